//! `nn-feedback`: computed torque at the actual state with the nominal model plus
//! a feedback network on time-delayed joint values, eqs 32-35.
//!
//! T = Ĵ(q)(T' + φ_b) + Ĥ(q, q̇),  φ_b = NN(q(t), q(t−1), q(t−2))  (6-10-2),
//! delay = one control period. The delay line enters the network through a
//! fixed invertible linear map D, [q(t), (q(t) − q(t−1))/dt,
//! (q(t) − 2q(t−1) + q(t−2))/dt²], before the per-input scale factors: the set of
//! functions the network can represent is exactly that of a 6-10-2 network on the
//! raw delayed values (its first layer is W1·diag(s)·D), but gradient descent on
//! raw values would have to build velocity out of differences of 1e-3 relative
//! size (an input condition number of about 1e6). Training signal and update as
//! in `nn-feedforward` (eq 30 with the measured q̈, paired one period back).

use arm_model::ArmModel;
use nalgebra::{SVector, Vector2};
use serde::{Deserialize, Serialize};

use crate::ct_common::t_prime;
use crate::mlp::{Mlp, Pass};
use crate::nn_common::{scale6, training_signal, validate_scale, validate_training};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "nn-feedback";
pub const HIDDEN: usize = 10;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NnFeedbackParams {
    /// Learning rate η of eq 35.
    pub eta: f64,
    /// Momentum α of eq 35.
    pub alpha: f64,
    /// Multiplier of η for the output biases only (1 = plain eq 35).
    pub eta_out_bias: f64,
    /// Spread of the initial hidden-layer weights (uniform ±init_scale/√6).
    pub init_scale: f64,
    pub seed: u64,
    /// Scale of q(t) (1/rad), of the first difference /dt (s/rad) and of the
    /// second difference /dt² (s²/rad).
    pub scale_q: f64,
    pub scale_qd: f64,
    pub scale_qdd: f64,
    /// Divergence guard: weight norm above this → `Diverged`.
    pub weight_bound: f64,
    /// Largest gain ‖∂φ/∂(q̈ input)‖ of the network from its own
    /// second-difference input, kept by projection (small-gain bound of the
    /// loop network → torque → q̈ → input, docs/controllers.md).
    pub accel_gain_max: f64,
}

impl Default for NnFeedbackParams {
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
            accel_gain_max: 0.5,
        }
    }
}

impl NnFeedbackParams {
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
        validate_scale(NAME, "scale_qdd", self.scale_qdd)?;
        if !(self.accel_gain_max.is_finite()
            && self.accel_gain_max > 0.0
            && self.accel_gain_max < 1.0)
        {
            return Err(ConfigError::new(
                format!("laws.{NAME}.accel_gain_max"),
                self.accel_gain_max,
                "must be in (0, 1): at 1 and above the loop through the network's own q̈ input can oscillate",
            ));
        }
        Ok(())
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "computed torque (nominal model, actual state) + online 6-10-2 network on q(t), q(t-1), q(t-2), eqs 32-35",
    param_docs: &[
        ("eta", "learning rate η of eq 35"),
        ("alpha", "momentum α of eq 35, in [0, 1)"),
        ("eta_out_bias", "multiplier of η for the output-layer biases (1 = plain eq 35)"),
        ("init_scale", "hidden-layer initial weights uniform in ±init_scale/√6; output layer starts at 0"),
        ("seed", "seed of the splitmix64 initialisation"),
        ("scale_q", "input scale of q(t), 1/rad"),
        ("scale_qd", "input scale of (q(t) − q(t−1))/dt, s/rad"),
        ("scale_qdd", "input scale of (q(t) − 2q(t−1) + q(t−2))/dt², s²/rad"),
        ("weight_bound", "divergence guard: weight norm above this → Diverged"),
        (
            "accel_gain_max",
            "limit in (0, 1) on the network's gain from its own second-difference (q̈) input, enforced at the pass just trained (a heuristic, not a bound for every input)",
        ),
    ],
    defaults: defaults_of::<NnFeedbackParams>,
    build: |t, ctx| {
        let p: NnFeedbackParams = parse_params(NAME, t)?;
        p.validate()?;
        Ok(Box::new(NnFeedback::new(&p, ctx)))
    },
};

