use rt_timing::watchdog::GapStats;
use rt_timing::Distribution;
use serde::{Deserialize, Serialize};

/// What the controller daemon writes at the end of a run (`--summary-json`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ControllerSummary {
    pub controller: String,
    pub mode: String,
    pub rate_hz: f64,
    /// Simulated time covered by the ticks, s.
    pub duration_s: f64,
    pub ticks: u64,
    /// Eqs 45-46 over the run.
    pub i1: f64,
    pub i2: f64,
    pub residual_i1: f64,
    pub residual_i2: f64,
    pub max_abs_e1: f64,
    pub max_abs_e2: f64,
    pub rms_tau1: f64,
    pub rms_tau2: f64,
    /// Wall time from the first tick's wake to the last one's, s (lockstep
    /// throughput = duration_s / loop_wall_s).
    pub loop_wall_s: f64,
    /// Ticks whose work did not finish before the next deadline, plus skipped periods.
    pub deadline_misses: u64,
    /// Ticks for which no setpoint had arrived (the previous one was held).
    pub missing_setpoints: u64,
    /// Ticks whose newest state was older than the previous tick's.
    pub stale_states: u64,
    /// Gaps in the joint-state and setpoint streams: bridged (below or past
    /// the grace) and latched (README, "Watchdogs").
    pub state_gaps: GapStats,
    pub setpoint_gaps: GapStats,
    /// Messages dropped at the boundary for NaN/Inf or a non-increasing sequence.
    pub rejected_messages: u64,
    /// The same by cause, both inputs together (`rejected.other_stream`: from a
    /// publisher that is not the one followed).
    pub rejected: RejectCounts,
    /// The same per input.
    pub rejected_states: RejectCounts,
    pub rejected_setpoints: RejectCounts,
    /// Every takeover of an input by another publisher (after the followed one
    /// timed out and the new one proved itself).
    pub takeovers: Vec<TakeoverEntry>,
    /// Control requests refused, by cause (`unknown_kind`, `text_not_utf8`,
    /// `text_too_long`, `bad_law_name`, `unknown_flags`, `blend_too_long`,
    /// `refused`).
    pub rejected_requests_by_cause: std::collections::BTreeMap<String, u64>,
    /// Tick records the reporter thread could not take (statistics and series
    /// miss them; the control itself is unaffected).
    pub dropped_records: u64,
    /// Torque or telemetry samples the daemon could not publish (iceoryx2
    /// refused the loan or the send).
    pub publish_failures: u64,
    /// Outputs that could not be written completely (the run fails when any is).
    pub outputs_failed: Vec<crate::output::OutputFailure>,
    pub wake_lateness_ns: Distribution,
    pub period_ns: Distribution,
    pub compute_ns: Distribution,
    pub state_age_ns: Distribution,
    /// Wake to torque published, ticks without a swap.
    pub tick_work_ns: Distribution,
    /// The same for the ticks on which a swap took effect.
    pub swap_tick_work_ns: Distribution,
    /// Every swap of the run, in order.
    pub swaps: Vec<SwapEntry>,
    /// Control requests refused (unknown law, bad parameter, busy...).
    pub rejected_requests: u64,
    /// Supervisor rounds started early by a client's wake-up
    /// (`ipc_types::control_wake`) rather than by the 5 ms round timer.
    #[serde(default)]
    pub control_wakeups: u64,
    /// The safe state latched at the end of the run (None: running normally).
    pub safe_state: Option<String>,
    /// Every safe state entered, in order.
    pub safe_states: Vec<SafeStateEntry>,
    /// Laws that failed and what replaced them.
    pub alarms: Vec<AlarmEntry>,
    /// Updates that exceeded safety.compute_budget_us (for `external`, a
    /// tick its law process did not answer in time counts too).
    pub overruns: u64,
    /// Ticks whose torque the fallback computed in place of an `external`
    /// law that gave no answer in time (the law stayed active).
    #[serde(default)]
    pub stand_in_ticks: u64,
    /// Heap allocations made on the control thread while the loop ran
    /// (counted by the daemon's allocator; 0 is the design).
    pub loop_allocations: u64,
    /// Allocations iceoryx2 0.10 makes inside our calls on the loop: one small
    /// shared-state object per published sample (two per tick) in
    /// `Publisher::loan_uninit`, plus connection bookkeeping when peers come or go.
    pub ipc_publish_allocations: u64,
    /// Final θ̂ for laws that estimate θ.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub theta_hat: Option<Vec<f64>>,
    /// Threads of the daemon that did not answer at the end of the run (the
    /// summary then lacks their figures; the run fails).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub unresponsive_threads: Vec<String>,
    /// The last command was the final zero torque (flagged for the plant).
    #[serde(default)]
    pub final_zero_torque: bool,
    /// How the run ended (`"completed"`, `"SIGTERM"`, `"error: …"`).
    pub exit: vocab::Exit,
}

/// What the plant writes at the end of a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PlantSummary {
    pub mode: String,
    pub steps: u64,
    /// Steps for which the torque answering the previous state had not arrived in time.
    pub late_commands: u64,
    /// Steps run on zero torque because no fresh command arrived within the timeout.
    pub zero_torque_steps: u64,
    /// Gaps in the torque stream: bridged on the last command, or latched
    /// into the safe state (README, "Watchdogs").
    pub command_gaps: GapStats,
    pub rejected_messages: u64,
    /// Plant publish of state k → plant receipt of the torque answering k.
    pub e2e_ns: Distribution,
    pub wake_lateness_ns: Distribution,
    pub exit: vocab::Exit,
    /// The plant's fault bookkeeping (safe state, detections, rejected-by-cause).
    #[serde(flatten)]
    pub faults: serde_json::Map<String, serde_json::Value>,
}

/// What the trajectory generator writes at the end of a run.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TrajectorySummary {
    pub mode: String,
    pub setpoints_published: u64,
    pub exit: vocab::Exit,
}

/// Writes `value` as pretty JSON, atomically (temp file + rename).
pub fn write_json<T: Serialize>(path: &std::path::Path, value: &T) -> std::io::Result<()> {
    crate::output::write_file(
        path,
        (serde_json::to_string_pretty(value)? + "\n").as_bytes(),
    )
}

/// One swap in a run's summary.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SwapEntry {
    pub tick: u64,
    pub from: String,
    pub to: String,
    /// |τ(k) − τ(k−1)| per joint at the swap tick, N·m.
    pub torque_step: [f64; 2],
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct SafeStateEntry {
    pub tick: u64,
    pub cause: String,
}

#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct AlarmEntry {
    pub tick: u64,
    pub law: String,
    pub fault: String,
    pub fallback: String,
}

/// Input messages the daemon dropped, by cause.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct RejectCounts {
    pub non_finite: u64,
    /// seq not above the last accepted one of the followed stream (joint
    /// states: of the same epoch; setpoints: their tick).
    pub not_newer: u64,
    /// From a publisher other than the followed one.
    pub other_stream: u64,
}

impl RejectCounts {
    pub fn total(&self) -> u64 {
        self.non_finite + self.not_newer + self.other_stream
    }
    pub fn plus(&self, o: &Self) -> Self {
        Self {
            non_finite: self.non_finite + o.non_finite,
            not_newer: self.not_newer + o.not_newer,
            other_stream: self.other_stream + o.other_stream,
        }
    }
}

/// A new publisher took over an input of the daemon.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TakeoverEntry {
    pub tick: u64,
    /// `joint_state` or `setpoint`.
    pub input: String,
    /// iceoryx2 publisher ids (hex) of the old and the new stream.
    pub from: String,
    pub to: String,
}
