//! `nn-feedback-error`: feedback-error based neural controller, eqs 36-40.
//!
//! T = Ĵ(q)(q̈_d + φ_a + K_v(ė + φ_v) + K_p(e + φ_p)) + Ĥ(q, q̇)
//!   = Ĵ(q)(T' + Φ) + Ĥ(q, q̇),  Φ = φ_a + K_v φ_v + K_p φ_p,
//! with a 6-9-6 network on (q_d, q̇_d, q̈_d) whose six outputs are the three
//! 2-vectors φ_p, φ_v, φ_a (errata 8: six outputs, as eq 36 prints them, not
//! the "6 x 9 x 2" of section 4). The outputs are scaled so that each channel
//! enters Φ with unit weight: φ_p = y_p / K_p, φ_v = y_v / K_v, φ_a = y_a; then
//! ∂Φ/∂y = [I, I, I] and eq 40's gradient (∂Φᵀ/∂w) u is backprop of g = [u, u, u].
//! Training signal u as eq 37 / eq 30 with the measured q̈, paired one period back.

use arm_model::ArmModel;
use nalgebra::{SVector, Vector2};
use serde::{Deserialize, Serialize};

use crate::ct_common::t_prime;
use crate::mlp::{Mlp, Pass};
use crate::nn_common::{desired_input, scale6, training_signal, validate_scale, validate_training};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "nn-feedback-error";
pub const HIDDEN: usize = 9;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NnFeedbackErrorParams {
    /// Learning rate η of eq 40.
    pub eta: f64,
    /// Momentum α of eq 40.
    pub alpha: f64,
    /// Multiplier of η for the output biases only (1 = plain eq 40).
    pub eta_out_bias: f64,
    /// Spread of the initial hidden-layer weights (uniform ±init_scale/√6).
    pub init_scale: f64,
    pub seed: u64,
    /// Input scale factors for q_d (1/rad), q̇_d (s/rad), q̈_d (s²/rad).
    pub scale_q: f64,
    pub scale_qd: f64,
    pub scale_qdd: f64,
    /// Divergence guard: weight norm above this → `Diverged`.
    pub weight_bound: f64,
}

impl Default for NnFeedbackErrorParams {
    fn default() -> Self {
        Self {
            eta: 0.05,
            alpha: 0.5,
            eta_out_bias: 1.0,
            init_scale: 1.0,
            seed: 1,
            scale_q: 2.0,
            scale_qd: 1.0,
            scale_qdd: 0.5,
            weight_bound: 1e3,
        }
    }
}

impl NnFeedbackErrorParams {
    pub fn validate(&self) -> Result<(), ConfigError> {
        validate_training(
            NAME,
            HIDDEN,
            self.eta,
            self.alpha,
            self.eta_out_bias,
            self.init_scale,
            self.weight_bound,
        )?;
        validate_scale(NAME, "scale_q", self.scale_q)?;
        validate_scale(NAME, "scale_qd", self.scale_qd)?;
        validate_scale(NAME, "scale_qdd", self.scale_qdd)
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "computed torque (nominal model) with a 6-9-6 network correcting the references by φ_p, φ_v, φ_a, eqs 36-40",
    param_docs: &[
        ("eta", "learning rate η of eq 40"),
        ("alpha", "momentum α of eq 40, in [0, 1)"),
        ("eta_out_bias", "multiplier of η for the output-layer biases (1 = plain eq 40)"),
        ("init_scale", "hidden-layer initial weights uniform in ±init_scale/√6; output layer starts at 0"),
        ("seed", "seed of the splitmix64 initialisation"),
        ("scale_q", "input scale of q_d, 1/rad"),
        ("scale_qd", "input scale of q̇_d, s/rad"),
        ("scale_qdd", "input scale of q̈_d, s²/rad"),
        ("weight_bound", "divergence guard: weight norm above this → Diverged"),
    ],
    defaults: defaults_of::<NnFeedbackErrorParams>,
    build: |t, ctx| {
        let p: NnFeedbackErrorParams = parse_params(NAME, t)?;
        p.validate()?;
        Ok(Box::new(NnFeedbackError::new(&p, ctx)))
    },
};

pub struct NnFeedbackError {
    model: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    net: Mlp<6, HIDDEN, 6>,
    last: Pass<6, HIDDEN, 6>,
    have_last: bool,
    eta: f64,
    alpha: f64,
    eta_out_bias: f64,
    bound: f64,
}

/// The three compensations of eq 36 from the network output.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Compensation {
    pub phi_p: Vector2<f64>,
    pub phi_v: Vector2<f64>,
    pub phi_a: Vector2<f64>,
}

