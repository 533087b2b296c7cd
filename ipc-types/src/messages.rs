use iceoryx2::prelude::*;

/// Length of a law name field; names are ASCII, NUL-padded.
pub const LAW_NAME_LEN: usize = 32;

/// A control law's name inside a message (fixed size, so it can be shared).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::LawName.v1")]
pub struct LawName {
    pub bytes: [u8; LAW_NAME_LEN],
}

impl Default for LawName {
    fn default() -> Self {
        Self {
            bytes: [0; LAW_NAME_LEN],
        }
    }
}

impl LawName {
    /// Truncates at `LAW_NAME_LEN` bytes (registry names are far shorter).
    pub fn new(s: &str) -> Self {
        let mut bytes = [0u8; LAW_NAME_LEN];
        let n = s.len().min(LAW_NAME_LEN);
        bytes[..n].copy_from_slice(&s.as_bytes()[..n]);
        Self { bytes }
    }
    /// The name, or `"<invalid>"` if a peer sent bytes that are not UTF-8.
    pub fn as_str(&self) -> &str {
        let n = self
            .bytes
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(LAW_NAME_LEN);
        core::str::from_utf8(&self.bytes[..n]).unwrap_or("<invalid>")
    }
}

/// Set on the plant's last state of a bounded run: peers finish when they see it.
pub const FLAG_END_OF_RUN: u32 = 1;
/// Set on the controller's last torque command (zero torque after a controlled stop).
pub const FLAG_FINAL_COMMAND: u32 = 2;

/// The plant's joint state after integrating up to `t`.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::JointState.v1")]
pub struct JointState {
    /// Tick index k (t = k·dt); strictly increasing within one plant run.
    pub seq: u64,
    /// CLOCK_MONOTONIC time of publishing, ns.
    pub stamp_ns: u64,
    /// Simulated time, s.
    pub t: f64,
    pub q: [f64; 2],
    pub qd: [f64; 2],
    /// Acceleration of the last integration step (under the torque held over it).
    pub qdd: [f64; 2],
    pub flags: u32,
    /// Random per plant start: a new value means the plant restarted.
    pub epoch: u32,
}

/// The desired motion for tick `seq`, published ahead of need.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::Setpoint.v1")]
pub struct Setpoint {
    /// The tick this setpoint is for.
    pub seq: u64,
    /// Its time, s (= seq·dt).
    pub t: f64,
    pub q_d: [f64; 2],
    pub qd_d: [f64; 2],
    pub qdd_d: [f64; 2],
    pub flags: u32,
    pub _pad: u32,
}

/// The torque the controller answers a joint state with.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::TorqueCommand.v1")]
pub struct TorqueCommand {
    /// Controller tick.
    pub seq: u64,
    /// `seq` of the joint state this torque answers.
    pub state_seq: u64,
    /// CLOCK_MONOTONIC time of publishing, ns.
    pub stamp_ns: u64,
    pub tau: [f64; 2],
    /// The law that computed it.
    pub controller: LawName,
    pub flags: u32,
    pub _pad: u32,
}

/// One record per controller tick.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::LoopTelemetry.v2")]
pub struct LoopTelemetry {
    pub tick: u64,
    /// CLOCK_MONOTONIC time of this tick's wake, ns (fault tests measure
    /// detection times against it).
    pub wake_ns: u64,
    pub state_seq: u64,
    pub t: f64,
    /// Wake time minus the absolute deadline, ns (lockstep: 0).
    pub wake_lateness_ns: i64,
    /// Time since the previous wake, ns.
    pub period_ns: i64,
    /// Time the law's update took, ns.
    pub compute_ns: u64,
    /// Wake time minus the used state's publish stamp, ns.
    pub state_age_ns: u64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub controller: LawName,
    /// 0 when running normally; otherwise the safe-state cause code.
    pub safe_state: u32,
    pub flags: u32,
    pub deadline_misses: u64,
    pub missing_setpoints: u64,
    /// Wake to torque published, ns: the whole work of the tick.
    pub work_ns: u64,
    /// On a swap tick (flag [`TELEMETRY_SWAP`]): new torque minus the previous tick's.
    pub torque_step: [f64; 2],
}

/// Telemetry flag: a law swap took effect on this tick.
pub const TELEMETRY_SWAP: u32 = 1;
/// Telemetry flag: another publisher's input stream took over on this tick.
pub const TELEMETRY_TAKEOVER: u32 = 2;
/// Telemetry flag: no fresh joint state this tick; the last one was used (a
/// bridged gap, README "Watchdogs").
pub const TELEMETRY_STATE_BRIDGED: u32 = 4;
/// Telemetry flag: no setpoint for this tick; the last reachable one was held.
pub const TELEMETRY_SETPOINT_BRIDGED: u32 = 8;
/// Telemetry flag: the gap bridged on this tick is longer than its grace.
pub const TELEMETRY_OVER_GRACE: u32 = 16;

/// One input stream's gaps over the run (README, "Watchdogs").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::GapCounts.v1")]
pub struct GapCounts {
    /// Gaps bridged (ended before the latch).
    pub bridged: u64,
    /// Of those, the ones longer than the grace.
    pub over_grace: u64,
    /// The longest gap, ns.
    pub max_ns: u64,
    /// Gaps that reached the latch.
    pub latched: u64,
}

