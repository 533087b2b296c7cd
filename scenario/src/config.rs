use std::path::{Path, PathBuf};

use arm_model::{ArmModel, ArmParams};
use control_laws::closed_loop::{RunResult, RunSpec};
use control_laws::control_core::{CoreConfig, QddSource};
pub use control_laws::control_core::{SafetyCfg, DEFAULT_GRACE_MS, DEFAULT_LATCH_MS};
use control_laws::LawContext;
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use trajectory::{Trajectory, TrajectorySpec};

use crate::errors::{ConfigFileError, ConfigFileErrorKind, GainBoundError, InvalidConfig};

/// The canonical scenario, compiled in: what every process uses without `--config`.
pub const CANONICAL_TOML: &str = include_str!("../../config/canonical.toml");

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioConfig {
    /// The plant's true arm.
    pub plant: ArmParams,
    /// The controllers' nominal model.
    pub nominal: ArmParams,
    #[serde(default)]
    pub initial: Initial,
    pub gains: Gains,
    pub timing: Timing,
    pub trajectory: TrajectorySpec,
    #[serde(default)]
    pub controller: ControllerCfg,
    #[serde(default)]
    pub plant_sim: PlantSimCfg,
    #[serde(default)]
    pub trajectory_gen: TrajectoryGenCfg,
    #[serde(default)]
    pub safety: SafetyCfg,
    /// `[laws.<name>]` parameter tables.
    #[serde(default)]
    pub laws: toml::Table,
    /// `[[events]]`: scheduled changes of the true arm (plant only).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub events: Vec<crate::WorldEvent>,
    /// `[sensor]`: noise, quantisation and delay of what the plant publishes.
    #[serde(default)]
    pub sensor: crate::SensorCfg,
    /// `[actuator]`: saturation and delay of what the plant applies.
    #[serde(default)]
    pub actuator: crate::ActuatorCfg,
}

