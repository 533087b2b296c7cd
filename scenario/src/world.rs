//! A world that changes: scheduled changes of the true arm (`[[events]]`),
//! the sensor model (`[sensor]`) and the actuator model (`[actuator]`).
//!
//! All three belong to the plant (what it applies and what it publishes), so
//! every law faces the same world and the controller daemon knows nothing
//! of them. The runtime change (`armctl plant set mp=5`) goes through the
//! same [`PlantChange`] and the same checks.

use arm_model::{ArmParams, PlantState};
use nalgebra::Vector2;
use serde::{Deserialize, Serialize};
use trajectory::rng::SplitMix64;

use crate::errors::InvalidConfig;
use crate::{show, BoundError, WorldBounds};

/// A change of the true arm's parameters; only the keys given change.
/// The keys are θ's (payload and friction, eq 44) and the link-2 mass: what
/// a real arm changes when it picks up or drops a load or its joints warm up.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlantChange {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mp: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub m20: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub v2: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c1: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2: Option<f64>,
}

/// The keys a [`PlantChange`] may name, in order.
pub const PLANT_CHANGE_KEYS: [&str; 6] = ["mp", "m20", "v1", "v2", "c1", "c2"];

/// Why a change cannot be applied to the arm: it would be unphysical, or
/// outside what the plant can simulate or hold. Names the key and the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ChangeError {
    #[error("{0}")]
    Param(arm_model::ParamError),
    #[error("{0}")]
    Bound(BoundError),
}

impl ChangeError {
    pub fn key(&self) -> &'static str {
        match self {
            Self::Param(e) => e.key,
            Self::Bound(e) => e.key,
        }
    }
    pub fn value(&self) -> f64 {
        match self {
            Self::Param(e) => e.value,
            Self::Bound(e) => e.value,
        }
    }
    /// The rule without the key and the value.
    pub fn rule(&self) -> String {
        match self {
            Self::Param(e) => e.reason.to_string(),
            Self::Bound(e) => e.rule.clone(),
        }
    }
}

/// Why a `KEY=VALUE` plant change is refused; names the key and the value.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlantChangeError {
    #[error("{item:?}: want KEY=VALUE (keys: {})", PLANT_CHANGE_KEYS.join(", "))]
    NotKeyValue { item: String },
    #[error("unknown plant key {key:?} (keys: {})", PLANT_CHANGE_KEYS.join(", "))]
    UnknownKey { key: String },
    #[error("{key} = {value:?}: not a number")]
    NotANumber { key: String, value: String },
    #[error("{0}")]
    Param(arm_model::ParamError),
    #[error("no KEY=VALUE given (keys: {})", PLANT_CHANGE_KEYS.join(", "))]
    Empty,
}

impl PlantChange {
    /// The values given, as (key, value).
    pub fn entries(&self) -> Vec<(&'static str, f64)> {
        [
            ("mp", self.mp),
            ("m20", self.m20),
            ("v1", self.v1),
            ("v2", self.v2),
            ("c1", self.c1),
            ("c2", self.c2),
        ]
        .into_iter()
        .filter_map(|(k, v)| v.map(|v| (k, v)))
        .collect()
    }

    /// The slot of `key`, if it is one of [`PLANT_CHANGE_KEYS`].
    fn slot(&mut self, key: &str) -> Option<&mut Option<f64>> {
        Some(match key {
            "mp" => &mut self.mp,
            "m20" => &mut self.m20,
            "v1" => &mut self.v1,
            "v2" => &mut self.v2,
            "c1" => &mut self.c1,
            "c2" => &mut self.c2,
            _ => return None,
        })
    }

    pub fn is_empty(&self) -> bool {
        self.entries().is_empty()
    }

    /// `p` with this change applied.
    pub fn applied_to(&self, p: &ArmParams) -> ArmParams {
        let mut q = *p;
        for (k, v) in self.entries() {
            match k {
                "mp" => q.mp = v,
                "m20" => q.m20 = v,
                "v1" => q.v1 = v,
                "v2" => q.v2 = v,
                "c1" => q.c1 = v,
                _ => q.c2 = v,
            }
        }
        q
    }

    /// Applies the change to `p` if the result is a physical arm.
    pub fn check_on(&self, p: &ArmParams) -> Result<ArmParams, arm_model::ParamError> {
        let q = self.applied_to(p);
        // a change must not make the arm unphysical
        q.validate()?;
        Ok(q)
    }

