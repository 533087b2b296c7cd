//! `bench-floor report`: the table, the ratios and their targets, from the
//! rows `scripts/bench.sh` collected (one JSON line per row, in the order
//! they ran).
//!
//! The rules that decide "met" or "NOT met" live here, as tested code:
//!
//! - a single ratio is system / floor of one field, both measured in the run;
//! - an interleaved ratio pairs each system row with the floor row run just
//!   before it (A B A B ...) and reports the median of the per-pair ratios
//!   with its spread (docs/benchmarks.md, "Interleaved ratios");
//! - the loop's overhead is, per pair, e2e p50 − the floor's round trip p50 −
//!   the law's compute p50; its median is held against 200 ns.
//!
//! The text and the JSON are what the Python this replaced printed, byte for
//! byte ([`crate::pyjson`]).

use crate::pyjson::{fmt_g, round, J};

/// The machine the rows ran on (the JSON's `machine`).
#[derive(Debug, Clone)]
pub struct Machine {
    pub cpu: String,
    pub cores: i64,
    pub kernel: String,
    pub date: String,
}

/// Reads the rows file: one JSON object a line, blank lines skipped.
pub fn parse_rows(text: &str) -> Result<Vec<J>, String> {
    text.lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .enumerate()
        .map(|(i, l)| match crate::pyjson::parse(l) {
            Ok(v @ J::Obj(_)) => Ok(v),
            Ok(_) => Err(format!("row {}: not a JSON object: {l}", i + 1)),
            Err(e) => Err(format!("row {}: {e}: {l}", i + 1)),
        })
        .collect()
}

/// A number as Python holds it: the JSON's integers stay integers through
/// subtraction, `min`, `max` and an odd `median`; a division makes a float.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Num {
    Int(i64),
    Float(f64),
}

impl Num {
    fn of(j: &J) -> Option<Num> {
        match *j {
            J::Int(i) => Some(Num::Int(i)),
            J::Float(f) => Some(Num::Float(f)),
            _ => None,
        }
    }
    fn f(self) -> f64 {
        match self {
            Num::Int(i) => i as f64,
            Num::Float(f) => f,
        }
    }
    fn sub(self, o: Num) -> Num {
        match (self, o) {
            (Num::Int(a), Num::Int(b)) => Num::Int(a - b),
            _ => Num::Float(self.f() - o.f()),
        }
    }
    /// `round(x, digits)`: an int stays an int.
    fn round(self, digits: usize) -> J {
        match self {
            Num::Int(i) => J::Int(i),
            Num::Float(f) => J::Float(round(f, digits)),
        }
    }
    fn j(self) -> J {
        match self {
            Num::Int(i) => J::Int(i),
            Num::Float(f) => J::Float(f),
        }
    }
}

fn sorted(v: &[Num]) -> Vec<Num> {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.f().total_cmp(&b.f()));
    s
}

/// `statistics.median`: the middle one, or the mean of the two middle ones.
fn median(v: &[Num]) -> Num {
    let s = sorted(v);
    let n = s.len();
    if n % 2 == 1 {
        s[n / 2]
    } else {
        Num::Float((s[n / 2 - 1].f() + s[n / 2].f()) / 2.0)
    }
}

/// The first and third quartile (`statistics.quantiles(n=4,
/// method="inclusive")`; one value: itself twice).
fn quartiles(v: &[Num]) -> (Num, Num) {
    let s = sorted(v);
    if s.len() < 2 {
        return (s[0], s[0]);
    }
    let m = s.len() as i64 - 1;
    let q = |i: i64| {
        let j = (i * m / 4) as usize;
        let delta = (i * m % 4) as f64;
        Num::Float((s[j].f() * (4.0 - delta) + s[j + 1].f() * delta) / 4.0)
    };
    (q(1), q(3))
}

/// Median, min, max, IQR and every pair's value, rounded to `digits`.
fn spread(vals: &[Num], digits: usize) -> J {
    let (q1, q3) = quartiles(vals);
    let s = sorted(vals);
    let mut d = J::obj();
    d.set("median", median(vals).round(digits));
    d.set("min", s[0].round(digits));
    d.set("max", s[s.len() - 1].round(digits));
    d.set("iqr", J::List(vec![q1.round(digits), q3.round(digits)]));
    d.set(
        "pairs",
        J::List(vals.iter().map(|v| v.round(digits)).collect()),
    );
    d.set("n_pairs", vals.len());
    d
}

