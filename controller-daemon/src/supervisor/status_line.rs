//! The one-line status the daemon prints every `--status-interval` seconds.

use std::io::Write;
use std::time::{Duration, Instant};

use rt_timing::watchdog::GapStats;

use super::protocol::TickRecord;
use super::stats::{Live, Stats};

pub struct StatusLine {
    /// `None`: no status lines (never asked for, or stdout went away).
    interval: Option<Duration>,
    last: Instant,
    /// max |e| since the last line.
    max_abs_e: [f64; 2],
}

impl StatusLine {
    pub fn new(interval: Option<Duration>) -> Self {
        Self {
            interval,
            last: Instant::now(),
            max_abs_e: [0.0; 2],
        }
    }

    pub fn record(&mut self, r: &TickRecord) {
        for (m, e) in self.max_abs_e.iter_mut().zip(r.e) {
            *m = m.max(e.abs());
        }
    }

    /// Writes a line to `out` when one is due and the loop has run.
    pub fn maybe_print(&mut self, live: &Live, st: &Stats, out: &mut impl Write) {
        let Some(iv) = self.interval else { return };
        if self.last.elapsed() < iv || st.compute.count() == 0 {
            return;
        }
        // Not println!: a reader that went away (a `| tee` ended by the same
        // Ctrl-C) must not panic this thread mid-stop.
        if let Err(e) = writeln!(out, "{}", line(live, st, self.max_abs_e)) {
            tracing::warn!("status line: stdout is gone ({e}); no more status lines");
            self.interval = None;
        }
        self.max_abs_e = [0.0; 2];
        self.last = Instant::now();
    }
}

/// The line itself, without its newline.
pub fn line(s: &Live, st: &Stats, max_abs_e: [f64; 2]) -> String {
    let (w, c) = (st.wake_lateness.summary(), st.compute.summary());
    format!(
        "t={:7.2}s law={:<18} |e1|max={:.2e} |e2|max={:.2e} wake p50={:.1}us p99={:.1}us compute p50={:.2}us misses={} {} swaps={}{}{}",
        s.t,
        s.law,
        max_abs_e[0],
        max_abs_e[1],
        w.p50 as f64 / 1e3,
        w.p99 as f64 / 1e3,
        c.p50 as f64 / 1e3,
        s.deadline_misses,
        gaps_text(&s.state_gaps, &s.setpoint_gaps),
        st.swaps.len(),
        drops_text(s),
        s.safe
            .map(|c| format!("  SAFE STATE: hold ({}); `armctl reset` to leave", c.as_str()))
            .unwrap_or_default()
    )
}

/// The losses, each only when non-zero: nothing is lost without a word.
fn drops_text(s: &Live) -> String {
    let mut t = String::new();
    if s.rejected_messages > 0 {
        t += &format!(" rejected={}", s.rejected_messages);
    }
    if s.dropped_records > 0 {
        t += &format!(
            " DROPPED RECORDS={} (statistics and series miss them)",
            s.dropped_records
        );
    }
    if s.publish_failures > 0 {
        t += &format!(" PUBLISH FAILURES={}", s.publish_failures);
    }
    t
}

/// The watchdog part: gaps bridged (and past the grace) per input, and the
/// ones that latched, so that the longest gap is never left unexplained
/// ("0 past the grace, longest 1005 ms" for a gap that latched).
fn gaps_text(state: &GapStats, setpoint: &GapStats) -> String {
    let one = |g: &GapStats| {
        let mut t = format!("{}/{}>grace", g.bridged, g.over_grace);
        if g.latched > 0 {
            t += &format!("/{}latched", g.latched);
        }
        t
    };
    format!(
        "gaps state={} setpoint={} max={:.1}ms",
        one(state),
        one(setpoint),
        state.max_ns.max(setpoint.max_ns) as f64 * 1e-6
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::SafeCause;

    fn ran_once() -> Stats {
        let mut st = Stats::default();
        st.record(&TickRecord {
            compute_ns: 2_500,
            lateness_ns: 40_000,
            ..Default::default()
        });
        st
    }

    #[test]
    fn a_healthy_line_names_the_law_the_gaps_and_no_losses() {
        let mut live = Live::new("ct-nominal");
        live.t = 1.5;
        live.state_gaps = GapStats {
            bridged: 2,
            over_grace: 1,
            max_ns: 25_000_000,
            ..Default::default()
        };
        let l = line(&live, &ran_once(), [1e-3, 2e-4]);
        assert!(l.starts_with("t=   1.50s law=ct-nominal "), "{l}");
        assert!(l.contains("|e1|max=1.00e-3 |e2|max=2.00e-4"), "{l}");
        assert!(
            l.contains("gaps state=2/1>grace setpoint=0/0>grace max=25.0ms"),
            "{l}"
        );
        assert!(l.ends_with("swaps=0"), "{l}");
        assert!(!l.contains("DROPPED") && !l.contains("SAFE STATE"), "{l}");
    }

    /// A gap that latched is not a bridged one, so it is not "past the
    /// grace" either; the line says it latched, or its length would stand
    /// unexplained beside "0 past the grace".
    #[test]
    fn a_latched_gap_is_named_beside_the_longest_gap() {
        let mut live = Live::new("ct-nominal");
        live.state_gaps = GapStats {
            latched: 1,
            max_ns: 1_005_000_000,
            ..Default::default()
        };
        let l = line(&live, &ran_once(), [0.0; 2]);
        assert!(
            l.contains("gaps state=0/0>grace/1latched setpoint=0/0>grace max=1005.0ms"),
            "{l}"
        );
    }

    #[test]
    fn losses_and_a_latched_hold_are_spelled_out() {
        let mut live = Live::new("pd");
        live.dropped_records = 12;
        live.rejected_messages = 3;
        live.publish_failures = 1;
        live.safe = Some(SafeCause::SetpointTimeout);
        let l = line(&live, &ran_once(), [0.0; 2]);
        assert!(l.contains(" rejected=3"), "{l}");
        assert!(l.contains("DROPPED RECORDS=12"), "{l}");
        assert!(l.contains("PUBLISH FAILURES=1"), "{l}");
        assert!(
            l.ends_with("SAFE STATE: hold (setpoint_timeout); `armctl reset` to leave"),
            "{l}"
        );
    }

    #[test]
    fn a_line_is_printed_only_once_due_and_after_the_first_tick_and_a_dead_stdout_stops_them() {
        let live = Live::new("pd");
        let mut sl = StatusLine::new(Some(Duration::ZERO));
        let mut out = Vec::new();
        sl.maybe_print(&live, &Stats::default(), &mut out);
        assert!(out.is_empty(), "a line before the loop ran");
        sl.record(&TickRecord {
            e: [0.25, 0.0],
            ..Default::default()
        });
        sl.maybe_print(&live, &ran_once(), &mut out);
        let text = String::from_utf8(out).unwrap();
        assert_eq!(text.lines().count(), 1, "{text}");
        assert!(text.contains("|e1|max=2.50e-1"), "{text}");

        struct Gone;
        impl Write for Gone {
            fn write(&mut self, _: &[u8]) -> std::io::Result<usize> {
                Err(std::io::ErrorKind::BrokenPipe.into())
            }
            fn flush(&mut self) -> std::io::Result<()> {
                Ok(())
            }
        }
        sl.maybe_print(&live, &ran_once(), &mut Gone);
        assert!(sl.interval.is_none(), "still printing into a closed pipe");
        let mut out = Vec::new();
        sl.maybe_print(&live, &ran_once(), &mut out);
        assert!(out.is_empty());
    }
}
