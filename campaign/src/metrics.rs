//! What a campaign measures per run, the re-convergence after a plant
//! event, and the ranking per scenario (median and worst over the seeds).

use std::fmt::Write as _;
use std::path::Path;
use std::time::Duration;

use anyhow::{Context, Result};
use serde::Serialize;
use serde_json::Value;

use crate::campaign_file::Campaign;

/// The band before an event is |e|'s largest value over this window, s.
pub const BAND_WINDOW_S: f64 = 2.0;

/// One run's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    #[serde(skip)]
    pub id: usize,
    pub scenario: String,
    pub law: String,
    pub seed: u64,
    pub i1: f64,
    pub i2: f64,
    pub residual_i1: f64,
    pub residual_i2: f64,
    pub max_abs_e: f64,
    pub rms_tau: f64,
    /// Laws that failed and were replaced by the fallback (or the hold).
    pub alarms: usize,
    /// The first alarm's tick.
    pub fallback_tick: Option<u64>,
    pub safe_state: Option<String>,
    /// The first plant event's tick, and |e|'s band before it.
    pub event_tick: Option<u64>,
    pub band_before: Option<f64>,
    /// Time from the event until |e| stays within twice the band; `None`
    /// when it never got back by the end of the run (see `reconverged`).
    pub reconv_s: Option<f64>,
    pub reconverged: Option<bool>,
    pub exit: String,
    pub error: Option<String>,
    pub wall_s: f64,
}

impl RunResult {
    pub fn new(id: usize, scenario: &str, law: &str, seed: u64) -> Self {
        Self {
            id,
            scenario: scenario.into(),
            law: law.into(),
            seed,
            i1: f64::NAN,
            i2: f64::NAN,
            residual_i1: f64::NAN,
            residual_i2: f64::NAN,
            max_abs_e: f64::NAN,
            rms_tau: f64::NAN,
            alarms: 0,
            fallback_tick: None,
            safe_state: None,
            event_tick: None,
            band_before: None,
            reconv_s: None,
            reconverged: None,
            exit: String::new(),
            error: None,
            wall_s: 0.0,
        }
    }

    /// I1 + I2: the ranking's score.
    pub fn score(&self) -> f64 {
        if self.error.is_some() {
            f64::INFINITY
        } else {
            self.i1 + self.i2
        }
    }

    pub fn take_summaries(&mut self, ctrl: &Value, plant: &Value) {
        let f = |k: &str| ctrl.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
        self.i1 = f("i1");
        self.i2 = f("i2");
        self.residual_i1 = f("residual_i1");
        self.residual_i2 = f("residual_i2");
        self.max_abs_e = f("max_abs_e1").max(f("max_abs_e2"));
        self.rms_tau = f("rms_tau1").hypot(f("rms_tau2"));
        let alarms = ctrl.get("alarms").and_then(Value::as_array);
        self.alarms = alarms.map_or(0, Vec::len);
        self.fallback_tick = alarms
            .and_then(|a| a.first())
            .and_then(|a| a.get("tick"))
            .and_then(Value::as_u64);
        self.safe_state = ctrl
            .get("safe_state")
            .and_then(Value::as_str)
            .map(str::to_string);
        self.exit = ctrl
            .get("exit")
            .and_then(Value::as_str)
            .unwrap_or("?")
            .to_string();
        self.event_tick = plant
            .get("plant_events")
            .and_then(Value::as_array)
            .and_then(|a| a.first())
            .and_then(|e| e.get("tick"))
            .and_then(Value::as_u64);
    }

    pub fn line(&self) -> String {
        if let Some(e) = &self.error {
            return format!("FAILED: {e}");
        }
        let mut s = format!(
            "I1 {:.3e}  I2 {:.3e}  max|e| {:.2e}  rms tau {:.1}  alarms {}",
            self.i1, self.i2, self.max_abs_e, self.rms_tau, self.alarms
        );
        if self.event_tick.is_some() {
            let _ = write!(
                s,
                "  reconv {}",
                fmt_reconv(self.reconv_s, self.reconverged)
            );
        }
        let _ = write!(s, "  ({:.1} s)", self.wall_s);
        s
    }
}