impl NnFeedbackError {
    pub fn new(p: &NnFeedbackErrorParams, ctx: &LawContext) -> Self {
        let s = scale6(p.scale_q, p.scale_qd, p.scale_qdd);
        Self {
            model: ctx.nominal,
            kp: ctx.kp,
            kv: ctx.kv,
            net: Mlp::new(p.seed, p.init_scale, s),
            last: Pass::default(),
            have_last: false,
            eta: p.eta,
            alpha: p.alpha,
            eta_out_bias: p.eta_out_bias,
            bound: p.weight_bound,
        }
    }

    #[inline]
    fn compensation(&self, y: &SVector<f64, 6>) -> Compensation {
        Compensation {
            phi_p: Vector2::new(y[0] / self.kp[0], y[1] / self.kp[1]),
            phi_v: Vector2::new(y[2] / self.kv[0], y[3] / self.kv[1]),
            phi_a: Vector2::new(y[4], y[5]),
        }
    }

    /// The network (for inspection and tests).
    pub fn net(&self) -> &Mlp<6, HIDDEN, 6> {
        &self.net
    }
}

impl Controller for NnFeedbackError {
    fn name(&self) -> &'static str {
        NAME
    }

    fn write_state(&self, out: &mut [f64]) -> usize {
        self.net.write_state(out)
    }
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        self.net.read_state(v)
    }
    fn activate(&mut self, _input: &ControlInput) {
        self.have_last = false;
        self.net.clear_momentum();
    }
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        if self.have_last {
            let u = training_signal(i, &self.kp, &self.kv);
            // ∂Φ/∂y = [I, I, I] with the output scaling: g = [u, u, u]
            let g = SVector::<f64, 6>::from([u[0], u[1], u[0], u[1], u[0], u[1]]);
            self.net
                .train(&self.last, &g, self.eta, self.alpha, self.eta_out_bias);
            self.net.check(self.bound)?;
        }
        self.last = self.net.forward(&desired_input(i));
        self.have_last = true;
        let c = self.compensation(&self.last.y);
        // eq 36 written out: the references are corrected, then T' as in eq 4
        let v = i.qdd_d
            + c.phi_a
            + self.kv.component_mul(&(i.ed() + c.phi_v))
            + self.kp.component_mul(&(i.e() + c.phi_p));
        debug_assert!({
            let phi = c.phi_a + self.kv.component_mul(&c.phi_v) + self.kp.component_mul(&c.phi_p);
            (v - (t_prime(i, &self.kp, &self.kv) + phi)).norm() <= 1e-9 * (1.0 + v.norm())
        });
        finite_or_err(self.model.inertia(&i.q) * v + self.model.h_vec(&i.q, &i.qd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;

    #[test]
    fn residual_shrinks_as_the_network_learns() {
        let (early, late) = early_and_late_residuals(NAME);
        for j in 0..2 {
            assert!(
                late[j] * 100.0 < early[j],
                "joint {j}: 0-5 s {early:?}, 15-20 s {late:?}"
            );
        }
    }

    #[test]
    fn meets_the_t20_targets_on_the_paper_and_two_untuned_trajectories() {
        assert_model_based_targets(NAME);
    }

    #[test]
    fn each_channel_enters_phi_with_unit_weight() {
        let law = NnFeedbackError::new(&NnFeedbackErrorParams::default(), &ctx());
        let y = SVector::<f64, 6>::from([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        let c = law.compensation(&y);
        let phi = c.phi_a + law.kv.component_mul(&c.phi_v) + law.kp.component_mul(&c.phi_p);
        assert!((phi - Vector2::new(1.0 + 3.0 + 5.0, 2.0 + 4.0 + 6.0)).norm() < 1e-12);
    }

    #[test]
    fn weights_past_their_bound_trip_the_divergence_guard() {
        // Learning rates the bound admits can still diverge (nn-nonmodel does,
        // below it); the guard catches that.
        assert_weight_guard_trips(NAME);
    }

    #[test]
    fn a_learning_rate_beyond_the_lms_bound_is_refused_naming_the_bound() {
        assert_eta_refused(NAME, 5.0, "0.3000");
    }

    #[test]
    fn bad_parameters_are_rejected_with_their_key() {
        assert_rejected(NAME, "eta", (-1.0).into());
        assert_rejected(NAME, "alpha", 1.5.into());
        assert_rejected(NAME, "init_scale", (-1.0).into());
        assert_rejected(NAME, "scale_q", 0.0.into());
        assert_rejected(NAME, "weight_bound", 0.0.into());
        assert_rejected(NAME, "outputs", 2.into());
    }
}
