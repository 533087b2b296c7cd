/// The safe-state vocabulary the core and the messages share (`vocab`); on
/// the wire it travels as its code (`LoopTelemetry::safe_state`,
/// `LoopStats::safe_state`).
pub use vocab::SafeCause;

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
    /// The name if it is printable ASCII followed by NUL padding only (a
    /// full 32-byte name has no padding), else why not.
    pub fn parse(&self) -> Result<&str, TextError> {
        let n = self
            .bytes
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(LAW_NAME_LEN);
        if let Some(at) = self.bytes[..n].iter().position(|b| !b.is_ascii_graphic()) {
            return Err(TextError::LawNameNotAscii {
                at,
                byte: self.bytes[at],
            });
        }
        if let Some(i) = self.bytes[n..].iter().position(|&b| b != 0) {
            return Err(TextError::LawNameBadPadding {
                at: n + i,
                byte: self.bytes[n + i],
            });
        }
        // Printable ASCII is UTF-8.
        Ok(core::str::from_utf8(&self.bytes[..n]).unwrap_or_default())
    }
    /// The name for display, or `"<invalid>"` if a peer sent bytes that are not
    /// a valid name (see [`LawName::parse`] for the reason).
    pub fn as_str(&self) -> &str {
        self.parse().unwrap_or("<invalid>")
    }
}

/// Set on the plant's last state of a bounded run: peers finish when they see it.
pub const FLAG_END_OF_RUN: u32 = 1;
/// Set on the controller's last torque command (zero torque after a controlled stop).
pub const FLAG_FINAL_COMMAND: u32 = 2;

/// Set on the plant's state of a tick at which the true arm changed (a
/// scheduled `[[events]]` entry or an `armctl plant set`): the change acts
/// from this state on.
pub const FLAG_PLANT_EVENT: u32 = 4;

/// Set on every state the plant publishes after its integration failed
/// (non-finite or runaway): the state is the last finite one, frozen, and
/// the plant is in its safe state (zero torque or the brake). The
/// controller holds (`plant_fault`); the plant stops once it has answered.
pub const FLAG_PLANT_FAULT: u32 = 8;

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
/// Telemetry flag: the active law (`external`) gave no answer in time and
/// the fallback's torque was sent on this tick (`controller` names the
/// fallback); the law stays active until `overrun_limit` such ticks in a row.
pub const TELEMETRY_STAND_IN: u32 = 32;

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

/// Bytes of free text in a control request (parameter overrides).
pub const REQUEST_TEXT: usize = 1024;
/// Bytes of free text in a control reply (a message, or JSON for status/list).
pub const REPLY_TEXT: usize = 16384;

/// What an operator asks the daemon's control service.
///
/// A Rust-side type only: on the bus the kind is the plain `u32`
/// [`ControlRequest::kind`], because a foreign peer (another language's
/// bindings, a broken client) can put any value there, and an out-of-range
/// discriminant in a Rust enum is undefined behaviour. Decode it with
/// [`ControlRequest::kind`]/[`RequestKind::try_from`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum RequestKind {
    /// The laws and their parameters (reply: JSON).
    List = 0,
    /// Swap to `law`, with `text` = overrides `key=value` one per line.
    Swap = 1,
    /// Change parameters of the running law (`text` = overrides), keeping its
    /// learned state.
    Set = 2,
    /// Status (reply: JSON).
    Status = 3,
    // 4 and 5 were save-state and load-state with a file path in `text`;
    // a learned state now travels in the messages of the state service
    // (`crate::state`), and the daemon opens no path a peer names.
    /// Leave a latched safe state.
    Reset = 6,
}

impl RequestKind {
    pub const ALL: [RequestKind; 5] =
        [Self::List, Self::Swap, Self::Set, Self::Status, Self::Reset];
    pub fn as_str(self) -> &'static str {
        match self {
            Self::List => "list",
            Self::Swap => "swap",
            Self::Set => "set",
            Self::Status => "status",
            Self::Reset => "reset",
        }
    }
}

impl TryFrom<u32> for RequestKind {
    type Error = RequestError;
    fn try_from(v: u32) -> Result<Self, RequestError> {
        Self::ALL
            .iter()
            .copied()
            .find(|k| *k as u32 == v)
            .ok_or(RequestError::UnknownKind(v))
    }
}

