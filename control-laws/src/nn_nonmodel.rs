//! `nn-nonmodel`: non-model-based neural control (section 3, Fig 3's inputs):
//! a PD loop plus a network trained by feedback-error learning.
//!
//! τ = τ_pd + φ,  τ_pd = J_d (K_p e + K_v ė) [+ G(q)],  φ = diag(c) NN(q, q̇, q̈_d, e, ė)
//! (10-10-2, tanh hidden). τ_pd uses the nominal model only (the diagonal of
//! the nominal J(0); `gravity = true` adds the nominal G(q)): the true model
//! is for `pd` and `ct-exact` alone. The default is a plain PD and the network
//! learns gravity with the rest. The network is
//! trained online with the PD's servo torque J_d(K_p e + K_v ė) as its error
//! signal (Kawato's feedback-error learning): eq 35 with u replaced by that
//! torque, so the network takes over what the feedback loop has to supply.
//! Weights can be pretrained offline ([`pretrain`]), saved ([`save_weights`]) and
//! loaded through `weights_file`.

use std::path::Path;

use arm_model::ArmModel;
use nalgebra::{Matrix2, SVector, Vector2};
use serde::{Deserialize, Serialize};

use crate::mlp::{Mlp, MlpWeights, Pass};
use crate::nn_common::{validate_scale, validate_training};
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "nn-nonmodel";
pub const INPUTS: usize = 10;
pub const HIDDEN: usize = 10;
/// Default projection radius: the weight norm nn-nonmodel reaches on the
/// trajectories it tracks well, with margin (docs/controllers.md).
pub const WEIGHT_MAX_DEFAULT: f64 = 400.0;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct NnNonmodelParams {
    /// Learning rate η of eq 35 (with the PD torque as the error signal).
    pub eta: f64,
    /// Momentum α of eq 35.
    pub alpha: f64,
    /// Multiplier of η for the output biases only.
    pub eta_out_bias: f64,
    /// Spread of the initial hidden-layer weights (uniform ±init_scale/√10).
    pub init_scale: f64,
    pub seed: u64,
    /// Input scales of q (1/rad), q̇ (s/rad), q̈_d (s²/rad), e (1/rad), ė (s/rad).
    pub scale_q: f64,
    pub scale_qd: f64,
    pub scale_qdd: f64,
    pub scale_e: f64,
    pub scale_ed: f64,
    /// Output scale c per joint, N·m: φ_j = c_j y_j.
    pub out_scale: [f64; 2],
    /// Divergence guard: weight norm above this → `Diverged`.
    pub weight_bound: f64,
    /// Radius of the weight-norm projection: after every eq-35 step the whole
    /// weight vector is put back on the ball ‖w‖ ≤ weight_max (docs/controllers.md,
    /// "nn-nonmodel's weight-norm projection"). Below `weight_bound`, so the
    /// learning law cannot drift into the divergence guard.
    pub weight_max: f64,
    /// σ of the σ-modification (leakage, Ioannou): every step also moves the
    /// weights by −η σ w, so that a persistent training signal cannot make
    /// them drift (docs/controllers.md, "nn-nonmodel: a learning law that
    /// cannot drift").
    pub leakage: f64,
    /// Add the nominal gravity G(q) (no payload) to the PD; false = plain PD.
    pub gravity: bool,
    /// Keep learning online (false: the loaded/initial weights stay fixed).
    pub online: bool,
    /// Weights to start from (written by [`save_weights`]); empty = seeded init.
    pub weights_file: String,
}

impl Default for NnNonmodelParams {
    fn default() -> Self {
        Self {
            eta: 0.002,
            alpha: 0.5,
            eta_out_bias: 1.0,
            init_scale: 1.0,
            seed: 1,
            scale_q: 2.0,
            scale_qd: 1.0,
            scale_qdd: 0.5,
            scale_e: 20.0,
            scale_ed: 5.0,
            out_scale: [1.0, 1.0],
            weight_bound: 1e3,
            weight_max: WEIGHT_MAX_DEFAULT,
            leakage: 0.01,
            gravity: false,
            online: true,
            weights_file: String::new(),
        }
    }
}

