//! What this machine's scheduler does to a fixed-rate loop: a short run of a
//! sleeping 1 kHz absolute-deadline loop, reported as the stalls it saw.
//!
//! The watchdogs' grace and latch thresholds must exceed the stalls an
//! ordinary machine inflicts on a healthy loop, or they trip without a fault.
//! The launcher runs this probe before it starts the processes and warns when
//! the machine stalls for longer than the configured grace.

use serde::{Deserialize, Serialize};

use crate::{now_ns, sleep_until, Histogram};

/// The stall thresholds counted, ms.
pub const THRESHOLDS_MS: [u64; 6] = [2, 5, 10, 20, 50, 100];

/// One probe run: how late each wake was after its absolute deadline.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct StallReport {
    pub seconds: f64,
    pub rate_hz: u32,
    pub wakes: u64,
    /// Wake lateness percentiles, ns.
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    /// The longest stall: largest lateness, ns.
    pub max_ns: u64,
    /// Wakes later than each of [`THRESHOLDS_MS`].
    pub over_ms: [u64; THRESHOLDS_MS.len()],
}

impl StallReport {
    pub fn max_ms(&self) -> f64 {
        self.max_ns as f64 * 1e-6
    }
}

/// Runs a sleeping loop at `rate_hz` for `seconds` and measures each wake's
/// lateness. Missed periods are skipped (a stall shows as one late wake, not a
/// burst of them).
pub fn stalls(seconds: f64, rate_hz: u32) -> StallReport {
    let period = 1_000_000_000 / rate_hz.max(1) as u64;
    let mut h = Histogram::new();
    let mut over = [0u64; THRESHOLDS_MS.len()];
    let start = now_ns();
    let end = start + (seconds.max(0.0) * 1e9) as u64;
    let mut next = start + period;
    while next <= end {
        sleep_until(next);
        let now = now_ns();
        let late = now.saturating_sub(next);
        h.record(late);
        for (c, t) in over.iter_mut().zip(THRESHOLDS_MS) {
            if late > t * 1_000_000 {
                *c += 1;
            }
        }
        next += period;
        if now >= next {
            next += ((now - next) / period + 1) * period;
        }
    }
    let d = h.summary();
    StallReport {
        seconds,
        rate_hz,
        wakes: d.count,
        p50_ns: d.p50,
        p99_ns: d.p99,
        p999_ns: d.p999,
        max_ns: d.max,
        over_ms: over,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_probe_counts_its_wakes() {
        let t0 = std::time::Instant::now();
        let r = stalls(0.05, 1000);
        let took = t0.elapsed();
        // 50 periods, fewer if the machine stalled (skipped, never burst):
        // at most one wake per period that passed, and at least one.
        let periods = (took.as_secs_f64() * 1000.0).ceil() as u64;
        assert!(
            r.wakes >= 1 && r.wakes <= 50.min(periods),
            "{r:?} in {took:?}"
        );
    }
}