pub struct NnFeedback {
    model: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    net: Mlp<6, HIDDEN, 2>,
    last: Pass<6, HIDDEN, 2>,
    have_last: bool,
    /// q(t−1), q(t−2), and the numbers of those measurements
    /// ([`ControlInput::seq`]): the differences are taken over the time
    /// between the samples, which a realtime loop that bridged or skipped a
    /// period makes other than `dt`.
    q1: Vector2<f64>,
    q2: Vector2<f64>,
    seq1: u64,
    seq2: u64,
    /// The last network input (a tick on the same measurement reuses it).
    last_x: SVector<f64, 6>,
    eta: f64,
    alpha: f64,
    eta_out_bias: f64,
    bound: f64,
    accel_gain_max: f64,
    /// Ticks on which the gain projection acted (diagnostics, tests).
    pub(crate) projections: u64,
}

impl NnFeedback {
    pub fn new(p: &NnFeedbackParams, ctx: &LawContext) -> Self {
        let s = scale6(p.scale_q, p.scale_qd, p.scale_qdd);
        Self {
            model: ctx.nominal,
            kp: ctx.kp,
            kv: ctx.kv,
            net: Mlp::new(p.seed, p.init_scale, s),
            last: Pass::default(),
            have_last: false,
            q1: Vector2::zeros(),
            q2: Vector2::zeros(),
            seq1: 0,
            seq2: 0,
            last_x: SVector::zeros(),
            eta: p.eta,
            alpha: p.alpha,
            eta_out_bias: p.eta_out_bias,
            bound: p.weight_bound,
            accel_gain_max: p.accel_gain_max,
            projections: 0,
        }
    }

    /// The network's gain from its two second-difference inputs at the pass
    /// `p`: G = W2 diag(1 − h²) W1[:, 4..6] diag(s_4, s_5), a 2×2 matrix; its
    /// Frobenius norm bounds the spectral one.
    pub fn accel_gain(&self, p: &Pass<6, HIDDEN, 2>) -> f64 {
        let n = &self.net;
        let mut g = nalgebra::Matrix2::<f64>::zeros();
        for k in 0..HIDDEN {
            let d = 1.0 - p.h[k] * p.h[k];
            for o in 0..2 {
                for a in 0..2 {
                    g[(o, a)] += n.w2[(o, k)] * d * n.w1[(k, 4 + a)] * n.in_scale[4 + a];
                }
            }
        }
        g.norm()
    }

    /// The gain limit: if the gain from the q̈ input exceeds `accel_gain_max`,
    /// scale the first-layer weights of that input down so that it is at the
    /// bound at the pass just trained (its activations, before the update).
    /// Not a projection onto a convex set, and not a bound at the next input:
    /// docs/controllers.md, "`nn-feedback`'s gain limit".
    #[inline]
    fn project_accel_gain(&mut self) {
        let g = self.accel_gain(&self.last);
        if g > self.accel_gain_max {
            let f = self.accel_gain_max / g;
            for k in 0..HIDDEN {
                for a in 4..6 {
                    self.net.w1[(k, a)] *= f;
                }
            }
            self.projections += 1;
        }
    }

    /// The network input D·[q(t), q(t−1), q(t−2)] for the measurement `seq`.
    /// On consecutive samples, the differences of the doc comment above.
    /// Otherwise the same differences over the real spacing h1 = n1·dt and
    /// h2 = n2·dt (n: how many ticks apart the samples are): the first
    /// difference (q − q1)/h1 and the second 2((q − q1)/h1 − (q1 − q2)/h2)/(h1 + h2),
    /// which are the uniform ones when n1 = n2 = 1. Differencing a skipped
    /// period as if it were one gave a q̈ input too large by n1² (and a
    /// bridged state one of order q̇/dt), which the network learnt from
    /// until it diverged (seen in a loaded realtime run).
    #[inline]
    fn input(&self, q: &Vector2<f64>, seq: u64, dt: f64) -> SVector<f64, 6> {
        let (n1, n2) = (
            seq.wrapping_sub(self.seq1),
            self.seq1.wrapping_sub(self.seq2),
        );
        let (d1, d2) = if n1 == 1 && n2 == 1 {
            (
                (q - self.q1) / dt,
                (q - self.q1 * 2.0 + self.q2) / (dt * dt),
            )
        } else {
            let (h1, h2) = (n1 as f64 * dt, n2 as f64 * dt);
            let v1 = (q - self.q1) / h1;
            let v2 = (self.q1 - self.q2) / h2;
            (v1, (v1 - v2) * (2.0 / (h1 + h2)))
        };
        SVector::<f64, 6>::from([q[0], q[1], d1[0], d1[1], d2[0], d2[1]])
    }

