//! The control-event topic (`events`): what happened to the control, once
//! per occurrence, so that a recording and a live viewer show it in order
//! with the signals. The daemon's supervisor thread publishes swaps,
//! parameter changes, safe states, alarms, fallbacks, resets and takeovers;
//! plant-sim publishes the changes of the true arm on the same topic
//! (`source` says who). Neither publishes from a control loop's tick.
//!
//! Fixed size, like every message: names and texts are NUL-padded bytes,
//! cut at their length (a text longer than [`EVENT_DETAIL_LEN`] is
//! truncated on a UTF-8 boundary).

use iceoryx2::prelude::*;

use crate::LawName;

/// Length of the key field (a parameter name, a safe-state cause, an input).
pub const EVENT_KEY_LEN: usize = 32;
/// Length of the free-text field (overrides, an error, a fault).
pub const EVENT_DETAIL_LEN: usize = 160;

/// `SwapRequested.key`: `armctl swap`.
pub const REQUESTED_SWAP: &str = "swap";
/// `SwapRequested.key`: `armctl set`.
pub const REQUESTED_SET: &str = "set";
/// `SwapRequested.key`: `armctl load-state`.
pub const REQUESTED_LOAD_STATE: &str = "load_state";
/// `SwapApplied.key`: a swap the daemon built at start.
pub const SWAP_ORIGIN_SCHEDULED: &str = "scheduled";
/// `SwapApplied.key`: a swap an operator requested.
pub const SWAP_ORIGIN_REQUESTED: &str = "requested";

/// Who published an event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventSource {
    /// The controller daemon's supervisor thread.
    Daemon = 1,
    /// plant-sim.
    Plant = 2,
}

impl EventSource {
    pub fn from_code(c: u32) -> Option<Self> {
        [Self::Daemon, Self::Plant]
            .into_iter()
            .find(|s| *s as u32 == c)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Daemon => "daemon",
            Self::Plant => "plant",
        }
    }
}

/// What happened. The fields each kind fills are listed per variant; the
/// others stay zero (NaN for `old`/`new`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum EventKind {
    /// `armctl swap|set|load-state` accepted and handed to the loop. `law`:
    /// the law asked for, `other`: the running one, `detail`: the overrides
    /// (or the state file). `tick`: the newest tick the supervisor knew.
    /// `key`: the request ([`REQUESTED_SWAP`], [`REQUESTED_SET`],
    /// [`REQUESTED_LOAD_STATE`]); `values`: the blend the swap was handed
    /// to the loop with (ticks) and 1 for `--resume` (else 0). Recordings
    /// made before these were added have an empty key.
    SwapRequested = 1,
    /// A swap took effect (requested or scheduled). `other` → `law`,
    /// `values`: the torque step (new torque minus the previous tick's).
    /// `key`: [`SWAP_ORIGIN_SCHEDULED`] (built at start: `--swap-at`, a
    /// replay's commands) or [`SWAP_ORIGIN_REQUESTED`] (empty in older
    /// recordings).
    SwapApplied = 2,
    /// A swap, set or load-state refused, by the supervisor (bad law, bad
    /// parameter, busy) or by the loop (the new law refused the state).
    /// `law`: the law asked for, `key`: the refusal's cause, `detail`: why.
    SwapRefused = 3,
    /// One parameter of the running law changed (an applied `set`, or a swap
    /// to the same law). `key`: the parameter, `old`/`new`: its values (NaN
    /// if not a number; `detail` then has both as TOML).
    ParamChanged = 4,
    /// A safe state was latched. `key`: its cause.
    SafeStateEntered = 5,
    /// `armctl reset` left the safe state. `key`: the cause it had.
    SafeStateExited = 6,
    /// The running law failed and `other` took over in the same tick
    /// (`other` = `hold` when there was no fallback). `law`: the failed law,
    /// `detail`: the fault.
    LawFault = 7,
    /// `armctl reset` answered by the loop. `key`: `left_hold`,
    /// `nothing_latched` or `still_holding`; `detail`: the cause.
    Reset = 8,
    /// Another publisher's input stream took over. `key`: the input
    /// (`joint_state`, `setpoint`), `detail`: from and to publisher ids.
    Takeover = 9,
    /// plant-sim changed the true arm. `key`: the arm parameter (`mp`, ...),
    /// `old`/`new`: its values, `detail`: where the change came from
    /// (`events[i]` or `armctl plant set`). `tick`: the joint state's `seq`
    /// from which the change acts; `stamp_ns`: that state's stamp.
    PlantChange = 10,
}

impl EventKind {
    pub const ALL: [EventKind; 10] = [
        Self::SwapRequested,
        Self::SwapApplied,
        Self::SwapRefused,
        Self::ParamChanged,
        Self::SafeStateEntered,
        Self::SafeStateExited,
        Self::LawFault,
        Self::Reset,
        Self::Takeover,
        Self::PlantChange,
    ];
    pub fn from_code(c: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == c)
    }
    /// The name in recordings and on the live bridge.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SwapRequested => "swap_requested",
            Self::SwapApplied => "swap",
            Self::SwapRefused => "swap_refused",
            Self::ParamChanged => "param_changed",
            Self::SafeStateEntered => "safe_state_entered",
            Self::SafeStateExited => "safe_state_exited",
            Self::LawFault => "law_fault",
            Self::Reset => "reset",
            Self::Takeover => "takeover",
            Self::PlantChange => "plant_change",
        }
    }
}

