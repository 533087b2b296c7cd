//! Issue 11's targets, checked on the runs of a scenario marked
//! `targets = true` (the default campaign's random sines): no alarm except
//! `fault-injector`'s; `adaptive-indirect` and the model-based networks
//! within 10 % of `ct-exact` on I1 and I2 with residuals ≥ 1000× below
//! `ct-nominal`'s; `adaptive-direct` and `slotine-li` ≥ 10× below
//! `ct-nominal`; `nn-nonmodel` ≥ 100× below `pd`.
//!
//! "Within 10 %" is checked both ways: literally (|I/I_ct-exact − 1| < 10 %)
//! and as decided in docs/controllers.md ("What 'within 10 % of ct-exact'
//! means here"): at most 10 % worse than `ct-exact`, the 10 % taken of
//! max(I_j, 5 % of I1 + I2) of `ct-exact`. The same rule is in
//! `paper-table/tests/random_sines.rs`.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use crate::metrics::RunResult;

pub const MODEL_BASED: [&str; 4] = [
    "adaptive-indirect",
    "nn-feedforward",
    "nn-feedback",
    "nn-feedback-error",
];

/// The decided band on I_j around `ct-exact`'s (see the module doc).
pub fn ct_exact_band(ex: [f64; 2], j: usize) -> f64 {
    0.10 * ex[j].max(0.05 * (ex[0] + ex[1]))
}

#[derive(Debug, Default, PartialEq)]
pub struct Check {
    /// Targets missed, as decided (each names the seed, the law and the margin).
    pub misses: Vec<String>,
    /// Outside the literal two-sided ±10 % of `ct-exact` (reported, not a miss).
    pub literal: Vec<String>,
    /// Seeds checked.
    pub seeds: usize,
}

/// Checks the runs of one scenario. Seeds without the three reference laws
/// (`ct-exact`, `ct-nominal`, `pd`) are skipped and said so.
pub fn check(runs: &[&RunResult]) -> Check {
    let mut by: BTreeMap<u64, BTreeMap<&str, &RunResult>> = BTreeMap::new();
    for r in runs {
        by.entry(r.seed).or_default().insert(r.law.as_str(), r);
    }
    let mut c = Check::default();
    for (seed, laws) in &by {
        for (l, r) in laws {
            if *l != "fault-injector" && (r.alarms > 0 || r.safe_state.is_some()) {
                c.misses.push(format!(
                    "seed {seed} {l}: {} alarm(s), safe state {:?}, first at tick {:?}",
                    r.alarms, r.safe_state, r.fallback_tick
                ));
            }
        }
        let (Some(ex), Some(nom), Some(pd)) =
            (laws.get("ct-exact"), laws.get("ct-nominal"), laws.get("pd"))
        else {
            c.misses.push(format!(
                "seed {seed}: ct-exact, ct-nominal or pd missing, not checked"
            ));
            continue;
        };
        c.seeds += 1;
        let e = [ex.i1, ex.i2];
        let res = |r: &RunResult| [r.residual_i1, r.residual_i2];
        let below = |reference: &RunResult, r: &RunResult, j: usize| res(reference)[j] / res(r)[j];
        for (l, r) in laws {
            let i = [r.i1, r.i2];
            for j in 0..2 {
                if MODEL_BASED.contains(l) {
                    let rel = i[j] / e[j] - 1.0;
                    if rel.is_nan() || rel.abs() >= 0.10 {
                        c.literal.push(format!(
                            "seed {seed} {l}: I{} {:+.2} % from ct-exact",
                            j + 1,
                            100.0 * rel
                        ));
                    }
                    let band = ct_exact_band(e, j);
                    if (i[j] - e[j]).is_nan() || i[j] - e[j] > band {
                        c.misses.push(format!(
                            "seed {seed} {l}: I{} {:.3e} above ct-exact's {:.3e} (band {:.3e})",
                            j + 1,
                            i[j] - e[j],
                            e[j],
                            band
                        ));
                    }
                }
                let (reference, target) = match *l {
                    l if MODEL_BASED.contains(&l) => (*nom, 1000.0),
                    "adaptive-direct" | "slotine-li" => (*nom, 10.0),
                    "nn-nonmodel" => (*pd, 100.0),
                    _ => continue,
                };
                let x = below(reference, r, j);
                if x.is_nan() || x < target {
                    c.misses.push(format!(
                        "seed {seed} {l}: residual{} {x:.1}× below {} (target {target}×)",
                        j + 1,
                        reference.law
                    ));
                }
            }
        }
    }
    c
}

