//! The watchdogs, limits and safe states of a control tick. Every check is
//! fixed-size and runs on the control thread, before and after the law; every
//! transition into a safe state is latched here. Leaving one needs an
//! explicit reset.

use nalgebra::Vector2;
use rt_timing::watchdog::{Gap, GapWatch};
use serde::{Deserialize, Serialize};

use crate::hold::Hold;
use crate::limits::TorqueLimiter;
use crate::{ControlInput, LawContext, LawError};

/// Default watchdog thresholds, ms (derivation: README, "Watchdogs"): above
/// the stalls a shared, non-real-time 2-vCPU machine inflicts on a healthy
/// loop, so that only a real fault latches. `config/strict-rt.toml` has the
/// 3 ms settings for a PREEMPT_RT machine.
pub const DEFAULT_GRACE_MS: f64 = 20.0;
pub const DEFAULT_LATCH_MS: f64 = 250.0;

/// The control core's watchdogs, limits and safe states (`[safety]` of a
/// scenario).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SafetyCfg {
    /// A gap in the joint-state stream shorter than this is bridged without
    /// remark (the law runs on the last state, the gap is counted), ms.
    pub state_grace_ms: f64,
    /// No new joint state for this long (and for at least three of the
    /// daemon's own ticks): hold (`stale_state`), latched, ms.
    pub state_latch_ms: f64,
    /// As `state_grace_ms`, for the setpoint stream: the last reachable
    /// setpoint is held meanwhile, ms.
    pub setpoint_grace_ms: f64,
    /// No setpoint for this long (and three ticks): hold (`setpoint_timeout`), ms.
    pub setpoint_latch_ms: f64,
    /// This many consecutive non-finite joint states: hold (`non_finite_input`).
    pub nonfinite_limit: u32,
    /// Torque saturation per joint, N·m.
    pub tau_max: [f64; 2],
    /// Torque slew-rate limit per joint, N·m/s.
    pub slew_max: [f64; 2],
    /// Joint position limits, rad, and velocity limit, rad/s: outside, hold (`joint_limit`).
    pub q_min: [f64; 2],
    pub q_max: [f64; 2],
    pub qd_max: [f64; 2],
    /// |e_i| above this, rad: abort the trajectory and hold (`tracking_error`).
    pub tracking_tolerance: f64,
    /// Law used when the active one fails (non-finite, diverged, panic,
    /// overruns): a law name or "hold".
    pub fallback: String,
    /// A law's update() longer than this is an overrun, µs.
    pub compute_budget_us: f64,
    /// This many consecutive overruns: fallback law.
    pub overrun_limit: u32,
    /// On SIGINT/SIGTERM in realtime: hold this long, then a final zero torque, s.
    pub stop_hold_s: f64,
}

impl Default for SafetyCfg {
    fn default() -> Self {
        Self {
            state_grace_ms: DEFAULT_GRACE_MS,
            state_latch_ms: DEFAULT_LATCH_MS,
            setpoint_grace_ms: DEFAULT_GRACE_MS,
            setpoint_latch_ms: DEFAULT_LATCH_MS,
            nonfinite_limit: 3,
            tau_max: [400.0, 150.0],
            slew_max: [2e5, 1e5],
            q_min: [-3.2, -3.2],
            q_max: [3.2, 3.2],
            qd_max: [10.0, 10.0],
            tracking_tolerance: 1.0,
            fallback: "pd".into(),
            compute_budget_us: 300.0,
            overrun_limit: 10,
            stop_hold_s: 0.2,
        }
    }
}

impl SafetyCfg {
    /// No limit, no watchdog that could trip, no fallback: the law alone, as
    /// the law unit tests run it (the torque limiter lets everything through).
    pub fn unguarded() -> Self {
        Self {
            state_grace_ms: f64::INFINITY,
            state_latch_ms: f64::INFINITY,
            setpoint_grace_ms: f64::INFINITY,
            setpoint_latch_ms: f64::INFINITY,
            nonfinite_limit: u32::MAX,
            tau_max: [f64::INFINITY; 2],
            slew_max: [f64::INFINITY; 2],
            q_min: [f64::NEG_INFINITY; 2],
            q_max: [f64::INFINITY; 2],
            qd_max: [f64::INFINITY; 2],
            tracking_tolerance: f64::INFINITY,
            fallback: "hold".into(),
            compute_budget_us: f64::INFINITY,
            overrun_limit: u32::MAX,
            stop_hold_s: 0.0,
        }
    }
}

/// Why the core is in its **hold** safe state: the shared vocabulary (the
/// messages carry its code), defined below both laws and messages.
pub use vocab::SafeCause;