/// Why the bytes of a text field are not acceptable. Text is validated, never
/// silently replaced: an override list that is not UTF-8 must not turn into
/// "no overrides".
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TextError {
    #[error("text_len {len} is beyond the {max}-byte text field")]
    TooLong { len: u32, max: usize },
    #[error("text is not valid UTF-8 (first bad byte at offset {at})")]
    InvalidUtf8 { at: usize },
    #[error("law name byte {at} is 0x{byte:02x}: a law name is printable ASCII")]
    LawNameNotAscii { at: usize, byte: u8 },
    #[error("law name has byte 0x{byte:02x} at {at} after its NUL terminator: the padding must be all NUL")]
    LawNameBadPadding { at: usize, byte: u8 },
}

/// Why a control request is refused before it is looked at further.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RequestError {
    #[error("unknown request kind {0} (known: 0 list, 1 swap, 2 set, 3 status, 6 reset; save-state and load-state are requests of the state service)")]
    UnknownKind(u32),
    #[error("unknown request flag bits 0x{0:x} (known: 0x1 resume)")]
    UnknownFlags(u32),
    #[error("law name: {0}")]
    LawName(TextError),
    #[error("text: {0}")]
    Text(TextError),
    #[error("blend_ticks {got} is beyond the limit {max}")]
    BlendTooLong { got: u32, max: u32 },
}

impl RequestError {
    /// A short stable name per cause, for counting rejections.
    pub fn cause(&self) -> &'static str {
        match self {
            Self::UnknownKind(_) => "unknown_kind",
            Self::UnknownFlags(_) => "unknown_flags",
            Self::LawName(_) => "bad_law_name",
            Self::Text(TextError::TooLong { .. }) => "text_too_long",
            Self::Text(_) => "text_not_utf8",
            Self::BlendTooLong { .. } => "blend_too_long",
        }
    }
}

/// Validates a length-prefixed UTF-8 text field.
pub(crate) fn checked_text(bytes: &[u8], len: u32) -> Result<&str, TextError> {
    let n = len as usize;
    if n > bytes.len() {
        return Err(TextError::TooLong {
            len,
            max: bytes.len(),
        });
    }
    core::str::from_utf8(&bytes[..n]).map_err(|e| TextError::InvalidUtf8 {
        at: e.valid_up_to(),
    })
}

/// Request flag: swap back in the learned state of the law when it last ran.
pub const REQUEST_RESUME: u32 = 1;
/// Every request flag bit the daemon knows; any other bit is refused.
pub const REQUEST_FLAGS: u32 = REQUEST_RESUME;

/// A control request as it crosses the bus: only plain integers and bytes, so
/// every bit pattern a peer can send is a valid value (see [`crate::bits`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlRequest.v3")]
pub struct ControlRequest {
    /// A [`RequestKind`] discriminant (any other value is refused by name).
    pub kind: u32,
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
            kind: kind as u32,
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
    /// The decoded kind, or the unknown value.
    pub fn kind(&self) -> Result<RequestKind, RequestError> {
        RequestKind::try_from(self.kind)
    }
    /// The text, or why its bytes are refused (beyond the buffer, not UTF-8).
    pub fn text(&self) -> Result<&str, TextError> {
        checked_text(&self.text, self.text_len)
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlReply.v3")]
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
        // Cut at a char boundary, so the reply text stays valid UTF-8.
        let mut n = text.len().min(REPLY_TEXT);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }
    /// The text, or why its bytes are refused.
    pub fn text(&self) -> Result<&str, TextError> {
        checked_text(&self.text, self.text_len)
    }
}

/// Bytes of text in a plant control request (`mp=5 v1=3.5`).
pub const PLANT_REQUEST_TEXT: usize = 256;
/// Bytes of text in a plant control reply.
pub const PLANT_REPLY_TEXT: usize = 1024;

/// What an operator asks the plant's control service (a Rust-side type; on
/// the bus the plain `u32` [`PlantRequest::kind`], like [`RequestKind`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum PlantRequestKind {
    /// Change the true arm: `text` = `KEY=VALUE ...` (mp, m20, v1, v2, c1, c2),
    /// applied at the plant's next tick.
    Set = 0,
    /// The plant's current parameters and the changes applied so far (JSON).
    Get = 1,
}