/// Bytes of free text in a control request (parameter overrides, file paths).
pub const REQUEST_TEXT: usize = 1024;
/// Bytes of free text in a control reply (a message, or JSON for status/list).
pub const REPLY_TEXT: usize = 16384;

/// What an operator asks the daemon's control service.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::RequestKind.v1")]
pub enum RequestKind {
    /// The laws and their parameters (reply: JSON).
    List,
    /// Swap to `law`, with `text` = overrides `key=value` one per line.
    Swap,
    /// Change parameters of the running law (`text` = overrides), keeping its
    /// learned state.
    Set,
    /// Status (reply: JSON).
    Status,
    /// Save the running law's learned state to the file `text`.
    SaveState,
    /// Swap to the law saved in the file `text` (learned state restored).
    LoadState,
    /// Leave a latched safe state.
    Reset,
}

/// Request flag: swap back in the learned state of the law when it last ran.
pub const REQUEST_RESUME: u32 = 1;

#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlRequest.v1")]
pub struct ControlRequest {
    pub kind: RequestKind,
    pub flags: u32,
    /// Torque blending window for this swap, ticks (0: the daemon's default).
    pub blend_ticks: u32,
    pub law: LawName,
    pub text_len: u32,
    pub text: [u8; REQUEST_TEXT],
}

impl ControlRequest {
    pub fn new(kind: RequestKind, law: &str, text: &str) -> Self {
        let mut r = Self {
            kind,
            flags: 0,
            blend_ticks: 0,
            law: LawName::new(law),
            text_len: 0,
            text: [0; REQUEST_TEXT],
        };
        let n = text.len().min(REQUEST_TEXT);
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }
    pub fn text(&self) -> &str {
        let n = (self.text_len as usize).min(REQUEST_TEXT);
        core::str::from_utf8(&self.text[..n]).unwrap_or("")
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlReply.v1")]
pub struct ControlReply {
    /// 1 accepted, 0 rejected.
    pub ok: u32,
    pub text_len: u32,
    /// The tick at which the request took effect (swaps, sets).
    pub tick: u64,
    pub text: [u8; REPLY_TEXT],
}

impl ControlReply {
    pub fn new(ok: bool, tick: u64, text: &str) -> Self {
        let mut r = Self {
            ok: ok as u32,
            text_len: 0,
            tick,
            text: [0; REPLY_TEXT],
        };
        let n = text.len().min(REPLY_TEXT);
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }
    pub fn text(&self) -> &str {
        let n = (self.text_len as usize).min(REPLY_TEXT);
        core::str::from_utf8(&self.text[..n]).unwrap_or("")
    }
}

/// Percentiles of one timing distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::DistNs.v1")]
pub struct DistNs {
    pub count: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

/// The daemon's rolling summary, published once per second (`armctl stats`,
/// `armctl monitor`). Distributions cover the last second; counters the run.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::LoopStats.v2")]
pub struct LoopStats {
    pub tick: u64,
    pub t: f64,
    pub controller: LawName,
    pub e: [f64; 2],
    /// max |e| over the last second.
    pub max_abs_e: [f64; 2],
    pub wake_lateness: DistNs,
    pub period: DistNs,
    pub compute: DistNs,
    pub state_age: DistNs,
    pub work: DistNs,
    pub deadline_misses: u64,
    pub swaps: u64,
    /// Gaps in the joint-state and setpoint streams, over the run.
    pub state_gaps: GapCounts,
    pub setpoint_gaps: GapCounts,
    /// Tick records the daemon's reporter thread never got (statistics and
    /// the series CSV miss them), over the run.
    pub dropped_records: u64,
    /// Input messages rejected at the daemon's boundary, and torque or
    /// telemetry samples it could not publish, over the run.
    pub rejected_messages: u64,
    pub publish_failures: u64,
    /// 0: running; otherwise a safe-state cause code (see `SafeCause`).
    pub safe_state: u32,
    pub _pad: u32,
}

/// Why the daemon is in its **hold** safe state (telemetry code = discriminant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SafeCause {
    /// No new joint state for `safety.state_latch_ms`.
    StaleState = 1,
    /// No setpoint for `safety.setpoint_latch_ms`.
    SetpointTimeout = 2,
    /// A persistent stream of non-finite joint states.
    NonFiniteInput = 3,
    /// A joint left its position or velocity limits.
    JointLimit = 4,
    /// |e| beyond `tracking_tolerance`: the trajectory is aborted.
    TrackingError = 5,
    /// SIGINT/SIGTERM: controlled stop, then a final zero torque.
    Shutdown = 6,
    /// The law failed and so did the fallback (or the fallback is `hold`).
    LawFault = 7,
}

impl SafeCause {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StaleState => "stale_state",
            Self::SetpointTimeout => "setpoint_timeout",
            Self::NonFiniteInput => "non_finite_input",
            Self::JointLimit => "joint_limit",
            Self::TrackingError => "tracking_error",
            Self::Shutdown => "shutdown",
            Self::LawFault => "law_fault",
        }
    }
    pub fn from_code(c: u32) -> Option<Self> {
        Some(match c {
            1 => Self::StaleState,
            2 => Self::SetpointTimeout,
            3 => Self::NonFiniteInput,
            4 => Self::JointLimit,
            5 => Self::TrackingError,
            6 => Self::Shutdown,
            7 => Self::LawFault,
            _ => return None,
        })
    }
}
