//! The one JSON row every subcommand prints, and the pure helpers that shape it.

use rt_timing::Histogram;
use serde::Serialize;

/// One result line: `{"name","n","p50_ns","p99_ns","p999_ns","max_ns","cpu_pct","missed"}`,
/// plus `"unit"` when the values are not ns and `"note"` for placement remarks.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Row {
    pub name: String,
    pub n: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
    /// CPU time of this process (and its echo child) over the measured window,
    /// divided by the window's wall time, × 100: 200 means both vCPUs were busy.
    pub cpu_pct: f64,
    pub missed: u64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub note: Option<String>,
    /// System rows: the law's own compute time per tick, p50 (the daemon's
    /// `compute_ns`), so that the loop's overhead can be taken out of e2e.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub compute_p50_ns: Option<u64>,
}

impl Row {
    pub fn from_histogram(
        name: impl Into<String>,
        h: &Histogram,
        cpu_pct: f64,
        missed: u64,
    ) -> Self {
        let s = h.summary();
        Self {
            name: name.into(),
            n: s.count,
            p50_ns: s.p50,
            p99_ns: s.p99,
            p999_ns: s.p999,
            max_ns: s.max,
            cpu_pct: round1(cpu_pct),
            missed,
            unit: None,
            note: None,
            compute_p50_ns: None,
        }
    }

    pub fn with_note(mut self, note: impl Into<String>) -> Self {
        self.note = Some(note.into());
        self
    }

    /// Appends `-<tag>` to the name (a floor measured twice in one run, e.g. before
    /// and after the system rows, must keep two distinct names).
    pub fn tagged(mut self, tag: Option<&str>) -> Self {
        if let Some(t) = tag.filter(|t| !t.is_empty()) {
            self.name = format!("{}-{}", self.name, t);
        }
        self
    }

    /// The single line printed on stdout.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a Row always serializes")
    }
}

fn round1(x: f64) -> f64 {
    if x.is_finite() {
        (x * 10.0).round() / 10.0
    } else {
        0.0
    }
}

/// `1000` → `1khz`, `10000` → `10khz`, `500` → `500hz`, `2500` → `2500hz`.
pub fn rate_name(rate_hz: u32) -> String {
    let (khz, rest) = (rate_hz / 1000, rate_hz % 1000);
    if khz > 0 && rest == 0 {
        format!("{khz}khz")
    } else {
        format!("{rate_hz}hz")
    }
}

/// `bare-timer-<rate>-<mode>`.
pub fn bare_timer_name(rate_hz: u32, mode: rt_timing::WaitMode) -> String {
    let m = match mode {
        rt_timing::WaitMode::Sleep => "sleep",
        rt_timing::WaitMode::Spin => "spin",
        rt_timing::WaitMode::Hybrid => "hybrid",
    };
    format!("bare-timer-{}-{m}", rate_name(rate_hz))
}

/// CPU-time / wall-time percentage (0 when no wall time passed).
pub fn cpu_pct(cpu_ns: u64, wall_ns: u64) -> f64 {
    if wall_ns == 0 {
        0.0
    } else {
        cpu_ns as f64 / wall_ns as f64 * 100.0
    }
}

/// Parses utime + stime (clock ticks) out of a `/proc/<pid>/stat` line. The
/// command name may contain spaces and parentheses, so fields are counted after
/// the last `)`.
pub fn parse_proc_stat_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    // after ")": state(3) ppid(4) ... utime(14) stime(15); rest starts at field 3
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11)?.parse().ok()?;
    let stime: u64 = f.get(12)?.parse().ok()?;
    Some(utime + stime)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rt_timing::WaitMode;

    #[test]
    fn rate_names() {
        assert_eq!(rate_name(1000), "1khz");
        assert_eq!(rate_name(10000), "10khz");
        assert_eq!(rate_name(500), "500hz");
        assert_eq!(rate_name(2500), "2500hz");
        assert_eq!(
            bare_timer_name(1000, WaitMode::Sleep),
            "bare-timer-1khz-sleep"
        );
        assert_eq!(
            bare_timer_name(10000, WaitMode::Hybrid),
            "bare-timer-10khz-hybrid"
        );
    }

    #[test]
    fn row_json_has_the_agreed_fields_in_order() {
        let r = Row {
            name: "udp-pingpong".into(),
            n: 3,
            p50_ns: 3400,
            p99_ns: 5000,
            p999_ns: 6000,
            max_ns: 7000,
            cpu_pct: round1(199.96),
            missed: 0,
            unit: None,
            note: None,
            compute_p50_ns: None,
        };
        assert_eq!(
            r.to_json(),
            r#"{"name":"udp-pingpong","n":3,"p50_ns":3400,"p99_ns":5000,"p999_ns":6000,"max_ns":7000,"cpu_pct":200.0,"missed":0}"#
        );
        let r = r.with_note("pinned").tagged(Some("after"));
        let v: serde_json::Value = serde_json::from_str(&r.to_json()).unwrap();
        assert_eq!(v["name"], "udp-pingpong-after");
        assert_eq!(v["note"], "pinned");
        assert!(v.get("unit").is_none());
    }

    #[test]
    fn row_from_empty_histogram_is_zero_not_a_panic() {
        let r = Row::from_histogram("x", &Histogram::new(), f64::NAN, 2);
        assert_eq!(
            (r.n, r.p50_ns, r.max_ns, r.cpu_pct, r.missed),
            (0, 0, 0, 0.0, 2)
        );
    }

    #[test]
    fn proc_stat_fields_survive_odd_command_names() {
        let line = "4242 (bench floor) (x)) R 1 2 3 4 5 6 7 8 9 10 120 35 0 0 20 0 1 0";
        assert_eq!(parse_proc_stat_ticks(line), Some(155));
        assert_eq!(cpu_pct(1, 2), 50.0);
        assert_eq!(cpu_pct(1, 0), 0.0);
    }
}
