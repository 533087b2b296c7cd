//! `nn-feedforward`: computed torque with the nominal model plus a feedforward
//! network, eqs 28-31 and 33-35.
//!
//! T = Ĵ(x)(T' + φ_f) + Ĥ(x),  φ_f = NN(q_d, q̇_d, q̈_d)  (6-10-2, tanh hidden),
//! with x the desired state (q_d, q̇_d) as printed in eq 28 or the actual one
//! (q, q̇), chosen by `model_state` (errata 7). Training signal u = ë + K_v ė + K_p e (eq 30)
//! with ë = q̈_d − q̈ from the measured acceleration q̈, which the plant reached
//! under the previous torque: u computed at tick k trains the forward pass of
//! tick k−1 that produced that torque (errata 9). Update: eq 35.

use arm_model::ArmModel;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::ct_common::t_prime;
use crate::mlp::{Mlp, Pass};
use crate::nn_common::{desired_input, scale6, training_signal, validate_scale, validate_training};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "nn-feedforward";
pub const HIDDEN: usize = 10;

/// Where Ĵ and Ĥ are evaluated (errata 7).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ModelState {
    /// Ĵ(q), Ĥ(q, q̇): the reading under which eq 29 holds exactly.
    Actual,
    /// Ĵ(q_d), Ĥ(q_d, q̇_d): eq 28 as printed.
    Desired,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NnFeedforwardParams {
    /// Learning rate η of eq 35.
    pub eta: f64,
    /// Momentum α of eq 35.
    pub alpha: f64,
    /// Multiplier of η for the output biases only (1 = plain eq 35).
    pub eta_out_bias: f64,
    /// Spread of the initial hidden-layer weights (uniform ±init_scale/√6).
    pub init_scale: f64,
    /// Seed of the initialisation.
    pub seed: u64,
    /// Input scale factors for q_d (1/rad), q̇_d (s/rad), q̈_d (s²/rad).
    pub scale_q: f64,
    pub scale_qd: f64,
    pub scale_qdd: f64,
    /// Divergence guard: the law fails with `Diverged` above this weight norm.
    pub weight_bound: f64,
    /// Ĵ, Ĥ at the actual or the desired state (errata 7).
    pub model_state: ModelState,
}

impl Default for NnFeedforwardParams {
    fn default() -> Self {
        Self {
            eta: 0.15,
            alpha: 0.5,
            eta_out_bias: 1.0,
            init_scale: 1.0,
            seed: 1,
            scale_q: 2.0,
            scale_qd: 1.0,
            scale_qdd: 0.5,
            weight_bound: 1e3,
            model_state: ModelState::Desired,
        }
    }
}

impl NnFeedforwardParams {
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
    summary: "computed torque (nominal model) + online feedforward 6-10-2 network on (q_d, q̇_d, q̈_d), eqs 28-35",
    param_docs: &[
        ("eta", "learning rate η of eq 35"),
        ("alpha", "momentum α of eq 35, in [0, 1)"),
        ("eta_out_bias", "multiplier of η for the output-layer biases (1 = plain eq 35)"),
        ("init_scale", "hidden-layer initial weights uniform in ±init_scale/√6; output layer starts at 0"),
        ("seed", "seed of the splitmix64 initialisation"),
        ("scale_q", "input scale of q_d, 1/rad"),
        ("scale_qd", "input scale of q̇_d, s/rad"),
        ("scale_qdd", "input scale of q̈_d, s²/rad"),
        ("weight_bound", "divergence guard: weight norm above this → Diverged"),
        ("model_state", "\"actual\" (Ĵ(q), Ĥ(q, q̇)) or \"desired\" (Ĵ(q_d), Ĥ(q_d, q̇_d), eq 28 as printed)"),
    ],
    defaults: defaults_of::<NnFeedforwardParams>,
    build: |t, ctx| {
        let p: NnFeedforwardParams = parse_params(NAME, t)?;
        p.validate()?;
        Ok(Box::new(NnFeedforward::new(&p, ctx)))
    },
};

