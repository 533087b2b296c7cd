//! The in-process runner: the same plant, trajectory and law code as the three
//! processes, stepped in one thread without IPC. A lockstep run across the
//! processes performs exactly these operations in exactly this order, so the two
//! give bit-identical I1, I2 (tested in `tests/lockstep.rs`).
//!
//! Also here: the performance criterion of eqs 45-46 ([`Metrics`]) and its closed
//! form for exact computed torque ([`closed_form_i`]).

use arm_model::{ArmModel, Plant, PlantState, Theta};
use nalgebra::{Matrix2, Vector2};
use trajectory::{tick_time, Setpoint, Trajectory};

use crate::{ControlInput, Controller, LawError};

/// The input of tick `k`: one definition for the runner and the daemon.
#[inline]
pub fn control_input(k: u64, dt: f64, s: &PlantState, sp: &Setpoint) -> ControlInput {
    ControlInput {
        t: tick_time(k, dt),
        dt,
        q: s.q,
        qd: s.qd,
        qdd: s.qdd,
        q_d: sp.q,
        qd_d: sp.qd,
        qdd_d: sp.qdd,
    }
}

/// Running mean-square tracking errors (eqs 45-46) and the other figures of a run.
/// Fixed-size: recording a tick never allocates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Metrics {
    n: u64,
    sum_e2: [f64; 2],
    max_abs_e: [f64; 2],
    sum_tau2: [f64; 2],
    /// Ticks at or after this one also count in the residual.
    residual_from: u64,
    res_n: u64,
    res_sum_e2: [f64; 2],
}

impl Metrics {
    /// `residual_from`: first tick of the residual window (the last 5 s, say).
    pub fn new(residual_from: u64) -> Self {
        Self {
            n: 0,
            sum_e2: [0.0; 2],
            max_abs_e: [0.0; 2],
            sum_tau2: [0.0; 2],
            residual_from,
            res_n: 0,
            res_sum_e2: [0.0; 2],
        }
    }

    /// Records tick `k` with error `e` and the torque the law answered with.
    /// I = (1/T)∫e² dt is taken as the mean of e_k² over the ticks
    /// (rectangle rule: Σ e_k² dt / (N dt)).
    #[inline]
    pub fn record(&mut self, k: u64, e: &Vector2<f64>, tau: &Vector2<f64>) {
        self.n += 1;
        for j in 0..2 {
            self.sum_e2[j] += e[j] * e[j];
            self.max_abs_e[j] = self.max_abs_e[j].max(e[j].abs());
            self.sum_tau2[j] += tau[j] * tau[j];
        }
        if k >= self.residual_from {
            self.res_n += 1;
            for j in 0..2 {
                self.res_sum_e2[j] += e[j] * e[j];
            }
        }
    }

    pub fn ticks(&self) -> u64 {
        self.n
    }
    /// [I1, I2] of eqs 45-46 over the recorded ticks.
    pub fn i(&self) -> [f64; 2] {
        let n = self.n.max(1) as f64;
        [self.sum_e2[0] / n, self.sum_e2[1] / n]
    }
    /// Mean-square errors over the residual window.
    pub fn residual(&self) -> [f64; 2] {
        let n = self.res_n.max(1) as f64;
        [self.res_sum_e2[0] / n, self.res_sum_e2[1] / n]
    }
    pub fn max_abs_e(&self) -> [f64; 2] {
        self.max_abs_e
    }
    pub fn rms_tau(&self) -> [f64; 2] {
        let n = self.n.max(1) as f64;
        [(self.sum_tau2[0] / n).sqrt(), (self.sum_tau2[1] / n).sqrt()]
    }
}

/// Everything an in-process run needs.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub plant_model: ArmModel,
    pub q0: Vector2<f64>,
    pub qd0: Vector2<f64>,
    pub dt: f64,
    pub substeps: u32,
    /// Control ticks to run (states 0..ticks are answered).
    pub ticks: u64,
    pub residual_from: u64,
    pub trajectory: Trajectory,
    /// Keep the time series (t, e, τ) for plots.
    pub record_series: bool,
    /// The torque limiter the daemon applies after the law (None: unlimited).
    pub limiter: Option<crate::limits::TorqueLimiter>,
}

/// One row of a recorded time series.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesRow {
    pub t: f64,
    pub e: Vector2<f64>,
    pub tau: Vector2<f64>,
}

#[derive(Debug, Clone)]
pub struct RunResult {
    pub metrics: Metrics,
    pub theta_hat: Option<Theta>,
    pub series: Vec<SeriesRow>,
    /// Set if the law failed; the run stops at that tick.
    pub error: Option<(u64, LawError)>,
}