/// `name` is `base` or `base-pairN` (the row's interleaved repeats).
fn is_row(name: &str, base: &str) -> bool {
    match name.strip_prefix(base) {
        Some("") => true,
        Some(rest) => rest
            .strip_prefix("-pair")
            .is_some_and(|n| !n.is_empty() && n.bytes().all(|b| b.is_ascii_digit())),
        None => false,
    }
}

fn name(r: &J) -> &str {
    r.get("name").and_then(J::as_str).unwrap_or("")
}

/// Each system row with the floor row run just before it (a floor row is
/// used once; a system row with no floor before it is left out).
fn pairs<'a>(rows: &'a [J], sys: &str, floor: &str) -> Vec<(&'a J, &'a J)> {
    let mut out = Vec::new();
    let mut last: Option<&J> = None;
    for r in rows {
        if is_row(name(r), floor) {
            last = Some(r);
        } else if is_row(name(r), sys) {
            if let Some(f) = last.take() {
                out.push((r, f));
            }
        }
    }
    out
}

fn field(r: &J, key: &str) -> Option<Num> {
    r.get(key).and_then(Num::of)
}

/// A target of a ratio: how it reads, and the rule (value, system, floor).
struct Target {
    text: &'static str,
    met: fn(f64, f64, f64) -> bool,
}

const AT_MOST_1_5: Target = Target {
    text: "<= 1.5",
    met: |v, _, _| v <= 1.5,
};
/// Wake lateness p50: within 10 %, or within 2 µs of the bare timer's.
const WAKE_P50: Target = Target {
    text: "<= 1.1 or within 2 us",
    met: |v, a, b| v <= 1.1 || a - b <= 2000.0,
};

/// Everything the report computes from the rows.
pub struct Report {
    pub rows: Vec<J>,
    /// Key → ratio, in the order the Python wrote them.
    pub ratios: J,
    pub overhead: J,
}

/// One ratio of two rows of the run.
fn single_ratio(ratios: &mut J, rows: &[J], key: &str, num: &str, den: &str, f: &str, t: &Target) {
    let find = |n: &str| rows.iter().rev().find(|r| name(r) == n);
    let (Some(a), Some(b)) = (find(num), find(den)) else {
        return;
    };
    let (Some(x), Some(y)) = (field(a, f), field(b, f)) else {
        return;
    };
    if y.f() == 0.0 {
        return;
    }
    let v = x.f() / y.f();
    let mut d = J::obj();
    d.set("value", round(v, 3));
    d.set("system_ns", x.j());
    d.set("floor_ns", y.j());
    d.set("target", t.text);
    d.set("met", (t.met)(v, x.f(), y.f()));
    ratios.set(key, d);
}

/// An interleaved ratio: the median of the per-pair ratios.
fn paired_ratio(ratios: &mut J, rows: &[J], key: &str, sys: &str, floor: &str, f: &str, t: &Target) {
    let ps: Vec<(Num, Num)> = pairs(rows, sys, floor)
        .into_iter()
        .filter_map(|(a, b)| Some((field(a, f)?, field(b, f)?)))
        .filter(|(_, b)| b.f() != 0.0)
        .collect();
    if ps.is_empty() {
        return;
    }
    let vals: Vec<Num> = ps.iter().map(|(a, b)| Num::Float(a.f() / b.f())).collect();
    let sys_v: Vec<Num> = ps.iter().map(|p| p.0).collect();
    let floor_v: Vec<Num> = ps.iter().map(|p| p.1).collect();
    let mut d = spread(&vals, 3);
    let med = d.get("median").and_then(J::num).unwrap_or(f64::NAN);
    d.set("value", med);
    d.set(
        "method",
        "median of per-pair ratios, floor run just before system",
    );
    d.set("system_ns", J::List(sys_v.iter().map(|v| v.j()).collect()));
    d.set("floor_ns", J::List(floor_v.iter().map(|v| v.j()).collect()));
    d.set("target", t.text);
    d.set(
        "met",
        (t.met)(med, median(&sys_v).f(), median(&floor_v).f()),
    );
    ratios.set(key, d);
}

