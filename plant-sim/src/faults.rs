//! The plant's fault bookkeeping: why commands were dropped, the safe state and
//! its history, and the summary fields that go with them.
//!
//! Every list is allocated once at start with a fixed capacity, so recording an
//! event on the control path never allocates; events beyond the capacity are
//! only counted.

use scenario::PlantSimCfg;

/// Why the plant is in its safe state (zero torque or the brake).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeCause {
    /// No fresh torque for `command_latch_ms`: left when a fresh command
    /// stream arrives.
    CommandTimeout,
    /// A joint left its position or speed limits: latched for the rest of the run.
    JointLimit,
    /// The integration failed (non-finite or runaway state): the state stays
    /// the last finite one and the run stops in order.
    PlantFault,
}

impl SafeCause {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::CommandTimeout => "command_timeout",
            Self::JointLimit => "joint_limit",
            Self::PlantFault => "plant_fault",
        }
    }
}

/// Why the integration failed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FaultCause {
    /// The step produced a non-finite state (arm-model's `IntegrationError`).
    NonFinite,
    /// The step was finite but created this much energy (J) beyond the
    /// torque's work (`scenario::WorldBounds::runaway`).
    Runaway(f64),
}

impl FaultCause {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::Runaway(_) => "runaway",
        }
    }
}

impl core::fmt::Display for FaultCause {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite => f.write_str("integration produced a non-finite state"),
            Self::Runaway(e) => write!(
                f,
                "integration ran away: the step created {e:.3e} J the torque did not put in"
            ),
        }
    }
}

/// The step that failed, and the state the plant kept.
#[derive(Debug, Clone, Copy)]
pub struct PlantFault {
    /// The tick whose step failed (its state is the one kept).
    pub tick: u64,
    pub cause: FaultCause,
    /// The torque held over that step.
    pub tau: [f64; 2],
    /// The last finite state, kept and published from then on.
    pub q: [f64; 2],
    pub qd: [f64; 2],
    /// Forced by `--test-nonfinite-at-tick` (tests only).
    pub forced: bool,
    /// The first state published flagged, and whether a command answering
    /// it (or a later one) arrived before the plant stopped.
    pub flagged_from: Option<u64>,
    pub answered: bool,
}

/// Why a torque command was dropped before reaching the integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reject {
    /// NaN or ±Inf in τ.
    NonFinite,
    /// `seq` not greater than the last accepted one of its stream (duplicate,
    /// replay, reordering).
    SeqNotIncreasing,
    /// `state_seq` names a state the plant has not published yet.
    FutureStateSeq,
    /// `state_seq` older than the command timeout: computed from a stale state.
    StaleStateSeq,
    /// `stamp_ns` later than the plant's clock.
    FutureStamp,
    /// From a second publisher while the followed stream is live.
    OtherStream,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct Rejected {
    pub non_finite: u64,
    pub seq_not_increasing: u64,
    pub future_state_seq: u64,
    pub stale_state_seq: u64,
    pub future_stamp: u64,
    pub other_stream: u64,
}

impl Reject {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::NonFinite => "non_finite",
            Self::SeqNotIncreasing => "seq_not_increasing",
            Self::FutureStateSeq => "future_state_seq",
            Self::StaleStateSeq => "stale_state_seq",
            Self::FutureStamp => "future_stamp",
            Self::OtherStream => "other_stream",
        }
    }
}

impl Rejected {
    #[inline]
    pub fn count(&mut self, r: Reject) {
        let c = match r {
            Reject::NonFinite => &mut self.non_finite,
            Reject::SeqNotIncreasing => &mut self.seq_not_increasing,
            Reject::FutureStateSeq => &mut self.future_state_seq,
            Reject::StaleStateSeq => &mut self.stale_state_seq,
            Reject::FutureStamp => &mut self.future_stamp,
            Reject::OtherStream => &mut self.other_stream,
        };
        *c += 1;
    }
    pub fn total(&self) -> u64 {
        self.non_finite
            + self.seq_not_increasing
            + self.future_state_seq
            + self.stale_state_seq
            + self.future_stamp
            + self.other_stream
    }
}

/// One entry into the command-timeout safe state.
#[derive(Debug, Clone, Copy)]
pub struct Detection {
    /// The first step run on the safe-state torque.
    pub tick: u64,
    /// Periods (plant deadlines) from the tick in which the last command
    /// arrived to that step: the timeout as the plant counts it.
    pub periods: u64,
    /// Wall time from the last command's arrival to the decision, ns.
    pub since_arrival_ns: u64,
    /// CLOCK_MONOTONIC time of the decision, ns.
    pub at_ns: u64,
}

#[derive(Debug, Clone, Copy)]
pub struct SafeEvent {
    pub tick: u64,
    pub at_ns: u64,
    pub cause: SafeCause,
    pub enter: bool,
}

#[derive(Debug, Clone, Copy)]
pub struct LimitHit {
    pub tick: u64,
    /// 0-based joint index.
    pub joint: usize,
    /// "q" or "qd".
    pub quantity: &'static str,
    pub value: f64,
    pub limit: f64,
}

