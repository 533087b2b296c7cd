//! What the control loop and the supervisor thread tell each other: the
//! commands the supervisor hands the loop (`LoopCmd`, through a bounded
//! channel the loop polls with `try_recv`) and the reports the loop sends back
//! (`Report`, with `try_send`; laws it no longer needs come back in them, so
//! they are dropped on the supervisor's thread).

use control_laws::{Controller, LawError, MAX_STATE};

/// A preallocated learned-state buffer that travels to the loop and back.
pub type StateBuf = Box<[f64; MAX_STATE]>;

pub fn state_buf() -> StateBuf {
    vec![0.0; MAX_STATE]
        .into_boxed_slice()
        .try_into()
        .expect("MAX_STATE numbers")
}

/// A new law for the loop, built and configured here.
pub struct SwapCmd {
    pub id: u64,
    pub law: Box<dyn Controller>,
    /// Take effect at this tick (scheduled swaps); `None`: the next tick.
    pub at_tick: Option<u64>,
    /// Carry the running law's learned state into the new one (`set`).
    pub transfer: bool,
    /// Blend old and new torque linearly over this many ticks (0: switch at once).
    pub blend_ticks: u32,
    pub buf: StateBuf,
}

pub enum LoopCmd {
    Swap(Box<SwapCmd>),
    SaveState {
        id: u64,
        buf: StateBuf,
    },
    /// Leave the latched safe state (if its condition has cleared).
    Reset {
        id: u64,
    },
    /// A fresh fallback law, after the previous one was used.
    Fallback(Box<dyn Controller>),
}

/// What the loop tells this thread each tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickRecord {
    pub tick: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub lateness_ns: i64,
    pub period_ns: i64,
    pub compute_ns: u64,
    pub state_age_ns: u64,
    pub work_ns: u64,
    pub deadline_misses: u64,
    pub swap: bool,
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

pub enum Report {
    Tick(TickRecord),
    /// A swap took effect at `tick` (the torque step is the new law's first
    /// torque minus the last one published).
    SwapDone {
        id: u64,
        tick: u64,
        from: &'static str,
        to: &'static str,
        torque_step: [f64; 2],
    },
    /// The law swapped out (after its blend, if any), to be dropped here.
    Returned {
        old: Box<dyn Controller>,
        buf: StateBuf,
    },
    /// The new law refused the running law's state; it comes back to be dropped here.
    SwapFailed {
        id: u64,
        tick: u64,
        error: LawError,
        new: Box<dyn Controller>,
    },
    StateSaved {
        id: u64,
        tick: u64,
        law: &'static str,
        n: usize,
        buf: StateBuf,
    },
    /// The loop latched a safe state.
    SafeState {
        tick: u64,
        cause: crate::safety::SafeCause,
    },
    /// The active law failed and `fallback` took over in the same tick.
    Faulted {
        tick: u64,
        law: Box<dyn Controller>,
        fault: crate::safety::LawFault,
        fallback: &'static str,
    },
    /// The active law failed and there was no fallback: the loop holds.
    FaultNoFallback {
        tick: u64,
        law: &'static str,
        fault: crate::safety::LawFault,
    },
    ResetDone {
        id: u64,
        tick: u64,
        result: Result<Option<crate::safety::SafeCause>, crate::safety::SafeCause>,
    },
    /// A law the loop no longer needs, to be dropped here.
    Dropped {
        law: Box<dyn Controller>,
    },
    /// Another publisher took over `input` (`joint_state`, `setpoint`) at `tick`.
    Takeover {
        tick: u64,
        input: &'static str,
        from: u128,
        to: u128,
    },
    Done,
}