/// The loop's own overhead per pair: e2e p50 − floor p50 − compute p50.
fn overhead(rows: &[J], sys: &str, floor: &str, method: &str) -> Option<J> {
    let ps: Vec<(Num, Num, Num)> = pairs(rows, sys, floor)
        .into_iter()
        .filter_map(|(a, b)| Some((field(a, "p50_ns")?, field(b, "p50_ns")?, field(a, "compute_p50_ns")?)))
        .collect();
    if ps.is_empty() {
        return None;
    }
    let vals: Vec<Num> = ps.iter().map(|(e, f, c)| e.sub(*f).sub(*c)).collect();
    let mut d = spread(&vals, 0);
    let med = d.get("median").cloned().unwrap_or(J::Null);
    let met = med.num().is_some_and(|m| m <= 200.0);
    d.set("value", med);
    d.set("target", "<= 200");
    d.set("met", met);
    let col = |i: usize| {
        J::List(
            ps.iter()
                .map(|p| [p.0, p.1, p.2][i].j())
                .collect(),
        )
    };
    d.set("e2e_p50_ns", col(0));
    d.set("floor_p50_ns", col(1));
    d.set("compute_p50_ns", col(2));
    d.set("method", method);
    Some(d)
}

const E2E_SPIN: &str = "e2e-1khz-spin";
const PINGPONG_SPIN: &str = "iceoryx2-pingpong-spin";
const PACED: &str = "iceoryx2-pingpong-spin-every-1000us";
const MODES: [&str; 3] = ["sleep", "hybrid", "spin"];

/// Every ratio and overhead the rows allow.
pub fn assess(rows: Vec<J>) -> Report {
    let mut ratios = J::obj();
    single_ratio(
        &mut ratios,
        &rows,
        "e2e-1khz-spin / iceoryx2-pingpong-spin p50",
        E2E_SPIN,
        PINGPONG_SPIN,
        "p50_ns",
        &AT_MOST_1_5,
    );
    for m in MODES {
        let (w, t) = (format!("wake-lateness-1khz-{m}"), format!("bare-timer-1khz-{m}"));
        single_ratio(&mut ratios, &rows, &format!("{w} / {t} p50"), &w, &t, "p50_ns", &WAKE_P50);
        single_ratio(&mut ratios, &rows, &format!("{w} / {t} p99"), &w, &t, "p99_ns", &AT_MOST_1_5);
        missed_fraction(&mut ratios, &rows, &w, &t);
    }
    paired_ratio(&mut ratios, &rows, "e2e_spin_over_floor", E2E_SPIN, PINGPONG_SPIN, "p50_ns", &AT_MOST_1_5);
    // What the loop adds to iceoryx2 at the rate it runs.
    paired_ratio(&mut ratios, &rows, "e2e_spin_over_paced_floor", E2E_SPIN, PACED, "p50_ns", &AT_MOST_1_5);
    for m in MODES {
        let (s, f) = (format!("wake-lateness-1khz-{m}"), format!("bare-timer-1khz-{m}"));
        paired_ratio(&mut ratios, &rows, &format!("wake_lateness_{m}_p50_over_floor"), &s, &f, "p50_ns", &WAKE_P50);
        paired_ratio(&mut ratios, &rows, &format!("wake_lateness_{m}_p99_over_floor"), &s, &f, "p99_ns", &AT_MOST_1_5);
    }
    let mut over = J::obj();
    const PER_PAIR: &str = "e2e p50 - floor round-trip p50 (run just before) - the law's compute_ns p50, per pair; median";
    if let Some(d) = overhead(&rows, E2E_SPIN, PINGPONG_SPIN, PER_PAIR) {
        over.set("ct-nominal", d);
    }
    if let Some(d) = overhead(&rows, "e2e-1khz-spin-pd", "iceoryx2-pingpong-spin-for-pd", PER_PAIR) {
        over.set("pd", d);
    }
    // ct-nominal's overhead over the paced floor (the pd pairs have none of their own).
    const PACED_PAIR: &str = "e2e p50 - 1 kHz-paced ping-pong p50 (same pair) - the law's compute_ns p50, per pair; median";
    if let Some(d) = overhead(&rows, E2E_SPIN, PACED, PACED_PAIR) {
        over.set("ct-nominal-vs-paced-floor", d);
    }
    Report {
        rows,
        ratios,
        overhead: over,
    }
}

