//! `adaptive-indirect`: computed torque with the filtered-torque least-squares
//! estimator, eqs 15-27.
//!
//! Filter h = ω_f/(s + ω_f). Without acceleration measurements (errata point 5):
//! J q̈ + V q̇ + G + F = d/dt(J q̇) + n(q, q̇), n = V q̇ + G + F − J̇ q̇, and for a
//! signal w, h ∗ ẇ = ω_f (w − h ∗ w) when the filter of w starts at w(0). Column
//! by column (the known torque T_C, then the five columns of R):
//!
//!   Φ_i = ω_f (p_i − h ∗ p_i) + h ∗ n_i,
//!
//! p_C = J_C q̇,  n_C = V_C q̇ + G_C − J̇_C q̇;   p_mp = J_m q̇,  n_mp = V_m q̇ + G_m − J̇_m q̇;
//! the friction columns [q̇1,0], [0,q̇2], [sgn q̇1,0], [0,sgn q̇2] have p = 0 and sit
//! wholly in n (the Coulomb columns are never differentiated).
//!
//! ε_f = T_Cf + Φ θ̂ − T_f (eq 23) with T_f the filtered torque this law applied;
//! θ̂̇ = −Γ Φᵀ ε_f (eq 25), Γ̇ = −Γ ΦᵀΦ Γ (eq 26), discretised as recursive least
//! squares (the exact update of Γ⁻¹ += ΦᵀΦ dt), with a minimum-eigenvalue floor
//! on Γ against covariance collapse (errata point 6). Control: eq 27.
//!
//! Discretisation of the filters (exact for the hold each signal has): the
//! applied torque is a zero-order hold, so T_f uses the exact ZOH step; p and n
//! are continuous, sampled at the ticks, and use the exact first-order-hold
//! (piecewise-linear) step. See docs/controllers.md (adaptive laws).

use arm_model::{sgn, ArmModel, Theta};
use nalgebra::{Cholesky, Matrix2, SMatrix, SymmetricEigen, Vector2};
use serde::{Deserialize, Serialize};

use crate::adaptive_common::{
    check_positive, check_positive_scalar, check_theta, check_update_finite, inertia_pd, Matrix5,
    ThetaBox, DEFAULT_THETA_MAX,
};
use crate::ct_common::t_prime;
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "adaptive-indirect";

/// Column 0: the known torque; columns 1..=5: the regressor R.
type Cols = SMatrix<f64, 2, 6>;
pub(crate) type Phi = SMatrix<f64, 2, 5>;

/// Tunables of `adaptive-indirect` (`[laws.adaptive-indirect]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveIndirectParams {
    /// Filter bandwidth ω_f of H(s) = ω_f/(s + ω_f), rad/s.
    pub omega_f: f64,
    /// Diagonal of Γ(0), for θ = [m_p, v1, v2, C1, C2].
    pub gamma0: [f64; 5],
    /// Floor on the eigenvalues of Γ (covariance-collapse safeguard, eq 26).
    pub gamma_min: f64,
    /// |θ̂_i| above this is divergence.
    pub theta_bound: f64,
    /// Upper corner of the parameter box 0 ≤ θ̂ ≤ theta_max (projection in
    /// the metric Γ⁻¹).
    pub theta_max: [f64; 5],
    /// Covariance resetting: once the estimator has converged (‖ε_f‖ below
    /// half this), a filtered prediction error ‖ε_f‖ above this (N·m) means
    /// the plant changed: Γ ← Γ(0) and the filters restart from the
    /// measurement, so only data of the new plant is used. 0 disables it.
    pub reset_threshold: f64,
    /// Least time between two resets, s.
    pub reset_holdoff_s: f64,
}

