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
    let r = run(law.as_mut(), &spec);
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
