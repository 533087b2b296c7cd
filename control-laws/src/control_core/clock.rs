//! The core's only source of time: how long the law took (the compute
//! budget). Wake times come in with each tick; a fake clock makes the core's
//! tests deterministic.

/// Monotonic nanoseconds.
pub trait Clock {
    fn now_ns(&self) -> u64;
}

/// CLOCK_MONOTONIC, as the daemon's deadlines.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    #[inline]
    fn now_ns(&self) -> u64 {
        rt_timing::now_ns()
    }
}