    /// Applies the change to `p` if the result is a physical arm the plant
    /// can simulate and its drives can hold ([`WorldBounds`]): what every
    /// source of a change is checked with. A key this change names is
    /// reported before one it left as it was.
    pub fn check_within(
        &self,
        p: &ArmParams,
        bounds: &WorldBounds,
    ) -> Result<ArmParams, ChangeError> {
        let q = self.check_on(p).map_err(ChangeError::Param)?;
        let named: Vec<&str> = self.entries().iter().map(|(k, _)| *k).collect();
        bounds.check(&q, &named).map_err(ChangeError::Bound)?;
        Ok(q)
    }

    /// Parses `mp=5 v1=3.5` (items separated by whitespace, commas or new
    /// lines): what `armctl plant set` sends.
    pub fn parse(text: &str) -> Result<Self, PlantChangeError> {
        let mut c = Self::default();
        for item in text
            .split(|ch: char| ch.is_whitespace() || ch == ',')
            .filter(|s| !s.is_empty())
        {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| PlantChangeError::NotKeyValue { item: item.into() })?;
            let (k, v) = (k.trim(), v.trim());
            let slot = c
                .slot(k)
                .ok_or_else(|| PlantChangeError::UnknownKey { key: k.into() })?;
            *slot = Some(v.parse().map_err(|_| PlantChangeError::NotANumber {
                key: k.into(),
                value: v.into(),
            })?);
        }
        if c.is_empty() {
            return Err(PlantChangeError::Empty);
        }
        // the range checks of [plant] (finite, > 0 / >= 0), on a neutral arm
        c.check_on(&ArmParams::canonical_true())
            .map_err(PlantChangeError::Param)?;
        Ok(c)
    }

    /// `mp=5 v1=3.5`: the form [`PlantChange::parse`] reads.
    pub fn to_text(&self) -> String {
        self.entries()
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ")
    }
}

/// One `[[events]]` entry: at simulated time `at` (s; applied at tick
/// round(at·rate_hz), before the state of that tick is published), the
/// true arm changes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldEvent {
    pub at: f64,
    pub plant: PlantChange,
}

/// `[sensor] model`: the paper's assumption, or what a robot's sensors give.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorModel {
    /// The true q, q̇ and the plant's q̈, exactly and at once: the paper's
    /// assumption (section 2, "the states are measured"). Every other key
    /// must keep its default.
    Ideal,
    /// q from an encoder (`quantum_q`, `noise_q`), q̇ per `velocity`, and no
    /// q̈ unless `accel_noise` adds an accelerometer: the controller
    /// estimates q̈ itself (`[controller] qdd_cutoff_hz`).
    Robot,
}

/// `[sensor] velocity`: how a robot sensor gives q̇.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum VelocitySensor {
    /// The true q̇ plus `noise_qd` (a tachometer, or a drive's estimate
    /// taken as exact but noisy).
    #[default]
    Measured,
    /// What a drive computes from its encoder: the backward difference of
    /// the measured q through a first-order low-pass at
    /// `velocity_cutoff_hz` (delay dt/2 + dt(1 − α)/α, α = 1 − exp(−2π f_c dt):
    /// 0.9 ms at 200 Hz and 1 kHz); `noise_qd` is not used.
    Differentiated,
}

/// `[sensor]`: what the plant publishes is the true state through this.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorCfg {
    /// `ideal` or `robot`. Absent: `ideal` when every other key has its
    /// default, else `robot` (so a scenario that adds noise gets no free q̈).
    pub model: Option<SensorModel>,
    /// Gaussian noise on q, σ in rad (0: none).
    pub noise_q: f64,
    /// Gaussian noise on q̇, σ in rad/s (0: none).
    pub noise_qd: f64,
    /// Encoder resolution, rad: q is rounded to a multiple of it (0: none).
    pub quantum_q: f64,
    /// The state published at tick k is the one measured at k − delay_ticks.
    pub delay_ticks: u32,
    /// Seed of the noise generator: the same seed gives the same noise.
    pub seed: u64,
    pub velocity: VelocitySensor,
    /// Cut-off of the `differentiated` velocity's low-pass, Hz.
    pub velocity_cutoff_hz: f64,
    /// An accelerometer-like sensor: the plant's q̈ with Gaussian noise of
    /// this σ, rad/s² (absent: q̈ is not measured).
    pub accel_noise: Option<f64>,
}

