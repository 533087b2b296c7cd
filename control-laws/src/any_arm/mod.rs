//! Laws for any serial arm (issue 27 item 3, first slice): `pd` (+ gravity),
//! `ct-exact` and `ct-nominal` over `dynamics::Model`, for up to
//! [`MAX_JOINTS`] joints, run in-process by [`run`].
//!
//! The paper's arm keeps its own laws ([`crate::Controller`], closed forms of
//! `arm-model`), so that Table 1 stays bit for bit. These laws take the same
//! lifecycle: built from their parameters (configure), [`ArmLaw::activate`]
//! at a tick boundary, [`ArmLaw::update`] each period with no allocation.
//!
//! What each law may read (the rule of the paper's arm): `ct-exact` and `pd`
//! may read the true model, every other law the nominal one, which is the
//! URDF with no payload and no friction ([`ArmContext`]).

// joint-indexed maths reads as the equations
#![allow(clippy::needless_range_loop)]

pub mod ct;
pub mod pd;
pub mod run;

use dynamics::{Model, MAX_JOINTS};

use crate::LawError;

/// One period's input, the first `dof` entries used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmInput {
    pub dof: usize,
    /// Measured joint positions and velocities.
    pub q: [f64; MAX_JOINTS],
    pub qd: [f64; MAX_JOINTS],
    /// Setpoint q_d, q̇_d, q̈_d.
    pub q_d: [f64; MAX_JOINTS],
    pub qd_d: [f64; MAX_JOINTS],
    pub qdd_d: [f64; MAX_JOINTS],
}

impl ArmInput {
    /// e = q_d − q (the paper's sign).
    pub fn e(&self, j: usize) -> f64 {
        self.q_d[j] - self.q[j]
    }
    /// ė = q̇_d − q̇.
    pub fn ed(&self, j: usize) -> f64 {
        self.qd_d[j] - self.qd[j]
    }
}

/// What a law is built against.
#[derive(Debug, Clone)]
pub struct ArmContext {
    /// The plant's model (payload and friction included): `pd`, `ct-exact` only.
    pub true_model: Model,
    /// The URDF as is: no payload, no friction.
    pub nominal: Model,
    /// Control period, s.
    pub dt: f64,
}

impl ArmContext {
    /// The nominal model of `true_model`: the same URDF and armature, no
    /// payload, no friction.
    pub fn new(true_model: Model, dt: f64) -> Self {
        let mut nominal = true_model.clone();
        let n = nominal.nv();
        let zero = [0.0; MAX_JOINTS];
        nominal
            .set_payload(dynamics::Payload::NONE)
            .expect("no payload is a valid payload");
        nominal
            .set_friction(&zero[..n], &zero[..n])
            .expect("zero friction is valid");
        Self {
            true_model,
            nominal,
            dt,
        }
    }

    pub fn dof(&self) -> usize {
        self.true_model.nv()
    }
}

/// A law for any arm.
pub trait ArmLaw: Send {
    fn name(&self) -> &'static str;
    /// Seeds internal state from the measurement and setpoint (no allocation).
    fn activate(&mut self, input: &ArmInput);
    /// One period: τ into `tau[..dof]`. No allocation, lock, log or syscall.
    fn update(&mut self, input: &ArmInput, tau: &mut [f64]) -> Result<(), LawError>;
    /// Per-joint K_p and K_v, for the summary.
    fn gains(&self) -> (&[f64], &[f64]);
}

/// Why a law could not be built for an arm.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArmLawError {
    #[error(
        "law {0:?} is not available for an n-joint arm yet (issue 27): pd, ct-exact and \
         ct-nominal are"
    )]
    NotForThisArm(String),
    #[error("{law}: unknown parameter {key:?} (known: kp, kv, bandwidth_hz, zeta)")]
    UnknownParam { law: &'static str, key: String },
    #[error("{law}: {key} = {value}: {why}")]
    BadValue {
        law: &'static str,
        key: String,
        value: String,
        why: String,
    },
}

