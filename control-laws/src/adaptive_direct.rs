//! `adaptive-direct`: computed torque with the gradient adaptation law, eqs 7-14.
//!
//! τ = J(q, θ̂) T' + V(q, q̇, θ̂) q̇ + G(q, θ̂) + F(q̇, θ̂)          (eq 9 / eq 3)
//! θ̂̇ = +Ω Rᵀ(q, q̇, q̈) J(q, θ̂)⁻¹ B_mᵀ P x,  x = [e, ė]       (eq 13, sign corrected)
//! A_mᵀ P + P A_m = −Q                                         (eq 14, solved in code)
//!
//! Sign (errata point 3, derivation in docs/controllers.md (adaptive laws)): with
//! e = q_d − q and θ̃ = θ̂ − θ the closed loop is J(q, θ̂)(ë + K_v ė + K_p e) = −R θ̃,
//! so V = xᵀPx + θ̃ᵀΩ⁻¹θ̃ has V̇ = −xᵀQx only with the **plus** sign above; the
//! paper prints minus. R uses the measured acceleration `input.qdd` (the paper's
//! choice, errata point 4). θ̂ is integrated by explicit Euler at the period dt.

use arm_model::{ArmModel, Theta};
use nalgebra::{Matrix4, SMatrix, Vector2, Vector4};
use serde::{Deserialize, Serialize};

use crate::adaptive_common::{
    check_positive, check_positive_scalar, check_theta, check_update_finite, inertia_pd, ThetaBox,
    DEFAULT_THETA_MAX,
};
use crate::ct_common::t_prime;
use crate::lyapunov::{error_dynamics, solve_lyapunov4};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "adaptive-direct";

/// Tunables of `adaptive-direct` (`[laws.adaptive-direct]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdaptiveDirectParams {
    /// Diagonal of the adaptation gain Ω of eq 13, for θ = [m_p, v1, v2, C1, C2].
    pub omega: [f64; 5],
    /// Diagonal of Q in eq 14, for x = [e1, e2, ė1, ė2].
    pub q: [f64; 4],
    /// |θ̂_i| above this is divergence (the law errors, the manager falls back).
    pub theta_bound: f64,
    /// Upper corner of the parameter box 0 ≤ θ̂ ≤ theta_max that the
    /// projection keeps θ̂ in (m_p ≥ 0 keeps J(q, θ̂) positive definite).
    pub theta_max: [f64; 5],
}

impl Default for AdaptiveDirectParams {
    fn default() -> Self {
        Self {
            omega: [20000.0, 20000.0, 2000.0, 20000.0, 2000.0],
            q: [1.0, 1.0, 1.0, 1.0],
            theta_bound: 100.0,
            theta_max: DEFAULT_THETA_MAX,
        }
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary:
        "computed torque + gradient adaptation (eqs 7-14, sign of eq 13 corrected, measured q̈)",
    param_docs: &[
        ("omega", "diagonal of Ω (eq 13) for [m_p, v1, v2, C1, C2]"),
        ("q", "diagonal of Q (eq 14) for [e1, e2, ė1, ė2]"),
        ("theta_bound", "divergence bound on |θ̂_i|"),
        (
            "theta_max",
            "projection box 0 ≤ θ̂ ≤ theta_max for [m_p, v1, v2, C1, C2] (m_p ≥ 0: J(θ̂) positive definite)",
        ),
    ],
    defaults: defaults_of::<AdaptiveDirectParams>,
    build: |t, ctx| {
        let p: AdaptiveDirectParams = parse_params(NAME, t)?;
        Ok(Box::new(AdaptiveDirect::new(&p, ctx, 1.0)?))
    },
};

pub struct AdaptiveDirect {
    nominal: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    omega: Theta,
    /// B_mᵀ P: the rows of P that multiply the ė part of the state.
    bp: SMatrix<f64, 2, 4>,
    theta_hat: Theta,
    theta_bound: f64,
    /// The parameter set Θ the projection keeps θ̂ in.
    theta_box: ThetaBox,
    /// Ticks on which the projection was active (diagnostics, tests).
    pub(crate) projections: u64,
    dt: f64,
    /// +1: the derived law; −1: the sign printed in eq 13 (tests only).
    sign: f64,
}

impl AdaptiveDirect {
    /// `sign` = +1 is the stable law; −1 reproduces the paper's printed sign.
    pub(crate) fn new(
        p: &AdaptiveDirectParams,
        ctx: &LawContext,
        sign: f64,
    ) -> Result<Self, ConfigError> {
        check_positive(NAME, "omega", &p.omega)?;
        check_positive(NAME, "q", &p.q)?;
        check_positive_scalar(NAME, "theta_bound", p.theta_bound)?;
        let a = error_dynamics(&ctx.kp, &ctx.kv);
        let q = Matrix4::from_diagonal(&Vector4::from(p.q));
        let pm = solve_lyapunov4(&a, &q).ok_or_else(|| {
            ConfigError::new(
                "gains",
                format!("kp {:?} kv {:?}", ctx.kp, ctx.kv),
                "A_m is not Hurwitz: the Lyapunov equation (eq 14) has no positive definite solution",
            )
        })?;
        let theta_hat = ctx.nominal.theta();
        check_theta(&theta_hat, p.theta_bound).map_err(|_| {
            ConfigError::new(
                format!("laws.{NAME}.theta_bound"),
                p.theta_bound,
                "the nominal θ lies outside the bound",
            )
        })?;
        let theta_box = ThetaBox::new(NAME, &p.theta_max, &theta_hat)?;
        Ok(Self {
            theta_box,
            projections: 0,
            nominal: ctx.nominal,
            kp: ctx.kp,
            kv: ctx.kv,
            omega: Theta::from(p.omega),
            bp: pm.fixed_rows::<2>(2).into_owned(),
            theta_hat,
            theta_bound: p.theta_bound,
            dt: ctx.dt,
            sign,
        })
    }
}

impl Controller for AdaptiveDirect {
    fn name(&self) -> &'static str {
        NAME
    }

