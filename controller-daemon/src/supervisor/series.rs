//! The optional per-tick series CSV (`--series-csv`), written here, off the
//! control thread. Every write is checked by [`CheckedWriter`]: the first
//! failure is logged with its path and ends up in the summary.

use scenario::output::{CheckedWriter, OutputFailure};

use super::protocol::TickRecord;

pub const HEADER: &str = "t,e1,e2,tau1,tau2,law";

pub struct Series(CheckedWriter);

impl Series {
    /// Starts the file with its header.
    pub fn new(mut w: CheckedWriter) -> Self {
        w.line(None, format_args!("{HEADER}"));
        Self(w)
    }

    /// One row per tick, each number the shortest text that parses back to
    /// the same f64 (ryu: in lockstep this thread formats a row every few
    /// µs, next to the loop, and core's `{:e}` took ~15 % of a CPU there).
    pub fn record(&mut self, r: &TickRecord) {
        let mut b = [ryu::Buffer::new(); 5];
        let [b0, b1, b2, b3, b4] = &mut b;
        self.0.line(
            Some(r.tick),
            format_args!(
                "{},{},{},{},{},{}",
                b0.format(r.t),
                b1.format(r.e[0]),
                b2.format(r.e[1]),
                b3.format(r.tau[0]),
                b4.format(r.tau[1]),
                r.law
            ),
        );
    }

    /// Flushes and syncs; the failure, if the file lost anything.
    pub fn finish(self, tick: Option<u64>) -> Option<OutputFailure> {
        self.0.finish(tick)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_csv_has_its_header_then_one_row_per_tick_in_full_precision() {
        let path = std::env::temp_dir().join(format!("series-{}.csv", std::process::id()));
        let mut s = Series::new(CheckedWriter::create(&path).unwrap());
        for k in 1..=2 {
            s.record(&TickRecord {
                tick: k,
                t: k as f64 * 1e-3,
                e: [1.0 / 3.0, -2e-7],
                tau: [4.5, -0.0],
                law: "ct-nominal",
                ..Default::default()
            });
        }
        assert!(s.finish(Some(2)).is_none());
        let text = std::fs::read_to_string(&path).unwrap();
        let _ = std::fs::remove_file(&path);
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines[0], HEADER);
        assert_eq!(
            lines[1],
            "0.001,0.3333333333333333,-2e-7,4.5,-0.0,ct-nominal"
        );
        assert_eq!(lines.len(), 3, "{text}");
        // Every number reads back to the same f64.
        let e1: f64 = lines[1].split(',').nth(1).unwrap().parse().unwrap();
        assert_eq!(e1.to_bits(), (1.0f64 / 3.0).to_bits());
    }

    #[test]
    fn a_full_disk_is_reported_as_a_failure_of_the_file() {
        if !std::path::Path::new("/dev/full").exists() {
            return;
        }
        let mut s = Series::new(CheckedWriter::create("/dev/full".as_ref()).unwrap());
        for k in 0..10_000 {
            s.record(&TickRecord {
                tick: k,
                law: "pd",
                ..Default::default()
            });
        }
        let f = s.finish(Some(10_000)).expect("a failure on /dev/full");
        assert_eq!(f.path, "/dev/full");
    }
}