fn fmt_reconv(r: Option<f64>, converged: Option<bool>) -> String {
    match (r, converged) {
        (Some(t), _) => format!("{t:.3} s"),
        (None, Some(false)) => "never".into(),
        _ => "-".into(),
    }
}

/// (t, e1, e2) per tick of a series CSV (`t,e1,e2,tau1,tau2,law`).
pub fn read_series(path: &Path) -> Result<Vec<(f64, f64, f64)>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
    let mut out = Vec::with_capacity(text.len() / 80);
    for line in text.lines().skip(1) {
        let mut it = line.split(',');
        let mut next = || -> Option<f64> { it.next()?.parse().ok() };
        if let (Some(t), Some(e1), Some(e2)) = (next(), next(), next()) {
            out.push((t, e1, e2));
        }
    }
    Ok(out)
}

/// |e| of a row: the larger joint error.
fn norm(r: &(f64, f64, f64)) -> f64 {
    r.1.abs().max(r.2.abs())
}

/// The band before the event at row `tick` (|e|'s largest value over the
/// `window_s` before it) and the re-convergence time: from the event to
/// the first tick after which |e| stays within twice the band; 0 if it
/// never left, `None` if it is still out at the end of the run.
pub fn reconvergence(
    rows: &[(f64, f64, f64)],
    tick: usize,
    dt: f64,
    window_s: f64,
) -> (f64, Option<f64>) {
    let tick = tick.min(rows.len());
    let w = ((window_s / dt).round() as usize).max(1);
    let band = rows[tick.saturating_sub(w)..tick]
        .iter()
        .map(norm)
        .fold(0.0, f64::max);
    let after = &rows[tick..];
    match after.iter().rposition(|r| norm(r) > 2.0 * band) {
        None => (band, Some(0.0)),
        Some(i) if i + 1 == after.len() => (band, None),
        Some(i) => (band, Some((i + 1) as f64 * dt)),
    }
}

/// One law on one scenario, over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    pub scenario: String,
    pub rank: usize,
    pub law: String,
    pub runs: usize,
    pub failed: usize,
    pub median_i1: f64,
    pub median_i2: f64,
    /// I1 + I2: median and worst over the seeds.
    pub median_score: f64,
    pub worst_score: f64,
    pub median_residual: f64,
    pub worst_max_abs_e: f64,
    pub median_rms_tau: f64,
    /// Alarms over all seeds, and the runs that had one.
    pub alarms: usize,
    pub runs_with_alarms: usize,
    pub safe_states: usize,
    pub median_reconv_s: Option<f64>,
    /// The worst re-convergence (`None` with `never_reconverged` > 0).
    pub worst_reconv_s: Option<f64>,
    pub never_reconverged: usize,
}

fn median(mut v: Vec<f64>) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn worst(v: &[f64]) -> f64 {
    v.iter().cloned().fold(f64::NEG_INFINITY, |a, x| {
        if x.is_nan() {
            f64::INFINITY
        } else {
            a.max(x)
        }
    })
}

pub fn aggregate(c: &Campaign, results: &[RunResult]) -> Vec<Aggregate> {
    let mut out = Vec::new();
    for sc in &c.scenarios {
        let mut rows: Vec<Aggregate> = c
            .laws
            .iter()
            .map(|law| {
                let rs: Vec<&RunResult> = results
                    .iter()
                    .filter(|r| r.scenario == sc.name && &r.law == law)
                    .collect();
                let ok: Vec<&&RunResult> = rs.iter().filter(|r| r.error.is_none()).collect();
                let get =
                    |f: &dyn Fn(&RunResult) -> f64| ok.iter().map(|r| f(r)).collect::<Vec<_>>();
                let scores: Vec<f64> = rs.iter().map(|r| r.score()).collect();
                let reconv: Vec<f64> = ok.iter().filter_map(|r| r.reconv_s).collect();
                let never = ok.iter().filter(|r| r.reconverged == Some(false)).count();
                let with_event = ok.iter().any(|r| r.event_tick.is_some());
                Aggregate {
                    scenario: sc.name.clone(),
                    rank: 0,
                    law: law.clone(),
                    runs: rs.len(),
                    failed: rs.len() - ok.len(),
                    median_i1: median(get(&|r| r.i1)),
                    median_i2: median(get(&|r| r.i2)),
                    median_score: median(scores.clone()),
                    worst_score: worst(&scores),
                    median_residual: median(get(&|r| r.residual_i1 + r.residual_i2)),
                    worst_max_abs_e: worst(&get(&|r| r.max_abs_e)),
                    median_rms_tau: median(get(&|r| r.rms_tau)),
                    alarms: ok.iter().map(|r| r.alarms).sum(),
                    runs_with_alarms: ok.iter().filter(|r| r.alarms > 0).count(),
                    safe_states: ok.iter().filter(|r| r.safe_state.is_some()).count(),
                    median_reconv_s: (with_event && !reconv.is_empty() && never * 2 < ok.len())
                        .then(|| median(reconv.clone())),
                    worst_reconv_s: (with_event && never == 0 && !reconv.is_empty())
                        .then(|| worst(&reconv)),
                    never_reconverged: never,
                }
            })
            .collect();
        rows.sort_by(|a, b| {
            a.median_score
                .total_cmp(&b.median_score)
                .then(a.worst_score.total_cmp(&b.worst_score))
        });
        for (i, r) in rows.iter_mut().enumerate() {
            r.rank = i + 1;
        }
        out.extend(rows);
    }
    out
}

