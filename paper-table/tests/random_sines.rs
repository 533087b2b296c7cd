//! Issue 11's envelope check, in process: 20 seeded random sums of sines
//! (amplitude ≤ 0.8 rad per joint, ω ≤ 4 rad/s), every law through the
//! canonical scenario's core (guard, limiter, fallback `pd`), exactly as a
//! lockstep run across the three processes drives it
//! (`ScenarioConfig::run_in_process`), T = 20 s.
//!
//! Targets (the "Done means"): no alarm, no safe state and no
//! fallback for any law; `adaptive-indirect` and the three model-based
//! networks within 10 % of `ct-exact` on I1 and I2 (read as decided in
//! `ct_exact_band`; the literal reading is printed) with residuals ≥ 1000×
//! below `ct-nominal`'s; `adaptive-direct` and `slotine-li` ≥ 10× below
//! `ct-nominal`; `nn-nonmodel` ≥ 100× below `pd`.
//!
//! About 25 s in release on the 2-vCPU machine (200 runs of 20 s), so it runs
//! with the others (`scripts/test.sh`);
//!
//!     cargo test --release -p paper-table --test random_sines -- --nocapture
//!
//! prints the per-law margins of every seed. `RANDOM_SINES_SEEDS=0,3` runs a
//! subset; `RANDOM_SINES_T=10` another horizon. The generator is
//! `trajectory::envelope`, the same family and seeds (1-20) as the
//! campaign's `random-sines` scenario through the processes.

use scenario::ScenarioConfig;
use trajectory::TrajectorySpec;

use trajectory::envelope::{random_sines, AMPLITUDE_MAX, OMEGA_MAX};

#[derive(Debug, Clone)]
struct Row {
    law: String,
    i: [f64; 2],
    residual: [f64; 2],
    /// Empty: a clean run. Otherwise every alarm / safe state, with its tick.
    alarms: Vec<String>,
}

fn run(cfg: &ScenarioConfig, law: &str, t: f64) -> Row {
    let ticks = (t * cfg.timing.rate_hz).round() as u64;
    let l = cfg.build_law(law).expect("law builds");
    let r = cfg
        .run_in_process(l, ticks, false)
        .expect("fallback builds");
    let mut alarms: Vec<String> = r.events.iter().map(|e| format!("{e:?}")).collect();
    if let Some(c) = r.latched {
        alarms.push(format!("latched {c:?}"));
    }
    if let Some(k) = r.plant_failed {
        alarms.push(format!("plant failed at {k}"));
    }
    Row {
        law: law.to_string(),
        i: r.metrics.i(),
        residual: r.metrics.residual(),
        alarms,
    }
}

const MODEL_BASED: [&str; 4] = [
    "adaptive-indirect",
    "nn-feedforward",
    "nn-feedback",
    "nn-feedback-error",
];

/// "Within 10 % of ct-exact on I_j", as decided in docs/controllers.md
/// ("The envelope check"): a law may be at most 10 % worse than ct-exact,
/// where the 10 % is of ct-exact's I_j or, for a joint whose share of
/// ct-exact's I1 + I2 is below 5 %, of 5 % of that total. ct-exact's I_j is
/// its start-up transient, c_j q̇_dj(0)² (the arm starts at rest, q̇_d(0) ≠ 0),
/// so on a seed where q̇_dj(0) is near 0 a plain 10 % band is a band on the
/// trajectory's initial slope, not on tracking. Lower than ct-exact is not a
/// miss. The literal two-sided reading is printed beside it.
fn ct_exact_band(ex: [f64; 2], j: usize) -> f64 {
    0.10 * ex[j].max(0.05 * (ex[0] + ex[1]))
}

