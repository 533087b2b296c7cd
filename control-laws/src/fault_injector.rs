//! `fault-injector`: computed torque with the nominal model (like
//! `ct-nominal`) that misbehaves on purpose after `after_s` seconds, so that the
//! daemon's fault handling can be provoked for real in tests and demos (like
//! ros2_control's test hardware). `mode`:
//! - `none`: never misbehaves (the default);
//! - `nan`: returns a NaN torque;
//! - `diverge`: reports `LawError::Diverged`;
//! - `panic`: panics inside `update()`;
//! - `slow`: burns `slow_us` µs of CPU per update (overruns its budget);
//! - `huge`: asks for 1e9 N·m (the limiter must bound it).

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

use crate::ct_common::ComputedTorque;
use crate::spec::{defaults_of, parse_params, ConfigError, LawSpec};
use crate::{ControlInput, Controller, LawContext, LawError};

pub const NAME: &str = "fault-injector";

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultParams {
    pub mode: String,
    pub after_s: f64,
    pub slow_us: f64,
}

impl Default for FaultParams {
    fn default() -> Self {
        Self {
            mode: "none".into(),
            after_s: 0.0,
            slow_us: 2000.0,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Mode {
    None,
    Nan,
    Diverge,
    Panic,
    Slow,
    Huge,
}

pub const SPEC: LawSpec = LawSpec {
    name: NAME,
    summary: "ct-nominal that misbehaves on purpose after after_s (nan, diverge, panic, slow, huge): for fault tests",
    param_docs: &[
        ("mode", "none | nan | diverge | panic | slow | huge"),
        ("after_s", "seconds after activation before it misbehaves"),
        ("slow_us", "mode slow: CPU time burnt per update, µs"),
    ],
    defaults: defaults_of::<FaultParams>,
    build: |t, ctx| Ok(Box::new(FaultInjector::new(&parse_params::<FaultParams>(NAME, t)?, ctx)?)),
};

pub struct FaultInjector {
    base: ComputedTorque,
    mode: Mode,
    after_s: f64,
    slow_ns: u64,
    t0: Option<f64>,
}

impl FaultInjector {
    pub fn new(p: &FaultParams, ctx: &LawContext) -> Result<Self, ConfigError> {
        let mode = match p.mode.as_str() {
            "none" => Mode::None,
            "nan" => Mode::Nan,
            "diverge" => Mode::Diverge,
            "panic" => Mode::Panic,
            "slow" => Mode::Slow,
            "huge" => Mode::Huge,
            m => {
                return Err(ConfigError::new(
                    format!("laws.{NAME}.mode"),
                    format!("{m:?}"),
                    "want none, nan, diverge, panic, slow or huge",
                ))
            }
        };
        if !(p.after_s.is_finite() && p.after_s >= 0.0) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.after_s"),
                p.after_s,
                "must be >= 0",
            ));
        }
        if !(p.slow_us.is_finite() && p.slow_us >= 0.0 && p.slow_us <= 1e6) {
            return Err(ConfigError::new(
                format!("laws.{NAME}.slow_us"),
                p.slow_us,
                "must be in [0, 1e6]",
            ));
        }
        Ok(Self {
            base: ComputedTorque::new(NAME, ctx.nominal, ctx),
            mode,
            after_s: p.after_s,
            slow_ns: (p.slow_us * 1e3) as u64,
            t0: None,
        })
    }
}

fn burn(ns: u64) {
    let t = std::time::Instant::now();
    while (t.elapsed().as_nanos() as u64) < ns {
        core::hint::spin_loop();
    }
}

impl Controller for FaultInjector {
    fn name(&self) -> &'static str {
        NAME
    }
    fn activate(&mut self, input: &ControlInput) {
        self.t0 = Some(input.t);
        self.base.activate(input);
    }
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let tau = self.base.update(i)?;
        let due = i.t - self.t0.unwrap_or(i.t) >= self.after_s;
        if !due {
            return Ok(tau);
        }
        match self.mode {
            Mode::None => Ok(tau),
            Mode::Nan => Ok(Vector2::new(f64::NAN, tau[1])),
            Mode::Diverge => Err(LawError::Diverged),
            Mode::Panic => panic!("fault-injector: panic inside update() as configured"),
            Mode::Slow => {
                burn(self.slow_ns);
                Ok(tau)
            }
            Mode::Huge => Ok(Vector2::new(1e9, -1e9)),
        }
    }
}