#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Initial {
    pub q: [f64; 2],
    pub qd: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Gains {
    pub kp: [f64; 2],
    pub kv: [f64; 2],
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Timing {
    pub rate_hz: f64,
    pub substeps: u32,
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerCfg {
    pub law: String,
    pub residual_window_s: f64,
    pub phase_offset: f64,
    /// Cut-off of the core's q̈ estimate, Hz, used when `[sensor]` measures
    /// no q̈ (a robot sensor without an accelerometer): the laws then get
    /// the filtered backward difference of the measured q̇, delayed by
    /// 0.9 ms at the default 200 Hz and 1 kHz (`QddEstimator::delay_s`),
    /// and never the message's.
    pub qdd_cutoff_hz: f64,
}

impl Default for ControllerCfg {
    fn default() -> Self {
        Self {
            law: "ct-nominal".into(),
            residual_window_s: 5.0,
            phase_offset: 0.25,
            qdd_cutoff_hz: control_laws::control_core::DEFAULT_QDD_CUTOFF_HZ,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantSimCfg {
    /// A gap in the torque stream shorter than this is bridged without remark
    /// (the last command is held, the gap counted), ms.
    pub command_grace_ms: f64,
    /// No fresh torque for this long (and for at least three of the plant's own
    /// on-time periods): the plant enters its safe state, ms.
    pub command_latch_ms: f64,
    /// Torque in the safe state: −brake_damping·q̇ per joint, N·m·s/rad
    /// (0 = pure zero torque).
    pub brake_damping: f64,
    /// Joint position limits, rad: leaving [q_min, q_max] latches the safe state.
    pub q_min: [f64; 2],
    pub q_max: [f64; 2],
    /// Joint speed limit, rad/s: |q̇| above it latches the safe state.
    pub qd_max: [f64; 2],
}

impl Default for PlantSimCfg {
    fn default() -> Self {
        let pi = core::f64::consts::PI;
        Self {
            command_grace_ms: DEFAULT_GRACE_MS,
            command_latch_ms: DEFAULT_LATCH_MS,
            brake_damping: 0.0,
            q_min: [-pi, -pi],
            q_max: [pi, pi],
            qd_max: [10.0, 10.0],
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrajectoryGenCfg {
    pub lead_ticks: u32,
    pub batch_ticks: u32,
}

impl Default for TrajectoryGenCfg {
    fn default() -> Self {
        Self {
            lead_ticks: 50,
            batch_ticks: 10,
        }
    }
}

/// The error dynamics ë = −K_v ė − K_p e under a zero-order hold of period
/// dt are x_{k+1} = A_d x_k with trace 2 − K_p dt²/2 − K_v dt and determinant
/// 1 − K_v dt + K_p dt²/2. Jury's test on z² − tr z + det gives the two
/// conditions below (the third, K_p dt² > 0, always holds).
pub fn discrete_error_dynamics_stable(kp: f64, kv: f64, dt: f64) -> Result<(), GainBoundError> {
    if kv * dt >= 2.0 {
        return Err(GainBoundError::KvDt { kv_dt: kv * dt });
    }
    if kp * dt >= 2.0 * kv {
        return Err(GainBoundError::KpDt {
            kp_dt: kp * dt,
            two_kv: 2.0 * kv,
        });
    }
    Ok(())
}

/// A watchdog's two levels: `grace` > 0 and `latch` >= `grace`, both finite.
fn check_watchdog(key: &str, grace_ms: f64, latch_ms: f64) -> Result<(), InvalidConfig> {
    if !(grace_ms.is_finite() && grace_ms > 0.0) {
        return Err(InvalidConfig::value(
            format!("{key}_grace_ms"),
            grace_ms,
            "must be > 0",
        ));
    }
    if !(latch_ms.is_finite() && latch_ms >= grace_ms && latch_ms <= 60_000.0) {
        return Err(InvalidConfig::value(
            format!("{key}_latch_ms"),
            latch_ms,
            format!("must be in [{key}_grace_ms = {grace_ms}, 60000]"),
        ));
    }
    Ok(())
}

/// Largest setpoint lead (must stay below the setpoint buffer of ipc-types).
pub const MAX_LEAD_TICKS: u32 = 200;

impl ScenarioConfig {
    /// Loads `path`, or the compiled-in canonical scenario when `None`, and
    /// validates every value (including building each configured law once).
    pub fn load(path: Option<&Path>) -> Result<Self, ConfigFileError> {
        let (file, text) = match path {
            None => ("<canonical>".to_string(), CANONICAL_TOML.to_string()),
            Some(p) => {
                let file = p.display().to_string();
                let text = std::fs::read_to_string(p).map_err(|e| ConfigFileError {
                    file: file.clone(),
                    kind: ConfigFileErrorKind::Read(e),
                })?;
                (file, text)
            }
        };
        Self::parse(&file, &text)
    }

    pub fn parse(file: &str, text: &str) -> Result<Self, ConfigFileError> {
        let fail = |kind: ConfigFileErrorKind| ConfigFileError {
            file: file.to_string(),
            kind,
        };
        let text = with_base(text).map_err(fail)?;
        let cfg: Self = toml::from_str(&text).map_err(|e| fail(ConfigFileErrorKind::Syntax(e)))?;
        cfg.validate().map_err(|e| fail(e.into()))?;
        Ok(cfg)
    }

    /// Every check that does not need the processes: the message names key and value.
    pub fn validate(&self) -> Result<(), InvalidConfig> {
        for (table, p) in [("plant", &self.plant), ("nominal", &self.nominal)] {
            p.validate()
                .map_err(|error| InvalidConfig::Arm { table, error })?;
        }
        let t = &self.timing;
        if !(t.rate_hz.is_finite() && t.rate_hz >= 1.0 && t.rate_hz <= 100_000.0) {
            return Err(InvalidConfig::value(
                "timing.rate_hz",
                t.rate_hz,
                "must be in [1, 100000]",
            ));
        }
        if !(1..=1000).contains(&t.substeps) {
            return Err(InvalidConfig::value(
                "timing.substeps",
                t.substeps,
                "must be in [1, 1000]",
            ));
        }
        for (name, g) in [("kp", self.gains.kp), ("kv", self.gains.kv)] {
            for (j, v) in g.iter().enumerate() {
                if !(v.is_finite() && *v > 0.0) {
                    return Err(InvalidConfig::value(
                        format!("gains.{name}[{j}]"),
                        v,
                        "must be > 0 (the error dynamics need positive-definite gains)",
                    ));
                }
            }
        }
        let dt = self.dt();
        for j in 0..2 {
            let (kp, kv) = (self.gains.kp[j], self.gains.kv[j]);
            if let Err(bound) = discrete_error_dynamics_stable(kp, kv, dt) {
                return Err(InvalidConfig::SampledGains {
                    joint: j,
                    kp,
                    kv,
                    rate_hz: t.rate_hz,
                    bound,
                });
            }
        }
        for (name, v) in [
            ("initial.q", self.initial.q),
            ("initial.qd", self.initial.qd),
        ] {
            if !v.iter().all(|x| x.is_finite()) {
                return Err(InvalidConfig::value(
                    name,
                    format!("{v:?}"),
                    "must be finite",
                ));
            }
        }
        let c = &self.controller;
        if !(c.residual_window_s.is_finite() && c.residual_window_s >= 0.0) {
            return Err(InvalidConfig::value(
                "controller.residual_window_s",
                c.residual_window_s,
                "must be >= 0",
            ));
        }
        let nyquist = self.timing.rate_hz / 2.0;
        if !(c.qdd_cutoff_hz.is_finite() && c.qdd_cutoff_hz > 0.0 && c.qdd_cutoff_hz <= nyquist) {
            return Err(InvalidConfig::value(
                "controller.qdd_cutoff_hz",
                c.qdd_cutoff_hz,
                format!("must be in (0, {nyquist}] Hz (half the rate)"),
            ));
        }
        if !(c.phase_offset.is_finite() && (0.0..1.0).contains(&c.phase_offset)) {
            return Err(InvalidConfig::value(
                "controller.phase_offset",
                c.phase_offset,
                "must be in [0, 1) of a period",
            ));
        }
        let ps = &self.plant_sim;
        check_watchdog(
            "plant_sim.command",
            ps.command_grace_ms,
            ps.command_latch_ms,
        )?;
        if !(ps.brake_damping.is_finite() && ps.brake_damping >= 0.0) {
            return Err(InvalidConfig::value(
                "plant_sim.brake_damping",
                ps.brake_damping,
                "must be >= 0 (a negative damping would push the arm)",
            ));
        }
        for j in 0..2 {
            let (lo, hi, v) = (ps.q_min[j], ps.q_max[j], ps.qd_max[j]);
            if !(lo.is_finite() && hi.is_finite() && lo < hi) {
                return Err(InvalidConfig::values(
                    [
                        (format!("plant_sim.q_min[{j}]"), lo.to_string()),
                        (format!("plant_sim.q_max[{j}]"), hi.to_string()),
                    ],
                    "must be finite with q_min < q_max",
                ));
            }
            if !(v.is_finite() && v > 0.0) {
                return Err(InvalidConfig::value(
                    format!("plant_sim.qd_max[{j}]"),
                    v,
                    "must be > 0",
                ));
            }
            if !(lo..=hi).contains(&self.initial.q[j]) || self.initial.qd[j].abs() > v {
                return Err(InvalidConfig::values(
                    [
                        (format!("initial.q[{j}]"), self.initial.q[j].to_string()),
                        (format!("initial.qd[{j}]"), self.initial.qd[j].to_string()),
                    ],
                    "outside the plant's limits (plant_sim.q_min/q_max/qd_max)",
                ));
            }
        }
        let tg = &self.trajectory_gen;
        if tg.lead_ticks == 0 || tg.lead_ticks > MAX_LEAD_TICKS {
            return Err(InvalidConfig::value(
                "trajectory_gen.lead_ticks",
                tg.lead_ticks,
                format!("must be in [1, {MAX_LEAD_TICKS}]"),
            ));
        }
        if tg.batch_ticks == 0 || tg.batch_ticks > tg.lead_ticks {
            return Err(InvalidConfig::value(
                "trajectory_gen.batch_ticks",
                tg.batch_ticks,
                format!("must be in [1, lead_ticks = {}]", tg.lead_ticks),
            ));
        }
        self.validate_safety()?;
        crate::world::validate(self)?;
        self.trajectory.build()?;
        control_laws::find(&c.law).ok_or_else(|| {
            InvalidConfig::value(
                "controller.law",
                format!("{:?}", c.law),
                format!("unknown law; known: {}", law_names().join(", ")),
            )
        })?;
        let ctx = self.law_context();
        for (name, params) in &self.laws {
            let table = params.as_table().ok_or_else(|| InvalidConfig::NotATable {
                name: name.clone(),
                got: params.to_string(),
            })?;
            if control_laws::find(name).is_none() {
                return Err(InvalidConfig::UnknownLawTable {
                    name: name.clone(),
                    known: law_names().join(", "),
                });
            }
            control_laws::build(name, table, &ctx)?;
        }
        Ok(())
    }

    fn validate_safety(&self) -> Result<(), InvalidConfig> {
        let s = &self.safety;
        check_watchdog("safety.state", s.state_grace_ms, s.state_latch_ms)?;
        check_watchdog("safety.setpoint", s.setpoint_grace_ms, s.setpoint_latch_ms)?;
        for (k, v) in [
            ("nonfinite_limit", s.nonfinite_limit),
            ("overrun_limit", s.overrun_limit),
        ] {
            if v == 0 {
                return Err(InvalidConfig::value(
                    format!("safety.{k}"),
                    0,
                    "must be >= 1",
                ));
            }
        }
        for (k, v) in [
            ("tau_max", s.tau_max),
            ("slew_max", s.slew_max),
            ("qd_max", s.qd_max),
        ] {
            for (j, x) in v.iter().enumerate() {
                if !(x.is_finite() && *x > 0.0) {
                    return Err(InvalidConfig::value(
                        format!("safety.{k}[{j}]"),
                        x,
                        "must be > 0",
                    ));
                }
            }
        }
        for j in 0..2 {
            if !(s.q_min[j].is_finite() && s.q_max[j].is_finite() && s.q_min[j] < s.q_max[j]) {
                return Err(InvalidConfig::values(
                    [
                        (format!("safety.q_min[{j}]"), s.q_min[j].to_string()),
                        (format!("q_max[{j}]"), s.q_max[j].to_string()),
                    ],
                    "need q_min < q_max",
                ));
            }
        }
        for (k, v) in [
            ("tracking_tolerance", s.tracking_tolerance),
            ("compute_budget_us", s.compute_budget_us),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(InvalidConfig::value(
                    format!("safety.{k}"),
                    v,
                    "must be > 0",
                ));
            }
        }
        if !(s.stop_hold_s.is_finite() && s.stop_hold_s >= 0.0) {
            return Err(InvalidConfig::value(
                "safety.stop_hold_s",
                s.stop_hold_s,
                "must be >= 0",
            ));
        }
        if s.fallback != "hold" && control_laws::find(&s.fallback).is_none() {
            return Err(InvalidConfig::value(
                "safety.fallback",
                format!("{:?}", s.fallback),
                format!("want \"hold\" or a law: {}", law_names().join(", ")),
            ));
        }
        if s.fallback == control_laws::external::NAME {
            // the fallback stands in when a law does not answer in time: it
            // must be a law of this process, built before the run
            return Err(InvalidConfig::value(
                "safety.fallback",
                format!("{:?}", s.fallback),
                "the fallback must be computed in the daemon (an external law can be the one that does not answer)",
            ));
        }
        Ok(())
    }

    /// The limiter every command passes, from `[safety]`.
    pub fn dt(&self) -> f64 {
        1.0 / self.timing.rate_hz
    }

    /// Period in ns, rounded.
    pub fn period_ns(&self) -> u64 {
        (1e9 / self.timing.rate_hz).round() as u64
    }

    pub fn law_context(&self) -> LawContext {
        LawContext {
            true_model: ArmModel::new(self.plant),
            nominal: ArmModel::new(self.nominal),
            kp: Vector2::from(self.gains.kp),
            kv: Vector2::from(self.gains.kv),
            dt: self.dt(),
        }
    }

    /// Every law with its parameters (this scenario's over the law's
    /// defaults) and their docs: the `list` reply's laws.
    pub fn describe_laws(&self) -> Vec<vocab::LawDescription> {
        control_laws::describe(|name| self.law_params(name))
    }

    /// The `[laws.<name>]` table (empty if absent: all defaults).
    pub fn law_params(&self, name: &str) -> toml::Table {
        self.laws
            .get(name)
            .and_then(|v| v.as_table())
            .cloned()
            .unwrap_or_default()
    }

    /// Builds law `name` from this scenario's parameters.
    pub fn build_law(
        &self,
        name: &str,
    ) -> Result<Box<dyn control_laws::Controller>, control_laws::ConfigError> {
        control_laws::build(name, &self.law_params(name), &self.law_context())
    }

    pub fn build_trajectory(&self) -> Trajectory {
        self.trajectory.build().expect("validated at load")
    }

    /// The tick at which a `[[events]]` entry at `at` s applies.
    pub fn event_tick(&self, at: f64) -> u64 {
        self.ticks_for(at)
    }

    /// The true arm from each `[[events]]` tick on ([`crate::plant_schedule`]).
    pub fn plant_schedule(&self) -> Vec<(u64, ArmParams)> {
        crate::world::plant_schedule(&self.plant, &self.events, |at| self.event_tick(at))
    }

    /// Number of control ticks in `duration_s`.
    pub fn ticks_for(&self, duration_s: f64) -> u64 {
        (duration_s * self.timing.rate_hz).round() as u64
    }

    /// First tick of the residual window for a run of `ticks`.
    pub fn residual_from(&self, ticks: u64) -> u64 {
        ticks.saturating_sub(self.ticks_for(self.controller.residual_window_s))
    }

    /// The in-process run of this scenario for `ticks` ticks.
    pub fn run_spec(&self, ticks: u64, record_series: bool) -> RunSpec {
        RunSpec {
            plant_model: ArmModel::new(self.plant),
            q0: Vector2::from(self.initial.q),
            qd0: Vector2::from(self.initial.qd),
            dt: self.dt(),
            substeps: self.timing.substeps,
            ticks,
            residual_from: self.residual_from(ticks),
            trajectory: self.build_trajectory(),
            record_series,
        }
    }

    /// The control core of this scenario, for a run of `ticks` (`None`: until
    /// stopped): the guard, limiter and hold the daemon and the in-process
    /// runner share.
    pub fn core_config(&self, ticks: Option<u64>) -> CoreConfig {
        CoreConfig {
            safety: self.safety.clone(),
            ctx: self.law_context(),
            period_ns: self.period_ns(),
            residual_from: self.residual_from(ticks.unwrap_or(u64::MAX)),
            qdd: if self.sensor.measures_qdd() {
                QddSource::Measured
            } else {
                QddSource::Estimated {
                    cutoff_hz: self.controller.qdd_cutoff_hz,
                }
            },
        }
    }

    /// The fallback law of `[safety]` (`None` for "hold").
    pub fn build_fallback(
        &self,
    ) -> Result<Option<Box<dyn control_laws::Controller>>, control_laws::ConfigError> {
        match self.safety.fallback.as_str() {
            "hold" => Ok(None),
            name => self.build_law(name).map(Some),
        }
    }

    /// Runs `law` on this scenario in-process for `ticks`, exactly as a
    /// lockstep run through the three processes does: the same core, guard,
    /// limiter and fallback, and the plant's `[[events]]` at the same ticks.
    /// The `[sensor]` and `[actuator]` models live in plant-sim only: with
    /// either set, the runs differ.
    pub fn run_in_process(
        &self,
        law: Box<dyn control_laws::Controller>,
        ticks: u64,
        record_series: bool,
    ) -> Result<RunResult, control_laws::ConfigError> {
        let fallback = self.build_fallback()?;
        // The plant's [[events]] at the same ticks as plant-sim applies them.
        let events: Vec<_> = self
            .plant_schedule()
            .into_iter()
            .map(|(tick, p)| control_laws::closed_loop::PlantEvent {
                tick,
                model: ArmModel::new(p),
            })
            .collect();
        Ok(control_laws::closed_loop::run_guarded_with_plant_events(
            &self.core_config(Some(ticks)),
            law,
            fallback,
            &self.run_spec(ticks, record_series),
            Vec::new(),
            &events,
        ))
    }
}

pub fn law_names() -> Vec<&'static str> {
    control_laws::REGISTRY.iter().map(|s| s.name).collect()
}

/// A scenario may start with `base = "canonical"`: its tables are then laid
/// over the canonical scenario, key by key, so that a profile such as
/// `config/strict-rt.toml` states only what it changes.
fn with_base(text: &str) -> Result<std::borrow::Cow<'_, str>, ConfigFileErrorKind> {
    let mut table: toml::Table = match toml::from_str(text) {
        Ok(t) => t,
        // not even TOML: the typed parse reports it with its line
        Err(_) => return Ok(text.into()),
    };
    let Some(base) = table.remove("base") else {
        return Ok(text.into());
    };
    if base.as_str() != Some("canonical") {
        return Err(ConfigFileErrorKind::UnknownBase(base.to_string()));
    }
    // compiled in and loaded by a unit test: it always parses
    let mut merged: toml::Table =
        toml::from_str(CANONICAL_TOML).map_err(ConfigFileErrorKind::Syntax)?;
    overlay(&mut merged, table);
    toml::to_string(&merged)
        .map(Into::into)
        .map_err(ConfigFileErrorKind::Merge)
}

fn overlay(base: &mut toml::Table, top: toml::Table) {
    for (k, v) in top {
        match (base.get_mut(&k), v) {
            // a tagged table of another kind (`[trajectory] kind = "random-sines"`
            // over the base's sines) replaces the base's: its keys are not ours
            (Some(toml::Value::Table(b)), toml::Value::Table(t))
                if t.get("kind")
                    .is_some_and(|kind| b.get("kind") != Some(kind)) =>
            {
                *b = t;
            }
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => overlay(b, t),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Resolves a `--config` argument: `None` means the canonical scenario.
pub fn config_path(arg: &Option<PathBuf>) -> Option<&Path> {
    arg.as_deref()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::errors::{ConfigFileErrorKind, GainBoundError, InvalidConfig};

    #[test]
    fn canonical_scenario_loads_and_is_the_issue_s_numbers() {
        let c = ScenarioConfig::load(None).unwrap();
        assert_eq!(c.plant, ArmParams::canonical_true());
        assert_eq!(c.nominal, ArmParams::canonical_nominal());
        assert_eq!(c.gains.kp, [50.0, 50.0]);
        assert_eq!(c.gains.kv, [6.0, 15.0]);
        assert_eq!(c.period_ns(), 1_000_000);
        assert_eq!(c.trajectory, TrajectorySpec::paper());
    }

    fn with(replace: &str, by: &str) -> Result<ScenarioConfig, ConfigFileError> {
        assert!(CANONICAL_TOML.contains(replace), "{replace}");
        ScenarioConfig::parse("test.toml", &CANONICAL_TOML.replacen(replace, by, 1))
    }

    #[test]
    fn a_profile_on_the_canonical_base_changes_only_what_it_names() {
        let c = ScenarioConfig::parse(
            "p.toml",
            "base = \"canonical\"\n[safety]\nstate_latch_ms = 3.0\nstate_grace_ms = 1.0\n",
        )
        .unwrap();
        let canonical = ScenarioConfig::load(None).unwrap();
        assert_eq!(c.safety.state_latch_ms, 3.0);
        assert_eq!(c.safety.state_grace_ms, 1.0);
        assert_eq!(c.safety.tau_max, canonical.safety.tau_max);
        assert_eq!(c.plant, canonical.plant);
        // a key the base does not know is still refused, naming it
        let e = ScenarioConfig::parse("p.toml", "base = \"canonical\"\n[safety]\nlatch = 3.0\n")
            .unwrap_err();
        assert!(e.message().contains("latch"), "{e}");
        let e = ScenarioConfig::parse("p.toml", "base = \"mine.toml\"\n").unwrap_err();
        assert!(e.message().contains("mine.toml"), "{e}");
    }

    #[test]
    fn the_strict_rt_profile_is_the_three_period_watchdog() {
        let c = ScenarioConfig::load(Some(&repo_file("config/strict-rt.toml"))).unwrap();
        assert_eq!(c.safety.state_latch_ms, 3.0);
        assert_eq!(c.plant_sim.command_latch_ms, 3.0);
        assert_eq!(c.safety.setpoint_latch_ms, 20.0);
    }

    fn repo_file(p: &str) -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..").join(p)
    }

    /// The bound against the sampled loop itself: just inside it the error
    /// decays, just outside it grows.
    #[test]
    fn the_gain_bound_is_where_the_sampled_error_dynamics_turn_unstable() {
        let dt = 1e-3;
        let grows = |kp: f64, kv: f64| {
            let (mut e, mut ed) = (0.0f64, 1.0f64);
            for _ in 0..20_000 {
                let u = -kv * ed - kp * e; // held over the period (ZOH)
                e += ed * dt + u * dt * dt / 2.0;
                ed += u * dt;
            }
            e.abs() + ed.abs() > 1.0
        };
        for (kp, kv) in [(50.0, 1990.0), (50.0, 2010.0), (3.9e4, 20.0), (4.1e4, 20.0)] {
            assert_eq!(
                discrete_error_dynamics_stable(kp, kv, dt).is_err(),
                grows(kp, kv),
                "kp {kp} kv {kv}"
            );
        }
        let e = with("kv = [6.0, 15.0]", "kv = [6.0, 2500.0]").unwrap_err();
        assert!(
            e.message().contains("gains.kv[1] = 2500") && e.message().contains("below 2"),
            "{e}"
        );
    }

    #[test]
    fn watchdog_thresholds_are_checked_and_named() {
        let e = with("state_latch_ms = 250.0", "state_latch_ms = 5.0").unwrap_err();
        assert!(e.message().contains("safety.state_latch_ms = 5"), "{e}");
        let e = with("command_grace_ms = 20.0", "command_grace_ms = nan").unwrap_err();
        assert!(
            e.message().contains("plant_sim.command_grace_ms = NaN"),
            "{e}"
        );
    }

    #[test]
    fn unknown_key_is_refused_with_its_name_and_the_file() {
        let e = with("substeps = 10", "substeps = 10\nsubstepz = 3").unwrap_err();
        assert!(
            e.to_string().contains("substepz") && e.to_string().contains("test.toml"),
            "{e}"
        );
    }

    #[test]
    fn wrong_type_is_refused() {
        let e = with("rate_hz = 1000.0", "rate_hz = \"fast\"").unwrap_err();
        assert!(e.message().contains("rate_hz"), "{e}");
    }

    #[test]
    fn bad_values_are_named() {
        assert!(with("kp = [50.0, 50.0]", "kp = [50.0, -1.0]")
            .unwrap_err()
            .message()
            .contains("gains.kp[1] = -1"));
        assert!(with("rate_hz = 1000.0", "rate_hz = 0.0")
            .unwrap_err()
            .message()
            .contains("timing.rate_hz = 0"));
        assert!(with("command_latch_ms = 250.0", "command_latch_ms = 0.0")
            .unwrap_err()
            .message()
            .contains("plant_sim.command_latch_ms = 0"));
        assert!(with("law = \"ct-nominal\"", "law = \"nope\"")
            .unwrap_err()
            .message()
            .contains("\"nope\""));
        assert!(with("l2 = 0.5", "l2 = -0.5")
            .unwrap_err()
            .message()
            .contains("plant.l2 = -0.5"));
        assert!(with("[laws]", "[laws.bogus]\nx = 1")
            .unwrap_err()
            .message()
            .contains("laws.bogus"));
        assert!(with("[laws]", "[laws.pd]\nx = 1")
            .unwrap_err()
            .message()
            .contains("laws.pd"));
    }

    /// Callers can tell the kinds apart without reading the text, and each
    /// error carries the key and the value the text shows.
    #[test]
    fn errors_are_typed_by_kind_and_carry_key_and_value() {
        let e = ScenarioConfig::load(Some(Path::new("/nonexistent/x.toml"))).unwrap_err();
        assert!(
            matches!(&e.kind, ConfigFileErrorKind::Read(io) if io.kind() == std::io::ErrorKind::NotFound),
            "{e}"
        );
        let e = with("substeps = 10", "substeps = 10\nsubstepz = 3").unwrap_err();
        assert!(matches!(e.kind, ConfigFileErrorKind::Syntax(_)), "{e}");
        let e = ScenarioConfig::parse("p.toml", "base = \"mine.toml\"\n").unwrap_err();
        assert!(
            matches!(&e.kind, ConfigFileErrorKind::UnknownBase(b) if b == "\"mine.toml\""),
            "{e}"
        );
        let e = with("kp = [50.0, 50.0]", "kp = [50.0, -1.0]").unwrap_err();
        match &e.kind {
            ConfigFileErrorKind::Invalid(InvalidConfig::Value { key, value, .. }) => {
                assert_eq!((key.as_str(), value.as_str()), ("gains.kp[1]", "-1"))
            }
            k => panic!("{k:?}"),
        }
        let e = with("kv = [6.0, 15.0]", "kv = [6.0, 2500.0]").unwrap_err();
        assert!(
            matches!(
                e.kind,
                ConfigFileErrorKind::Invalid(InvalidConfig::SampledGains {
                    joint: 1,
                    bound: GainBoundError::KvDt { .. },
                    ..
                })
            ),
            "{e}"
        );
        let e = with("[laws]", "[laws.pd]\nx = 1").unwrap_err();
        match &e.kind {
            ConfigFileErrorKind::Invalid(i @ InvalidConfig::Law(_)) => {
                assert_eq!(i.key(), "laws.pd")
            }
            k => panic!("{k:?}"),
        }
        let e = with("l2 = 0.5", "l2 = -0.5").unwrap_err();
        match &e.kind {
            ConfigFileErrorKind::Invalid(i @ InvalidConfig::Arm { table: "plant", .. }) => {
                assert_eq!(i.key(), "plant.l2")
            }
            k => panic!("{k:?}"),
        }
        assert_eq!(
            discrete_error_dynamics_stable(4.1e4, 20.0, 1e-3),
            Err(GainBoundError::KpDt {
                kp_dt: 41.0,
                two_kv: 40.0
            })
        );
    }

    /// The fallback stands in when a law does not answer in time, so it must
    /// be computed in the daemon: `external` is refused as the fallback.
    #[test]
    fn an_external_fallback_is_refused_naming_the_key() {
        let text = CANONICAL_TOML.replace("fallback = \"pd\"", "fallback = \"external\"");
        assert_ne!(
            text, CANONICAL_TOML,
            "the canonical scenario names its fallback"
        );
        let e = ScenarioConfig::parse("x.toml", &text)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("safety.fallback") && e.contains("computed in the daemon"),
            "{e}"
        );
    }

    #[test]
    fn missing_file_is_named() {
        let e = ScenarioConfig::load(Some(Path::new("/nonexistent/x.toml"))).unwrap_err();
        assert!(e.to_string().contains("/nonexistent/x.toml"), "{e}");
    }
}