    fn write_state(&self, out: &mut [f64]) -> usize {
        crate::state_io::write_all(out, self.theta_hat.as_slice())
    }
    /// A θ̂ outside the parameter box is refused (the projection's invariant).
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        let mut th = self.theta_hat;
        crate::state_io::read_all(v, th.as_mut_slice())?;
        if !self.theta_box.contains(&th) {
            return Err(LawError::IncompatibleState);
        }
        self.theta_hat = th;
        Ok(())
    }

    /// Keeps θ̂: a fresh law starts from the nominal θ (set in `configure`).
    fn activate(&mut self, _input: &ControlInput) {}

    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let e = i.e();
        let ed = i.ed();
        let x = Vector4::new(e[0], e[1], ed[0], ed[1]);
        let model = self.nominal.with_theta(&self.theta_hat);
        let j = inertia_pd(&model, &i.q)?;
        // eq 13 (corrected sign): θ̂̇ = Ω Rᵀ J⁻¹ Bᵀ P x
        let w = arm_model::solve2(&j, &(self.bp * x)).ok_or(LawError::SingularInertia)?;
        let r = self.nominal.regressor(&i.q, &i.qd, &i.qdd);
        let theta_dot = self.omega.component_mul(&(r.transpose() * w)) * self.sign;
        self.theta_hat += theta_dot * self.dt;
        check_update_finite(&self.theta_hat)?;
        // Projection onto Θ: Ω is diagonal, so the Ω⁻¹-metric projection is
        // the clamp of each entry (docs/controllers.md, "Projection").
        if self.theta_box.clip(&mut self.theta_hat) {
            self.projections += 1;
        }
        check_theta(&self.theta_hat, self.theta_bound)?;
        // eq 9 with the updated estimate
        let model = self.nominal.with_theta(&self.theta_hat);
        let j = inertia_pd(&model, &i.q)?;
        let tp = t_prime(i, &self.kp, &self.kv);
        finite_or_err(j * tp + model.h_vec(&i.q, &i.qd))
    }

    fn theta_hat(&self) -> Option<Theta> {
        Some(self.theta_hat)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::closed_loop::{run, RunSpec};
    use crate::testutil::*;
    use trajectory::TrajectorySpec;

    fn true_theta() -> Theta {
        ctx().true_model.theta()
    }

    fn rel_err(th: &Theta) -> Theta {
        (th - true_theta()).component_div(&true_theta()).abs()
    }

    /// The closed loop with a given sign, directly on the runner.
    fn run_sign(sign: f64, t: f64) -> crate::closed_loop::RunResult {
        let c = ctx();
        let mut law = AdaptiveDirect::new(&AdaptiveDirectParams::default(), &c, sign).unwrap();
        let ticks = (t / c.dt).round() as u64;
        let spec = RunSpec {
            plant_model: c.true_model,
            q0: Vector2::zeros(),
            qd0: Vector2::zeros(),
            dt: c.dt,
            substeps: 10,
            ticks,
            residual_from: ticks.saturating_sub(2000),
            trajectory: TrajectorySpec::paper().build().unwrap(),
            record_series: false,
        };
        run(&mut law, &spec)
    }

    #[test]
    fn direct_closed_loop_stays_bounded_and_beats_nominal_computed_torque() {
        let r = run_law(NAME, 20.0);
        let nom = run_law("ct-nominal", 20.0);
        assert!(r.max_abs_e[0] < 0.05 && r.max_abs_e[1] < 0.05, "{r:?}");
        for j in 0..2 {
            assert!(r.residual[j] < nom.residual[j] / 10.0, "{r:?} vs {nom:?}");
        }
    }

    /// RMS over the last 5 s of the paper trajectory of the torque error R θ̃ that
    /// an estimate leaves (the part of θ that the trajectory excites).
    pub(crate) fn torque_error_rms(th: &Theta) -> f64 {
        let c = ctx();
        let traj = TrajectorySpec::paper().build().unwrap();
        let mut acc = 0.0;
        let n = 500;
        for k in 0..n {
            let sp = traj.sample(15.0 + 0.01 * k as f64);
            let r = c.nominal.regressor(&sp.q, &sp.qd, &sp.qdd);
            acc += (r * (th - true_theta())).norm_squared();
        }
        (acc / n as f64).sqrt()
    }

    #[test]
    fn direct_estimates_move_toward_the_true_theta() {
        let early = run_law(NAME, 2.0).theta_hat.unwrap();
        let late = run_law(NAME, 20.0).theta_hat.unwrap();
        let (e0, e2, e20) = (
            torque_error_rms(&Theta::zeros()),
            torque_error_rms(&early),
            torque_error_rms(&late),
        );
        // the torque the estimate gets wrong shrinks over the run
        // (slowly: with measured q̈ and Q = I about a third is left at 20 s, errata 4)
        assert!(
            e20 < e2 && e2 < 0.6 * e0,
            "{e0} -> {e2} -> {e20}; θ̂(20) {late:?}"
        );
        assert!(e20 < 0.4 * e0, "{e0} -> {e20}; θ̂(20) {late:?}");
        // the payload, the best excited parameter, is learned; the viscous and
        // Coulomb coefficients of a joint trade off against each other (errata 4)
        assert!(
            rel_err(&late)[0] < rel_err(&early)[0] && rel_err(&late)[0] < 0.5,
            "{late:?}"
        );
    }

    #[test]
    fn direct_printed_sign_of_eq13_diverges_while_the_derived_sign_converges() {
        let good = run_sign(1.0, 10.0);
        let bad = run_sign(-1.0, 10.0);
        assert!(good.error.is_none(), "{:?}", good.error);
        let good_res = good.metrics.residual();
        match bad.error {
            Some(_) => {} // diverged: θ̂ left its bound or J(θ̂) lost definiteness
            None => {
                let bad_res = bad.metrics.residual();
                assert!(
                    bad_res[0] > 100.0 * good_res[0] && bad_res[1] > 100.0 * good_res[1],
                    "printed sign {bad_res:?} vs derived {good_res:?}"
                );
            }
        }
        let th = good.theta_hat.unwrap();
        assert!(rel_err(&th)[0] < 0.1, "{th:?}");
    }

    #[test]
    fn direct_target_on_three_trajectories_residual_10x_below_ct_nominal() {
        for traj in [
            TrajectorySpec::paper(),
            TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0),
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
        ] {
            let none = toml::Table::new();
            let r = run_law_with(NAME, &none, 20.0, traj.clone());
            let nom = run_law_with("ct-nominal", &none, 20.0, traj.clone());
            for j in 0..2 {
                assert!(
                    r.residual[j] * 10.0 < nom.residual[j],
                    "{traj:?}: {r:?} vs {nom:?}"
                );
            }
        }
    }

    #[test]
    fn direct_bad_parameters_are_rejected_with_the_key_named() {
        let c = ctx();
        for (key, val) in [
            (
                "omega",
                toml::Value::try_from([1.0, 1.0, -1.0, 1.0, 1.0]).unwrap(),
            ),
            ("q", toml::Value::try_from([1.0, 0.0, 1.0, 1.0]).unwrap()),
            ("theta_bound", toml::Value::Float(f64::NAN)),
        ] {
            let mut t = toml::Table::new();
            t.insert(key.into(), val);
            let err = crate::build(NAME, &t, &c).err().expect("must be rejected");
            assert_eq!(err.key, format!("laws.{NAME}.{key}"), "{err}");
        }
        let mut t = toml::Table::new();
        t.insert("eta".into(), toml::Value::Float(1.0));
        let err = crate::build(NAME, &t, &c).err().unwrap();
        assert!(
            err.key == format!("laws.{NAME}") && err.reason.contains("eta"),
            "{err}"
        );
        // defaults round-trip through the registry
        assert!(crate::build(NAME, &(SPEC.defaults)(), &c).is_ok());
    }
}