pub struct NnFeedforward {
    model: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    net: Mlp<6, HIDDEN, 2>,
    /// The forward pass whose output is in the torque now being applied.
    last: Pass<6, HIDDEN, 2>,
    have_last: bool,
    eta: f64,
    alpha: f64,
    eta_out_bias: f64,
    bound: f64,
    state: ModelState,
}

impl NnFeedforward {
    pub fn new(p: &NnFeedforwardParams, ctx: &LawContext) -> Self {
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
            state: p.model_state,
        }
    }

    /// The network's weights (for inspection and tests).
    pub fn net(&self) -> &Mlp<6, HIDDEN, 2> {
        &self.net
    }
}

impl Controller for NnFeedforward {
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
        // The measured acceleration at the next tick was caused by whatever law
        // ran before: nothing to pair it with. Weights are kept, momentum is not.
        self.have_last = false;
        self.net.clear_momentum();
    }
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        if self.have_last {
            let u = training_signal(i, &self.kp, &self.kv);
            // eq 34: ∂J/∂w = −∂φᵀ/∂w u, so descent is +η ∂φᵀ/∂w u (eq 35)
            self.net
                .train(&self.last, &u, self.eta, self.alpha, self.eta_out_bias);
            self.net.check(self.bound)?;
        }
        self.last = self.net.forward(&desired_input(i));
        self.have_last = true;
        let phi = self.last.y;
        let tp = t_prime(i, &self.kp, &self.kv);
        let (q, qd) = match self.state {
            ModelState::Actual => (i.q, i.qd),
            ModelState::Desired => (i.q_d, i.qd_d),
        };
        finite_or_err(self.model.inertia(&q) * (tp + phi) + self.model.h_vec(&q, &qd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use trajectory::TrajectorySpec;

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
    fn actual_state_reading_also_meets_the_paper_targets() {
        let mut t = toml::Table::new();
        t.insert("model_state".into(), "actual".into());
        let ex = run_law("ct-exact", 20.0);
        let nom = run_law("ct-nominal", 20.0);
        let r = run_law_with(NAME, &t, 20.0, TrajectorySpec::paper());
        for j in 0..2 {
            assert!((r.i[j] / ex.i[j] - 1.0).abs() < 0.10, "{r:?} vs {ex:?}");
            assert!(r.residual[j] * 1000.0 < nom.residual[j], "{r:?} vs {nom:?}");
        }
    }

    #[test]
    fn a_learning_rate_beyond_the_lms_bound_is_refused_naming_the_bound() {
        // H = 10, alpha = 0.5, eta_out_bias = 1: 2 * 1.5 / 11
        for eta in [1e308, 0.3] {
            assert_eta_refused(NAME, eta, "0.2727");
        }
        let mut t = toml::Table::new();
        t.insert("eta".into(), 0.27.into());
        assert!(crate::build(NAME, &t, &ctx()).is_ok());
    }

    #[test]
    fn weights_past_their_bound_trip_the_divergence_guard() {
        // Learning rates the bound admits can still diverge (nn-nonmodel does,
        // below it); the guard catches that.
        assert_weight_guard_trips(NAME);
    }

    #[test]
    fn bad_parameters_are_rejected_with_their_key() {
        assert_rejected(NAME, "eta", (-0.1).into());
        assert_rejected(NAME, "alpha", 1.0.into());
        assert_rejected(NAME, "init_scale", f64::NAN.into());
        assert_rejected(NAME, "scale_qd", 0.0.into());
        assert_rejected(NAME, "weight_bound", (-1.0).into());
        assert_rejected(NAME, "eta_out_bias", (-1.0).into());
        assert_rejected(NAME, "model_state", "sideways".into());
        assert_rejected(NAME, "no_such_key", 1.0.into());
    }

    #[test]
    fn defaults_table_builds_and_round_trips() {
        let d = (SPEC.defaults)();
        assert!(crate::build(NAME, &d, &ctx()).is_ok());
        for (k, _) in SPEC.param_docs {
            assert!(d.contains_key(*k), "{k} has no default");
        }
        assert_eq!(d.len(), SPEC.param_docs.len());
    }
}
