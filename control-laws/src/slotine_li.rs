//! `slotine-li`: the passivity-based adaptive law of Slotine and Li (not in the
//! paper; its reference [16] is the composite variant).
//!
//! s = ė + Λe,  q̇_r = q̇_d + Λe,  q̈_r = q̈_d + Λė,
//! τ = Y(q, q̇, q̇_r, q̈_r) θ̂ + [J_C q̈_r + C_C(q, q̇) q̇_r + G_C] + K_d s,
//! θ̂̇ = Γ Yᵀ s   (explicit Euler at dt),
//!
//! with Y θ = J_θ q̈_r + C_θ(q, q̇) q̇_r + G_θ + F_θ(q̇) and C the Christoffel
//! matrix (errata point 1), so that J̇ − 2C is skew-symmetric. With
//! θ̃ = θ̂ − θ the closed loop is J ṡ + C s + K_d s = −Y θ̃, and
//! V = ½ sᵀ J s + ½ θ̃ᵀ Γ⁻¹ θ̃ gives V̇ = −sᵀ K_d s. No acceleration, no
//! inverse inertia.

use arm_model::{sgn, ArmModel, Regressor, Theta};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::adaptive_common::{
    check_positive, check_positive_scalar, check_theta, check_update_finite, ThetaBox,
    DEFAULT_THETA_MAX,
};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "slotine-li";

/// Tunables of `slotine-li` (`[laws.slotine-li]`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SlotineLiParams {
    /// Diagonal of Λ (s = ė + Λe), 1/s.
    pub lambda: [f64; 2],
    /// Diagonal of K_d, N·m·s/rad.
    pub kd: [f64; 2],
    /// Diagonal of the adaptation gain Γ for [m_p, v1, v2, C1, C2].
    pub gamma: [f64; 5],
    /// |θ̂_i| above this is divergence.
    pub theta_bound: f64,
    /// Upper corner of the parameter box 0 ≤ θ̂ ≤ theta_max (projection).
    pub theta_max: [f64; 5],
}

impl Default for SlotineLiParams {
    fn default() -> Self {
        Self {
            lambda: [10.0, 10.0],
            kd: [100.0, 20.0],
            gamma: [20.0, 50.0, 20.0, 20.0, 10.0],
            theta_bound: 100.0,
            theta_max: DEFAULT_THETA_MAX,
        }
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "Slotine-Li passivity-based adaptive control (Christoffel C), no q'' and no J^-1",
    param_docs: &[
        ("lambda", "diagonal of Λ in s = ė + Λe, 1/s"),
        ("kd", "diagonal of K_d, N·m·s/rad"),
        (
            "gamma",
            "diagonal of Γ in θ̂̇ = Γ Yᵀ s for [m_p, v1, v2, C1, C2]",
        ),
        ("theta_bound", "divergence bound on |θ̂_i|"),
        (
            "theta_max",
            "projection box 0 ≤ θ̂ ≤ theta_max for [m_p, v1, v2, C1, C2]",
        ),
    ],
    defaults: defaults_of::<SlotineLiParams>,
    build: |t, ctx| {
        let p: SlotineLiParams = parse_params(NAME, t)?;
        Ok(Box::new(SlotineLi::new(&p, ctx)?))
    },
};

/// The known part J_C q̈_r + C_C(q, q̇) q̇_r + G_C and the regressor Y with
/// Y θ = J_θ q̈_r + C_θ(q, q̇) q̇_r + G_θ + F_θ(q̇), for the structure of `m0`
/// (θ = 0) and `m1` (θ = unit payload, no friction). Everything is linear in
/// m2, so the payload column is the difference of the two models.
#[inline]
pub fn slotine_regressor(
    m0: &ArmModel,
    m1: &ArmModel,
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    qd_r: &Vector2<f64>,
    qdd_r: &Vector2<f64>,
) -> (Vector2<f64>, Regressor) {
    let part =
        |m: &ArmModel| m.inertia(q) * qdd_r + m.coriolis_christoffel(q, qd) * qd_r + m.gravity(q);
    let known = part(m0);
    let mut y = Regressor::zeros();
    y.set_column(0, &(part(m1) - known));
    y[(0, 1)] = qd[0];
    y[(1, 2)] = qd[1];
    y[(0, 3)] = sgn(qd[0]);
    y[(1, 4)] = sgn(qd[1]);
    (known, y)
}

pub struct SlotineLi {
    m0: ArmModel,
    m1: ArmModel,
    lambda: Vector2<f64>,
    kd: Vector2<f64>,
    gamma: Theta,
    theta_hat: Theta,
    theta_bound: f64,
    theta_box: ThetaBox,
    /// Ticks on which the projection was active (diagnostics, tests).
    pub(crate) projections: u64,
    dt: f64,
}

impl SlotineLi {
    pub fn new(p: &SlotineLiParams, ctx: &LawContext) -> Result<Self, ConfigError> {
        check_positive(NAME, "lambda", &p.lambda)?;
        check_positive(NAME, "kd", &p.kd)?;
        check_positive(NAME, "gamma", &p.gamma)?;
        check_positive_scalar(NAME, "theta_bound", p.theta_bound)?;
        let theta_hat = ctx.nominal.theta();
        check_theta(&theta_hat, p.theta_bound).map_err(|_| {
            ConfigError::new(
                format!("laws.{NAME}.theta_bound"),
                p.theta_bound,
                "the nominal θ lies outside the bound",
            )
        })?;
        let theta_box = ThetaBox::new(NAME, &p.theta_max, &theta_hat)?;
        let mut unit = Theta::zeros();
        unit[0] = 1.0;
        Ok(Self {
            theta_box,
            projections: 0,
            m0: ctx.nominal.with_theta(&Theta::zeros()),
            m1: ctx.nominal.with_theta(&unit),
            lambda: Vector2::from(p.lambda),
            kd: Vector2::from(p.kd),
            gamma: Theta::from(p.gamma),
            theta_hat,
            theta_bound: p.theta_bound,
            dt: ctx.dt,
        })
    }
}

impl Controller for SlotineLi {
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

