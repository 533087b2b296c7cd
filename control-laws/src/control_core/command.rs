//! What goes into the core besides the inputs (commands, built off the
//! control thread) and what comes out besides the torque (events, carrying
//! back every law the core no longer needs so that it is freed elsewhere).

use crate::{Controller, LawError, MAX_STATE};

use super::guard::{LawFault, SafeCause};

/// A law owned by the core. The lifetime lets the in-process runner lend a law
/// it keeps (`&mut L` is a law too); the daemon's are `'static`.
pub type LawBox<'l> = Box<dyn Controller + 'l>;

/// A preallocated learned-state buffer that travels to the loop and back.
pub type StateBuf = Box<[f64; MAX_STATE]>;

pub fn state_buf() -> StateBuf {
    vec![0.0; MAX_STATE]
        .into_boxed_slice()
        .try_into()
        .expect("MAX_STATE numbers")
}

/// A new law, built and configured off the control thread.
pub struct SwapCmd<'l> {
    pub id: u64,
    pub law: LawBox<'l>,
    /// Take effect at this tick (scheduled swaps); `None`: the next tick.
    pub at_tick: Option<u64>,
    /// Carry the running law's learned state into the new one (`set`).
    pub transfer: bool,
    /// Blend old and new torque linearly over this many ticks (0: switch at once).
    pub blend_ticks: u32,
    pub buf: StateBuf,
}

pub enum Command<'l> {
    Swap(Box<SwapCmd<'l>>),
    SaveState {
        id: u64,
        buf: StateBuf,
    },
    /// Leave the latched safe state (if its condition has cleared).
    Reset {
        id: u64,
        /// Take effect at this tick (a replayed `armctl reset`); `None`: the next tick.
        at_tick: Option<u64>,
    },
    /// A fresh fallback law, after the previous one was used.
    Fallback(LawBox<'l>),
}

/// Something that happened in a tick, for the manager to log, count or free.
pub enum Event<'l> {
    /// A swap took effect at `tick` (the torque step is the new law's first
    /// torque minus the last one published).
    SwapDone {
        id: u64,
        tick: u64,
        from: &'static str,
        to: &'static str,
        torque_step: [f64; 2],
    },
    /// The law swapped out (after its blend, if any), to be dropped elsewhere.
    Returned { old: LawBox<'l>, buf: StateBuf },
    /// The new law refused the running law's state; it comes back to be dropped.
    SwapFailed {
        id: u64,
        tick: u64,
        error: LawError,
        new: LawBox<'l>,
    },
    StateSaved {
        id: u64,
        tick: u64,
        law: &'static str,
        n: usize,
        buf: StateBuf,
    },
    /// A safe state was latched.
    SafeState { tick: u64, cause: SafeCause },
    /// The active law failed and `fallback` took over in the same tick.
    Faulted {
        tick: u64,
        law: LawBox<'l>,
        fault: LawFault,
        fallback: &'static str,
    },
    /// The active law failed and there was no fallback: the core holds.
    FaultNoFallback {
        tick: u64,
        law: &'static str,
        fault: LawFault,
    },
    ResetDone {
        id: u64,
        tick: u64,
        result: Result<Option<SafeCause>, SafeCause>,
    },
    /// A law the core no longer needs, to be dropped elsewhere.
    Dropped { law: LawBox<'l> },
}

impl core::fmt::Debug for Event<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::SwapDone {
                id, tick, from, to, ..
            } => {
                write!(f, "SwapDone #{id} at {tick}: {from} -> {to}")
            }
            Self::Returned { old, .. } => write!(f, "Returned {}", old.name()),
            Self::SwapFailed {
                id, tick, error, ..
            } => {
                write!(f, "SwapFailed #{id} at {tick}: {error}")
            }
            Self::StateSaved {
                id, tick, law, n, ..
            } => {
                write!(f, "StateSaved #{id} at {tick}: {law}, {n} numbers")
            }
            Self::SafeState { tick, cause } => write!(f, "SafeState at {tick}: {cause}"),
            Self::Faulted {
                tick,
                law,
                fault,
                fallback,
            } => write!(
                f,
                "Faulted at {tick}: {} ({fault}) -> {fallback}",
                law.name()
            ),
            Self::FaultNoFallback { tick, law, fault } => {
                write!(f, "FaultNoFallback at {tick}: {law} ({fault})")
            }
            Self::ResetDone { id, tick, result } => {
                write!(f, "ResetDone #{id} at {tick}: {result:?}")
            }
            Self::Dropped { law } => write!(f, "Dropped {}", law.name()),
        }
    }
}

/// Events not yet taken by the manager. Fixed capacity: one tick emits at
/// most four, and the manager takes them every tick; while any wait, the core
/// holds back its next command (so a full channel only delays a swap).
pub const OUTBOX: usize = 8;

pub struct Outbox<'l> {
    items: [Option<Event<'l>>; OUTBOX],
    head: usize,
    len: usize,
    /// Events that found the outbox full (their laws were freed on the
    /// control thread: a manager that never takes its events).
    pub lost: u64,
}

impl Default for Outbox<'_> {
    fn default() -> Self {
        Self::new()
    }
}

impl<'l> Outbox<'l> {
    pub fn new() -> Self {
        Self {
            items: Default::default(),
            head: 0,
            len: 0,
            lost: 0,
        }
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn len(&self) -> usize {
        self.len
    }
    #[inline]
    pub fn push(&mut self, e: Event<'l>) {
        if self.len == OUTBOX {
            self.lost += 1;
            return;
        }
        self.items[(self.head + self.len) % OUTBOX] = Some(e);
        self.len += 1;
    }
    /// Hands the events to `take` in order, until it gives one back (no room
    /// on its side): that one and the rest stay for the next call.
    #[inline]
    pub fn drain(&mut self, mut take: impl FnMut(Event<'l>) -> Result<(), Event<'l>>) {
        while self.len > 0 {
            let Some(e) = self.items[self.head].take() else {
                break;
            };
            match take(e) {
                Ok(()) => {
                    self.head = (self.head + 1) % OUTBOX;
                    self.len -= 1;
                }
                Err(e) => {
                    self.items[self.head] = Some(e);
                    return;
                }
            }
        }
    }
}
