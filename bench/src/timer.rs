//! The bare fixed-rate loop: absolute deadlines and nothing else, the floor of
//! any loop the controller runs on the same wait mode.

use rt_timing::{now_ns, wait_until, Histogram, WaitMode};

use crate::row::{bare_timer_name, Row};
use crate::sys::CpuWindow;

pub struct TimerConfig {
    pub rate_hz: u32,
    pub mode: WaitMode,
    pub seconds: f64,
    pub hybrid_margin_ns: u64,
    pub warmup_seconds: f64,
}

/// Deadline k+1 after a wake at `now`: the next one still ahead, counting the
/// periods skipped on the way (never several wakes to catch up).
#[inline]
pub fn advance(next: u64, period: u64, now: u64) -> (u64, u64) {
    let next = next + period;
    if now < next {
        (next, 0)
    } else {
        let skipped = (now - next) / period + 1;
        (next + skipped * period, skipped)
    }
}

pub fn run(cfg: &TimerConfig) -> Row {
    let period = 1_000_000_000u64 / cfg.rate_hz.max(1) as u64;
    let mut hist = Histogram::new();
    let start = now_ns();
    let measure_from = start + (cfg.warmup_seconds * 1e9) as u64;
    let end = measure_from + (cfg.seconds * 1e9) as u64;
    let mut next = start + period;
    let mut missed = 0u64;
    let mut window: Option<CpuWindow> = None;
    while next < end {
        let wake = wait_until(next, cfg.mode, cfg.hybrid_margin_ns);
        let measuring = next >= measure_from;
        if measuring {
            if window.is_none() {
                window = Some(CpuWindow::start(None));
            }
            hist.record(wake.saturating_sub(next));
        }
        let (n, skipped) = advance(next, period, now_ns());
        if measuring {
            missed += skipped;
        }
        next = n;
    }
    let cpu = window.map(|w| w.cpu_pct()).unwrap_or(0.0);
    let mut row = Row::from_histogram(bare_timer_name(cfg.rate_hz, cfg.mode), &hist, cpu, missed);
    if cfg.mode == WaitMode::Hybrid {
        row = row.with_note(format!(
            "sleep to {} us before the deadline, then spin",
            cfg.hybrid_margin_ns / 1000
        ));
    }
    row
}

#[cfg(test)]
mod tests {
    use super::advance;

    #[test]
    fn advance_skips_missed_periods_without_bursting() {
        assert_eq!(advance(1000, 100, 1050), (1100, 0)); // on time
        assert_eq!(advance(1000, 100, 1100), (1200, 1)); // woke exactly at the next deadline
        assert_eq!(advance(1000, 100, 1350), (1400, 3)); // 1100, 1200, 1300 skipped
    }
}
