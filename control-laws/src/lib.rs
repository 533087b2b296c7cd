//! The control laws, one file each, behind the [`Controller`] trait.
//!
//! The lifecycle follows ros2_control: a law is *configured* from typed
//! parameters off the control thread ([`LawSpec::build`]: parsing, validation and
//! every allocation happen there), *activated* from the current measurement at a
//! tick boundary ([`Controller::activate`]), then *updated* once per period
//! ([`Controller::update`]), which must not allocate, lock, log or make a syscall.
//! The manager (the daemon, or the in-process runner) owns timing and switching;
//! a law only computes.

mod adaptive_common;
pub mod adaptive_direct;
pub mod adaptive_indirect;
pub mod any_arm;
pub mod closed_loop;
pub mod control_core;
pub mod ct;
mod ct_common;
pub mod external;
pub mod fault_injector;
pub mod hold;
pub mod limits;
pub mod lyapunov;
pub mod mlp;
mod nn_common;
pub mod nn_feedback;
pub mod nn_feedback_error;
pub mod nn_feedforward;
pub mod nn_nonmodel;
pub mod pd;
mod registry;
pub mod slotine_li;
pub mod spec;

pub use registry::{build, describe, find, parameters_markdown, REGISTRY};
pub use spec::{ConfigError, LawSpec};

use arm_model::{ArmModel, Theta};
use nalgebra::Vector2;

/// What a law sees at one tick: the measurement and the setpoint for the tick.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ControlInput {
    /// Time of the tick, s.
    pub t: f64,
    /// The number of the measurement below (the plant's tick that produced
    /// it). Consecutive ticks normally see consecutive numbers; a tick that
    /// bridged a late state sees the same number again, and a realtime loop
    /// that skipped periods sees a jump. Laws that difference measurements
    /// over time (`nn-feedback`) space their samples by it, not by `dt`.
    pub seq: u64,
    /// Control period, s.
    pub dt: f64,
    /// Measured joint positions, velocities and the acceleration of the plant's
    /// last integration step (the paper's direct adaptive law uses it).
    pub q: Vector2<f64>,
    pub qd: Vector2<f64>,
    pub qdd: Vector2<f64>,
    /// Desired q_d, q̇_d, q̈_d.
    pub q_d: Vector2<f64>,
    pub qd_d: Vector2<f64>,
    pub qdd_d: Vector2<f64>,
}

impl ControlInput {
    /// Tracking error e = q_d − q (the paper's sign, section 2.1).
    #[inline]
    pub fn e(&self) -> Vector2<f64> {
        self.q_d - self.q
    }
    /// ė = q̇_d − q̇.
    #[inline]
    pub fn ed(&self) -> Vector2<f64> {
        self.qd_d - self.qd
    }
    /// True when every number is finite; the daemon drops inputs that are not
    /// before they reach a law.
    pub fn is_finite(&self) -> bool {
        [self.q, self.qd, self.qdd, self.q_d, self.qd_d, self.qdd_d]
            .iter()
            .all(|v| v.iter().all(|x| x.is_finite()))
            && self.t.is_finite()
            && self.dt.is_finite()
    }
}

/// Everything a law may be configured against, shared by all laws: the true and
/// nominal models, the gains of the error dynamics, the period.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LawContext {
    /// The plant's true model (only laws that assume an exactly known model,
    /// `pd` and `ct-exact`, may use it).
    pub true_model: ArmModel,
    /// The nominal model (m_p = 0, no friction in the canonical scenario).
    pub nominal: ArmModel,
    /// Diagonal gains K_p, K_v of eq 4.
    pub kp: Vector2<f64>,
    pub kv: Vector2<f64>,
    /// Control period, s.
    pub dt: f64,
}

/// Why a law could not produce a torque this tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawError {
    /// The computed torque or an internal state is NaN or infinite.
    NonFinite,
    /// An internal state (weights, estimates, covariance) left its allowed bound.
    Diverged,
    /// The estimated inertia matrix could not be inverted.
    SingularInertia,
    /// A learned state handed to `read_state` does not fit this law (length,
    /// or a value that is not finite).
    IncompatibleState,
    /// A law computed elsewhere (`external`) sent no answer for this tick
    /// within its budget: the tick counts as an overrun and the fallback
    /// stands in for it (`control_core`, "stand-in").
    NoAnswer,
    /// A law computed elsewhere reported that its update failed.
    External,
}

impl core::fmt::Display for LawError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::NonFinite => "non-finite output",
            Self::Diverged => "internal state diverged",
            Self::SingularInertia => "estimated inertia is singular",
            Self::IncompatibleState => "learned state does not fit this law",
            Self::NoAnswer => "no answer within its budget",
            Self::External => "the law process reported an error in its update",
        })
    }
}
impl std::error::Error for LawError {}

/// A control law. Implementations live one per file in this crate.
pub trait Controller: Send {
    /// The law's name, as in the registry (part of the interface).
    fn name(&self) -> &'static str;