/// The markdown section for table.md.
pub fn section(scenario: &str, c: &Check) -> String {
    let mut s = String::new();
    let _ = writeln!(
        s,
        "\n#### Targets on {scenario} ({} seeds; issue 11, the band as decided in docs/controllers.md)\n",
        c.seeds
    );
    if c.misses.is_empty() {
        let _ = writeln!(s, "Every target met on every seed.");
    } else {
        let _ = writeln!(s, "{} miss(es):\n", c.misses.len());
        for m in &c.misses {
            let _ = writeln!(s, "- {m}");
        }
    }
    let _ = writeln!(
        s,
        "\nOutside the literal ±10 % of ct-exact (not a miss as decided; where ct-exact's I_j is tiny): {}",
        if c.literal.is_empty() { "none".to_string() } else { String::new() }
    );
    for m in &c.literal {
        let _ = writeln!(s, "- {m}");
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run(law: &str, seed: u64, i: [f64; 2], res: [f64; 2]) -> RunResult {
        let mut r = RunResult::new(0, "s", law, seed);
        (r.i1, r.i2, r.residual_i1, r.residual_i2) = (i[0], i[1], res[0], res[1]);
        r
    }

    fn world(extra: Vec<RunResult>) -> Vec<RunResult> {
        let mut v = vec![
            run("ct-exact", 1, [1e-4, 1e-7], [1e-9, 1e-9]),
            run("ct-nominal", 1, [1e-3, 1e-3], [1e-3, 1e-3]),
            run("pd", 1, [1e-3, 1e-3], [1e-2, 1e-2]),
        ];
        v.extend(extra);
        v
    }

    #[test]
    fn a_tiny_ct_exact_score_is_banded_by_the_total_and_better_is_not_a_miss() {
        // I2 30 % above a tiny ct-exact I2, 1e-7 + 3e-8: inside 10 % of 5 % of
        // the total (5e-7); I2 80 % below: literal only
        let v = world(vec![
            run("nn-feedforward", 1, [1.05e-4, 1.3e-7], [1e-9, 1e-9]),
            run("nn-feedback", 1, [1.0e-4, 0.2e-7], [1e-9, 1e-9]),
        ]);
        let c = check(&v.iter().collect::<Vec<_>>());
        assert!(c.misses.is_empty(), "{:?}", c.misses);
        assert_eq!(c.literal.len(), 2, "{:?}", c.literal);
    }

    #[test]
    fn a_law_worse_than_the_band_or_short_of_its_ratio_or_alarmed_misses() {
        let mut alarmed = run("slotine-li", 1, [1e-4, 1e-4], [1e-5, 1e-5]);
        alarmed.alarms = 1;
        alarmed.fallback_tick = Some(15);
        let v = world(vec![
            run("adaptive-indirect", 1, [1.2e-4, 1e-7], [1e-9, 1e-9]),
            run("nn-nonmodel", 1, [1e-5, 1e-5], [2e-4, 1e-9]),
            alarmed,
        ]);
        let c = check(&v.iter().collect::<Vec<_>>());
        let m = c.misses.join("\n");
        assert!(m.contains("adaptive-indirect: I1"), "{m}");
        assert!(m.contains("nn-nonmodel: residual1"), "{m}");
        assert!(m.contains("slotine-li: 1 alarm(s)"), "{m}");
        assert_eq!(c.misses.len(), 3, "{m}");
    }

    #[test]
    fn a_seed_without_its_references_is_not_silently_passed() {
        let v = [run("nn-feedback", 4, [1.0, 1.0], [1.0, 1.0])];
        let c = check(&v.iter().collect::<Vec<_>>());
        assert_eq!(c.seeds, 0);
        assert!(c.misses[0].contains("not checked"), "{:?}", c.misses);
    }
}