/// Default cut-off of a `differentiated` velocity, Hz.
pub const DEFAULT_VELOCITY_CUTOFF_HZ: f64 = 200.0;

impl Default for SensorCfg {
    fn default() -> Self {
        Self {
            model: None,
            noise_q: 0.0,
            noise_qd: 0.0,
            quantum_q: 0.0,
            delay_ticks: 0,
            seed: 1,
            velocity: VelocitySensor::Measured,
            velocity_cutoff_hz: DEFAULT_VELOCITY_CUTOFF_HZ,
            accel_noise: None,
        }
    }
}

impl SensorCfg {
    /// The keys that differ from their defaults (but the seed), by name.
    fn non_default_keys(&self) -> Vec<&'static str> {
        let d = Self::default();
        [
            ("noise_q", self.noise_q != d.noise_q),
            ("noise_qd", self.noise_qd != d.noise_qd),
            ("quantum_q", self.quantum_q != d.quantum_q),
            ("delay_ticks", self.delay_ticks != d.delay_ticks),
            ("velocity", self.velocity != d.velocity),
            (
                "velocity_cutoff_hz",
                self.velocity_cutoff_hz != d.velocity_cutoff_hz,
            ),
            ("accel_noise", self.accel_noise.is_some()),
        ]
        .into_iter()
        .filter_map(|(k, differs)| differs.then_some(k))
        .collect()
    }

    /// The model in effect (see [`SensorCfg::model`]).
    pub fn model(&self) -> SensorModel {
        match self.model {
            Some(m) => m,
            None if self.non_default_keys().is_empty() => SensorModel::Ideal,
            None => SensorModel::Robot,
        }
    }

    /// Whether the published q̈ is a measurement the laws may read: the
    /// ideal sensor's, or an accelerometer's. Otherwise the controller
    /// estimates q̈ and ignores the message's.
    pub fn measures_qdd(&self) -> bool {
        self.model() == SensorModel::Ideal || self.accel_noise.is_some()
    }
}

/// `[actuator]`: what the plant applies is the command through this.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ActuatorCfg {
    /// The drives' own saturation, N·m per joint (absent: none beyond the
    /// controller's `safety.tau_max`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tau_max: Option<[f64; 2]>,
    /// The torque applied over step k is the command answering state
    /// k − delay_ticks (zero before the first).
    pub delay_ticks: u32,
}

/// Longest sensor or actuator delay, ticks (the plant's delay lines are
/// allocated once at start).
pub const MAX_DELAY_TICKS: u32 = 1000;