/// One control event.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlEvent.v1")]
pub struct ControlEvent {
    /// Per publisher, from 1: a gap is a lost event.
    pub seq: u64,
    /// The publisher's start instant (CLOCK_MONOTONIC, ns): a restarted
    /// publisher starts a new sequence.
    pub epoch: u64,
    /// The controller tick the event belongs to (plant: the state's seq).
    pub tick: u64,
    /// CLOCK_MONOTONIC, ns: when the publisher learned of it (plant: the
    /// stamp of the state from which the change acts).
    pub stamp_ns: u64,
    /// [`EventSource`] code.
    pub source: u32,
    /// [`EventKind`] code.
    pub kind: u32,
    pub law: LawName,
    pub other: LawName,
    pub key: [u8; EVENT_KEY_LEN],
    pub old: f64,
    pub new: f64,
    pub values: [f64; 2],
    pub detail_len: u32,
    pub _pad: u32,
    pub detail: [u8; EVENT_DETAIL_LEN],
}

impl Default for ControlEvent {
    fn default() -> Self {
        Self {
            seq: 0,
            epoch: 0,
            tick: 0,
            stamp_ns: 0,
            source: 0,
            kind: 0,
            law: LawName::default(),
            other: LawName::default(),
            key: [0; EVENT_KEY_LEN],
            old: f64::NAN,
            new: f64::NAN,
            values: [0.0; 2],
            detail_len: 0,
            _pad: 0,
            detail: [0; EVENT_DETAIL_LEN],
        }
    }
}

/// The longest prefix of `s` of at most `n` bytes that ends on a char boundary.
fn cut(s: &str, n: usize) -> &str {
    let mut end = s.len().min(n);
    while !s.is_char_boundary(end) {
        end -= 1;
    }
    &s[..end]
}

impl ControlEvent {
    pub fn new(source: EventSource, kind: EventKind, tick: u64, stamp_ns: u64) -> Self {
        Self {
            source: source as u32,
            kind: kind as u32,
            tick,
            stamp_ns,
            ..Self::default()
        }
    }
    pub fn law(mut self, s: &str) -> Self {
        self.law = LawName::new(s);
        self
    }
    pub fn other(mut self, s: &str) -> Self {
        self.other = LawName::new(s);
        self
    }
    pub fn key(mut self, s: &str) -> Self {
        let s = cut(s, EVENT_KEY_LEN);
        self.key = [0; EVENT_KEY_LEN];
        self.key[..s.len()].copy_from_slice(s.as_bytes());
        self
    }
    pub fn change(mut self, old: f64, new: f64) -> Self {
        self.old = old;
        self.new = new;
        self
    }
    pub fn values(mut self, v: [f64; 2]) -> Self {
        self.values = v;
        self
    }
    pub fn detail(mut self, s: &str) -> Self {
        let s = cut(s, EVENT_DETAIL_LEN);
        self.detail = [0; EVENT_DETAIL_LEN];
        self.detail[..s.len()].copy_from_slice(s.as_bytes());
        self.detail_len = s.len() as u32;
        self
    }

    pub fn source(&self) -> Option<EventSource> {
        EventSource::from_code(self.source)
    }
    pub fn kind(&self) -> Option<EventKind> {
        EventKind::from_code(self.kind)
    }
    /// The kind's name, or `unknown(<code>)` for a code from another build.
    pub fn kind_name(&self) -> String {
        self.kind()
            .map(|k| k.as_str().to_string())
            .unwrap_or_else(|| format!("unknown({})", self.kind))
    }
    /// The key, up to its first NUL; `None` if a peer sent bytes that are
    /// not UTF-8.
    pub fn key_str(&self) -> Option<&str> {
        let n = self
            .key
            .iter()
            .position(|&b| b == 0)
            .unwrap_or(EVENT_KEY_LEN);
        core::str::from_utf8(&self.key[..n]).ok()
    }
    /// The detail text; `None` if its length is out of range or it is not UTF-8.
    pub fn detail_str(&self) -> Option<&str> {
        let n = self.detail_len as usize;
        if n > EVENT_DETAIL_LEN {
            return None;
        }
        core::str::from_utf8(&self.detail[..n]).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn texts_are_cut_on_a_char_boundary_and_read_back() {
        let long = "é".repeat(200);
        let e = ControlEvent::new(EventSource::Daemon, EventKind::SwapRefused, 7, 1)
            .key(&long)
            .detail(&long);
        assert_eq!(e.key_str().unwrap().len(), EVENT_KEY_LEN);
        assert_eq!(e.detail_str().unwrap().len(), EVENT_DETAIL_LEN);
        assert_eq!(e.kind(), Some(EventKind::SwapRefused));
        let mut bad = e;
        bad.detail_len = u32::MAX;
        assert_eq!(bad.detail_str(), None);
        bad.kind = 99;
        assert_eq!(bad.kind_name(), "unknown(99)");
        for k in EventKind::ALL {
            assert_eq!(EventKind::from_code(k as u32), Some(k));
        }
    }
}