impl Default for AdaptiveIndirectParams {
    fn default() -> Self {
        Self {
            omega_f: 20.0,
            gamma0: [1.0e6; 5],
            gamma_min: 0.01,
            theta_bound: 100.0,
            theta_max: DEFAULT_THETA_MAX,
            reset_threshold: 0.5,
            reset_holdoff_s: 1.0,
        }
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "computed torque + filtered-torque least squares (eqs 15-27), no acceleration needed",
    param_docs: &[
        ("omega_f", "bandwidth ω_f of the filter ω_f/(s+ω_f), rad/s"),
        (
            "gamma0",
            "diagonal of Γ(0) (eq 26) for [m_p, v1, v2, C1, C2]",
        ),
        (
            "gamma_min",
            "floor on the eigenvalues of Γ against covariance collapse; at most min(gamma0)",
        ),
        ("theta_bound", "divergence bound on |θ̂_i|"),
        (
            "theta_max",
            "projection box 0 ≤ θ̂ ≤ theta_max for [m_p, v1, v2, C1, C2], in the metric Γ⁻¹",
        ),
        (
            "reset_threshold",
            "covariance resetting: ‖ε_f‖ above this (N·m) after convergence resets Γ to Γ(0) and restarts the filters; 0: off",
        ),
        ("reset_holdoff_s", "least time between two covariance resets, s"),
    ],
    defaults: defaults_of::<AdaptiveIndirectParams>,
    build: |t, ctx| {
        let p: AdaptiveIndirectParams = parse_params(NAME, t)?;
        Ok(Box::new(AdaptiveIndirect::new(&p, ctx)?))
    },
};

/// The filtered known torque T_Cf, regressor Φ and torque T_f, computed from
/// (q, q̇) and the applied torque only.
#[derive(Debug, Clone)]
pub(crate) struct FilteredRegressor {
    omega_f: f64,
    dt: f64,
    /// exp(−ω_f dt)
    a: f64,
    /// FOH weights of the previous and the current sample.
    b0: f64,
    b1: f64,
    /// The known structure (θ = 0) and the same with a unit payload.
    m0: ArmModel,
    m1: ArmModel,
    pf: Cols,
    nf: Cols,
    tf: Vector2<f64>,
    p_prev: Cols,
    n_prev: Cols,
    qd_prev: Vector2<f64>,
}

impl FilteredRegressor {
    pub(crate) fn new(nominal: &ArmModel, omega_f: f64, dt: f64) -> Self {
        let a = (-omega_f * dt).exp();
        let b1 = 1.0 - (1.0 - a) / (omega_f * dt);
        let b0 = (1.0 - a) - b1;
        let mut unit = Theta::zeros();
        unit[0] = 1.0;
        Self {
            omega_f,
            dt,
            a,
            b0,
            b1,
            m0: nominal.with_theta(&Theta::zeros()),
            m1: nominal.with_theta(&unit),
            pf: Cols::zeros(),
            nf: Cols::zeros(),
            tf: Vector2::zeros(),
            p_prev: Cols::zeros(),
            n_prev: Cols::zeros(),
            qd_prev: Vector2::zeros(),
        }
    }

    /// The momentum-like parts p_i and the rest n_i of every column at (q, q̇).
    #[inline]
    fn samples(&self, q: &Vector2<f64>, qd: &Vector2<f64>) -> (Cols, Cols) {
        let (m0, m1) = (&self.m0, &self.m1);
        let j0 = m0.inertia(q);
        let jm = m1.inertia(q) - j0;
        let jd0 = m0.inertia_dot(q, qd);
        let jdm = m1.inertia_dot(q, qd) - jd0;
        let c0 = m0.coriolis_torque(q, qd);
        let cm = m1.coriolis_torque(q, qd) - c0;
        let g0 = m0.gravity(q);
        let gm = m1.gravity(q) - g0;
        let mut p = Cols::zeros();
        let mut n = Cols::zeros();
        p.set_column(0, &(j0 * qd));
        n.set_column(0, &(c0 + g0 + m0.friction(qd) - jd0 * qd));
        p.set_column(1, &(jm * qd));
        n.set_column(1, &(cm + gm - jdm * qd));
        n[(0, 2)] = qd[0];
        n[(1, 3)] = qd[1];
        n[(0, 4)] = sgn(qd[0]);
        n[(1, 5)] = sgn(qd[1]);
        (p, n)
    }

    /// Starts the filters at (q, q̇): h∗p at p (so the derivative identity holds
    /// exactly from here on, whatever q̇ is), h∗n and h∗T at zero.
    pub(crate) fn reset(&mut self, q: &Vector2<f64>, qd: &Vector2<f64>) {
        let (p, n) = self.samples(q, qd);
        self.pf = p;
        self.nf = Cols::zeros();
        self.tf = Vector2::zeros();
        self.p_prev = p;
        self.n_prev = n;
        self.qd_prev = *qd;
    }

