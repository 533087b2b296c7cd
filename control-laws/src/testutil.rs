//! Closed loops on the in-process runner, on the canonical scenario.
use crate::closed_loop::{closed_form_i as cf, run, RunSpec};
use crate::LawContext;
use arm_model::{ArmModel, ArmParams, Theta};
use nalgebra::Vector2;
use trajectory::TrajectorySpec;

pub fn ctx() -> LawContext {
    LawContext {
        true_model: ArmModel::new(ArmParams::canonical_true()),
        nominal: ArmModel::new(ArmParams::canonical_nominal()),
        kp: Vector2::new(50.0, 50.0),
        kv: Vector2::new(6.0, 15.0),
        dt: 1e-3,
    }
}

#[derive(Debug)]
pub struct Outcome {
    pub i: [f64; 2],
    pub residual: [f64; 2],
    pub max_abs_e: [f64; 2],
    pub theta_hat: Option<Theta>,
}

/// Runs law `name` with default parameters on the paper trajectory for `t` s;
/// the residual is the last 5 s (or the whole run if shorter).
pub fn run_law(name: &str, t: f64) -> Outcome {
    run_law_with(name, &toml::Table::new(), t, TrajectorySpec::paper())
}

pub fn run_law_with(name: &str, params: &toml::Table, t: f64, traj: TrajectorySpec) -> Outcome {
    let r = run_raw(name, params, t, traj);
    assert!(r.error.is_none(), "{name} failed: {:?}", r.error);
    Outcome {
        i: r.metrics.i(),
        residual: r.metrics.residual(),
        max_abs_e: r.metrics.max_abs_e(),
        theta_hat: r.theta_hat,
    }
}

/// Closed-form I1, I2 for the canonical gains on the paper trajectory.
pub fn closed_form_i(t: f64) -> (f64, f64) {
    let c = ctx();
    let ed0 = Vector2::new(
        0.4 * 0.4 * std::f64::consts::PI,
        -0.5 * 0.5 * std::f64::consts::PI,
    );
    let r = cf(c.kp, c.kv, ed0, t);
    (r[0], r[1])
}

/// Runs law `name` and returns the raw result (errors included, not asserted).
pub fn run_raw(
    name: &str,
    params: &toml::Table,
    t: f64,
    traj: TrajectorySpec,
) -> crate::closed_loop::RunResult {
    let c = ctx();
    let mut law = crate::build(name, params, &c).unwrap();
    let ticks = (t / c.dt).round() as u64;
    let spec = RunSpec {
        plant_model: c.true_model,
        q0: Vector2::zeros(),
        qd0: Vector2::zeros(),
        dt: c.dt,
        substeps: 10,
        ticks,
        residual_from: ticks.saturating_sub(5000),
        trajectory: traj.build().unwrap(),
        record_series: false,
    };
    run(law.as_mut(), &spec)
}

/// The paper trajectory and the two the neural laws were not tuned on.
pub fn three_trajectories() -> [(&'static str, TrajectorySpec); 3] {
    [
        ("paper", TrajectorySpec::paper()),
        (
            "sines(0.3,1.0,-0.4,2.0)",
            TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0),
        ),
        (
            "sines(0.5,0.7,0.3,1.7)",
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
        ),
    ]
}

/// The "Done means" for a model-based neural law with default parameters
/// at T = 20 s on all three trajectories: I1, I2 within 10 % of `ct-exact`, and
/// residuals at least 1000x below `ct-nominal`'s.
pub fn assert_model_based_targets(name: &str) {
    let none = toml::Table::new();
    for (tn, tr) in three_trajectories() {
        let ex = run_law_with("ct-exact", &none, 20.0, tr.clone());
        let nom = run_law_with("ct-nominal", &none, 20.0, tr.clone());
        let r = run_law_with(name, &none, 20.0, tr);
        for j in 0..2 {
            assert!(
                (r.i[j] / ex.i[j] - 1.0).abs() < 0.10,
                "{name} on {tn}: I{} = {:e} vs ct-exact {:e}",
                j + 1,
                r.i[j],
                ex.i[j]
            );
            assert!(
                r.residual[j] * 1000.0 < nom.residual[j],
                "{name} on {tn}: residual{} = {:e} vs ct-nominal {:e}",
                j + 1,
                r.residual[j],
                nom.residual[j]
            );
        }
    }
}

/// Residuals of a 5 s run (window 0-5 s) against those of a 20 s run (15-20 s).
pub fn early_and_late_residuals(name: &str) -> ([f64; 2], [f64; 2]) {
    let none = toml::Table::new();
    let early = run_law_with(name, &none, 5.0, TrajectorySpec::paper()).residual;
    let late = run_law_with(name, &none, 20.0, TrajectorySpec::paper()).residual;
    (early, late)
}

/// Building law `name` with `key = value` fails and names `laws.<name>.<key>`.
pub fn assert_rejected(name: &str, key: &str, value: toml::Value) {
    let mut t = toml::Table::new();
    t.insert(key.into(), value.clone());
    match crate::build(name, &t, &ctx()) {
        Ok(_) => panic!("{name}: {key} = {value} was accepted"),
        Err(e) => assert!(
            e.key == format!("laws.{name}.{key}")
                || (e.key == format!("laws.{name}") && e.reason.contains(key)),
            "{name}: {key} = {value} rejected under {:?}: {}",
            e.key,
            e
        ),
    }
}

/// A network law's learning rate `eta` is refused at build time, and the
/// message names the bound `bound` (its printed digits).
pub fn assert_eta_refused(name: &str, eta: f64, bound: &str) {
    let mut t = toml::Table::new();
    t.insert("eta".into(), eta.into());
    let msg = crate::build(name, &t, &ctx())
        .err()
        .unwrap_or_else(|| panic!("{name}: eta = {eta} was accepted"))
        .to_string();
    assert!(
        msg.contains(&format!("laws.{name}.eta")) && msg.contains(bound),
        "{msg}"
    );
}

/// A weight-norm bound below the initial weights makes the divergence guard
/// of network law `name` trip (the guard behind the learning-rate bound).
pub fn assert_weight_guard_trips(name: &str) {
    let mut t = toml::Table::new();
    t.insert("weight_bound".into(), 1e-3.into());
    let r = run_raw(name, &t, 1.0, trajectory::TrajectorySpec::paper());
    assert!(
        matches!(r.error, Some((_, crate::LawError::Diverged))),
        "{name}: {:?}",
        r.error
    );
}

/// The issue-11 envelope trajectories.
pub use trajectory::envelope;
