//! What the control loop and the supervisor thread tell each other: the
//! commands the supervisor hands the loop (`LoopCmd`, through a bounded
//! channel the loop polls with `try_recv`) and the reports the loop sends back
//! (`Report`, with `try_send`; laws it no longer needs come back in them, so
//! they are dropped on the supervisor's thread).

pub use control_laws::control_core::{state_buf, Event};

/// A command for the loop's core (laws built here, on this thread).
pub type LoopCmd = control_laws::control_core::Command<'static>;
pub type SwapCmd = control_laws::control_core::SwapCmd<'static>;

/// What the loop tells this thread each tick: every value of the tick's
/// telemetry sample too, computed once on the loop; the sample itself is
/// assembled and published here ([`TickRecord::telemetry`]), so no observer
/// of the telemetry topic touches the control thread.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickRecord {
    pub tick: u64,
    pub wake_ns: u64,
    pub state_seq: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub lateness_ns: i64,
    pub period_ns: i64,
    pub compute_ns: u64,
    pub state_age_ns: u64,
    /// Wake to the end of the tick's work (torque published, bookkeeping done).
    pub work_ns: u64,
    pub deadline_misses: u64,
    pub missing_setpoints: u64,
    pub swap: bool,
    /// `TELEMETRY_*` flags.
    pub flags: u32,
    /// 0 running; otherwise the safe-state cause code.
    pub safe_state: u32,
    /// On a swap tick: new torque minus the previous tick's.
    pub torque_step: [f64; 2],
    pub law: &'static str,
    /// Records the channel had no room for before this one.
    pub dropped_records: u64,
    /// Input messages rejected at the boundary, and samples not published, so far.
    pub rejected_messages: u64,
    pub publish_failures: u64,
    /// The input streams' gaps so far (README, "Watchdogs").
    pub state_gaps: rt_timing::watchdog::GapStats,
    pub setpoint_gaps: rt_timing::watchdog::GapStats,
}

impl TickRecord {
    /// The tick's sample on the telemetry topic.
    pub fn telemetry(&self) -> ipc_types::LoopTelemetry {
        ipc_types::LoopTelemetry {
            tick: self.tick,
            wake_ns: self.wake_ns,
            state_seq: self.state_seq,
            t: self.t,
            wake_lateness_ns: self.lateness_ns,
            period_ns: self.period_ns,
            compute_ns: self.compute_ns,
            state_age_ns: self.state_age_ns,
            e: self.e,
            tau: self.tau,
            controller: ipc_types::LawName::new(self.law),
            safe_state: self.safe_state,
            flags: self.flags,
            deadline_misses: self.deadline_misses,
            missing_setpoints: self.missing_setpoints,
            work_ns: self.work_ns,
            torque_step: self.torque_step,
        }
    }
}

pub enum Report {
    Tick(TickRecord),
    /// What the core reported (swaps, faults, safe states, laws to free here).
    Event(Event<'static>),
    /// Another publisher took over `input` (`joint_state`, `setpoint`) at `tick`.
    Takeover {
        tick: u64,
        input: &'static str,
        from: u128,
        to: u128,
    },
    /// The loop's node and ports exist. Requests are served from here on, so
    /// an answer to `status` means the whole daemon is up: nothing of it is
    /// still being created (a SIGKILL in the middle of iceoryx2 creating a
    /// service leaves a segment no cleanup finds).
    LoopUp,
    Done,
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every value of the telemetry sample comes from the record, in its own
    /// field (a field left out or crossed would show here).
    #[test]
    fn the_telemetry_sample_carries_every_value_of_the_record() {
        let r = TickRecord {
            tick: 7,
            wake_ns: 8,
            state_seq: 9,
            t: 0.25,
            e: [1.0, 2.0],
            tau: [3.0, 4.0],
            lateness_ns: -5,
            period_ns: 1_000_001,
            compute_ns: 11,
            state_age_ns: 12,
            work_ns: 13,
            deadline_misses: 14,
            missing_setpoints: 15,
            swap: true,
            flags: ipc_types::TELEMETRY_SWAP | ipc_types::TELEMETRY_TAKEOVER,
            safe_state: 3,
            torque_step: [0.5, 0.75],
            law: "ct-nominal",
            ..Default::default()
        };
        let m = r.telemetry();
        assert_eq!(
            m,
            ipc_types::LoopTelemetry {
                tick: 7,
                wake_ns: 8,
                state_seq: 9,
                t: 0.25,
                wake_lateness_ns: -5,
                period_ns: 1_000_001,
                compute_ns: 11,
                state_age_ns: 12,
                e: [1.0, 2.0],
                tau: [3.0, 4.0],
                controller: ipc_types::LawName::new("ct-nominal"),
                safe_state: 3,
                flags: ipc_types::TELEMETRY_SWAP | ipc_types::TELEMETRY_TAKEOVER,
                deadline_misses: 14,
                missing_setpoints: 15,
                work_ns: 13,
                torque_step: [0.5, 0.75],
            }
        );
    }
}