/// Missed periods: the system's fraction may exceed the bare timer's by 1 point.
fn missed_fraction(ratios: &mut J, rows: &[J], w: &str, t: &str) {
    let find = |n: &str| rows.iter().rev().find(|r| name(r) == n);
    let (Some(a), Some(b)) = (find(w), find(t)) else {
        return;
    };
    let num = |r: &J, k: &str| r.get(k).and_then(J::num).unwrap_or(0.0);
    let (na, nb) = (num(a, "n"), num(b, "n"));
    if na == 0.0 || nb == 0.0 {
        return;
    }
    let (fa, fb) = (num(a, "missed") / na, num(b, "missed") / nb);
    let mut d = J::obj();
    d.set("system_frac", round(fa, 5));
    d.set("floor_frac", round(fb, 5));
    d.set("target", "system <= floor + 0.01");
    d.set("met", fa <= fb + 0.01);
    ratios.set(&format!("{w} / {t} missed"), d);
}

/// One cell of the table: µs with 2 decimals, or the value and (in p50) its unit.
fn cell(r: &J, key: &str) -> String {
    let Some(v) = r.get(key).filter(|v| !matches!(v, J::Null)) else {
        return "-".into();
    };
    let x = v.num().unwrap_or(f64::NAN);
    match r.get("unit").and_then(J::as_str).unwrap_or("ns") {
        "ns" => format!("{:.2}", x / 1000.0),
        unit if key == "p50_ns" => format!("{} {unit}", fmt_g(x)),
        _ => fmt_g(x),
    }
}

fn plain(v: Option<&J>, default: &str) -> String {
    match v {
        Some(J::Str(s)) => s.clone(),
        Some(J::Null) | None => default.to_string(),
        Some(v) => v.repr(),
    }
}

/// The table of rows, then the notes.
pub fn table(rows: &[J]) -> String {
    let head = ["name", "n", "p50", "p99", "p99.9", "max", "cpu %", "missed"];
    let body: Vec<Vec<String>> = rows
        .iter()
        .map(|r| {
            let cpu = r.get("cpu_pct").and_then(J::num).unwrap_or(0.0);
            vec![
                plain(r.get("name"), ""),
                plain(r.get("n"), ""),
                cell(r, "p50_ns"),
                cell(r, "p99_ns"),
                cell(r, "p999_ns"),
                cell(r, "max_ns"),
                format!("{cpu:.1}"),
                plain(r.get("missed"), "0"),
            ]
        })
        .collect();
    let w: Vec<usize> = (0..head.len())
        .map(|i| {
            body.iter()
                .map(|b| b[i].chars().count())
                .chain([head[i].chars().count()])
                .max()
                .unwrap_or(0)
        })
        .collect();
    let fmt = |cells: &[String]| {
        cells
            .iter()
            .enumerate()
            .map(|(i, c)| {
                if i == 0 {
                    format!("{c:<0$}", w[0])
                } else {
                    format!("{c:>0$}", w[i])
                }
            })
            .collect::<Vec<_>>()
            .join("  ")
    };
    let mut out = String::from("latencies in us (unless a unit is shown)\n");
    out += &fmt(&head.map(String::from));
    out += "\n";
    out += &fmt(&w.iter().map(|n| "-".repeat(*n)).collect::<Vec<_>>());
    out += "\n";
    for b in &body {
        out += &fmt(b);
        out += "\n";
    }
    let notes: Vec<(String, &J)> = rows
        .iter()
        .filter_map(|r| r.get("note").filter(|n| n.truthy()).map(|n| (plain(r.get("name"), ""), n)))
        .collect();
    if !notes.is_empty() {
        out += "\n";
        for (name, note) in notes {
            out += &format!("  {name}: {}\n", plain(Some(note), ""));
        }
    }
    out
}

fn met(d: &J) -> &'static str {
    if d.get("met").is_some_and(J::truthy) {
        "met"
    } else {
        "NOT met"
    }
}

fn n(d: &J, k: &str) -> f64 {
    d.get(k).and_then(J::num).unwrap_or(f64::NAN)
}

fn iqr(d: &J, i: usize) -> f64 {
    match d.get("iqr") {
        Some(J::List(v)) => v.get(i).and_then(J::num).unwrap_or(f64::NAN),
        _ => f64::NAN,
    }
}