impl NnNonmodelParams {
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
        for (k, v) in [
            ("scale_q", self.scale_q),
            ("scale_qd", self.scale_qd),
            ("scale_qdd", self.scale_qdd),
            ("scale_e", self.scale_e),
            ("scale_ed", self.scale_ed),
        ] {
            validate_scale(NAME, k, v)?;
        }
        if !(self.leakage.is_finite() && self.leakage >= 0.0 && self.eta * self.leakage < 1.0) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.leakage"),
                self.leakage,
                format!(
                    "leakage sigma must be finite, >= 0 and eta * sigma below 1 (eta = {})",
                    self.eta
                ),
            ));
        }
        // inf: no projection (plain eq 35, as in the paper)
        if !(self.weight_max > 0.0
            && (self.weight_max < self.weight_bound || self.weight_max == f64::INFINITY))
        {
            return Err(ConfigError::new(
                format!("laws.{NAME}.weight_max"),
                self.weight_max,
                format!(
                    "projection radius must be > 0 and below weight_bound = {} (or inf: no projection)",
                    self.weight_bound
                ),
            ));
        }
        if !self.out_scale.iter().all(|c| c.is_finite() && *c > 0.0) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.out_scale"),
                format!("{:?}", self.out_scale),
                "output scales must be finite and > 0",
            ));
        }
        Ok(())
    }
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "PD (+ gravity) plus a 10-10-2 network on (q, q̇, q̈_d, e, ė) trained by feedback-error learning",
    param_docs: &[
        ("eta", "learning rate η of eq 35, error signal = PD servo torque"),
        ("alpha", "momentum α of eq 35, in [0, 1)"),
        ("eta_out_bias", "multiplier of η for the output-layer biases (1 = plain eq 35)"),
        ("init_scale", "hidden-layer initial weights uniform in ±init_scale/√10; output layer starts at 0"),
        ("seed", "seed of the splitmix64 initialisation"),
        ("scale_q", "input scale of q, 1/rad"),
        ("scale_qd", "input scale of q̇, s/rad"),
        ("scale_qdd", "input scale of q̈_d, s²/rad"),
        ("scale_e", "input scale of e, 1/rad"),
        ("scale_ed", "input scale of ė, s/rad"),
        ("out_scale", "output scale per joint, N·m (φ_j = c_j y_j)"),
        ("weight_bound", "divergence guard: weight norm above this → Diverged"),
        ("leakage", "sigma-modification: every step also moves the weights by -eta*sigma*w (0 = plain eq 35)"),
        ("weight_max", "weight-norm projection radius (< weight_bound; inf = none): after every update ‖w‖ is put back to ≤ weight_max"),
        ("gravity", "add the nominal G(q) (no payload) to the PD (false: plain PD, the network learns gravity)"),
        ("online", "keep learning online (false: weights fixed)"),
        ("weights_file", "TOML file of weights written by save_weights (empty: seeded init)"),
    ],
    defaults: defaults_of::<NnNonmodelParams>,
    build: |t, ctx| {
        let p: NnNonmodelParams = parse_params(NAME, t)?;
        p.validate()?;
        Ok(Box::new(NnNonmodel::new(&p, ctx)?))
    },
};

pub struct NnNonmodel {
    model: ArmModel,
    j_d: Matrix2<f64>,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    net: Mlp<INPUTS, HIDDEN, 2>,
    last: Pass<INPUTS, HIDDEN, 2>,
    out_scale: Vector2<f64>,
    eta: f64,
    alpha: f64,
    eta_out_bias: f64,
    bound: f64,
    weight_max: f64,
    leakage: f64,
    gravity: bool,
    online: bool,
    /// Ticks on which the weight-norm projection acted (diagnostics, tests).
    pub(crate) projections: u64,
}