    /// Seeds internal state from the current measurement and setpoint so that the
    /// first update after a switch has no derivative kick and no jump from a
    /// zeroed filter. Called on the control thread at a tick boundary: no
    /// allocation.
    fn activate(&mut self, input: &ControlInput);

    /// One control period: the joint torque τ. No allocation, lock, log or syscall.
    fn update(&mut self, input: &ControlInput) -> Result<Vector2<f64>, LawError>;

    /// The torque that left the limiter on this tick, after [`update`](Self::update)
    /// (what the plant is sent). It differs from the law's own answer under
    /// saturation, slew limiting or a swap's blend; a law whose estimator
    /// reads τ (adaptive-indirect's filtered torque of eq 23) takes this one.
    /// Called by the manager on the control thread: no allocation.
    fn applied(&mut self, _tau: &Vector2<f64>) {}

    /// Current parameter estimate θ̂ = [m_p, v1, v2, C1, C2] for laws that have one.
    fn theta_hat(&self) -> Option<Theta> {
        None
    }

    /// Copies the learned state (θ̂ and Γ, network weights) into `out` and returns
    /// how many numbers it wrote (0: nothing learned). No allocation: the daemon
    /// calls it on the control thread to carry state across a parameter change
    /// or to save it. `out` holds at least [`MAX_STATE`] numbers.
    fn write_state(&self, _out: &mut [f64]) -> usize {
        0
    }

    /// Replaces the learned state with numbers written by `write_state` of the
    /// same law. No allocation. A law with no learned state accepts only `[]`.
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        if v.is_empty() {
            Ok(())
        } else {
            Err(LawError::IncompatibleState)
        }
    }
}

/// A borrowed law is a law: the in-process runner lends the core a law its
/// caller keeps (to read its weights afterwards, say).
impl<T: Controller + ?Sized> Controller for &mut T {
    fn name(&self) -> &'static str {
        (**self).name()
    }
    fn activate(&mut self, input: &ControlInput) {
        (**self).activate(input)
    }
    #[inline]
    fn update(&mut self, input: &ControlInput) -> Result<Vector2<f64>, LawError> {
        (**self).update(input)
    }
    fn applied(&mut self, tau: &Vector2<f64>) {
        (**self).applied(tau)
    }
    fn theta_hat(&self) -> Option<Theta> {
        (**self).theta_hat()
    }
    fn write_state(&self, out: &mut [f64]) -> usize {
        (**self).write_state(out)
    }
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        (**self).read_state(v)
    }
}

/// Most numbers any law's learned state has (the daemon preallocates this;
/// one learned-state message carries it).
pub use vocab::MAX_STATE;

/// Sequential writer/reader of a flat learned-state vector (no allocation).
pub mod state_io {
    use crate::LawError;

    /// Appends `src` at `*n`, if it fits.
    #[inline]
    pub fn put(out: &mut [f64], n: &mut usize, src: &[f64]) {
        let end = (*n + src.len()).min(out.len());
        let k = end - *n;
        out[*n..end].copy_from_slice(&src[..k]);
        *n = end;
    }

    /// Copies the next `dst.len()` numbers from `v` at `*n`; every one must be finite.
    #[inline]
    pub fn take(v: &[f64], n: &mut usize, dst: &mut [f64]) -> Result<(), LawError> {
        let end = *n + dst.len();
        let src = v.get(*n..end).ok_or(LawError::IncompatibleState)?;
        if !src.iter().all(|x| x.is_finite()) {
            return Err(LawError::IncompatibleState);
        }
        dst.copy_from_slice(src);
        *n = end;
        Ok(())
    }

    /// The whole learned state is `src`: writes it, returns the count.
    #[inline]
    pub fn write_all(out: &mut [f64], src: &[f64]) -> usize {
        let mut n = 0;
        put(out, &mut n, src);
        n
    }

    /// The whole learned state is `dst`: `v` must be exactly its length, all
    /// finite; on error `dst` is left as it was.
    #[inline]
    pub fn read_all(v: &[f64], dst: &mut [f64]) -> Result<(), LawError> {
        if v.len() != dst.len() || !v.iter().all(|x| x.is_finite()) {
            return Err(LawError::IncompatibleState);
        }
        dst.copy_from_slice(v);
        Ok(())
    }

    /// `Ok` if all of `v` was consumed.
    #[inline]
    pub fn done(v: &[f64], n: usize) -> Result<(), LawError> {
        if n == v.len() {
            Ok(())
        } else {
            Err(LawError::IncompatibleState)
        }
    }
}

/// `Ok(tau)` if finite, the error otherwise: the check every law ends with.
#[inline]
pub fn finite_or_err(tau: Vector2<f64>) -> Result<Vector2<f64>, LawError> {
    if tau[0].is_finite() && tau[1].is_finite() {
        Ok(tau)
    } else {
        Err(LawError::NonFinite)
    }
}

#[cfg(test)]
mod adaptive_report;
#[cfg(test)]
mod figures;
#[cfg(test)]
mod noalloc;
#[cfg(test)]
mod sensor_tests;
#[cfg(test)]
mod state_tests;
#[cfg(test)]
pub(crate) mod testutil;