    /// Stateless apart from θ̂, which is kept.
    fn activate(&mut self, _input: &ControlInput) {}

    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let (e, ed) = (i.e(), i.ed());
        let s = ed + self.lambda.component_mul(&e);
        let qd_r = i.qd_d + self.lambda.component_mul(&e);
        let qdd_r = i.qdd_d + self.lambda.component_mul(&ed);
        let (known, y) = slotine_regressor(&self.m0, &self.m1, &i.q, &i.qd, &qd_r, &qdd_r);
        let tau = finite_or_err(y * self.theta_hat + known + self.kd.component_mul(&s))?;
        // θ̂̇ = Γ Yᵀ s, for the next tick
        self.theta_hat += self.gamma.component_mul(&(y.transpose() * s)) * self.dt;
        check_update_finite(&self.theta_hat)?;
        // Projection onto Θ (Γ diagonal: the clamp is the Γ⁻¹-metric projection)
        if self.theta_box.clip(&mut self.theta_hat) {
            self.projections += 1;
        }
        check_theta(&self.theta_hat, self.theta_bound)?;
        Ok(tau)
    }

    fn theta_hat(&self) -> Option<Theta> {
        Some(self.theta_hat)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use trajectory::TrajectorySpec;

    fn true_theta() -> Theta {
        ctx().true_model.theta()
    }

    #[test]
    fn slotine_regressor_reproduces_the_true_dynamics_with_christoffel_coriolis() {
        let c = ctx();
        let mut unit = Theta::zeros();
        unit[0] = 1.0;
        let (m0, m1) = (
            c.nominal.with_theta(&Theta::zeros()),
            c.nominal.with_theta(&unit),
        );
        let (q, qd) = (Vector2::new(0.3, -0.7), Vector2::new(0.4, -1.1));
        let (qd_r, qdd_r) = (Vector2::new(-0.2, 0.9), Vector2::new(1.5, 0.3));
        let (known, y) = slotine_regressor(&m0, &m1, &q, &qd, &qd_r, &qdd_r);
        let m = c.true_model;
        let direct = m.inertia(&q) * qdd_r
            + m.coriolis_christoffel(&q, &qd) * qd_r
            + m.gravity(&q)
            + m.friction(&qd);
        assert!((known + y * true_theta() - direct).abs().max() < 1e-12);
        // with q̇_r = q̇, q̈_r = q̈ it is the paper's regressor (same C q̇ product)
        let (k2, y2) = slotine_regressor(&m0, &m1, &q, &qd, &qd, &qdd_r);
        let r = c.nominal.regressor(&q, &qd, &qdd_r);
        assert!(
            (y2 - r).abs().max() < 1e-12
                && (k2 - m0.inverse_dynamics(&q, &qd, &qdd_r)).abs().max() < 1e-12
        );
    }

    #[test]
    fn slotine_closed_loop_stays_bounded_and_beats_nominal_computed_torque() {
        let r = run_law(NAME, 20.0);
        let nom = run_law("ct-nominal", 20.0);
        assert!(r.max_abs_e[0] < 0.05 && r.max_abs_e[1] < 0.05, "{r:?}");
        for j in 0..2 {
            assert!(r.residual[j] * 10.0 < nom.residual[j], "{r:?} vs {nom:?}");
        }
    }

    #[test]
    fn slotine_estimates_move_toward_the_true_theta() {
        let early = run_law(NAME, 2.0).theta_hat.unwrap();
        let late = run_law(NAME, 20.0).theta_hat.unwrap();
        let d = |t: &Theta| (t - true_theta()).component_div(&true_theta()).abs();
        // from θ̂(0) = 0 every relative error starts at 1
        assert!(
            d(&late).sum() < d(&early).sum() && d(&late).sum() < 5.0,
            "θ̂(2) {early:?} θ̂(20) {late:?}"
        );
        assert!(d(&late)[0] < 0.1, "payload: {late:?}");
    }

    #[test]
    fn slotine_target_on_three_trajectories_residual_10x_below_ct_nominal() {
        let none = toml::Table::new();
        for traj in [
            TrajectorySpec::paper(),
            TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0),
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
        ] {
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
    fn slotine_bad_parameters_are_rejected_with_the_key_named() {
        let c = ctx();
        for (key, val) in [
            ("lambda", toml::Value::try_from([1.0, -1.0]).unwrap()),
            ("kd", toml::Value::try_from([0.0, 1.0]).unwrap()),
            (
                "gamma",
                toml::Value::try_from([1.0, 1.0, 1.0, f64::INFINITY, 1.0]).unwrap(),
            ),
            ("theta_bound", toml::Value::Float(0.0)),
        ] {
            let mut t = toml::Table::new();
            t.insert(key.into(), val);
            let err = crate::build(NAME, &t, &c).err().expect("must be rejected");
            assert_eq!(err.key, format!("laws.{NAME}.{key}"), "{err}");
        }
        assert!(crate::build(NAME, &(SPEC.defaults)(), &c).is_ok());
    }
}