pub(crate) fn validate(cfg: &crate::ScenarioConfig) -> Result<(), InvalidConfig> {
    let (plant, events, sensor, actuator) = (&cfg.plant, &cfg.events, &cfg.sensor, &cfg.actuator);
    if let Some(t) = actuator.tau_max {
        for (j, x) in t.iter().enumerate() {
            if !(x.is_finite() && *x > 0.0) {
                return Err(InvalidConfig::value(
                    format!("actuator.tau_max[{j}]"),
                    x,
                    "must be > 0, N·m",
                ));
            }
        }
    }
    // The ranges of what the plant can simulate and hold: the arm at the
    // start, and after every event, as plant-sim checks an operator's change.
    let bounds = WorldBounds::of(cfg);
    bounds
        .check(plant, &[])
        .map_err(|e| InvalidConfig::value(format!("plant.{}", e.key), show(e.value), e.rule))?;
    let mut p = *plant;
    let mut last = 0.0;
    for (i, e) in events.iter().enumerate() {
        if !(e.at.is_finite() && e.at >= 0.0) {
            return Err(InvalidConfig::value(
                format!("events[{i}].at"),
                e.at,
                "must be a finite time >= 0, s",
            ));
        }
        if e.at < last {
            return Err(InvalidConfig::value(
                format!("events[{i}].at"),
                e.at,
                format!("events must be in time order (the one before is at {last})"),
            ));
        }
        last = e.at;
        if e.plant.is_empty() {
            return Err(InvalidConfig::value(
                format!("events[{i}].plant"),
                "{}",
                format!("names no key (keys: {})", PLANT_CHANGE_KEYS.join(", ")),
            ));
        }
        p = e.plant.check_within(&p, &bounds).map_err(|err| {
            InvalidConfig::value(
                format!("events[{i}].plant.{}", err.key()),
                show(err.value()),
                err.rule(),
            )
        })?;
    }
    if sensor.model == Some(SensorModel::Ideal) {
        if let Some(k) = sensor.non_default_keys().first() {
            return Err(InvalidConfig::value(
                format!("sensor.{k}"),
                "set",
                "the ideal sensor (sensor.model = \"ideal\") measures exactly: leave it out, or set sensor.model = \"robot\"",
            ));
        }
    }
    let rate = cfg.timing.rate_hz;
    if !(sensor.velocity_cutoff_hz.is_finite()
        && sensor.velocity_cutoff_hz > 0.0
        && sensor.velocity_cutoff_hz <= rate / 2.0)
    {
        return Err(InvalidConfig::value(
            "sensor.velocity_cutoff_hz",
            sensor.velocity_cutoff_hz,
            format!("must be in (0, {}] Hz (half the rate)", rate / 2.0),
        ));
    }
    if let Some(a) = sensor.accel_noise {
        if !(a.is_finite() && (0.0..=100.0).contains(&a)) {
            return Err(InvalidConfig::value(
                "sensor.accel_noise",
                a,
                "must be in [0, 100] rad/s²",
            ));
        }
    }
    for (k, v) in [
        ("noise_q", sensor.noise_q),
        ("noise_qd", sensor.noise_qd),
        ("quantum_q", sensor.quantum_q),
    ] {
        if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
            return Err(InvalidConfig::value(
                format!("sensor.{k}"),
                v,
                "must be in [0, 1] (0: off)",
            ));
        }
    }
    for (k, d) in [
        ("sensor.delay_ticks", sensor.delay_ticks),
        ("actuator.delay_ticks", actuator.delay_ticks),
    ] {
        if d > MAX_DELAY_TICKS {
            return Err(InvalidConfig::value(
                k,
                d,
                format!("must be in [0, {MAX_DELAY_TICKS}]"),
            ));
        }
    }
    Ok(())
}

/// The true arm over a run of `[[events]]`: (tick, the parameters from that
/// tick on), cumulative, in time order. For a runner that applies them as
/// plant-sim does: before the state of that tick is taken, so the step that
/// starts at that tick is the first with the new arm.
pub fn plant_schedule(
    plant: &ArmParams,
    events: &[WorldEvent],
    tick_of: impl Fn(f64) -> u64,
) -> Vec<(u64, ArmParams)> {
    let mut p = *plant;
    events
        .iter()
        .map(|e| {
            p = e.plant.applied_to(&p);
            (tick_of(e.at), p)
        })
        .collect()
}

/// What the plant publishes (`[sensor]`): the true state through noise, the
/// encoder, the velocity sensor, the accelerometer (if any) and a delay line.
/// The ideal sensor publishes the true state itself.
pub struct Sensor {
    cfg: SensorCfg,
    rng: SplitMix64,
    /// The last `delay_ticks + 1` measurements, a ring.
    ring: Vec<PlantState>,
    /// Measurements taken so far (ring position).
    taken: u64,
    last: Option<(u64, PlantState)>,
    ideal: bool,
    /// `differentiated` velocity: the last measured q and the filter's output.
    diff: Option<(Vector2<f64>, Vector2<f64>)>,
    /// α of the velocity's low-pass for one period.
    alpha: f64,
    dt: f64,
}

impl Sensor {
    /// `dt`: the period at which the plant publishes (the velocity's difference).
    pub fn new(cfg: SensorCfg, dt: f64) -> Self {
        Self {
            cfg,
            rng: SplitMix64::new(cfg.seed),
            ring: vec![PlantState::default(); cfg.delay_ticks as usize + 1],
            taken: 0,
            last: None,
            ideal: cfg.model() == SensorModel::Ideal,
            diff: None,
            alpha: 1.0 - (-2.0 * std::f64::consts::PI * cfg.velocity_cutoff_hz * dt).exp(),
            dt,
        }
    }

