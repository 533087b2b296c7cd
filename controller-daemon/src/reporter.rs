//! Off the control thread: per-tick records arrive over a bounded channel that
//! the loop feeds with `try_send` (no allocation, no lock, no syscall: this
//! thread never blocks on the channel, it polls it, so the sender never has to
//! wake anyone). Here they go into histograms and, once per interval, into a
//! status line.

use std::time::Duration;

use crossbeam_channel::{Receiver, TryRecvError};
use rt_timing::Histogram;

/// What the loop tells the reporter each tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickRecord {
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub lateness_ns: i64,
    pub period_ns: i64,
    pub compute_ns: u64,
    pub state_age_ns: u64,
    pub deadline_misses: u64,
    pub law: &'static str,
}

pub enum Report {
    Tick(TickRecord),
    Done,
}

#[derive(Default)]
pub struct Histograms {
    pub wake_lateness: Histogram,
    pub period: Histogram,
    pub compute: Histogram,
    pub state_age: Histogram,
}

/// Runs until `Done`; prints a status line every `interval` (None: silent) and,
/// with `series`, writes every tick's t, e, τ as CSV (for plots).
pub fn run(
    rx: Receiver<Report>,
    interval: Option<Duration>,
    mut series: Option<std::io::BufWriter<std::fs::File>>,
) -> Histograms {
    use std::io::Write;
    let mut h = Histograms::default();
    if let Some(w) = series.as_mut() {
        let _ = writeln!(w, "t,e1,e2,tau1,tau2,law");
    }
    let mut window_max = [0.0f64; 2];
    let mut last = TickRecord::default();
    let mut last_print = std::time::Instant::now();
    loop {
        // Poll, never block on the channel (see the module doc).
        std::thread::sleep(Duration::from_millis(10));
        loop {
            match rx.try_recv() {
                Ok(Report::Tick(r)) => {
                    h.wake_lateness.record(r.lateness_ns.max(0) as u64);
                    if r.period_ns > 0 {
                        h.period.record(r.period_ns as u64);
                    }
                    h.compute.record(r.compute_ns);
                    h.state_age.record(r.state_age_ns);
                    for j in 0..2 {
                        window_max[j] = window_max[j].max(r.e[j].abs());
                    }
                    if let Some(w) = series.as_mut() {
                        let _ = writeln!(
                            w,
                            "{},{:e},{:e},{:e},{:e},{}",
                            r.t, r.e[0], r.e[1], r.tau[0], r.tau[1], r.law
                        );
                    }
                    last = r;
                }
                Ok(Report::Done) | Err(TryRecvError::Disconnected) => {
                    if let Some(w) = series.as_mut() {
                        let _ = w.flush();
                    }
                    return h;
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        if let Some(iv) = interval {
            if last_print.elapsed() >= iv && h.compute.count() > 0 {
                let (w, c) = (h.wake_lateness.summary(), h.compute.summary());
                println!(
                    "t={:7.2}s law={:<18} |e1|max={:.2e} |e2|max={:.2e} wake p50={:.1}us p99={:.1}us compute p50={:.2}us misses={}",
                    last.t,
                    last.law,
                    window_max[0],
                    window_max[1],
                    w.p50 as f64 / 1e3,
                    w.p99 as f64 / 1e3,
                    c.p50 as f64 / 1e3,
                    last.deadline_misses
                );
                window_max = [0.0; 2];
                last_print = std::time::Instant::now();
            }
        }
    }
}