    /// Advances the filters by one period to the state (q, q̇) that
    /// `tau_applied` (held over the period) led to. Returns (Φ, T_Cf, T_f).
    #[inline]
    pub(crate) fn step(
        &mut self,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        tau_applied: &Vector2<f64>,
    ) -> (Phi, Vector2<f64>, Vector2<f64>) {
        let (p, n) = self.samples(q, qd);
        self.pf = self.pf * self.a + self.p_prev * self.b0 + p * self.b1;
        let coulomb_f = [self.nf[(0, 4)], self.nf[(1, 5)]];
        self.nf = self.nf * self.a + self.n_prev * self.b0 + n * self.b1;
        // The Coulomb columns are steps, not ramps: with q̇ linear over the
        // period, sgn q̇ switches once at the zero crossing; filter that step
        // exactly instead of interpolating the sign.
        for j in 0..2 {
            let (v0, v1) = (self.qd_prev[j], qd[j]);
            let (s0, s1) = (sgn(v0), sgn(v1));
            // fraction of the period before the switch
            let f = if s0 == s1 || s0 == 0.0 {
                0.0
            } else if s1 == 0.0 {
                1.0
            } else {
                v0 / (v0 - v1)
            };
            let tail = (-self.omega_f * self.dt * (1.0 - f)).exp(); // weight decay after the switch
            self.nf[(j, 4 + j)] = coulomb_f[j] * self.a + s0 * (tail - self.a) + s1 * (1.0 - tail);
        }
        self.tf = self.tf * self.a + tau_applied * (1.0 - self.a);
        self.p_prev = p;
        self.n_prev = n;
        self.qd_prev = *qd;
        let full = (p - self.pf) * self.omega_f + self.nf;
        (
            full.fixed_columns::<5>(1).into_owned(),
            full.column(0).into_owned(),
            self.tf,
        )
    }
}

/// Eqs 25-26 as recursive least squares with an eigenvalue floor on Γ.
#[derive(Debug, Clone)]
pub(crate) struct LeastSquares {
    pub(crate) theta: Theta,
    pub(crate) gamma: Matrix5,
    gamma_min: f64,
    /// How many times the floor lifted Γ (for tests and diagnostics).
    pub(crate) floor_hits: u64,
    /// The parameter set the estimate is projected onto (None: unprojected,
    /// the estimator-alone tests).
    pub(crate) theta_box: Option<ThetaBox>,
    /// How many steps the projection was active.
    pub(crate) projections: u64,
}

impl LeastSquares {
    pub(crate) fn new(theta0: Theta, gamma0: &[f64; 5], gamma_min: f64) -> Self {
        Self {
            theta: theta0,
            gamma: Matrix5::from_diagonal(&Theta::from(*gamma0)),
            gamma_min,
            floor_hits: 0,
            theta_box: None,
            projections: 0,
        }
    }

