//! The rows, the paper's Table 1 values, and the printed table.

use std::fmt::Write as _;

use serde::Serialize;

/// One (law, T) row, as written to the JSON file.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    pub controller: String,
    #[serde(rename = "T")]
    pub t: f64,
    pub i1: f64,
    pub i2: f64,
    pub residual_i1: f64,
    pub residual_i2: f64,
    pub max_abs_e1: f64,
    pub max_abs_e2: f64,
    pub rms_tau1: f64,
    pub rms_tau2: f64,
    /// Final θ̂ = [m_p, v1, v2, C1, C2] for the laws that estimate θ (null for
    /// the others, and for an estimating law the daemon replaced by a
    /// fallback that has none: then `alarms` says so).
    pub theta_hat: Option<Vec<f64>>,
    pub ticks: u64,
    /// How the run ended, with everything that makes it less than a clean
    /// completion: "completed; fallback at tick 15: estimated inertia is
    /// singular (adaptive-direct -> pd)", a safe state, dropped records, lost
    /// output.
    pub exit: String,
    /// Every law that failed in the run and what replaced it (empty: none).
    pub alarms: Vec<scenario::AlarmEntry>,
    /// The tick of the first fallback (null: the law ran to the end).
    pub fallback_tick: Option<u64>,
    /// Records the daemon's reporter never got (the series misses them).
    pub dropped_records: u64,
    /// Input messages dropped at the daemon's boundary.
    pub rejected_messages: u64,
    /// True only for a run that completed with no alarm, no safe state, no
    /// dropped record and no lost output.
    pub clean: bool,
}

impl Row {
    /// The row of one run's controller summary at horizon `t`.
    pub fn from_summary(s: &scenario::ControllerSummary, t: f64) -> Self {
        let (exit, clean) = honest_exit(s);
        Row {
            controller: s.controller.clone(),
            t,
            i1: s.i1,
            i2: s.i2,
            residual_i1: s.residual_i1,
            residual_i2: s.residual_i2,
            max_abs_e1: s.max_abs_e1,
            max_abs_e2: s.max_abs_e2,
            rms_tau1: s.rms_tau1,
            rms_tau2: s.rms_tau2,
            theta_hat: s.theta_hat.clone(),
            ticks: s.ticks,
            exit,
            alarms: s.alarms.clone(),
            fallback_tick: s.alarms.first().map(|a| a.tick),
            dropped_records: s.dropped_records,
            rejected_messages: s.rejected_messages,
            clean,
        }
    }

    /// A short mark for plots: "" for a clean run, otherwise what happened
    /// first ("fallback at tick 15 -> pd").
    pub fn plot_mark(&self) -> String {
        if self.clean {
            String::new()
        } else if let Some(a) = self.alarms.first() {
            format!("fallback at tick {} -> {}: {}", a.tick, a.fallback, a.fault)
        } else {
            format!("not clean: {}", self.exit)
        }
    }
}

/// The row's exit text and whether the run was clean (see [`Row::exit`]).
pub fn honest_exit(s: &scenario::ControllerSummary) -> (String, bool) {
    let mut notes = Vec::new();
    for a in &s.alarms {
        notes.push(format!(
            "fallback at tick {}: {} ({} -> {})",
            a.tick, a.fault, a.law, a.fallback
        ));
    }
    for st in &s.safe_states {
        notes.push(format!("SAFE STATE {} at tick {}", st.cause, st.tick));
    }
    if s.dropped_records > 0 {
        notes.push(format!("{} DROPPED RECORDS", s.dropped_records));
    }
    for o in &s.outputs_failed {
        notes.push(format!("OUTPUT LOST {}: {}", o.path, o.error));
    }
    let clean = s.exit.is_completed() && notes.is_empty();
    let mut text = s.exit.to_string();
    for n in notes {
        text.push_str("; ");
        text.push_str(&n);
    }
    (text, clean)
}

/// The paper's Table 1 row that a law stands for, as (row name, I1, I2).
pub fn paper_row(law: &str) -> Option<(&'static str, f64, f64)> {
    Some(match law {
        "pd" => ("Classical PD", 4.2e-4, 3.1e-4),
        "ct-exact" => ("Computed-torque", 1.2e-4, 0.8e-4),
        "adaptive-direct" => ("Direct adaptive", 1.7e-4, 1.0e-4),
        "adaptive-indirect" => ("Indirect adaptive", 1.1e-4, 0.7e-4),
        "nn-nonmodel" => ("Non-model based neural", 2e-4, 1.1e-4),
        "nn-feedforward" | "nn-feedback" | "nn-feedback-error" => {
            ("Model based neural", 0.9e-4, 0.5e-4)
        }
        _ => return None,
    })
}

fn sci(x: f64) -> String {
    if x.is_finite() {
        format!("{x:.2e}")
    } else {
        format!("{x}")
    }
}