/// Why a law was replaced by the fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawFault {
    Failed(LawError),
    Panicked,
    Overran,
}

impl core::fmt::Display for LawFault {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Failed(e) => write!(f, "{e}"),
            Self::Panicked => f.write_str("panicked inside update()"),
            Self::Overran => f.write_str("overran its compute budget repeatedly"),
        }
    }
}

pub struct Guard {
    pub cfg: SafetyCfg,
    pub latched: Option<SafeCause>,
    pub hold: Hold,
    pub limiter: TorqueLimiter,
    /// The graded watchdogs on the joint-state and setpoint streams, and what
    /// each found on this tick.
    pub state: GapWatch,
    pub setpoint: GapWatch,
    pub state_gap: Gap,
    pub setpoint_gap: Gap,
    /// Consecutive non-finite joint states of the followed stream.
    pub nonfinite: u32,
    /// Consecutive overruns of the compute budget.
    pub overruns: u32,
    pub budget_ns: u64,
    /// Ticks left of the controlled stop.
    pub stopping: Option<u64>,
    /// The newest state says the plant's integration failed.
    pub plant_fault: bool,
}

impl Guard {
    pub fn new(cfg: &SafetyCfg, ctx: &LawContext) -> Self {
        Self {
            cfg: cfg.clone(),
            latched: None,
            hold: Hold::new(ctx),
            limiter: TorqueLimiter::new(
                Vector2::from(cfg.tau_max),
                Vector2::from(cfg.slew_max),
                ctx.dt,
            ),
            state: GapWatch::new(cfg.state_grace_ms, cfg.state_latch_ms),
            setpoint: GapWatch::new(cfg.setpoint_grace_ms, cfg.setpoint_latch_ms),
            state_gap: Gap::Fresh,
            setpoint_gap: Gap::Fresh,
            nonfinite: 0,
            overruns: 0,
            budget_ns: (cfg.compute_budget_us * 1e3).min(u64::MAX as f64) as u64,
            stopping: None,
            plant_fault: false,
        }
    }

    /// The first watchdog that trips on this tick's input, if any.
    #[inline]
    pub fn check(&self, i: &ControlInput) -> Option<SafeCause> {
        let c = &self.cfg;
        // The plant's own failure first: everything else it causes (a frozen
        // state, an error that grows) follows from it.
        if self.plant_fault {
            return Some(SafeCause::PlantFault);
        }
        // Non-finite first: a stream of NaN states also stops fresh states, and
        // the cause should name the NaNs.
        if self.nonfinite >= c.nonfinite_limit {
            return Some(SafeCause::NonFiniteInput);
        }
        if self.state_gap == Gap::Latch {
            return Some(SafeCause::StaleState);
        }
        if self.setpoint_gap == Gap::Latch {
            return Some(SafeCause::SetpointTimeout);
        }
        for j in 0..i.q.len() {
            if i.q[j] < c.q_min[j] || i.q[j] > c.q_max[j] || i.qd[j].abs() > c.qd_max[j] {
                return Some(SafeCause::JointLimit);
            }
        }
        if i.e().iter().any(|e| e.abs() > c.tracking_tolerance) {
            return Some(SafeCause::TrackingError);
        }
        None
    }

    /// Latches `cause` and starts holding at `q`. Returns true if this is a new
    /// transition (to be reported once).
    #[inline]
    pub fn latch(&mut self, cause: SafeCause, q: Vector2<f64>) -> bool {
        if self.latched.is_some() {
            return false;
        }
        self.latched = Some(cause);
        self.hold.engage(q);
        true
    }

    /// Leaves the latched state if its condition has cleared. Returns the cause
    /// left, or the one still holding.
    pub fn reset(&mut self, i: &ControlInput) -> Result<Option<SafeCause>, SafeCause> {
        let Some(cause) = self.latched else {
            return Ok(None);
        };
        if cause == SafeCause::Shutdown {
            return Err(cause);
        }
        // An input still missing keeps the hold; otherwise the conditions
        // must trip afresh.
        let still = if self.plant_fault {
            Some(SafeCause::PlantFault)
        } else if self.state.in_gap() {
            Some(SafeCause::StaleState)
        } else if self.nonfinite > 0 {
            Some(SafeCause::NonFiniteInput)
        } else if self.setpoint.in_gap() {
            Some(SafeCause::SetpointTimeout)
        } else {
            match self.check(i) {
                Some(SafeCause::TrackingError) | None => None,
                other => other,
            }
        };
        if let Some(c) = still {
            return Err(c);
        }
        self.overruns = 0;
        self.latched = None;
        Ok(Some(cause))
    }
}