    /// One period: Γ⁻¹ ← Γ⁻¹ + ΦᵀΦ dt (via the 2×2 Woodbury form), then
    /// θ̂ ← θ̂ − dt Γ Φᵀ ε_f with the updated Γ; then the floor.
    #[inline]
    pub(crate) fn step(
        &mut self,
        phi: &Phi,
        tcf: &Vector2<f64>,
        tf: &Vector2<f64>,
        dt: f64,
    ) -> Result<(), LawError> {
        let eps = tcf + phi * self.theta - tf;
        let gpt = self.gamma * phi.transpose(); // 5×2
        let s = Matrix2::identity() + phi * gpt * dt;
        let s_inv = s.try_inverse().ok_or(LawError::Diverged)?;
        let k = gpt * s_inv; // = Γ_new Φᵀ
        self.gamma -= k * gpt.transpose() * dt;
        self.gamma = (self.gamma + self.gamma.transpose()) * 0.5;
        self.theta -= k * eps * dt;
        // Before the projection, which would map a NaN to a bound.
        check_update_finite(&self.theta)?;
        if !self.gamma.iter().all(|x| x.is_finite()) {
            return Err(LawError::Diverged);
        }
        // Projection onto Θ in the metric of the updated Γ⁻¹ (the information
        // matrix): V = θ̃ᵀΓ⁻¹θ̃ can only shrink by it (docs/controllers.md,
        // "Projection").
        if let Some(b) = &self.theta_box {
            let (th, active) = b.project_metric(&self.theta, &self.gamma);
            if active {
                self.theta = th;
                self.projections += 1;
            }
        }
        // Safeguard: keep every eigenvalue of Γ at or above gamma_min. Cheap test
        // first (Γ − γ_min I positive definite ⇔ its Cholesky exists).
        if Cholesky::new(self.gamma - Matrix5::identity() * self.gamma_min).is_none() {
            let mut eig = SymmetricEigen::new(self.gamma);
            for l in eig.eigenvalues.iter_mut() {
                *l = l.max(self.gamma_min);
            }
            self.gamma = eig.recompose();
            self.gamma = (self.gamma + self.gamma.transpose()) * 0.5;
            self.floor_hits += 1;
        }
        if self.gamma.iter().all(|x| x.is_finite()) {
            Ok(())
        } else {
            Err(LawError::Diverged)
        }
    }
}

pub struct AdaptiveIndirect {
    nominal: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    dt: f64,
    filt: FilteredRegressor,
    ls: LeastSquares,
    gamma_bound: f64,
    theta_bound: f64,
    prev_tau: Vector2<f64>,
    /// False on the first tick after `activate`: no applied torque to pair yet.
    primed: bool,
    gamma0: Matrix5,
    reset_threshold: f64,
    holdoff_ticks: u64,
    /// The detector fires only once ‖ε_f‖ has been below half the threshold.
    armed: bool,
    since_reset: u64,
    /// Covariance resets so far (diagnostics, tests).
    pub(crate) resets: u64,
}

impl AdaptiveIndirect {
    pub fn new(p: &AdaptiveIndirectParams, ctx: &LawContext) -> Result<Self, ConfigError> {
        check_positive_scalar(NAME, "omega_f", p.omega_f)?;
        if p.omega_f * ctx.dt > 1.0 {
            return Err(ConfigError::new(
                format!("laws.{NAME}.omega_f"),
                p.omega_f,
                format!(
                    "must be at most 1/dt = {} rad/s (the filter must be slower than the sampling)",
                    1.0 / ctx.dt
                ),
            ));
        }
        check_positive(NAME, "gamma0", &p.gamma0)?;
        check_positive_scalar(NAME, "theta_bound", p.theta_bound)?;
        let g0_min = p.gamma0.iter().cloned().fold(f64::INFINITY, f64::min);
        if !(p.gamma_min.is_finite() && p.gamma_min > 0.0 && p.gamma_min <= g0_min) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.gamma_min"),
                p.gamma_min,
                "must be > 0 and at most the smallest entry of gamma0",
            ));
        }
        let theta0 = ctx.nominal.theta();
        check_theta(&theta0, p.theta_bound).map_err(|_| {
            ConfigError::new(
                format!("laws.{NAME}.theta_bound"),
                p.theta_bound,
                "the nominal θ lies outside the bound",
            )
        })?;
        let g0_max = p.gamma0.iter().cloned().fold(0.0, f64::max);
        if !(p.reset_threshold.is_finite() && p.reset_threshold >= 0.0) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.reset_threshold"),
                p.reset_threshold,
                "must be finite and >= 0 (0: no covariance resetting)",
            ));
        }
        if !(p.reset_holdoff_s.is_finite() && p.reset_holdoff_s >= 0.0) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.reset_holdoff_s"),
                p.reset_holdoff_s,
                "must be finite and >= 0",
            ));
        }
        let mut ls = LeastSquares::new(theta0, &p.gamma0, p.gamma_min);
        ls.theta_box = Some(ThetaBox::new(NAME, &p.theta_max, &theta0)?);
        Ok(Self {
            nominal: ctx.nominal,
            kp: ctx.kp,
            kv: ctx.kv,
            dt: ctx.dt,
            filt: FilteredRegressor::new(&ctx.nominal, p.omega_f, ctx.dt),
            ls,
            // RLS only shrinks Γ and the floor lifts it to gamma_min ≤ gamma0:
            // anything above the initial trace is numerical trouble.
            gamma_bound: 10.0 * 5.0 * g0_max,
            theta_bound: p.theta_bound,
            prev_tau: Vector2::zeros(),
            primed: false,
            gamma0: Matrix5::from_diagonal(&Theta::from(p.gamma0)),
            reset_threshold: p.reset_threshold,
            holdoff_ticks: (p.reset_holdoff_s / ctx.dt).round() as u64,
            armed: false,
            since_reset: u64::MAX / 2,
            resets: 0,
        })
    }
}

