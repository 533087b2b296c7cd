//! A graded, time-based watchdog on one input stream.
//!
//! An ordinary (non-real-time) machine stalls a healthy 1 kHz loop for
//! several milliseconds now and then, so a watchdog that trips on the first
//! few missing samples trips without a fault. This one has two levels, in
//! wall-clock time since the last fresh sample:
//! - below `grace` a gap is **bridged**: the consumer keeps the last sample,
//!   and the gap is counted;
//! - a gap that passes `grace` is still bridged, but counted apart
//!   (`over_grace`): the machine or the peer is in trouble, visibly;
//! - past `latch`, and after at least `min_checks` checks of its own that
//!   were on time, the watchdog trips. The second condition keeps a stall of
//!   the checker itself (which also delays the peer's samples it would have
//!   seen) from counting as the peer's silence.
//!
//! Fixed-size and allocation-free: it runs on the control thread.

use serde::{Deserialize, Serialize};

/// Checks on time without a fresh sample needed, besides `latch`, to trip.
pub const MIN_STALE_CHECKS: u32 = 3;

/// What a gap has come to at one check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gap {
    /// A fresh sample: no gap.
    Fresh,
    /// No fresh sample, within `grace`: keep the last one.
    Bridged,
    /// No fresh sample for longer than `grace`: keep the last one, visibly.
    OverGrace,
    /// Past `latch`: the input is lost.
    Latch,
}

/// Counts of one stream's gaps over a run (a gap is counted when it ends, or
/// when it trips the latch).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct GapStats {
    /// Gaps bridged (ended before the latch).
    pub bridged: u64,
    /// Of those, the gaps longer than `grace`.
    pub over_grace: u64,
    /// Checks run on a kept (not fresh) sample.
    pub bridged_checks: u64,
    /// The longest gap seen (including one that tripped the latch), ns.
    pub max_ns: u64,
    /// Gaps that reached the latch.
    pub latched: u64,
}

#[derive(Debug, Clone, Copy)]
pub struct GapWatch {
    grace_ns: u64,
    latch_ns: u64,
    last_fresh_ns: Option<u64>,
    /// On-time checks without a fresh sample, in the current gap.
    stale_checks: u32,
    /// Age of the kept sample at the last check of the current gap, ns.
    gap_ns: u64,
    tripped: bool,
    pub stats: GapStats,
}

impl GapWatch {
    pub fn new(grace_ms: f64, latch_ms: f64) -> Self {
        Self {
            grace_ns: (grace_ms * 1e6) as u64,
            latch_ns: (latch_ms * 1e6) as u64,
            last_fresh_ns: None,
            stale_checks: 0,
            gap_ns: 0,
            tripped: false,
            stats: GapStats::default(),
        }
    }

    pub fn grace_ns(&self) -> u64 {
        self.grace_ns
    }
    pub fn latch_ns(&self) -> u64 {
        self.latch_ns
    }

    /// A fresh sample was taken at `now_ns`: the current gap, if any, ends.
    #[inline]
    pub fn fresh(&mut self, now_ns: u64) -> Gap {
        if self.gap_ns > 0 || self.stale_checks > 0 {
            if !self.tripped {
                self.stats.bridged += 1;
                if self.gap_ns > self.grace_ns {
                    self.stats.over_grace += 1;
                }
            }
            self.stats.max_ns = self.stats.max_ns.max(self.gap_ns);
        }
        self.last_fresh_ns = Some(now_ns);
        self.stale_checks = 0;
        self.gap_ns = 0;
        self.tripped = false;
        Gap::Fresh
    }

    /// A check at `now_ns` found no fresh sample. `on_time`: the checker itself
    /// ran when it should (it was not stalled or catching up). Before the first
    /// fresh sample ever there is nothing to keep: start-up, not a gap.
    #[inline]
    pub fn stale(&mut self, now_ns: u64, on_time: bool) -> Gap {
        let Some(last) = self.last_fresh_ns else {
            return Gap::Fresh;
        };
        let age = now_ns.saturating_sub(last);
        self.gap_ns = self.gap_ns.max(age);
        self.stats.bridged_checks += 1;
        if on_time {
            self.stale_checks = self.stale_checks.saturating_add(1);
        }
        if self.tripped || (age >= self.latch_ns && self.stale_checks >= MIN_STALE_CHECKS) {
            if !self.tripped {
                self.tripped = true;
                self.stats.latched += 1;
                self.stats.max_ns = self.stats.max_ns.max(age);
            }
            Gap::Latch
        } else if age > self.grace_ns {
            Gap::OverGrace
        } else {
            Gap::Bridged
        }
    }