/// What the table needs besides the rows.
pub struct Context<'a> {
    pub trajectory: &'a str,
    pub theta_true: [f64; 5],
    /// (T, [I1, I2]) of exact computed torque in closed form.
    pub closed_form: &'a [(f64, [f64; 2])],
    pub residual_window_s: f64,
}

/// The printed table: one block per horizon, rows in registry order.
pub fn render(rows: &[Row], horizons: &[f64], cx: &Context) -> String {
    let mut out = String::new();
    let _ = writeln!(out, "Trajectory: {}", cx.trajectory);
    for &t in horizons {
        let block: Vec<&Row> = rows.iter().filter(|r| r.t == t).collect();
        if block.is_empty() {
            continue;
        }
        let _ = writeln!(
            out,
            "\nT = {t} s  (lockstep, three processes; residual = mean-square e over the last {} s; paper = Table 1)",
            cx.residual_window_s.min(t)
        );
        let _ = writeln!(
            out,
            "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8} {:>8}  exit",
            "law",
            "I1",
            "paper I1",
            "I2",
            "paper I2",
            "res I1",
            "res I2",
            "max|e1|",
            "max|e2|",
            "rms tau1",
            "rms tau2",
        );
        for r in &block {
            let (p1, p2) = match paper_row(&r.controller) {
                Some((_, a, b)) => (sci(a), sci(b)),
                None => ("-".into(), "-".into()),
            };
            let _ = writeln!(
                out,
                "{:<18} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9} {:>8.2} {:>8.2}  {}",
                r.controller,
                sci(r.i1),
                p1,
                sci(r.i2),
                p2,
                sci(r.residual_i1),
                sci(r.residual_i2),
                sci(r.max_abs_e1),
                sci(r.max_abs_e2),
                r.rms_tau1,
                r.rms_tau2,
                r.exit
            );
        }
        if let Some((_, cf)) = cx.closed_form.iter().find(|(h, _)| *h == t) {
            let _ = writeln!(
                out,
                "closed form, exact computed torque (eq 4 error dynamics from e(0) = 0): I1 = {}, I2 = {}",
                sci(cf[0]),
                sci(cf[1])
            );
        }
        let adaptive: Vec<&&Row> = block.iter().filter(|r| r.theta_hat.is_some()).collect();
        if !adaptive.is_empty() {
            let _ = writeln!(
                out,
                "final θ̂ = [m_p, v1, v2, C1, C2]        true θ = {}",
                fmt_vec(&cx.theta_true)
            );
            for r in adaptive {
                let _ = writeln!(
                    out,
                    "  {:<18} {}",
                    r.controller,
                    fmt_vec(r.theta_hat.as_deref().unwrap_or(&[]))
                );
            }
        }
    }
    out
}

pub fn fmt_vec(v: &[f64]) -> String {
    let parts: Vec<String> = v.iter().map(|x| format!("{x:.3}")).collect();
    format!("[{}]", parts.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_row_whose_law_fell_back_or_dropped_records_is_not_clean_and_says_why() {
        let mut s = scenario::ControllerSummary {
            exit: scenario::Exit::Completed,
            ..Default::default()
        };
        assert_eq!(honest_exit(&s), ("completed".to_string(), true));
        s.alarms.push(scenario::AlarmEntry {
            tick: 15,
            law: "adaptive-direct".into(),
            fault: "estimated inertia is singular".into(),
            fallback: "pd".into(),
        });
        s.dropped_records = 3;
        let (text, clean) = honest_exit(&s);
        assert!(!clean);
        assert!(
            text.contains("fallback at tick 15: estimated inertia is singular"),
            "{text}"
        );
        assert!(text.contains("3 DROPPED RECORDS"), "{text}");
        let row = Row::from_summary(&s, 20.0);
        assert!(!row.clean && row.fallback_tick == Some(15), "{row:?}");
        let json = serde_json::to_value(&row).unwrap();
        assert_eq!(json["fallback_tick"], 15);
        assert_eq!(json["alarms"][0]["fault"], "estimated inertia is singular");
        assert!(json.get("theta_hat").is_some(), "{json}");
        assert!(row.plot_mark().contains("fallback at tick 15"));
        // a clean row: no alarms, null fallback tick, and θ̂ when the law has one
        let ok = scenario::ControllerSummary {
            exit: scenario::Exit::Completed,
            theta_hat: Some(vec![2.0, 4.0, 2.0, 1.5, 0.8]),
            ..Default::default()
        };
        let json = serde_json::to_value(Row::from_summary(&ok, 20.0)).unwrap();
        assert_eq!(json["fallback_tick"], serde_json::Value::Null);
        assert_eq!(json["alarms"].as_array().unwrap().len(), 0);
        assert_eq!(json["theta_hat"][0], 2.0);
        assert_eq!(json["clean"], true);
    }
}