impl Controller for AdaptiveIndirect {
    fn name(&self) -> &'static str {
        NAME
    }

    /// θ̂ and Γ (the filters restart from the measurement on activation).
    fn write_state(&self, out: &mut [f64]) -> usize {
        let mut n = 0;
        crate::state_io::put(out, &mut n, self.ls.theta.as_slice());
        crate::state_io::put(out, &mut n, self.ls.gamma.as_slice());
        n
    }
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        let (mut th, mut g) = (self.ls.theta, self.ls.gamma);
        let mut n = 0;
        crate::state_io::take(v, &mut n, th.as_mut_slice())?;
        crate::state_io::take(v, &mut n, g.as_mut_slice())?;
        crate::state_io::done(v, n)?;
        // θ̂ outside the box, or a Γ that is not symmetric positive definite, is refused
        if !self.ls.theta_box.is_none_or(|b| b.contains(&th))
            || Cholesky::new((g + g.transpose()) * 0.5).is_none()
        {
            return Err(LawError::IncompatibleState);
        }
        self.ls.theta = th;
        self.ls.gamma = g;
        Ok(())
    }

    /// The filtered torque τ_f of eq 23 must be of the torque the plant was
    /// driven with: under saturation the one the law asked for is not it, and
    /// ε_f would be biased by the difference (issue 28 item 3).
    fn applied(&mut self, tau: &Vector2<f64>) {
        self.prev_tau = *tau;
    }

    /// Restarts the filters from the current state; keeps θ̂ and Γ.
    fn activate(&mut self, input: &ControlInput) {
        self.filt.reset(&input.q, &input.qd);
        self.primed = false;
    }

    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        if self.primed {
            let (phi, tcf, tf) = self.filt.step(&i.q, &i.qd, &self.prev_tau);
            // the filtered prediction error of eq 23 with the current θ̂
            let eps = (tcf + phi * self.ls.theta - tf).norm();
            self.since_reset = self.since_reset.saturating_add(1);
            if self.reset_threshold > 0.0
                && self.armed
                && eps > self.reset_threshold
                && self.since_reset >= self.holdoff_ticks
            {
                // Covariance resetting (errata 6): the plant changed. Γ ← Γ(0)
                // and the filters restart here, so the identity of eq 23 is
                // exact from this tick and no datum of the old plant enters.
                self.ls.gamma = self.gamma0;
                self.filt.reset(&i.q, &i.qd);
                self.armed = false;
                self.since_reset = 0;
                self.resets += 1;
            } else {
                self.ls.step(&phi, &tcf, &tf, self.dt)?;
                if eps < 0.5 * self.reset_threshold {
                    self.armed = true;
                }
            }
            check_theta(&self.ls.theta, self.theta_bound)?;
            if self.ls.gamma.trace() > self.gamma_bound {
                return Err(LawError::Diverged);
            }
        } else {
            self.filt.reset(&i.q, &i.qd);
            self.primed = true;
        }
        // eq 27
        let model = self.nominal.with_theta(&self.ls.theta);
        let j = inertia_pd(&model, &i.q)?;
        let tau = finite_or_err(j * t_prime(i, &self.kp, &self.kv) + model.h_vec(&i.q, &i.qd))?;
        self.prev_tau = tau;
        Ok(tau)
    }

    fn theta_hat(&self) -> Option<Theta> {
        Some(self.ls.theta)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::control_input;
    use crate::testutil::*;
    use arm_model::Plant;
    use trajectory::{tick_time, TrajectorySpec};

    fn true_theta() -> Theta {
        ctx().true_model.theta()
    }

    /// Drives the true plant with `ct-exact` along `traj` and calls `f` every
    /// tick with the state and the torque applied over the previous period.
    fn drive_true_plant(
        traj: TrajectorySpec,
        t: f64,
        mut f: impl FnMut(u64, &ControlInput, &Vector2<f64>),
    ) {
        let c = ctx();
        let mut law = crate::build("ct-exact", &toml::Table::new(), &c).unwrap();
        let traj = traj.build().unwrap();
        let mut plant = Plant::new(c.true_model, Vector2::zeros(), Vector2::zeros(), c.dt, 10);
        let mut prev = Vector2::zeros();
        for k in 0..(t / c.dt).round() as u64 {
            let input = control_input(k, c.dt, &plant.state, &traj.sample(tick_time(k, c.dt)));
            f(k, &input, &prev);
            let tau = law.update(&input).unwrap();
            plant.step(&tau).unwrap();
            prev = tau;
        }
    }

    #[test]
    fn indirect_filtered_regressor_reproduces_the_filtered_torque_of_the_true_plant() {
        let c = ctx();
        let th = true_theta();
        let mut f = FilteredRegressor::new(&c.nominal, 20.0, c.dt);
        let (mut worst, mut scale) = (0.0f64, 0.0f64);
        drive_true_plant(
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
            10.0,
            |k, i, prev| {
                if k == 0 {
                    f.reset(&i.q, &i.qd);
                    return;
                }
                let (phi, tcf, tf) = f.step(&i.q, &i.qd, prev);
                let mismatch = (tcf + phi * th - tf).abs().max();
                worst = worst.max(mismatch);
                scale = scale.max(tf.abs().max());
            },
        );
        // O(dt²) from the first-order hold, plus the Coulomb switch inside a period
        assert!(worst < 1e-3 * scale, "worst {worst} of {scale}");
    }

    #[test]
    fn indirect_estimator_alone_converges_to_the_true_theta_on_a_known_excitation() {
        let c = ctx();
        let mut f = FilteredRegressor::new(&c.nominal, 20.0, c.dt);
        let mut ls = LeastSquares::new(Theta::zeros(), &[1.0e6; 5], 1e-6);
        drive_true_plant(TrajectorySpec::paper(), 10.0, |k, i, prev| {
            if k == 0 {
                f.reset(&i.q, &i.qd);
                return;
            }
            let (phi, tcf, tf) = f.step(&i.q, &i.qd, prev);
            ls.step(&phi, &tcf, &tf, c.dt).unwrap();
        });
        let rel = (ls.theta - true_theta()).component_div(&true_theta()).abs();
        assert!(rel.max() < 1e-3, "θ̂ {:?}", ls.theta);
    }

    #[test]
    fn indirect_covariance_floor_keeps_the_estimator_alert_after_a_payload_change() {
        // A long, strong excitation collapses Γ; then the payload changes.
        let phi_at = |k: u64| {
            let t = k as f64 * 1e-3;
            Phi::new(
                3.0 + (1.3 * t).sin(),
                (2.1 * t).cos(),
                0.0,
                (0.7 * t).sin().signum(),
                0.0,
                1.0 + (0.9 * t).cos(),
                0.0,
                (1.7 * t).sin(),
                0.0,
                (1.1 * t).cos().signum(),
            )
        };
        let run = |gamma_min: f64| {
            let mut ls = LeastSquares::new(Theta::zeros(), &[100.0; 5], gamma_min);
            let mut th = true_theta();
            for k in 0..200_000u64 {
                if k == 100_000 {
                    th[0] += 1.0; // the payload grows by 1 kg at t = 100 s
                }
                let phi = phi_at(k);
                ls.step(&phi, &Vector2::zeros(), &(phi * th), 1e-3).unwrap();
            }
            let lmin = ls.gamma.symmetric_eigenvalues().min();
            ((ls.theta[0] - th[0]).abs(), lmin, ls.floor_hits)
        };
        let (err_floor, lmin_floor, hits) = run(0.05);
        let (err_plain, lmin_plain, _) = run(1e-12);
        assert!(
            hits > 0 && lmin_floor >= 0.05 * (1.0 - 1e-9),
            "{lmin_floor} {hits}"
        );
        assert!(
            lmin_plain < 0.01,
            "no collapse to guard against: {lmin_plain}"
        );
        assert!(
            err_floor < 0.01,
            "with the floor: payload error {err_floor}"
        );
        assert!(
            err_plain > 0.2 && err_plain > 10.0 * err_floor,
            "without: {err_plain} vs {err_floor}"
        );
    }

    /// Data generated by a θ outside the physical set (negative payload and
    /// viscous friction, huge Coulomb friction): the unprojected estimator
    /// follows it out of the box, the projected one stays inside on every
    /// step, at the boundary.
    #[test]
    fn indirect_estimate_driven_out_of_the_box_by_the_data_stays_inside_it() {
        let c = ctx();
        let bad = Theta::from([-3.0, 4.0, -2.0, 1.5, 30.0]);
        let phi_at = |k: u64| {
            let t = k as f64 * 1e-3;
            Phi::new(
                3.0 + (1.3 * t).sin(),
                (2.1 * t).cos(),
                0.0,
                (0.7 * t).sin().signum(),
                0.0,
                1.0 + (0.9 * t).cos(),
                0.0,
                (1.7 * t).sin(),
                0.0,
                (1.1 * t).cos().signum(),
            )
        };
        let b = ThetaBox::new(NAME, &DEFAULT_THETA_MAX, &c.nominal.theta()).unwrap();
        let mut proj = LeastSquares::new(Theta::zeros(), &[1.0e6; 5], 0.01);
        proj.theta_box = Some(b);
        let mut plain = LeastSquares::new(Theta::zeros(), &[1.0e6; 5], 0.01);
        for k in 0..20_000u64 {
            let phi = phi_at(k);
            let tf = phi * bad;
            proj.step(&phi, &Vector2::zeros(), &tf, 1e-3).unwrap();
            plain.step(&phi, &Vector2::zeros(), &tf, 1e-3).unwrap();
            assert!(b.contains(&proj.theta), "tick {k}: {:?}", proj.theta);
        }
        assert!(!b.contains(&plain.theta), "{:?}", plain.theta);
        assert!(proj.projections > 0);
        // it sits on the bounds the data pushes against
        assert_eq!(proj.theta[0], 0.0, "{:?}", proj.theta);
        assert_eq!(proj.theta[2], 0.0, "{:?}", proj.theta);
        assert_eq!(proj.theta[4], DEFAULT_THETA_MAX[4], "{:?}", proj.theta);
    }

    /// Issue 11, item 6: the payload steps 2 → 5 kg at t = 10 s; by t = 12 s
    /// the estimate is within 2 % of 5 kg. Without covariance resetting (the
    /// eigenvalue floor alone) it is not.
    #[test]
    fn indirect_follows_a_payload_step_within_two_seconds() {
        use crate::closed_loop::{run_guarded_with_plant_events, PlantEvent, RunSpec};
        use crate::control_core::{CoreConfig, SafetyCfg};
        let c = ctx();
        let cfg = CoreConfig {
            safety: SafetyCfg::default(),
            ctx: c,
            period_ns: 1_000_000,
            residual_from: 10_000,
            qdd: crate::control_core::QddSource::Measured,
        };
        let go = |reset_threshold: f64| {
            let p = AdaptiveIndirectParams {
                reset_threshold,
                ..Default::default()
            };
            let law = AdaptiveIndirect::new(&p, &c).unwrap();
            let spec = RunSpec {
                plant_model: c.true_model,
                q0: Vector2::zeros(),
                qd0: Vector2::zeros(),
                dt: c.dt,
                substeps: 10,
                ticks: 12_000,
                residual_from: 10_000,
                trajectory: TrajectorySpec::paper().build().unwrap(),
                record_series: false,
            };
            let ev = [PlantEvent::payload(10_000, &c.true_model, 5.0)];
            let fb = crate::build("pd", &toml::Table::new(), &c).unwrap();
            let r =
                run_guarded_with_plant_events(&cfg, Box::new(law), Some(fb), &spec, vec![], &ev);
            assert!(r.events.is_empty() && r.latched.is_none(), "{:?}", r.events);
            r.theta_hat.unwrap()
        };
        let th = go(AdaptiveIndirectParams::default().reset_threshold);
        assert!((th[0] - 5.0).abs() < 0.02 * 5.0, "θ̂ at 12 s: {th:?}");
        let plain = go(0.0);
        println!(
            "payload step 2 -> 5 kg at 10 s: θ̂(12 s) with resetting {th:?}, without {plain:?}"
        );
        assert!(
            (plain[0] - 5.0).abs() > 0.02 * 5.0,
            "no resetting, yet θ̂ {plain:?}"
        );
    }

    /// The law with the manager's `applied` hidden from it: its filters see
    /// the torque it asked for, as before issue 28 item 3.
    struct Commanded(Box<dyn Controller>);
    impl Controller for Commanded {
        fn name(&self) -> &'static str {
            self.0.name()
        }
        fn activate(&mut self, input: &ControlInput) {
            self.0.activate(input)
        }
        fn update(&mut self, input: &ControlInput) -> Result<Vector2<f64>, LawError> {
            self.0.update(input)
        }
        fn theta_hat(&self) -> Option<Theta> {
            self.0.theta_hat()
        }
    }

    /// adaptive-indirect on the paper trajectory for 20 s with the core's
    /// limiter at `tau_max`: (max relative error of θ̂, ticks limited, peak |τ| per joint).
    fn under_saturation(tau_max: [f64; 2], hide_applied: bool) -> (f64, u64, [f64; 2]) {
        use crate::closed_loop::{run_guarded, RunSpec};
        use crate::control_core::{CoreConfig, SafetyCfg};
        let c = ctx();
        let mut safety = SafetyCfg::unguarded();
        safety.tau_max = tau_max;
        let cfg = CoreConfig {
            safety,
            ctx: c,
            period_ns: 1_000_000,
            residual_from: 0,
            qdd: crate::control_core::QddSource::Measured,
        };
        let spec = RunSpec {
            plant_model: c.true_model,
            q0: Vector2::zeros(),
            qd0: Vector2::zeros(),
            dt: c.dt,
            substeps: 10,
            ticks: 20_000,
            residual_from: 0,
            trajectory: TrajectorySpec::paper().build().unwrap(),
            record_series: true,
        };
        let law = crate::build(NAME, &toml::Table::new(), &c).unwrap();
        let law: Box<dyn Controller> = if hide_applied {
            Box::new(Commanded(law))
        } else {
            law
        };
        let r = run_guarded(&cfg, law, None, &spec, vec![]);
        assert!(r.fault.is_none(), "{:?}", r.fault);
        let limited = r
            .series
            .iter()
            .filter(|row| (0..2).any(|j| row.tau[j].abs() >= tau_max[j]))
            .count() as u64;
        let peak = [0, 1].map(|j| {
            r.series
                .iter()
                .map(|row| row.tau[j].abs())
                .fold(0.0, f64::max)
        });
        let th = r.theta_hat.unwrap();
        let rel = (th - true_theta()).component_div(&true_theta()).abs().max();
        (rel, limited, peak)
    }

    /// Issue 28 item 3: under a torque limit the law's filters must see the
    /// torque that left the limiter. With the commanded torque ε_f of eq 23
    /// carries the clipped part as if the plant had received it, and θ̂
    /// drifts; with the applied one the identity of eq 23 holds and θ̂ stays
    /// within 2 % of the true θ.
    #[test]
    fn indirect_estimate_stays_true_when_the_limiter_saturates_the_torque() {
        const FRACTION: f64 = 0.7;
        let free = [f64::INFINITY; 2];
        let (rel_free, _, peak) = under_saturation(free, false);
        // joint 1 limited to FRACTION of the torque it asks for unlimited
        let tau_max = [FRACTION * peak[0], f64::INFINITY];
        let (drift, limited, _) = under_saturation(tau_max, true);
        let (rel, limited_applied, _) = under_saturation(tau_max, false);
        eprintln!(
            "unlimited: θ̂ off by {:.3} %, peak τ {peak:?}; tau_max {tau_max:?}: commanded τ in the filters: θ̂ off by {:.2} % ({limited} ticks limited); applied τ: {:.3} % ({limited_applied} ticks limited)",
            rel_free * 100.0,
            drift * 100.0,
            rel * 100.0
        );
        assert!(
            limited > 500 && limited_applied > 500,
            "the limit must bite: {limited}, {limited_applied} ticks"
        );
        assert!(drift > 0.05, "the commanded torque should bias θ̂: {drift}");
        assert!(
            rel < 0.02,
            "θ̂ off by {:.2} % with the applied torque",
            rel * 100.0
        );
    }

    #[test]
    fn indirect_closed_loop_converges_and_matches_ct_exact() {
        let r = run_law(NAME, 20.0);
        let ex = run_law("ct-exact", 20.0);
        let nom = run_law("ct-nominal", 20.0);
        let th = r.theta_hat.unwrap();
        let rel = (th - true_theta()).component_div(&true_theta()).abs();
        assert!(rel.max() < 0.01, "θ̂ {th:?}");
        for j in 0..2 {
            assert!(
                (r.i[j] / ex.i[j] - 1.0).abs() < 0.1,
                "I{} {:?} vs ct-exact {:?}",
                j + 1,
                r.i,
                ex.i
            );
            assert!(r.residual[j] * 1000.0 < nom.residual[j], "{r:?} vs {nom:?}");
        }
    }

    #[test]
    fn indirect_target_holds_on_two_untuned_trajectories() {
        let none = toml::Table::new();
        for traj in [
            TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0),
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
        ] {
            let r = run_law_with(NAME, &none, 20.0, traj.clone());
            let ex = run_law_with("ct-exact", &none, 20.0, traj.clone());
            let nom = run_law_with("ct-nominal", &none, 20.0, traj.clone());
            let th = r.theta_hat.unwrap();
            let rel = (th - true_theta()).component_div(&true_theta()).abs();
            assert!(rel.max() < 0.01, "{traj:?}: θ̂ {th:?}");
            for j in 0..2 {
                assert!(
                    (r.i[j] / ex.i[j] - 1.0).abs() < 0.1,
                    "{traj:?}: I {:?} vs {:?}",
                    r.i,
                    ex.i
                );
                assert!(
                    r.residual[j] * 1000.0 < nom.residual[j],
                    "{traj:?}: {r:?} vs {nom:?}"
                );
            }
        }
    }

    #[test]
    fn indirect_bad_parameters_are_rejected_with_the_key_named() {
        let c = ctx();
        for (key, val) in [
            ("omega_f", toml::Value::Float(-1.0)),
            ("omega_f", toml::Value::Float(5000.0)),
            (
                "gamma0",
                toml::Value::try_from([1.0, 1.0, 0.0, 1.0, 1.0]).unwrap(),
            ),
            ("gamma_min", toml::Value::Float(1.0e7)),
            ("gamma_min", toml::Value::Float(0.0)),
            ("theta_bound", toml::Value::Float(-3.0)),
        ] {
            let mut t = toml::Table::new();
            t.insert(key.into(), val);
            let err = crate::build(NAME, &t, &c).err().expect("must be rejected");
            assert_eq!(err.key, format!("laws.{NAME}.{key}"), "{err}");
        }
        assert!(crate::build(NAME, &(SPEC.defaults)(), &c).is_ok());
    }
}