fn e(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.3e}")
    } else if x.is_nan() {
        "-".into()
    } else {
        "inf".into()
    }
}

pub fn table_md(
    c: &Campaign,
    aggs: &[Aggregate],
    results: &[RunResult],
    wall: Duration,
    jobs: usize,
) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "# Campaign: {} laws x {} scenarios, {} runs of {} s (lockstep, {jobs} at a time), {:.1} s wall\n",
        c.laws.len(),
        c.scenarios.len(),
        results.len(),
        c.duration,
        wall.as_secs_f64()
    );
    let _ = writeln!(
        s,
        "Score = I1 + I2 (eqs 45-46, rad²); median and worst over the seeds. Residual = residual I1 + I2 \
         (last controller.residual_window_s). Alarms: law faults replaced by the fallback (runs with one). \
         Re-convergence: from the first plant event until |e| stays within 2x its largest value over the \
         {BAND_WINDOW_S} s before the event.\n"
    );
    for sc in &c.scenarios {
        let rows: Vec<&Aggregate> = aggs.iter().filter(|a| a.scenario == sc.name).collect();
        let seeds = sc.seeds.len();
        let _ = writeln!(
            s,
            "## {} ({seeds} seed{}): {}\n",
            sc.name,
            if seeds == 1 { "" } else { "s" },
            sc.about
        );
        let reconv = rows
            .iter()
            .any(|r| r.median_reconv_s.is_some() || r.never_reconverged > 0);
        let _ = write!(
            s,
            "| # | law | I1 (median) | I2 (median) | score median | score worst | residual | max abs e (worst) | rms tau | alarms |"
        );
        if reconv {
            let _ = write!(s, " reconv median | reconv worst |");
        }
        let _ = writeln!(s);
        let _ = write!(s, "|---|---|---|---|---|---|---|---|---|---|");
        if reconv {
            let _ = write!(s, "---|---|");
        }
        let _ = writeln!(s);
        for r in rows {
            let alarms = if r.alarms == 0 {
                "0".to_string()
            } else {
                format!("{} ({}/{} runs)", r.alarms, r.runs_with_alarms, r.runs)
            };
            let failed = if r.failed > 0 {
                format!(" **{} failed**", r.failed)
            } else {
                String::new()
            };
            let _ = write!(
                s,
                "| {} | {}{failed} | {} | {} | {} | {} | {} | {} | {:.1} | {alarms} |",
                r.rank,
                r.law,
                e(r.median_i1),
                e(r.median_i2),
                e(r.median_score),
                e(r.worst_score),
                e(r.median_residual),
                e(r.worst_max_abs_e),
                r.median_rms_tau
            );
            if reconv {
                let never = if r.never_reconverged > 0 {
                    format!("never ({}/{})", r.never_reconverged, r.runs)
                } else {
                    "-".into()
                };
                let _ = write!(
                    s,
                    " {} | {} |",
                    r.median_reconv_s
                        .map_or(never.clone(), |t| format!("{t:.3} s")),
                    r.worst_reconv_s.map_or(never, |t| format!("{t:.3} s"))
                );
            }
            let _ = writeln!(s);
        }
        let _ = writeln!(s);
    }
    let failed: Vec<&RunResult> = results.iter().filter(|r| r.error.is_some()).collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "## Failed runs\n");
        for r in failed {
            let _ = writeln!(
                s,
                "- {} {} seed {}: {}",
                r.scenario,
                r.law,
                r.seed,
                r.error.as_deref().unwrap_or("")
            );
        }
        let _ = writeln!(s);
    }
    s
}