/// The ratios, one line each, with their targets.
pub fn ratio_lines(ratios: &J) -> String {
    let J::Obj(kv) = ratios else {
        return String::new();
    };
    if kv.is_empty() {
        return String::new();
    }
    let kw = kv.iter().map(|(k, _)| k.chars().count()).max().unwrap_or(0);
    let mut out = String::from("\nratios (system / floor, same run)\n");
    for (k, r) in kv {
        let val = if r.get("pairs").is_some() {
            format!(
                "{:.2}x  median of {} interleaved pairs, min {:.2} / IQR {:.2}-{:.2} / max {:.2}",
                n(r, "value"),
                plain(r.get("n_pairs"), ""),
                n(r, "min"),
                iqr(r, 0),
                iqr(r, 1),
                n(r, "max")
            )
        } else if r.get("value").is_some() {
            format!(
                "{:.2}x  ({:.2} / {:.2} us)",
                n(r, "value"),
                n(r, "system_ns") / 1000.0,
                n(r, "floor_ns") / 1000.0
            )
        } else {
            format!(
                "{:.2} % vs {:.2} % of periods",
                100.0 * n(r, "system_frac"),
                100.0 * n(r, "floor_frac")
            )
        };
        out += &format!(
            "  {k:<kw$}  {val}  target {}: {}\n",
            plain(r.get("target"), ""),
            met(r)
        );
    }
    out
}

/// The loop overhead lines.
pub fn overhead_lines(overhead: &J) -> String {
    let J::Obj(kv) = overhead else {
        return String::new();
    };
    if kv.is_empty() {
        return String::new();
    }
    let mut out = String::from(
        "\nloop overhead (e2e-1khz-spin[-law] p50 - iceoryx2-pingpong-spin[-every-1000us] p50 - law compute p50, per pair)\n",
    );
    for (law, d) in kv {
        let compute: Vec<Num> = match d.get("compute_p50_ns") {
            Some(J::List(v)) => v.iter().filter_map(Num::of).collect(),
            _ => Vec::new(),
        };
        let compute = if compute.is_empty() {
            f64::NAN
        } else {
            median(&compute).f()
        };
        out += &format!(
            "  {law:<26} {:.2} us  median of {} pairs, min {:.2} / IQR {:.2}-{:.2} / max {:.2} us; \
             compute p50 {:.2} us  target {} ns: {}\n",
            n(d, "value") / 1000.0,
            plain(d.get("n_pairs"), ""),
            n(d, "min") / 1000.0,
            iqr(d, 0) / 1000.0,
            iqr(d, 1) / 1000.0,
            n(d, "max") / 1000.0,
            compute / 1000.0,
            plain(d.get("target"), ""),
            met(d)
        );
    }
    out
}

