//! How the three lockstep processes hand a tick over to each other.
//!
//! A lockstep tick is two hand-overs: the plant's state to the controller and
//! the controller's torque back. With [`Handshake::Event`] each waiter blocks on
//! the iceoryx2 event and each sender notifies it: a `sendto` and a wake-up per
//! hop, several µs each on a VM. With [`Handshake::Hybrid`] a waiter first
//! busy-polls its subscriber for a bounded time (`--handshake-spin-us`), and
//! only then blocks on the event. A sender whose peer is certainly still in its
//! spin window skips the notify, so on two CPUs a tick makes no syscall at all.
//!
//! Only the timing depends on this choice, never a value: every waiter waits
//! for the exact sample it needs, whichever way it is woken. A wake that is
//! skipped wrongly (a clock stepped, a peer with another spin setting) costs at
//! most one [`HYBRID_BLOCK_SLICE_NS`] of delay, because a blocked hybrid waiter
//! re-polls at that interval.

use clap::ValueEnum;

/// The lockstep hand-over (`--handshake`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum, Default)]
pub enum Handshake {
    /// For a process started on its own: `event`. The launcher resolves it
    /// for the three together (it knows their placement): `hybrid` when it
    /// pins plant and controller to CPUs of their own, `event` otherwise
    /// (e.g. several systems side by side, unpinned).
    #[default]
    Auto,
    /// Block on the iceoryx2 event at once; every sample is notified.
    Event,
    /// Busy-poll for up to `--handshake-spin-us`, then block on the event.
    Hybrid,
}

impl Handshake {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Auto => "auto",
            Self::Event => "event",
            Self::Hybrid => "hybrid",
        }
    }
}

/// Default bound of a hybrid waiter's spin, µs: a tick of the fastest law and
/// the plant's step take a few µs, so a peer answers well inside it on two
/// CPUs, and a waiter that shares its CPU with its peer wastes at most this
/// much before it blocks and lets the peer run.
pub const DEFAULT_SPIN_US: u64 = 50;

/// Longest bound accepted for `--handshake-spin-us`: a spin is a wait that
/// takes a core, and never an unbounded one.
pub const MAX_SPIN_US: u64 = 1000;

/// A blocked hybrid waiter re-polls at least this often: the bound on the
/// delay of a wake that was skipped wrongly.
pub const HYBRID_BLOCK_SLICE_NS: u64 = 1_000_000;

/// The resolved hand-over of one process.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Waiter {
    /// 0: event (no spin, always notify).
    spin_ns: u64,
}

impl Waiter {
    /// A process cannot see where its peers run, and all three must agree
    /// (the trajectory generator's pace depends on it), so `auto` is the
    /// event hand-over here: a process spins only when told to.
    pub fn new(h: Handshake, spin_us: u64) -> Self {
        let hybrid = h == Handshake::Hybrid;
        Self {
            spin_ns: if hybrid {
                spin_us.min(MAX_SPIN_US) * 1000
            } else {
                0
            },
        }
    }

    pub fn event() -> Self {
        Self { spin_ns: 0 }
    }

    pub fn is_hybrid(&self) -> bool {
        self.spin_ns > 0
    }

    pub fn name(&self) -> &'static str {
        if self.is_hybrid() {
            "hybrid"
        } else {
            "event"
        }
    }

    /// Waiter's side: true while a wait that began at `since_ns` should still
    /// poll instead of blocking.
    #[inline]
    pub fn spinning(&self, since_ns: u64, now_ns: u64) -> bool {
        now_ns.saturating_sub(since_ns) < self.spin_ns
    }

    /// How long one blocking wait may last before the waiter re-polls:
    /// `event_slice_ns` for the event hand-over (every sample is notified),
    /// at most [`HYBRID_BLOCK_SLICE_NS`] for the hybrid one.
    #[inline]
    pub fn block_slice(&self, event_slice_ns: u64) -> u64 {
        if self.is_hybrid() {
            event_slice_ns.min(HYBRID_BLOCK_SLICE_NS)
        } else {
            event_slice_ns
        }
    }

    /// Sender's side: true when the notify can be skipped because the peer,
    /// which began waiting no earlier than `peer_since_ns`, is certainly still
    /// polling at `now_ns` (half its spin window left as the margin, so its
    /// last poll before blocking comes after our sample).
    #[inline]
    pub fn peer_polling(&self, peer_since_ns: u64, now_ns: u64) -> bool {
        self.is_hybrid() && now_ns.saturating_sub(peer_since_ns) < self.spin_ns / 2
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_process_spins_only_when_told() {
        assert!(!Waiter::new(Handshake::Auto, 50).is_hybrid());
        assert!(!Waiter::new(Handshake::Event, 50).is_hybrid());
        assert!(Waiter::new(Handshake::Hybrid, 50).is_hybrid());
        // a zero bound is the event hand-over
        assert!(!Waiter::new(Handshake::Hybrid, 0).is_hybrid());
    }

    #[test]
    fn spin_is_bounded() {
        let w = Waiter::new(Handshake::Hybrid, 1_000_000);
        assert!(w.spinning(0, MAX_SPIN_US * 1000 - 1));
        assert!(!w.spinning(0, MAX_SPIN_US * 1000));
        assert_eq!(w.block_slice(100_000_000), HYBRID_BLOCK_SLICE_NS);
        assert_eq!(Waiter::event().block_slice(100_000_000), 100_000_000);
    }

    #[test]
    fn notify_is_skipped_only_well_inside_the_peers_spin() {
        let w = Waiter::new(Handshake::Hybrid, 50);
        assert!(w.peer_polling(1_000, 1_000 + 24_999));
        assert!(!w.peer_polling(1_000, 1_000 + 25_000));
        // a stamp from the future (another clock) never skips by accident of
        // underflow: saturating, so it counts as "just started", which is
        // what the peer's own clock says too
        assert!(w.peer_polling(2_000, 1_000));
        assert!(!Waiter::event().peer_polling(1_000, 1_000));
    }
}