fn opt(x: Option<f64>) -> String {
    x.map(|v| format!("{v:e}")).unwrap_or_default()
}

pub fn runs_csv(results: &[RunResult]) -> String {
    let mut s = String::from(
        "scenario,law,seed,i1,i2,residual_i1,residual_i2,max_abs_e,rms_tau,alarms,fallback_tick,safe_state,event_tick,band_before,reconv_s,reconverged,exit,error,wall_s\n",
    );
    for r in results {
        let _ = writeln!(
            s,
            "{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{},{},{},{},{},{},{},{:.3}",
            r.scenario,
            r.law,
            r.seed,
            r.i1,
            r.i2,
            r.residual_i1,
            r.residual_i2,
            r.max_abs_e,
            r.rms_tau,
            r.alarms,
            r.fallback_tick.map(|t| t.to_string()).unwrap_or_default(),
            r.safe_state.clone().unwrap_or_default(),
            r.event_tick.map(|t| t.to_string()).unwrap_or_default(),
            opt(r.band_before),
            opt(r.reconv_s),
            r.reconverged.map(|b| b.to_string()).unwrap_or_default(),
            r.exit.replace(',', ";"),
            r.error
                .clone()
                .unwrap_or_default()
                .replace([',', '\n'], ";"),
            r.wall_s
        );
    }
    s
}

pub fn ranking_csv(aggs: &[Aggregate]) -> String {
    let mut s = String::from(
        "scenario,rank,law,runs,failed,median_i1,median_i2,median_score,worst_score,median_residual,worst_max_abs_e,median_rms_tau,alarms,runs_with_alarms,safe_states,median_reconv_s,worst_reconv_s,never_reconverged\n",
    );
    for a in aggs {
        let _ = writeln!(
            s,
            "{},{},{},{},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{},{},{},{}",
            a.scenario,
            a.rank,
            a.law,
            a.runs,
            a.failed,
            a.median_i1,
            a.median_i2,
            a.median_score,
            a.worst_score,
            a.median_residual,
            a.worst_max_abs_e,
            a.median_rms_tau,
            a.alarms,
            a.runs_with_alarms,
            a.safe_states,
            opt(a.median_reconv_s),
            opt(a.worst_reconv_s),
            a.never_reconverged
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rows(e: &[f64]) -> Vec<(f64, f64, f64)> {
        e.iter()
            .enumerate()
            .map(|(i, x)| (i as f64 * 0.001, *x, -0.5 * x))
            .collect()
    }

    #[test]
    fn reconvergence_is_the_time_until_e_stays_within_twice_its_band() {
        // band 0.01 over the window before tick 4; out (> 0.02) until tick 6
        let r = rows(&[
            0.01, -0.01, 0.005, 0.01, 0.5, 0.03, 0.021, 0.019, 0.001, 0.0,
        ]);
        let (band, t) = reconvergence(&r, 4, 0.001, 0.004);
        assert_eq!(band, 0.01);
        assert!((t.unwrap() - 0.003).abs() < 1e-12, "{t:?}");
        // never left: 0
        let r = rows(&[0.01, 0.01, 0.01, 0.01, 0.015, 0.01]);
        assert_eq!(reconvergence(&r, 4, 0.001, 0.004).1, Some(0.0));
        // still out at the end: None
        let r = rows(&[0.01, 0.01, 0.01, 0.01, 0.5, 0.5]);
        assert_eq!(reconvergence(&r, 4, 0.001, 0.004).1, None);
    }

    #[test]
    fn median_and_worst_over_seeds() {
        assert_eq!(median(vec![3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(vec![4.0, 1.0, 2.0, 3.0]), 2.5);
        assert_eq!(worst(&[1.0, f64::NAN]), f64::INFINITY);
        assert_eq!(worst(&[1.0, 5.0, 2.0]), 5.0);
    }
}
