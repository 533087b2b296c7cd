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
#[type_name("arm::LoopTelemetry.v1")]
pub struct LoopTelemetry {
    pub tick: u64,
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
}
