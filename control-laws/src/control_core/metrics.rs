//! The input of a tick, and the performance criterion of eqs 45-46.

use arm_model::PlantState;
use nalgebra::Vector2;
use trajectory::{tick_time, Setpoint};

use crate::ControlInput;

/// The input of tick `k`, on the measurement of tick `k` (a caller that used
/// another sets `seq`).
#[inline]
pub fn control_input(k: u64, dt: f64, s: &PlantState, sp: &Setpoint) -> ControlInput {
    ControlInput {
        t: tick_time(k, dt),
        seq: k,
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