/// Checks one seed; returns the misses (empty: all targets met) and the
/// misses of the literal two-sided ±10 % reading, and prints every law's
/// margins.
fn check_seed(seed: u64, t: f64) -> (Vec<String>, Vec<String>) {
    let mut cfg = ScenarioConfig::load(None).expect("canonical scenario");
    cfg.trajectory = random_sines(seed);
    let laws: Vec<&str> = scenario::law_names()
        .into_iter()
        .filter(|n| {
            ![
                control_laws::fault_injector::NAME,
                control_laws::external::NAME,
            ]
            .contains(n)
        })
        .collect();
    let rows: Vec<Row> = laws.iter().map(|l| run(&cfg, l, t)).collect();
    let get = |n: &str| rows.iter().find(|r| r.law == n).unwrap();
    let (ex, nom, pd) = (get("ct-exact"), get("ct-nominal"), get("pd"));
    let (mut misses, mut literal) = (vec![], vec![]);
    println!("seed {seed}: {:?}", cfg.trajectory);
    for r in &rows {
        let vs_nom = [
            nom.residual[0] / r.residual[0],
            nom.residual[1] / r.residual[1],
        ];
        let vs_pd = [
            pd.residual[0] / r.residual[0],
            pd.residual[1] / r.residual[1],
        ];
        let vs_ex = [r.i[0] / ex.i[0] - 1.0, r.i[1] / ex.i[1] - 1.0];
        println!(
            "  {:<18} I {:.3e} {:.3e}  res {:.3e} {:.3e}  I/ct-exact-1 {:+.2}% {:+.2}%  ct-nominal/res {:.3e} {:.3e}  pd/res {:.3e} {:.3e}  {}",
            r.law,
            r.i[0],
            r.i[1],
            r.residual[0],
            r.residual[1],
            100.0 * vs_ex[0],
            100.0 * vs_ex[1],
            vs_nom[0],
            vs_nom[1],
            vs_pd[0],
            vs_pd[1],
            if r.alarms.is_empty() { "clean".to_string() } else { r.alarms.join("; ") }
        );
        if !r.alarms.is_empty() {
            misses.push(format!("seed {seed} {}: {}", r.law, r.alarms.join("; ")));
        }
        for j in 0..2 {
            if MODEL_BASED.contains(&r.law.as_str()) {
                if vs_ex[j].abs() >= 0.10 {
                    literal.push(format!(
                        "seed {seed} {}: I{} {:+.2}% from ct-exact",
                        r.law,
                        j + 1,
                        100.0 * vs_ex[j]
                    ));
                }
                let band = ct_exact_band(ex.i, j);
                if r.i[j] - ex.i[j] > band {
                    misses.push(format!(
                        "seed {seed} {}: I{} = {:.3e}, {:.3e} above ct-exact's {:.3e} (band {:.3e})",
                        r.law,
                        j + 1,
                        r.i[j],
                        r.i[j] - ex.i[j],
                        ex.i[j],
                        band
                    ));
                }
                if short_of(vs_nom[j], 1000.0) {
                    misses.push(format!(
                        "seed {seed} {}: residual{} only {:.1}x below ct-nominal (target 1000x)",
                        r.law,
                        j + 1,
                        vs_nom[j]
                    ));
                }
            }
            if ["adaptive-direct", "slotine-li"].contains(&r.law.as_str())
                && short_of(vs_nom[j], 10.0)
            {
                misses.push(format!(
                    "seed {seed} {}: residual{} only {:.1}x below ct-nominal (target 10x)",
                    r.law,
                    j + 1,
                    vs_nom[j]
                ));
            }
            if r.law == "nn-nonmodel" && short_of(vs_pd[j], 100.0) {
                misses.push(format!(
                    "seed {seed} {}: residual{} only {:.1}x below pd (target 100x)",
                    r.law,
                    j + 1,
                    vs_pd[j]
                ));
            }
        }
    }
    (misses, literal)
}

/// A ratio that misses its target (NaN misses too).
fn short_of(ratio: f64, target: f64) -> bool {
    ratio.is_nan() || ratio < target
}

fn seeds() -> Vec<u64> {
    match std::env::var("RANDOM_SINES_SEEDS") {
        Ok(s) => s.split(',').map(|x| x.trim().parse().unwrap()).collect(),
        Err(_) => (1..=20).collect(),
    }
}

#[test]
fn random_sines_stay_in_the_envelope() {
    for s in 0..50 {
        let TrajectorySpec::Sines { q1, q2, .. } = random_sines(s) else {
            unreachable!()
        };
        for terms in [&q1, &q2] {
            let a: f64 = terms.iter().map(|t| t.amplitude.abs()).sum();
            assert!((a - AMPLITUDE_MAX).abs() < 1e-12, "seed {s}: {a}");
            assert!(terms
                .iter()
                .all(|t| t.omega >= 0.1 * OMEGA_MAX && t.omega <= OMEGA_MAX && t.phase == 0.0));
        }
    }
    assert_ne!(random_sines(1), random_sines(2));
    assert_eq!(random_sines(7), random_sines(7));
}

#[test]
fn every_law_meets_its_target_on_twenty_random_sine_trajectories() {
    let t: f64 = std::env::var("RANDOM_SINES_T")
        .ok()
        .map(|s| s.parse().unwrap())
        .unwrap_or(20.0);
    let (mut misses, mut literal) = (vec![], vec![]);
    for s in seeds() {
        let (m, l) = check_seed(s, t);
        misses.extend(m);
        literal.extend(l);
    }
    println!(
        "\n{} outside the literal ±10 % of ct-exact (not asserted, see ct_exact_band):",
        literal.len()
    );
    for m in &literal {
        println!("  LITERAL {m}");
    }
    println!("\n{} miss(es)", misses.len());
    for m in &misses {
        println!("  MISS {m}");
    }
    assert!(misses.is_empty(), "{misses:#?}");
}