impl NnNonmodel {
    pub fn new(p: &NnNonmodelParams, ctx: &LawContext) -> Result<Self, ConfigError> {
        let s = SVector::<f64, INPUTS>::from([
            p.scale_q,
            p.scale_q,
            p.scale_qd,
            p.scale_qd,
            p.scale_qdd,
            p.scale_qdd,
            p.scale_e,
            p.scale_e,
            p.scale_ed,
            p.scale_ed,
        ]);
        let mut net = Mlp::new(p.seed, p.init_scale, s);
        if !p.weights_file.is_empty() {
            let key = format!("laws.{NAME}.weights_file");
            // the key's value is the path: the reason need not repeat it
            let w = load_weights(Path::new(&p.weights_file))
                .map_err(|e| ConfigError::new(key.clone(), &p.weights_file, e.kind.to_string()))?;
            net.set_weights(&w)
                .map_err(|e| ConfigError::new(key, &p.weights_file, e.to_string()))?;
        }
        // Only the nominal model (no payload, no friction): the true one is for
        // `pd` and `ct-exact` alone.
        let j0 = ctx.nominal.inertia(&Vector2::zeros());
        Ok(Self {
            model: ctx.nominal,
            j_d: Matrix2::from_diagonal(&j0.diagonal()),
            kp: ctx.kp,
            kv: ctx.kv,
            net,
            last: Pass::default(),
            out_scale: Vector2::from(p.out_scale),
            eta: p.eta,
            alpha: p.alpha,
            eta_out_bias: p.eta_out_bias,
            bound: p.weight_bound,
            weight_max: p.weight_max,
            leakage: p.leakage,
            gravity: p.gravity,
            online: p.online,
            projections: 0,
        })
    }

    /// The learned weights (allocates: not for the control thread).
    pub fn weights(&self) -> MlpWeights {
        self.net.weights()
    }

    /// The network (for inspection and tests).
    pub fn net(&self) -> &Mlp<INPUTS, HIDDEN, 2> {
        &self.net
    }
}

impl Controller for NnNonmodel {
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
        self.net.clear_momentum();
    }
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let (e, ed) = (i.e(), i.ed());
        let x = SVector::<f64, INPUTS>::from([
            i.q[0], i.q[1], i.qd[0], i.qd[1], i.qdd_d[0], i.qdd_d[1], e[0], e[1], ed[0], ed[1],
        ]);
        self.last = self.net.forward(&x);
        let phi = self.out_scale.component_mul(&self.last.y);
        let servo = self.j_d * (self.kp.component_mul(&e) + self.kv.component_mul(&ed));
        let mut tau = servo + phi;
        if self.gravity {
            tau += self.model.gravity(&i.q);
        }
        if self.online {
            // feedback-error learning: the servo torque is the network's error;
            // ∂φ/∂y = diag(c), so the output-side signal is c ∘ τ_servo
            let g = self.out_scale.component_mul(&servo);
            self.net
                .train(&self.last, &g, self.eta, self.alpha, self.eta_out_bias);
            // σ-modification: the leak pulls w toward 0, which bounds it
            // whenever the training signal is bounded; the projection is the
            // hard backstop below the divergence guard.
            if self.leakage > 0.0 {
                self.net.scale(1.0 - self.eta * self.leakage);
            }
            if self.net.project_ball(self.weight_max) {
                self.projections += 1;
            }
            self.net.check(self.bound)?;
        }
        finite_or_err(tau)
    }
}

/// Writes weights as TOML.
pub fn save_weights(path: &Path, w: &MlpWeights) -> std::io::Result<()> {
    let text = toml::to_string(w).map_err(std::io::Error::other)?;
    std::fs::write(path, text)
}

/// A weights file that could not be loaded ([`load_weights`]), naming it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", .path.display())]
pub struct WeightsFileError {
    pub path: std::path::PathBuf,
    pub kind: WeightsFileErrorKind,
}