/// Per-joint K_p, K_v from `[laws.NAME]`: `kp = [..]`, `kv = [..]` given per
/// joint, or else `bandwidth_hz` (default 2) and `zeta` (default 1) as
/// K_p = ω², K_v = 2ζω (`arm_sim::Gains`).
pub fn gains_from(
    law: &'static str,
    params: &toml::Table,
    dof: usize,
) -> Result<arm_sim::Gains, ArmLawError> {
    let bad = |key: &str, value: String, why: &str| ArmLawError::BadValue {
        law,
        key: key.into(),
        value,
        why: why.into(),
    };
    for key in params.keys() {
        if !["kp", "kv", "bandwidth_hz", "zeta"].contains(&key.as_str()) {
            return Err(ArmLawError::UnknownParam {
                law,
                key: key.clone(),
            });
        }
    }
    let number = |key: &str, default: f64| -> Result<f64, ArmLawError> {
        match params.get(key) {
            None => Ok(default),
            Some(v) => {
                let x = v
                    .as_float()
                    .or_else(|| v.as_integer().map(|i| i as f64))
                    .ok_or_else(|| bad(key, v.to_string(), "want a number"))?;
                if x.is_finite() && x > 0.0 {
                    Ok(x)
                } else {
                    Err(bad(key, v.to_string(), "want a finite number > 0"))
                }
            }
        }
    };
    let bw = number("bandwidth_hz", arm_sim::gains::DEFAULT_BANDWIDTH_HZ)?;
    let zeta = number("zeta", arm_sim::gains::DEFAULT_ZETA)?;
    let mut g = arm_sim::Gains::from_bandwidth(dof, bw, zeta);
    for (key, out) in [("kp", &mut g.kp), ("kv", &mut g.kv)] {
        let Some(v) = params.get(key) else { continue };
        let arr = v
            .as_array()
            .ok_or_else(|| bad(key, v.to_string(), "want one number per joint"))?;
        if arr.len() != dof {
            return Err(bad(
                key,
                v.to_string(),
                &format!("{} values for {dof} joints", arr.len()),
            ));
        }
        for (j, x) in arr.iter().enumerate() {
            let x = x
                .as_float()
                .or_else(|| x.as_integer().map(|i| i as f64))
                .filter(|x| x.is_finite() && *x >= 0.0)
                .ok_or_else(|| bad(key, v.to_string(), &format!("joint {j}: want ≥ 0")))?;
            out[j] = x;
        }
    }
    Ok(g)
}

/// The laws that exist for any arm.
pub const ARM_LAWS: [&str; 3] = ["pd", "ct-exact", "ct-nominal"];

/// Builds law `name` for the arm of `ctx` (configure).
pub fn build(
    name: &str,
    params: &toml::Table,
    ctx: &ArmContext,
) -> Result<Box<dyn ArmLaw>, ArmLawError> {
    let dof = ctx.dof();
    match name {
        "pd" => Ok(Box::new(pd::PdGravity::new(
            gains_from("pd", params, dof)?,
            ctx,
        ))),
        "ct-exact" => Ok(Box::new(ct::ArmComputedTorque::new(
            "ct-exact",
            ctx.true_model.clone(),
            gains_from("ct-exact", params, dof)?,
        ))),
        "ct-nominal" => Ok(Box::new(ct::ArmComputedTorque::new(
            "ct-nominal",
            ctx.nominal.clone(),
            gains_from("ct-nominal", params, dof)?,
        ))),
        other => Err(ArmLawError::NotForThisArm(other.to_string())),
    }
}

pub(crate) fn check_finite(tau: &[f64]) -> Result<(), LawError> {
    if tau.iter().all(|t| t.is_finite()) {
        Ok(())
    } else {
        Err(LawError::NonFinite)
    }
}

#[cfg(test)]
mod tests;