    /// The delay line as if the arm had been moving at its current velocity
    /// up to the measurement `i.seq` (at rest: q(t−1) = q(t−2) = q(t)): no
    /// jump in the inputs.
    fn seed_delay_line(&mut self, i: &ControlInput) {
        self.q1 = i.q - i.qd * i.dt;
        self.q2 = i.q - i.qd * (2.0 * i.dt);
        self.seq1 = i.seq.wrapping_sub(1);
        self.seq2 = i.seq.wrapping_sub(2);
    }

    /// This tick's network input, moving the delay line on by one sample.
    /// A tick on the measurement already used (a bridged state) brings no
    /// new sample and reuses the last input; a measurement older than the
    /// last (a restarted plant's new run of numbers) starts the line afresh.
    #[inline]
    fn next_input(&mut self, i: &ControlInput) -> SVector<f64, 6> {
        if i.seq == self.seq1 {
            return self.last_x;
        }
        if i.seq.wrapping_sub(self.seq1) > u32::MAX as u64 {
            self.seed_delay_line(i);
        }
        let x = self.input(&i.q, i.seq, i.dt);
        self.q2 = self.q1;
        self.q1 = i.q;
        self.seq2 = self.seq1;
        self.seq1 = i.seq;
        self.last_x = x;
        x
    }

    /// The network (for inspection and tests).
    pub fn net(&self) -> &Mlp<6, HIDDEN, 2> {
        &self.net
    }
}