/// What was wrong with a weights file.
#[derive(Debug, thiserror::Error)]
pub enum WeightsFileErrorKind {
    /// The file could not be read (missing, a directory, no permission).
    #[error("cannot read: {0}")]
    Read(#[source] std::io::Error),
    /// The file is not the TOML that [`save_weights`] writes.
    #[error("not a weights file: {0}")]
    Parse(#[source] toml::de::Error),
}

/// Reads weights written by [`save_weights`].
pub fn load_weights(path: &Path) -> Result<MlpWeights, WeightsFileError> {
    let fail = |kind| WeightsFileError {
        path: path.to_path_buf(),
        kind,
    };
    let text = std::fs::read_to_string(path).map_err(|e| fail(WeightsFileErrorKind::Read(e)))?;
    toml::from_str(&text).map_err(|e| fail(WeightsFileErrorKind::Parse(e)))
}

/// Why offline pretraining ([`pretrain`]) produced no weights.
#[derive(Debug, thiserror::Error)]
pub enum PretrainError {
    /// The law's parameters (or its starting weights file) were refused.
    #[error(transparent)]
    Params(#[from] ConfigError),
    /// The training trajectory could not be built.
    #[error(transparent)]
    Trajectory(#[from] trajectory::TrajectoryError),
    /// The law failed during the run (diverged, non-finite output).
    #[error("pretraining failed at tick {tick}: {error}")]
    Failed { tick: u64, error: LawError },
}

/// Offline pretraining: runs the law (online learning on) on the in-process
/// runner for `seconds` on `traj` from rest at q = 0 and returns the learned
/// weights. `params.weights_file` may name a starting point.
pub fn pretrain(
    params: &NnNonmodelParams,
    ctx: &LawContext,
    traj: &trajectory::TrajectorySpec,
    seconds: f64,
) -> Result<MlpWeights, PretrainError> {
    let mut p = params.clone();
    p.online = true;
    p.validate()?;
    let mut law = NnNonmodel::new(&p, ctx)?;
    let ticks = (seconds / ctx.dt).round() as u64;
    let spec = crate::closed_loop::RunSpec {
        plant_model: ctx.true_model,
        q0: Vector2::zeros(),
        qd0: Vector2::zeros(),
        dt: ctx.dt,
        substeps: 10,
        ticks,
        residual_from: ticks,
        trajectory: traj.build()?,
        record_series: false,
    };
    let r = crate::closed_loop::run(&mut law, &spec);
    if let Some((tick, error)) = r.error {
        return Err(PretrainError::Failed { tick, error });
    }
    Ok(law.weights())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::*;
    use trajectory::TrajectorySpec;

    fn weights_path(tag: &str) -> std::path::PathBuf {
        std::env::temp_dir().join(format!("nn-nonmodel-{tag}-{}.toml", std::process::id()))
    }

    #[test]
    fn residual_shrinks_as_the_network_learns() {
        let (early, late) = early_and_late_residuals(NAME);
        for j in 0..2 {
            // the first 5 s already include most of the learning: a factor 10
            assert!(
                late[j] * 10.0 < early[j],
                "joint {j}: 0-5 s {early:?}, 15-20 s {late:?}"
            );
        }
    }

    #[test]
    fn residuals_are_100x_below_pd_on_the_paper_and_two_untuned_trajectories() {
        let none = toml::Table::new();
        for (tn, tr) in three_trajectories() {
            let pd = run_law_with("pd", &none, 20.0, tr.clone());
            let r = run_law_with(NAME, &none, 20.0, tr);
            for j in 0..2 {
                assert!(
                    r.residual[j] * 100.0 < pd.residual[j],
                    "{tn}: residual{} {:e} vs pd {:e}",
                    j + 1,
                    r.residual[j],
                    pd.residual[j]
                );
            }
        }
    }

    #[test]
    fn pretrain_save_load_round_trip_reproduces_the_weights_and_tracks_better() {
        let c = ctx();
        let p = NnNonmodelParams::default();
        let w = pretrain(&p, &c, &TrajectorySpec::paper(), 20.0).unwrap();
        let path = weights_path("roundtrip");
        save_weights(&path, &w).unwrap();
        assert_eq!(load_weights(&path).unwrap(), w);
        // the law built from the file starts with exactly those weights
        let mut t = toml::Table::new();
        t.insert(
            "weights_file".into(),
            path.to_string_lossy().into_owned().into(),
        );
        let loaded = NnNonmodel::new(&parse_params(NAME, &t).unwrap(), &c).unwrap();
        assert_eq!(loaded.weights(), w);
        // and tracks better from the start than a fresh network
        let fresh = run_law_with(NAME, &toml::Table::new(), 20.0, TrajectorySpec::paper());
        let pre = run_law_with(NAME, &t, 20.0, TrajectorySpec::paper());
        std::fs::remove_file(&path).ok();
        for j in 0..2 {
            assert!(
                pre.i[j] < fresh.i[j],
                "pretrained {pre:?} vs fresh {fresh:?}"
            );
        }
    }

    #[test]
    fn a_missing_or_mismatched_weights_file_is_a_config_error() {
        let mut t = toml::Table::new();
        t.insert("weights_file".into(), "/nonexistent/weights.toml".into());
        let e = crate::build(NAME, &t, &ctx())
            .err()
            .expect("accepted a missing file");
        assert_eq!(e.key, format!("laws.{NAME}.weights_file"));
        assert_eq!(e.value, "/nonexistent/weights.toml");
        assert!(e.reason.starts_with("cannot read: "), "{e}");
        let path = weights_path("mismatch");
        let small = crate::mlp::Mlp::<3, 4, 2>::new(1, 1.0, SVector::from([1.0; 3])).weights();
        save_weights(&path, &small).unwrap();
        t.insert(
            "weights_file".into(),
            path.to_string_lossy().into_owned().into(),
        );
        let e = crate::build(NAME, &t, &ctx())
            .err()
            .expect("accepted a 3-4-2 file");
        std::fs::remove_file(&path).ok();
        assert_eq!(e.key, format!("laws.{NAME}.weights_file"));
        assert!(e.reason.contains("10-10-2"), "{e}");
    }

    #[test]
    fn load_weights_names_the_file_and_tells_unreadable_from_malformed() {
        let missing = Path::new("/nonexistent/weights.toml");
        let e = load_weights(missing).unwrap_err();
        assert!(matches!(e.kind, WeightsFileErrorKind::Read(_)), "{e}");
        assert!(
            e.to_string()
                .starts_with("/nonexistent/weights.toml: cannot read: "),
            "{e}"
        );
        let path = weights_path("garbage");
        std::fs::write(&path, "inputs = \"ten\"\n").unwrap();
        let e = load_weights(&path).unwrap_err();
        std::fs::remove_file(&path).ok();
        assert!(matches!(e.kind, WeightsFileErrorKind::Parse(_)), "{e}");
        assert!(
            e.to_string()
                .contains(&format!("{}: not a weights file: ", path.display())),
            "{e}"
        );
    }

    #[test]
    fn pretraining_that_diverges_names_the_tick() {
        let p = NnNonmodelParams {
            eta: 0.05,
            leakage: 0.0,
            weight_max: f64::INFINITY,
            ..Default::default()
        };
        let e = pretrain(&p, &ctx(), &TrajectorySpec::paper(), 5.0).unwrap_err();
        assert!(
            matches!(
                e,
                PretrainError::Failed {
                    error: LawError::Diverged,
                    ..
                }
            ),
            "{e}"
        );
        assert!(
            e.to_string().starts_with("pretraining failed at tick "),
            "{e}"
        );
        let bad = NnNonmodelParams {
            eta: -1.0,
            ..Default::default()
        };
        let e = pretrain(&bad, &ctx(), &TrajectorySpec::paper(), 1.0).unwrap_err();
        assert!(
            matches!(&e, PretrainError::Params(c) if c.key == "laws.nn-nonmodel.eta"),
            "{e}"
        );
    }

    /// Eq 35 as the paper has it: no leak, no projection.
    fn plain_eq35() -> toml::Table {
        let mut t = toml::Table::new();
        t.insert("leakage".into(), 0.0.into());
        t.insert("weight_max".into(), f64::INFINITY.into());
        t
    }

    #[test]
    fn too_large_a_learning_rate_trips_the_divergence_guard() {
        let mut t = plain_eq35();
        t.insert("eta".into(), 0.05.into());
        let r = run_raw(NAME, &t, 5.0, TrajectorySpec::paper());
        assert!(
            matches!(r.error, Some((_, LawError::Diverged))),
            "{:?}",
            r.error
        );
    }

    /// Envelope seed 10 is the fastest of the campaign's 20 (|q̇_d| up to
    /// 2.7 rad/s): with plain eq 35 the weights drift and trip the guard after
    /// 97 s; with the σ-modification the law runs 120 s, its weights stay
    /// small and its residuals stay far below pd's.
    #[test]
    fn the_leakage_keeps_the_weights_bounded_where_plain_eq35_drifts_into_the_guard() {
        let traj = TrajectorySpec::random(10);
        let r = run_raw(NAME, &plain_eq35(), 120.0, traj.clone());
        assert!(
            matches!(r.error, Some((k, LawError::Diverged)) if k > 20_000),
            "plain eq 35 on seed 10: {:?}",
            r.error
        );

        let c = ctx();
        let mut law = NnNonmodel::new(&NnNonmodelParams::default(), &c).unwrap();
        let ticks = 120_000;
        let spec = crate::closed_loop::RunSpec {
            plant_model: c.true_model,
            q0: Vector2::zeros(),
            qd0: Vector2::zeros(),
            dt: c.dt,
            substeps: 10,
            ticks,
            residual_from: ticks - 5000,
            trajectory: traj.clone().build().unwrap(),
            record_series: false,
        };
        let r = crate::closed_loop::run(&mut law, &spec);
        assert!(r.error.is_none(), "{:?}", r.error);
        let pd = run_law_with("pd", &toml::Table::new(), 120.0, traj);
        let res = r.metrics.residual();
        for (j, (law_res, pd_res)) in res.iter().zip(pd.residual).enumerate() {
            assert!(
                law_res * 100.0 < pd_res,
                "joint {}: {law_res:e} vs pd {pd_res:e}",
                j + 1
            );
        }
        // the leak brought the weights back well inside the ball (the
        // projection touched only the early transient here)
        assert!(
            law.net().weight_norm() < 0.25 * WEIGHT_MAX_DEFAULT,
            "{}",
            law.net().weight_norm()
        );
    }

    #[test]
    fn the_projection_is_a_hard_bound_on_the_weight_norm() {
        // no leak and a learning rate far too large for the data: the
        // weights stay on the ball, never beyond it
        let mut t = toml::Table::new();
        t.insert("leakage".into(), 0.0.into());
        t.insert("weight_max".into(), 50.0.into());
        let c = ctx();
        let p: NnNonmodelParams = crate::spec::parse_params(NAME, &t).unwrap();
        let mut law = NnNonmodel::new(&p, &c).unwrap();
        let spec = crate::closed_loop::RunSpec {
            plant_model: c.true_model,
            q0: Vector2::zeros(),
            qd0: Vector2::zeros(),
            dt: c.dt,
            substeps: 10,
            ticks: 120_000,
            residual_from: 115_000,
            trajectory: TrajectorySpec::random(10).build().unwrap(),
            record_series: false,
        };
        let r = crate::closed_loop::run(&mut law, &spec);
        assert!(r.error.is_none(), "{:?}", r.error);
        assert!(law.projections > 0);
        assert!(law.net().weight_norm() <= 50.0 * (1.0 + 1e-12));
    }

    #[test]
    fn bad_parameters_are_rejected_with_their_key() {
        assert_rejected(NAME, "leakage", (-0.1).into());
        assert_rejected(NAME, "weight_max", 1e3.into());
        assert_rejected(NAME, "weight_max", f64::NAN.into());
        assert_rejected(NAME, "weight_max", 0.0.into());
        assert_rejected(NAME, "eta", (-1.0).into());
        assert_rejected(NAME, "alpha", 1.0.into());
        assert_rejected(NAME, "scale_e", 0.0.into());
        assert_rejected(NAME, "scale_ed", (-1.0).into());
        assert_rejected(
            NAME,
            "out_scale",
            toml::Value::Array(vec![1.0.into(), 0.0.into()]),
        );
        assert_rejected(NAME, "weight_bound", f64::NAN.into());
        assert_rejected(NAME, "gravity", "yes".into());
        assert_rejected(NAME, "hidden", 20.into());
    }
}