/// Runs `law` on the plant for `spec.ticks` ticks.
pub fn run(law: &mut dyn Controller, spec: &RunSpec) -> RunResult {
    let mut plant = Plant::new(spec.plant_model, spec.q0, spec.qd0, spec.dt, spec.substeps);
    let mut metrics = Metrics::new(spec.residual_from);
    let mut series = Vec::with_capacity(if spec.record_series {
        spec.ticks as usize
    } else {
        0
    });
    let mut error = None;
    let mut limiter = spec.limiter;
    for k in 0..spec.ticks {
        let sp = spec.trajectory.sample(tick_time(k, spec.dt));
        let input = control_input(k, spec.dt, &plant.state, &sp);
        if k == 0 {
            law.activate(&input);
        }
        let tau = match law.update(&input) {
            Ok(t) => t,
            Err(e) => {
                error = Some((k, e));
                break;
            }
        };
        let tau = match limiter.as_mut() {
            Some(l) => l.apply(tau).0,
            None => tau,
        };
        metrics.record(k, &input.e(), &tau);
        if spec.record_series {
            series.push(SeriesRow {
                t: input.t,
                e: input.e(),
                tau,
            });
        }
        if plant.step(&tau).is_err() {
            error = Some((k, LawError::NonFinite));
            break;
        }
    }
    RunResult {
        metrics,
        theta_hat: law.theta_hat(),
        series,
        error,
    }
}

/// Closed-form [I1, I2] over horizon T for the error dynamics ë + K_v ė + K_p e = 0
/// from e(0) = 0, ė(0) = ė0 (exact computed torque from rest on a trajectory with
/// q̇_d(0) = −ė0... i.e. ė0 = q̇_d(0) − q̇(0)).
///
/// With x = [e, ė], A = [[0, 1], [−K_p, −K_v]] and P solving AᵀP + PA = −diag(1, 0),
/// ∫₀ᵀ e² dt = x0ᵀ P x0 − x(T)ᵀ P x(T), x(T) = e^{AT} x0. P in closed form:
/// p12 = 1/(2K_p), p22 = 1/(2 K_p K_v), p11 = 1/(2K_v) + K_v/(2K_p).
pub fn closed_form_i(kp: Vector2<f64>, kv: Vector2<f64>, ed0: Vector2<f64>, t: f64) -> [f64; 2] {
    let mut out = [0.0; 2];
    for j in 0..2 {
        let (a, b) = (kp[j], kv[j]);
        let am = Matrix2::new(0.0, 1.0, -a, -b);
        let p = Matrix2::new(
            1.0 / (2.0 * b) + b / (2.0 * a),
            1.0 / (2.0 * a),
            1.0 / (2.0 * a),
            1.0 / (2.0 * a * b),
        );
        let x0 = Vector2::new(0.0, ed0[j]);
        let xt = (am * t).exp() * x0;
        out[j] = (x0.dot(&(p * x0)) - xt.dot(&(p * xt))) / t;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form against a fine numerical integration of the same ODE.
    #[test]
    fn closed_form_matches_numerical_integration_of_the_error_ode() {
        let (kp, kv, ed0) = (
            Vector2::new(50.0, 50.0),
            Vector2::new(6.0, 15.0),
            Vector2::new(0.5, -0.8),
        );
        let t = 2.0;
        let cf = closed_form_i(kp, kv, ed0, t);
        for j in 0..2 {
            let (mut e, mut ed, mut acc) = (0.0f64, ed0[j], 0.0);
            let h = 1e-5;
            for _ in 0..(t / h) as usize {
                acc += e * e * h;
                let edd = -kv[j] * ed - kp[j] * e;
                e += ed * h;
                ed += edd * h;
            }
            assert!(
                (acc / t / cf[j] - 1.0).abs() < 1e-3,
                "joint {j}: {} vs {}",
                acc / t,
                cf[j]
            );
        }
    }

    #[test]
    fn closed_form_for_the_paper_is_the_errata_figure() {
        // infinite-horizon value ė0²/(2 K_v K_p) / T, tails are e^-15 and below
        let ed0 = Vector2::new(
            0.4 * 0.4 * std::f64::consts::PI,
            -0.5 * 0.5 * std::f64::consts::PI,
        );
        let cf = closed_form_i(Vector2::new(50.0, 50.0), Vector2::new(6.0, 15.0), ed0, 5.0);
        assert!((cf[0] - ed0[0] * ed0[0] / 3000.0).abs() < 1e-9, "{cf:?}");
        assert!((cf[1] - ed0[1] * ed0[1] / 7500.0).abs() < 1e-9, "{cf:?}");
    }
}
