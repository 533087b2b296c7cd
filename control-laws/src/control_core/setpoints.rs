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

/// What became of an offered setpoint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SetpointOffer {
    Accepted,
    /// A number is not finite: dropped.
    NonFinite,
    /// Its tick is not above the newest accepted one of the stream (a
    /// duplicate or a late, out-of-order one): dropped, so that an old
    /// setpoint never takes the slot of a tick still to come.
    NotNewer,
}

pub struct SetpointRing {
    slots: [Option<SetpointSample>; SETPOINT_SLOTS],
    /// The newest setpoint handed to the loop (held when the next one is missing).
    last_used: Option<Setpoint>,
    /// The newest tick accepted from the stream.
    newest: Option<u64>,
    /// The newest tick whose setpoint was refused as non-finite.
    refused: Option<u64>,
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
            newest: None,
            refused: None,
        }
    }

    #[inline]
    fn slot(tick: u64) -> usize {
        (tick % SETPOINT_SLOTS as u64) as usize
    }

    /// Stores `s`, unless a number is not finite or its tick is not above
    /// the newest accepted one (then it is dropped).
    pub fn insert(&mut self, s: SetpointSample) -> SetpointOffer {
        if !s.is_finite() {
            self.refused = self.refused.max(Some(s.tick));
            return SetpointOffer::NonFinite;
        }
        if self.newest.is_some_and(|n| s.tick <= n) {
            return SetpointOffer::NotNewer;
        }
        self.newest = Some(s.tick);
        self.slots[Self::slot(s.tick)] = Some(s);
        SetpointOffer::Accepted
    }

    /// Another publisher now feeds the setpoints: its ticks are judged on
    /// their own from here (the old stream's newest tick is forgotten).
    pub fn new_stream(&mut self) {
        self.newest = None;
        self.refused = None;
    }

    pub fn has(&self, tick: u64) -> bool {
        matches!(self.slots[Self::slot(tick)], Some(s) if s.tick == tick)
    }

    /// `tick`'s setpoint is here, or will never be: it was refused as
    /// non-finite, or the stream has already sent a later tick (a later one
    /// makes an earlier one "not newer"). Lockstep waits only while this is
    /// false; then the tick holds the last setpoint, as in realtime.
    pub fn settled(&self, tick: u64) -> bool {
        self.has(tick)
            || self.newest.is_some_and(|n| n > tick)
            || self.refused.is_some_and(|r| r >= tick)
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