    /// True while a gap is open (the last check found no fresh sample).
    pub fn in_gap(&self) -> bool {
        self.stale_checks > 0 || self.gap_ns > 0
    }

    /// Forget the current gap's progress towards the latch (after a reset the
    /// condition must trip afresh), keeping the counts.
    pub fn restart(&mut self, now_ns: u64) {
        if self.last_fresh_ns.is_some() {
            self.last_fresh_ns = Some(now_ns);
        }
        self.stale_checks = 0;
        self.gap_ns = 0;
        self.tripped = false;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn a_short_gap_is_bridged_and_counted_once() {
        let mut w = GapWatch::new(20.0, 250.0);
        assert_eq!(w.fresh(0), Gap::Fresh);
        for k in 1..=5 {
            assert_eq!(w.stale(k * MS, true), Gap::Bridged);
        }
        assert_eq!(w.fresh(6 * MS), Gap::Fresh);
        assert_eq!(w.stats.bridged, 1);
        assert_eq!(w.stats.over_grace, 0);
        assert_eq!(w.stats.bridged_checks, 5);
        assert_eq!(w.stats.max_ns, 5 * MS);
    }

    #[test]
    fn a_gap_past_grace_is_still_bridged_but_counted_apart() {
        let mut w = GapWatch::new(20.0, 250.0);
        w.fresh(0);
        assert_eq!(w.stale(10 * MS, true), Gap::Bridged);
        assert_eq!(w.stale(30 * MS, true), Gap::OverGrace);
        w.fresh(31 * MS);
        assert_eq!((w.stats.bridged, w.stats.over_grace), (1, 1));
    }

    #[test]
    fn the_latch_trips_at_latch_time_and_not_before() {
        let mut w = GapWatch::new(20.0, 250.0);
        w.fresh(0);
        for k in 1..250 {
            assert_ne!(w.stale(k * MS, true), Gap::Latch, "tripped at {k} ms");
        }
        assert_eq!(w.stale(250 * MS, true), Gap::Latch);
        // it stays tripped until a fresh sample
        assert_eq!(w.stale(251 * MS, true), Gap::Latch);
        assert_eq!(w.stats.latched, 1);
        w.fresh(300 * MS);
        assert_eq!(w.stats.bridged, 0, "a latched gap is not a bridged one");
        assert_eq!(w.stats.max_ns, 251 * MS);
    }

    #[test]
    fn a_stall_of_the_checker_itself_does_not_trip_until_it_has_checked_on_time() {
        let mut w = GapWatch::new(20.0, 250.0);
        w.fresh(0);
        // the checker wakes 400 ms late (the VM stalled it): not yet its peer's fault
        assert_eq!(w.stale(400 * MS, false), Gap::OverGrace);
        assert_eq!(w.stale(401 * MS, true), Gap::OverGrace);
        assert_eq!(w.stale(402 * MS, true), Gap::OverGrace);
        // the peer's sample arrives right after: bridged, never latched
        w.fresh(402 * MS + 500_000);
        assert_eq!(w.stats.latched, 0);
        // with three on-time checks and no sample it trips
        w.fresh(1000 * MS);
        w.stale(1400 * MS, false);
        for k in 1..=2 {
            assert_ne!(w.stale((1400 + k) * MS, true), Gap::Latch);
        }
        assert_eq!(w.stale(1403 * MS, true), Gap::Latch);
    }

    #[test]
    fn nothing_is_a_gap_before_the_first_sample() {
        let mut w = GapWatch::new(1.0, 3.0);
        for k in 0..100 {
            assert_eq!(w.stale(k * MS, true), Gap::Fresh);
        }
        assert_eq!(w.stats, GapStats::default());
    }

    #[test]
    fn a_restart_makes_the_latch_trip_afresh() {
        let mut w = GapWatch::new(1.0, 3.0);
        w.fresh(0);
        for k in 1..=5 {
            w.stale(k * MS, true);
        }
        assert_eq!(w.stale(6 * MS, true), Gap::Latch);
        w.restart(6 * MS);
        assert_eq!(w.stale(7 * MS, true), Gap::Bridged);
    }
}