const MAX_EVENTS: usize = 1024;

pub struct Faults {
    pub safe: Option<SafeCause>,
    pub rejected: Rejected,
    /// Commands taken into the zero-order hold (the only way to the integrator).
    pub accepted_commands: u64,
    pub detections: Vec<Detection>,
    pub events: Vec<SafeEvent>,
    /// Events that did not fit in the preallocated lists.
    pub events_dropped: u64,
    /// Steps after which a joint was beyond a limit.
    pub limit_violations: u64,
    /// The first limit hit (the one that latched the safe state).
    pub joint_limit: Option<LimitHit>,
    /// The integration's failure, if it failed.
    pub plant_fault: Option<PlantFault>,
    cfg: PlantSimCfg,
    period_ns: u64,
}

impl Faults {
    pub fn new(cfg: &PlantSimCfg, period_ns: u64) -> Self {
        Self {
            safe: None,
            rejected: Rejected::default(),
            accepted_commands: 0,
            detections: Vec::with_capacity(MAX_EVENTS),
            events: Vec::with_capacity(MAX_EVENTS),
            events_dropped: 0,
            limit_violations: 0,
            joint_limit: None,
            plant_fault: None,
            cfg: *cfg,
            period_ns,
        }
    }

    fn push_event(&mut self, e: SafeEvent) {
        if self.events.len() < self.events.capacity() {
            self.events.push(e);
        } else {
            self.events_dropped += 1;
        }
    }

    pub fn enter(&mut self, tick: u64, at_ns: u64, cause: SafeCause) {
        self.safe = Some(cause);
        self.push_event(SafeEvent {
            tick,
            at_ns,
            cause,
            enter: true,
        });
    }

    pub fn leave(&mut self, tick: u64, cause: SafeCause) {
        self.safe = None;
        self.push_event(SafeEvent {
            tick,
            at_ns: rt_timing::now_ns(),
            cause,
            enter: false,
        });
    }

    pub fn detected(&mut self, tick: u64, periods: u64, since_arrival_ns: u64, at_ns: u64) {
        if self.detections.len() < self.detections.capacity() {
            self.detections.push(Detection {
                tick,
                periods,
                since_arrival_ns,
                at_ns,
            });
        } else {
            self.events_dropped += 1;
        }
    }

    /// The fault fields of the summary (only the plant has them).
    pub fn summary_fields(&self) -> serde_json::Map<String, serde_json::Value> {
        use serde_json::json;
        let num = |x: f64| {
            if x.is_finite() {
                json!(x)
            } else {
                serde_json::Value::Null
            }
        };
        let detections: Vec<_> = self
            .detections
            .iter()
            .map(|d| {
                json!({
                    "tick": d.tick,
                    "periods": d.periods,
                    "since_arrival_ns": d.since_arrival_ns,
                    "since_arrival_periods": num(d.since_arrival_ns as f64 / self.period_ns as f64),
                    "at_ns": d.at_ns,
                })
            })
            .collect();
        let events: Vec<_> = self
            .events
            .iter()
            .map(|e| {
                json!({
                    "tick": e.tick,
                    "at_ns": e.at_ns,
                    "event": if e.enter { "enter" } else { "leave" },
                    "cause": e.cause.as_str(),
                })
            })
            .collect();
        let joint_limit = self.joint_limit.as_ref().map(|h| {
            json!({
                "tick": h.tick,
                "joint": h.joint + 1,
                "quantity": h.quantity,
                "value": num(h.value),
                "limit": num(h.limit),
            })
        });
        let plant_fault = self.plant_fault.as_ref().map(|f| {
            json!({
                "tick": f.tick,
                "cause": f.cause.as_str(),
                "detail": f.cause.to_string(),
                "energy_excess_j": match f.cause {
                    FaultCause::Runaway(e) => num(e),
                    FaultCause::NonFinite => serde_json::Value::Null,
                },
                "tau": f.tau.map(num),
                "q": f.q.map(num),
                "qd": f.qd.map(num),
                "forced": f.forced,
                "flagged_from": f.flagged_from,
                "answered": f.answered,
            })
        });
        let r = &self.rejected;
        let v = json!({
            "safe_state": self.safe.map(|c| c.as_str()),
            "command_timeout_detections": detections,
            "safe_state_events": events,
            "events_dropped": self.events_dropped,
            "joint_limit_violations": self.limit_violations,
            "joint_limit": joint_limit,
            "plant_fault": plant_fault,
            "accepted_commands": self.accepted_commands,
            "rejected": {
                "non_finite": r.non_finite,
                "seq_not_increasing": r.seq_not_increasing,
                "future_state_seq": r.future_state_seq,
                "stale_state_seq": r.stale_state_seq,
                "future_stamp": r.future_stamp,
                "other_stream": r.other_stream,
            },
            "command_grace_ms": num(self.cfg.command_grace_ms),
            "command_latch_ms": num(self.cfg.command_latch_ms),
            "brake_damping": num(self.cfg.brake_damping),
            "period_ns": self.period_ns,
        });
        match v {
            serde_json::Value::Object(m) => m,
            _ => serde_json::Map::new(),
        }
    }
}
