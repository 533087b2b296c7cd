//! The daemon's watchdogs and safe states. Every check runs on the control
//! thread, fixed-size, before and after the law; every transition into a safe
//! state is latched here and reported to the supervisor (which logs it once).
//! Leaving one needs an explicit reset.

use control_laws::hold::Hold;
use control_laws::limits::TorqueLimiter;
use control_laws::ControlInput;
use nalgebra::Vector2;
use rt_timing::watchdog::{Gap, GapWatch};
use scenario::{SafetyCfg, ScenarioConfig};

pub use ipc_types::SafeCause;

/// Why a law was replaced by the fallback.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LawFault {
    Failed(control_laws::LawError),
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
    /// Consecutive non-finite joint states (set by the drain).
    pub nonfinite: u32,
    /// Consecutive overruns of the compute budget.
    pub overruns: u32,
    pub budget_ns: u64,
    /// Ticks left of the controlled stop.
    pub stopping: Option<u64>,
}

impl Guard {
    pub fn new(cfg: &ScenarioConfig) -> Self {
        Self {
            cfg: cfg.safety.clone(),
            latched: None,
            hold: Hold::new(&cfg.law_context()),
            limiter: cfg.limiter(),
            state: GapWatch::new(cfg.safety.state_grace_ms, cfg.safety.state_latch_ms),
            setpoint: GapWatch::new(cfg.safety.setpoint_grace_ms, cfg.safety.setpoint_latch_ms),
            state_gap: Gap::Fresh,
            setpoint_gap: Gap::Fresh,
            nonfinite: 0,
            overruns: 0,
            budget_ns: (cfg.safety.compute_budget_us * 1e3) as u64,
            stopping: None,
        }
    }

    /// The first watchdog that trips on this tick's input, if any.
    #[inline]
    pub fn check(&self, i: &ControlInput) -> Option<SafeCause> {
        let c = &self.cfg;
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
        for j in 0..2 {
            if i.q[j] < c.q_min[j] || i.q[j] > c.q_max[j] || i.qd[j].abs() > c.qd_max[j] {
                return Some(SafeCause::JointLimit);
            }
        }
        let e = i.e();
        if e[0].abs() > c.tracking_tolerance || e[1].abs() > c.tracking_tolerance {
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
        let still = if self.state.in_gap() {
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