impl Controller for NnFeedback {
    fn name(&self) -> &'static str {
        NAME
    }

    fn write_state(&self, out: &mut [f64]) -> usize {
        self.net.write_state(out)
    }
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        self.net.read_state(v)
    }
    fn activate(&mut self, i: &ControlInput) {
        self.seed_delay_line(i);
        self.have_last = false;
        self.net.clear_momentum();
    }
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        if self.have_last {
            let u = training_signal(i, &self.kp, &self.kv);
            self.net
                .train(&self.last, &u, self.eta, self.alpha, self.eta_out_bias);
            self.project_accel_gain();
            self.net.check(self.bound)?;
        }
        let x = self.next_input(i);
        self.last = self.net.forward(&x);
        self.have_last = true;
        let tp = t_prime(i, &self.kp, &self.kv);
        finite_or_err(self.model.inertia(&i.q) * (tp + self.last.y) + self.model.h_vec(&i.q, &i.qd))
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
    fn seeded_delay_line_gives_a_kick_free_first_input() {
        let c = ctx();
        let mut law = NnFeedback::new(&NnFeedbackParams::default(), &c);
        let i = ControlInput {
            t: 3.0,
            dt: c.dt,
            q: Vector2::new(0.3, -0.2),
            qd: Vector2::new(0.5, -0.4),
            ..Default::default()
        };
        law.activate(&i);
        let x = law.input(&i.q, i.seq, i.dt);
        assert!(
            (x[2] - 0.5).abs() < 1e-9 && (x[3] + 0.4).abs() < 1e-9,
            "{x:?}"
        );
        assert!(x[4].abs() < 1e-6 && x[5].abs() < 1e-6, "{x:?}");
    }

    /// A realtime loop under load bridges late states (the same measurement
    /// on two ticks) and skips periods (a jump in the measurement numbers).
    /// The network's difference inputs must still be the motion's velocity
    /// and acceleration, not q̇/dt or n²·q̈ (they were, and the law diverged).
    #[test]
    fn the_difference_inputs_follow_the_motion_through_bridged_and_skipped_samples() {
        let c = ctx();
        let mut law = NnFeedback::new(&NnFeedbackParams::default(), &c);
        let (a, w) = (0.5, 2.0);
        let at = |seq: u64| {
            let t = seq as f64 * c.dt;
            ControlInput {
                t,
                seq,
                dt: c.dt,
                q: Vector2::new(a * (w * t).sin(), -a * (w * t).cos()),
                qd: Vector2::new(a * w * (w * t).cos(), a * w * (w * t).sin()),
                ..Default::default()
            }
        };
        law.activate(&at(100));
        // measurements: consecutive (past the seeded line's two samples,
        // which assume no acceleration), then repeated (bridged), then 3 and
        // 5 periods apart (skipped), then consecutive again
        for seq in 101..103 {
            law.next_input(&at(seq));
        }
        let seqs = [103, 104, 104, 104, 107, 112, 113, 114, 114, 117, 118];
        let mut worst = [0.0f64; 2];
        for &seq in &seqs {
            let i = at(seq);
            let x = law.next_input(&i);
            let t = seq as f64 * c.dt;
            let qd = [a * w * (w * t).cos(), a * w * (w * t).sin()];
            let qdd = [-a * w * w * (w * t).sin(), a * w * w * (w * t).cos()];
            for j in 0..2 {
                // the differences lag the motion by about half their span
                // (at most 5 periods here): q̇ within 5·dt·|q̈|, q̈ within
                // 10·dt·|q⃛| plus the rounding of q differences over dt²
                worst[0] = worst[0].max((x[2 + j] - qd[j]).abs());
                worst[1] = worst[1].max((x[4 + j] - qdd[j]).abs());
            }
        }
        assert!(
            worst[0] < 5.0 * c.dt * a * w * w,
            "q̇ input off by {}",
            worst[0]
        );
        assert!(worst[1] < 0.05, "q̈ input off by {} rad/s²", worst[1]);
    }

    /// Seed 16 of the envelope (issue 11; 8 of its 20 seeds diverge without
    /// the projection): the loop through the network's own q̈ input turns
    /// unstable at t ≈ 9.2 s (the
    /// torque alternates sign tick by tick, the weights run away, the guard
    /// trips); with it the law tracks to the end and the gain never exceeds
    /// its bound.
    #[test]
    fn the_gain_projection_keeps_the_law_alive_on_a_fast_trajectory_where_plain_eq35_diverges() {
        use crate::closed_loop::{run, RunSpec};
        let c = ctx();
        let traj = envelope::random_sines(16);
        let go = |gain_max: f64| {
            let mut law = NnFeedback::new(&NnFeedbackParams::default(), &c);
            law.accel_gain_max = gain_max;
            let spec = RunSpec {
                plant_model: c.true_model,
                q0: Vector2::zeros(),
                qd0: Vector2::zeros(),
                dt: c.dt,
                substeps: 10,
                ticks: 20_000,
                residual_from: 15_000,
                trajectory: traj.build().unwrap(),
                record_series: false,
            };
            let r = run(&mut law, &spec);
            (r, law.projections, law.accel_gain(&law.last))
        };
        let (plain, _, _) = go(f64::INFINITY);
        assert!(
            matches!(plain.error, Some((_, LawError::Diverged))),
            "no divergence to guard against: {:?}",
            plain.error
        );
        let (r, hits, gain) = go(NnFeedbackParams::default().accel_gain_max);
        assert!(r.error.is_none(), "{:?}", r.error);
        assert!(hits > 0 && gain <= 0.5 * (1.0 + 1e-9), "{hits} {gain}");
        let res = r.metrics.residual();
        assert!(res[0] < 1e-7 && res[1] < 1e-7, "{res:?}");
    }

    #[test]
    fn weights_past_their_bound_trip_the_divergence_guard() {
        // Learning rates the bound admits can still diverge (nn-nonmodel does,
        // below it); the guard catches that.
        assert_weight_guard_trips(NAME);
    }

    #[test]
    fn a_learning_rate_beyond_the_lms_bound_is_refused_naming_the_bound() {
        assert_eta_refused(NAME, 5.0, "0.2727");
    }

    #[test]
    fn bad_parameters_are_rejected_with_their_key() {
        assert_rejected(NAME, "eta", 0.0.into());
        assert_rejected(NAME, "alpha", (-0.5).into());
        assert_rejected(NAME, "scale_qdd", (-2.0).into());
        assert_rejected(NAME, "weight_bound", f64::INFINITY.into());
        assert_rejected(NAME, "seed", (-3).into());
        assert_rejected(NAME, "hidden", 12.into());
    }
}
