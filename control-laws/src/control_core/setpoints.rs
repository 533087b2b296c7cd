//! The setpoints received ahead of need, indexed by tick. Fixed-size: filling
//! and looking up never allocate.

use trajectory::Setpoint;

/// Ticks of setpoints the ring holds: more than any lead the trajectory
/// generator keeps over the loop (the daemon checks it against its
/// subscriber's buffer at build time).
pub const SETPOINT_SLOTS: usize = 1024;

/// The setpoint of one tick, as it arrives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SetpointSample {
    pub tick: u64,
    /// Its time, s (checked for finiteness with the rest).
    pub t: f64,
    pub sp: Setpoint,
}

impl SetpointSample {
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && [self.sp.q, self.sp.qd, self.sp.qdd]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()))
    }
}

pub struct SetpointRing {
    slots: [Option<SetpointSample>; SETPOINT_SLOTS],
    /// The newest setpoint handed to the loop (held when the next one is missing).
    last_used: Option<Setpoint>,
}

impl Default for SetpointRing {
    fn default() -> Self {
        Self::new()
    }
}

impl SetpointRing {
    pub fn new() -> Self {
        Self {
            slots: [None; SETPOINT_SLOTS],
            last_used: None,
        }
    }

    #[inline]
    fn slot(tick: u64) -> usize {
        (tick % SETPOINT_SLOTS as u64) as usize
    }

    /// Stores `s`; returns false (and drops it) if any number is not finite.
    pub fn insert(&mut self, s: SetpointSample) -> bool {
        let finite = s.is_finite();
        if finite {
            self.slots[Self::slot(s.tick)] = Some(s);
        }
        finite
    }

    pub fn has(&self, tick: u64) -> bool {
        matches!(self.slots[Self::slot(tick)], Some(s) if s.tick == tick)
    }

    /// The setpoint for `tick`, or (`false`) the last one used if it has not
    /// arrived: holding the last reachable setpoint is the safe choice.
    pub fn take(&mut self, tick: u64) -> (Option<Setpoint>, bool) {
        let found = match self.slots[Self::slot(tick)] {
            Some(s) if s.tick == tick => Some(s.sp),
            _ => None,
        };
        if found.is_some() {
            self.last_used = found;
        }
        (self.last_used, found.is_some())
    }
}