    /// The state published at tick `k` for the true state `st` (once per
    /// tick: a second call for the same tick gives the same reading and
    /// draws nothing).
    pub fn read(&mut self, k: u64, st: &PlantState) -> PlantState {
        if self.ideal {
            return *st;
        }
        if let Some((lk, m)) = self.last {
            if lk == k {
                return m;
            }
        }
        let c = self.cfg;
        let mut m = *st;
        // four draws per tick, always, so the stream depends on the tick only
        let n = [
            self.rng.gaussian(),
            self.rng.gaussian(),
            self.rng.gaussian(),
            self.rng.gaussian(),
        ];
        for j in 0..2 {
            m.q[j] += c.noise_q * n[j];
            m.qd[j] += c.noise_qd * n[2 + j];
            if c.quantum_q > 0.0 {
                // the encoder counts whole increments of its resolution
                m.q[j] = (m.q[j] / c.quantum_q).round() * c.quantum_q;
            }
        }
        if c.velocity == VelocitySensor::Differentiated {
            m.qd = match self.diff {
                // the drive was running before the first reading: its filter
                // starts at the true velocity
                None => st.qd,
                Some((q_prev, y)) => y + ((m.q - q_prev) / self.dt - y) * self.alpha,
            };
            self.diff = Some((m.q, m.qd));
        }
        m.qdd = match c.accel_noise {
            // two more draws only with an accelerometer: the streams of
            // scenarios without one stay as they were
            Some(s) => st.qdd + Vector2::new(self.rng.gaussian(), self.rng.gaussian()) * s,
            // not measured: the controller estimates it (it reads no q̈ from
            // a robot sensor, whatever the message says)
            None => Vector2::zeros(),
        };
        let len = self.ring.len() as u64;
        if self.taken == 0 {
            // before the line has filled, the first measurement stands
            self.ring.fill(m);
        }
        self.ring[(self.taken % len) as usize] = m;
        self.taken += 1;
        // the oldest of the last delay+1 measurements: d ticks ago
        let out = self.ring[(self.taken % len) as usize];
        self.last = Some((k, out));
        out
    }
}

/// What the plant applies (`[actuator]`): the command through a delay line and the
/// drives' own saturation.
pub struct Actuator {
    cfg: ActuatorCfg,
    ring: Vec<Vector2<f64>>,
    steps: u64,
}

impl Actuator {
    pub fn new(cfg: ActuatorCfg) -> Self {
        Self {
            cfg,
            ring: vec![Vector2::zeros(); cfg.delay_ticks as usize + 1],
            steps: 0,
        }
    }