impl PlantRequestKind {
    pub const ALL: [PlantRequestKind; 2] = [Self::Set, Self::Get];
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Set => "set",
            Self::Get => "get",
        }
    }
}

/// Why a plant request is refused before its text is read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlantRequestError {
    #[error("unknown plant request kind {0} (known: 0 set, 1 get)")]
    UnknownKind(u32),
    #[error("unknown plant request flag bits 0x{0:x} (none are defined)")]
    UnknownFlags(u32),
    #[error("text: {0}")]
    Text(TextError),
}

impl PlantRequestError {
    pub fn cause(&self) -> &'static str {
        match self {
            Self::UnknownKind(_) => "unknown_kind",
            Self::UnknownFlags(_) => "unknown_flags",
            Self::Text(TextError::TooLong { .. }) => "text_too_long",
            Self::Text(_) => "text_not_utf8",
        }
    }
}

/// A plant control request as it crosses the bus: plain integers and bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::PlantRequest.v1")]
pub struct PlantRequest {
    /// A [`PlantRequestKind`] discriminant (any other value is refused by name).
    pub kind: u32,
    /// No flag is defined: any bit set is refused.
    pub flags: u32,
    pub text_len: u32,
    pub text: [u8; PLANT_REQUEST_TEXT],
}

impl PlantRequest {
    pub fn new(kind: PlantRequestKind, text: &str) -> Self {
        let mut r = Self {
            kind: kind as u32,
            flags: 0,
            text_len: 0,
            text: [0; PLANT_REQUEST_TEXT],
        };
        let n = text.len().min(PLANT_REQUEST_TEXT);
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }
    /// The kind and the text, or why the request is refused.
    pub fn decode(&self) -> Result<(PlantRequestKind, &str), PlantRequestError> {
        let kind = PlantRequestKind::ALL
            .iter()
            .copied()
            .find(|k| *k as u32 == self.kind)
            .ok_or(PlantRequestError::UnknownKind(self.kind))?;
        if self.flags != 0 {
            return Err(PlantRequestError::UnknownFlags(self.flags));
        }
        let text = checked_text(&self.text, self.text_len).map_err(PlantRequestError::Text)?;
        Ok((kind, text))
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::PlantReply.v1")]
pub struct PlantReply {
    /// 1 accepted, 0 rejected.
    pub ok: u32,
    pub text_len: u32,
    /// The tick from which an accepted change acts.
    pub tick: u64,
    pub text: [u8; PLANT_REPLY_TEXT],
}

impl PlantReply {
    pub fn new(ok: bool, tick: u64, text: &str) -> Self {
        let mut r = Self {
            ok: ok as u32,
            text_len: 0,
            tick,
            text: [0; PLANT_REPLY_TEXT],
        };
        let mut n = text.len().min(PLANT_REPLY_TEXT);
        while !text.is_char_boundary(n) {
            n -= 1;
        }
        r.text[..n].copy_from_slice(&text.as_bytes()[..n]);
        r.text_len = n as u32;
        r
    }
    pub fn text(&self) -> Result<&str, TextError> {
        checked_text(&self.text, self.text_len)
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

#[cfg(test)]
mod plant_request_tests {
    use super::*;

    /// What a hostile peer can put in a plant request is refused by name,
    /// never read past its buffer or as an out-of-range enum.
    #[test]
    fn hostile_plant_requests_are_refused_naming_the_cause() {
        let ok = PlantRequest::new(PlantRequestKind::Set, "mp=5");
        assert_eq!(ok.decode(), Ok((PlantRequestKind::Set, "mp=5")));
        let mut r = ok;
        r.kind = u32::MAX;
        assert_eq!(r.decode(), Err(PlantRequestError::UnknownKind(u32::MAX)));
        let mut r = ok;
        r.flags = 1;
        assert_eq!(r.decode(), Err(PlantRequestError::UnknownFlags(1)));
        let mut r = ok;
        r.text_len = PLANT_REQUEST_TEXT as u32 + 1;
        assert_eq!(r.decode().unwrap_err().cause(), "text_too_long");
        let mut r = ok;
        r.text[1] = 0xc0;
        assert_eq!(r.decode().unwrap_err().cause(), "text_not_utf8");
        let long = "x".repeat(5000);
        assert_eq!(
            PlantReply::new(true, 1, &long).text().unwrap().len(),
            PLANT_REPLY_TEXT
        );
    }
}