/// The JSON document: machine, rows, ratios, overhead (indent 2, newline).
pub fn document(m: &Machine, r: &Report) -> String {
    let mut machine = J::obj();
    machine.set("cpu", m.cpu.as_str());
    machine.set("cores", m.cores);
    machine.set("kernel", m.kernel.as_str());
    machine.set("date", m.date.as_str());
    let mut doc = J::obj();
    doc.set("machine", machine);
    doc.set("rows", J::List(r.rows.clone()));
    doc.set("ratios", r.ratios.clone());
    doc.set("overhead_ns", r.overhead.clone());
    doc.dump(2) + "\n"
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(name: &str, p50: i64, p99: i64) -> String {
        format!(
            r#"{{"name":"{name}","n":1000,"p50_ns":{p50},"p99_ns":{p99},"p999_ns":{p99},"max_ns":{p99},"cpu_pct":100.0,"missed":0}}"#
        )
    }

    fn e2e(name: &str, p50: i64, compute: i64) -> String {
        format!(
            r#"{{"name":"{name}","n":1000,"p50_ns":{p50},"p99_ns":{p50},"p999_ns":{p50},"max_ns":{p50},"cpu_pct":100.0,"missed":0,"compute_p50_ns":{compute}}}"#
        )
    }

    fn rows(lines: &[String]) -> Vec<J> {
        parse_rows(&lines.join("\n")).unwrap()
    }

    #[test]
    fn a_system_row_pairs_with_the_floor_run_just_before_it_and_each_floor_once() {
        let r = rows(&[
            row("iceoryx2-pingpong-spin", 1000, 0),
            row("iceoryx2-pingpong-spin-pair2", 2000, 0),
            e2e("e2e-1khz-spin-pair2", 3000, 100),
            // no floor before this one: left out
            e2e("e2e-1khz-spin-pair3", 9000, 100),
            // `-after` and `-for-pd` are other rows, not repeats
            row("iceoryx2-pingpong-spin-after", 1, 0),
            row("iceoryx2-pingpong-spin-for-pd", 1, 0),
        ]);
        let p = pairs(&r, E2E_SPIN, PINGPONG_SPIN);
        assert_eq!(p.len(), 1);
        assert_eq!(name(p[0].0), "e2e-1khz-spin-pair2");
        assert_eq!(name(p[0].1), "iceoryx2-pingpong-spin-pair2");
        assert!(is_row("x-pair12", "x") && !is_row("x-pair", "x") && !is_row("x-pairs1", "x"));
    }

    #[test]
    fn the_interleaved_ratio_is_the_median_of_per_pair_ratios_and_its_target_is_judged() {
        let mut lines = Vec::new();
        // ratios 1.2, 1.4, 2.0: median 1.4 → met; one bad pair does not fail it
        for (i, (f, s)) in [(1000, 1200), (1000, 1400), (1000, 2000)].iter().enumerate() {
            let tag = if i == 0 { String::new() } else { format!("-pair{}", i + 1) };
            lines.push(row(&format!("iceoryx2-pingpong-spin{tag}"), *f, 0));
            lines.push(e2e(&format!("e2e-1khz-spin{tag}"), *s, 100));
        }
        let rep = assess(rows(&lines));
        let d = rep.ratios.get("e2e_spin_over_floor").unwrap();
        assert_eq!(d.get("value"), Some(&J::Float(1.4)));
        assert_eq!(d.get("n_pairs"), Some(&J::Int(3)));
        assert_eq!(d.get("met"), Some(&J::Bool(true)));
        assert_eq!(d.get("min"), Some(&J::Float(1.2)));
        // quartiles, inclusive method: 1.3 and 1.7
        assert_eq!(
            d.get("iqr"),
            Some(&J::List(vec![J::Float(1.3), J::Float(1.7)]))
        );
        // overhead per pair: 200-100, 400-100, 1000-100 → median 300 ns: NOT met
        let o = rep.overhead.get("ct-nominal").unwrap();
        assert_eq!(o.get("value"), Some(&J::Int(300)));
        assert_eq!(o.get("met"), Some(&J::Bool(false)));
        assert!(overhead_lines(&rep.overhead).contains("0.30 us  median of 3 pairs"));
        assert!(overhead_lines(&rep.overhead).contains("target <= 200 ns: NOT met"));
        // a median above 1.5 fails
        let mut worse = lines.clone();
        worse[3] = e2e("e2e-1khz-spin-pair2", 1600, 100);
        let d = assess(rows(&worse)).ratios.get("e2e_spin_over_floor").cloned().unwrap();
        assert_eq!(d.get("value"), Some(&J::Float(1.6)));
        assert_eq!(d.get("met"), Some(&J::Bool(false)));
    }

    #[test]
    fn wake_lateness_p50_is_met_within_10_percent_or_2_us_and_missed_within_1_point() {
        let within_2us = rows(&[
            row("bare-timer-1khz-sleep", 10_000, 20_000),
            row("wake-lateness-1khz-sleep", 11_900, 25_000),
        ]);
        let rep = assess(within_2us);
        let p50 = rep.ratios.get("wake-lateness-1khz-sleep / bare-timer-1khz-sleep p50").unwrap();
        assert_eq!(p50.get("value"), Some(&J::Float(1.19)));
        assert_eq!(p50.get("met"), Some(&J::Bool(true)), "1.9 us over: within 2 us");
        let p99 = rep.ratios.get("wake-lateness-1khz-sleep / bare-timer-1khz-sleep p99").unwrap();
        assert_eq!(p99.get("met"), Some(&J::Bool(true)));
        let beyond = rows(&[
            row("bare-timer-1khz-sleep", 10_000, 20_000),
            row("wake-lateness-1khz-sleep", 12_100, 31_000),
        ]);
        let rep = assess(beyond);
        let p50 = rep.ratios.get("wake-lateness-1khz-sleep / bare-timer-1khz-sleep p50").unwrap();
        assert_eq!(p50.get("met"), Some(&J::Bool(false)), "2.1 us and 21 % over");
        let p99 = rep.ratios.get("wake-lateness-1khz-sleep / bare-timer-1khz-sleep p99").unwrap();
        assert_eq!(p99.get("met"), Some(&J::Bool(false)));
        let missed = |sys: i64| {
            let r = rows(&[
                r#"{"name":"bare-timer-1khz-spin","n":1000,"p50_ns":1,"p99_ns":1,"p999_ns":1,"max_ns":1,"cpu_pct":1.0,"missed":5}"#.to_string(),
                format!(r#"{{"name":"wake-lateness-1khz-spin","n":1000,"p50_ns":1,"p99_ns":1,"p999_ns":1,"max_ns":1,"cpu_pct":1.0,"missed":{sys}}}"#),
            ]);
            let rep = assess(r);
            rep.ratios.get("wake-lateness-1khz-spin / bare-timer-1khz-spin missed").cloned().unwrap()
        };
        assert_eq!(missed(15).get("met"), Some(&J::Bool(true)));
        assert_eq!(missed(16).get("met"), Some(&J::Bool(false)));
        assert_eq!(missed(16).get("system_frac"), Some(&J::Float(0.016)));
    }

    #[test]
    fn a_missing_or_zero_floor_gives_no_ratio_rather_than_a_division_by_zero() {
        let rep = assess(rows(&[
            row("iceoryx2-pingpong-spin", 0, 0),
            e2e("e2e-1khz-spin", 3000, 100),
        ]));
        assert!(rep.ratios.get("e2e-1khz-spin / iceoryx2-pingpong-spin p50").is_none());
        assert!(rep.ratios.get("e2e_spin_over_floor").is_none());
        assert_eq!(ratio_lines(&rep.ratios), "");
        let rep = assess(rows(&[e2e("e2e-1khz-spin", 3000, 100)]));
        assert_eq!(rep.ratios, J::obj());
        assert_eq!(rep.overhead, J::obj());
    }

    #[test]
    fn the_table_aligns_columns_and_shows_units_once_per_row() {
        let r = rows(&[
            row("udp-pingpong", 3400, 5000),
            r#"{"name":"lockstep-sim-seconds-per-second","n":3,"p50_ns":12.34,"p99_ns":13.0,"p999_ns":13.0,"max_ns":13.0,"cpu_pct":150.0,"missed":0,"unit":"sim_s_per_s","note":"pinned 0,1"}"#.to_string(),
        ]);
        let t = table(&r);
        let lines: Vec<&str> = t.lines().collect();
        assert_eq!(lines[0], "latencies in us (unless a unit is shown)");
        assert_eq!(
            lines[1],
            "name                                n                p50   p99  p99.9   max  cpu %  missed"
        );
        assert_eq!(
            lines[3],
            "udp-pingpong                     1000               3.40  5.00   5.00  5.00  100.0       0"
        );
        assert_eq!(
            lines[4],
            "lockstep-sim-seconds-per-second     3  12.34 sim_s_per_s    13     13    13  150.0       0"
        );
        assert_eq!(lines[6], "  lockstep-sim-seconds-per-second: pinned 0,1");
    }

    #[test]
    fn a_bad_rows_line_is_refused_with_its_number() {
        let e = parse_rows("{\"name\":\"a\"}\nnot json").unwrap_err();
        assert!(e.starts_with("row 2: "), "{e}");
        assert!(parse_rows("[1]").unwrap_err().contains("not a JSON object"));
    }

    #[test]
    fn the_document_has_machine_rows_ratios_and_overhead_in_that_order() {
        let m = Machine {
            cpu: "cpu".into(),
            cores: 2,
            kernel: "k".into(),
            date: "d".into(),
        };
        let rep = assess(rows(&[row("a", 1, 2)]));
        let doc = document(&m, &rep);
        let v = crate::pyjson::parse(&doc).unwrap();
        let J::Obj(kv) = &v else { panic!() };
        let keys: Vec<&str> = kv.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(keys, ["machine", "rows", "ratios", "overhead_ns"]);
        assert!(doc.ends_with("}\n"));
        assert!(doc.contains("\"ratios\": {},"));
    }
}