    /// The torque applied over this step when `commanded` is the command
    /// held now (called once per step; the line advances every step).
    pub fn through(&mut self, commanded: Vector2<f64>) -> Vector2<f64> {
        let len = self.ring.len() as u64;
        self.ring[(self.steps % len) as usize] = commanded;
        self.steps += 1;
        let mut tau = self.ring[(self.steps % len) as usize];
        if let Some(m) = self.cfg.tau_max {
            for j in 0..2 {
                tau[j] = tau[j].clamp(-m[j], m[j]);
            }
        }
        tau
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_sensor_delays_by_its_ticks_and_quantises() {
        let mut s = Sensor::new(
            SensorCfg {
                delay_ticks: 2,
                quantum_q: 0.01,
                ..SensorCfg::default()
            },
            1e-3,
        );
        let st = |x: f64| PlantState {
            q: Vector2::new(x, -x),
            ..Default::default()
        };
        let out: Vec<f64> = (0..5)
            .map(|k| s.read(k, &st(0.1 * k as f64 + 0.004)).q[0])
            .collect();
        // k = 0, 1 see the first reading, then two ticks late, on the 0.01 grid
        assert_eq!(out, vec![0.0, 0.0, 0.0, 0.1, 0.2]);
        assert_eq!(s.read(4, &st(9.0)).q[0], 0.2, "one reading per tick");
    }

    /// A robot sensor publishes no q̈ (issue 28): the plant's is replaced by
    /// zeros, and the controller estimates its own. The ideal one hands the
    /// true state over untouched, q̈ included; an accelerometer adds noise.
    #[test]
    fn only_the_ideal_sensor_and_an_accelerometer_publish_the_plant_s_acceleration() {
        let st = PlantState {
            q: Vector2::new(0.1, 0.2),
            qd: Vector2::new(1.0, -1.0),
            qdd: Vector2::new(3.0, -4.0),
        };
        let ideal = SensorCfg::default();
        assert_eq!(ideal.model(), SensorModel::Ideal);
        assert!(ideal.measures_qdd());
        assert_eq!(Sensor::new(ideal, 1e-3).read(0, &st), st);
        let noisy = SensorCfg {
            noise_q: 1e-4,
            ..SensorCfg::default()
        };
        assert_eq!(noisy.model(), SensorModel::Robot);
        assert!(!noisy.measures_qdd());
        assert_eq!(Sensor::new(noisy, 1e-3).read(0, &st).qdd, Vector2::zeros());
        // a robot sensor with a perfect encoder: still no q̈
        let exact_robot = SensorCfg {
            model: Some(SensorModel::Robot),
            ..SensorCfg::default()
        };
        assert!(!exact_robot.measures_qdd());
        let m = Sensor::new(exact_robot, 1e-3).read(0, &st);
        assert_eq!((m.q, m.qd, m.qdd), (st.q, st.qd, Vector2::zeros()));
        let accel = SensorCfg {
            accel_noise: Some(0.5),
            ..SensorCfg::default()
        };
        assert!(accel.measures_qdd());
        let a = Sensor::new(accel, 1e-3).read(0, &st).qdd;
        assert!(a != st.qdd && (a - st.qdd).abs().max() < 5.0, "{a:?}");
    }

    /// `velocity = "differentiated"`: the filtered backward difference of the
    /// measured q, so a ramp q = v t reads v once the filter has settled,
    /// with no noise_qd drawn into it.
    #[test]
    fn a_differentiated_velocity_is_the_filtered_difference_of_the_encoder() {
        let cfg = SensorCfg {
            velocity: VelocitySensor::Differentiated,
            noise_qd: 1.0,
            ..SensorCfg::default()
        };
        let mut s = Sensor::new(cfg, 1e-3);
        let v = 0.3;
        let mut last = Vector2::zeros();
        for k in 0..200u64 {
            let t = k as f64 * 1e-3;
            let st = PlantState {
                q: Vector2::new(v * t, -v * t),
                qd: Vector2::new(0.0, 0.0), // the true q̇ is not what it reads
                qdd: Vector2::zeros(),
            };
            last = s.read(k, &st).qd;
        }
        assert!(
            (last[0] - v).abs() < 1e-9 && (last[1] + v).abs() < 1e-9,
            "{last:?}"
        );
    }

    #[test]
    fn an_ideal_sensor_with_noise_is_refused_by_name() {
        let text = "base = \"canonical\"\n[sensor]\nmodel = \"ideal\"\nnoise_q = 1e-4\n";
        let err = crate::ScenarioConfig::parse("t.toml", text)
            .unwrap_err()
            .to_string();
        assert!(err.contains("sensor.noise_q"), "{err}");
    }

    #[test]
    fn the_actuator_delays_then_saturates() {
        let mut a = Actuator::new(ActuatorCfg {
            tau_max: Some([5.0, 5.0]),
            delay_ticks: 1,
        });
        let v = |x: f64| Vector2::new(x, -x);
        assert_eq!(a.through(v(1.0)), v(0.0));
        assert_eq!(a.through(v(9.0)), v(1.0));
        assert_eq!(a.through(v(2.0)), v(5.0));
    }

    #[test]
    fn seeded_noise_repeats_for_a_seed_and_not_for_another() {
        let cfg = |seed| SensorCfg {
            noise_q: 1e-3,
            noise_qd: 1e-2,
            seed,
            ..SensorCfg::default()
        };
        let run = |seed| {
            let mut s = Sensor::new(cfg(seed), 1e-3);
            (0..100)
                .map(|k| s.read(k, &PlantState::default()).q[0].to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(run(5), run(5));
        assert_ne!(run(5), run(6));
    }
    use super::*;

    #[test]
    fn a_plant_change_parses_keys_and_names_the_bad_one() {
        let c = PlantChange::parse("mp=5 v1=3.5").unwrap();
        assert_eq!((c.mp, c.v1, c.c1), (Some(5.0), Some(3.5), None));
        assert_eq!(c.to_text(), "mp=5 v1=3.5");
        let p = c.applied_to(&ArmParams::canonical_true());
        assert_eq!((p.mp, p.v1, p.v2), (5.0, 3.5, 2.0));
        let e = PlantChange::parse("mq=5").unwrap_err();
        assert!(e.to_string().contains("\"mq\""), "{e}");
        let e = PlantChange::parse("mp=heavy").unwrap_err();
        assert!(e.to_string().contains("mp = \"heavy\""), "{e}");
        let e = PlantChange::parse("mp=-1").unwrap_err();
        assert!(e.to_string().contains("mp = -1"), "{e}");
        let e = PlantChange::parse("mp=nan").unwrap_err();
        assert!(e.to_string().contains("mp = NaN"), "{e}");
        assert!(matches!(
            PlantChange::parse("mp"),
            Err(PlantChangeError::NotKeyValue { .. })
        ));
        assert_eq!(PlantChange::parse(" "), Err(PlantChangeError::Empty));
    }
}

#[cfg(test)]
mod scenario_tests {
    use crate::ScenarioConfig;

    fn parse(extra: &str) -> Result<ScenarioConfig, crate::ConfigFileError> {
        ScenarioConfig::parse("w.toml", &format!("base = \"canonical\"\n{extra}"))
    }

    #[test]
    fn events_sensor_and_actuator_load_and_their_bad_values_are_named() {
        let c = parse(
            "[[events]]\nat = 10.0\nplant = { mp = 5.0 }\n[[events]]\nat = 15.0\nplant = { mp = 0.0, v1 = 5.0 }\n\
             [sensor]\nnoise_q = 1e-4\nquantum_q = 1e-5\nseed = 3\n[actuator]\ndelay_ticks = 1\ntau_max = [300.0, 100.0]\n",
        )
        .unwrap();
        assert_eq!(c.events.len(), 2);
        assert_eq!(c.event_tick(c.events[0].at), 10_000);
        assert_eq!(c.events[1].plant.v1, Some(5.0));
        assert_eq!(c.sensor.seed, 3);
        let sched = c.plant_schedule();
        assert_eq!(sched.len(), 2);
        assert_eq!((sched[0].0, sched[0].1.mp), (10_000, 5.0));
        assert_eq!(
            (sched[1].0, sched[1].1.mp, sched[1].1.v1),
            (15_000, 0.0, 5.0)
        );
        assert_eq!(c.actuator.tau_max, Some([300.0, 100.0]));
        let msg = |extra: &str| parse(extra).unwrap_err().to_string();
        let m = msg("[[events]]\nat = 10.0\nplant = { mp = -5.0 }\n");
        assert!(
            m.contains("events[0].plant.mp = -5") && m.contains("w.toml"),
            "{m}"
        );
        let m = msg("[[events]]\nat = 10.0\nplant = { mass = 5.0 }\n");
        assert!(m.contains("mass"), "{m}");
        let m = msg("[[events]]\nat = -1.0\nplant = { mp = 5.0 }\n");
        assert!(m.contains("events[0].at = -1"), "{m}");
        let m = msg("[[events]]\nat = 5.0\nplant = { mp = 5.0 }\n[[events]]\nat = 4.0\nplant = { mp = 1.0 }\n");
        assert!(m.contains("events[1].at = 4"), "{m}");
        let m = msg("[sensor]\nnoise_q = -1e-4\n");
        assert!(m.contains("sensor.noise_q = -0.0001"), "{m}");
        let m = msg("[sensor]\nnoize_q = 1e-4\n");
        assert!(m.contains("noize_q"), "{m}");
        let m = msg("[actuator]\ntau_max = [0.0, 100.0]\n");
        assert!(m.contains("actuator.tau_max[0] = 0"), "{m}");
        let m = msg("[actuator]\ndelay_ticks = 5000\n");
        assert!(m.contains("actuator.delay_ticks = 5000"), "{m}");
        let m = msg("[trajectory]\nkind = \"random-sines\"\nterms = 3\namplitude_max = 0.8\nomega_max = -4.0\nseed = 1\n");
        assert!(m.contains("trajectory.omega_max = -4"), "{m}");
        let c = parse("[trajectory]\nkind = \"random-sines\"\nterms = 3\namplitude_max = 0.8\nomega_max = 4.0\nseed = 3\n").unwrap();
        assert_eq!(c.trajectory, trajectory::TrajectorySpec::random(3));
    }
}
