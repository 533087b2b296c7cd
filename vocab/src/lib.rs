//! The vocabulary that the control core and the messages both speak, kept
//! below both so that neither depends on the other (docs/architecture.md):
//!
//! - [`SafeCause`]: why the core holds; on the wire it travels as its
//!   [`SafeCause::code`] (`LoopTelemetry::safe_state`, `LoopStats::safe_state`);
//! - [`MAX_STATE`]: the most numbers any law's learned state has (the core
//!   preallocates it, one `LearnedState` message carries it);
//! - [`LawDescription`]: what a law says of itself (name, summary, parameters
//!   with their values), built by the law registry, answered by `list`;
//! - [`Exit`]: how a process's run ended, as its summary says it
//!   (`"completed"`, `"SIGTERM"`, `"error: …"`).
//!
//! Plain data (serde only): nothing here computes a torque or opens a port.

/// Most numbers any law's learned state has: the core preallocates this much
/// for a save, and one learned-state message holds it whole.
pub const MAX_STATE: usize = 4096;

/// Why the core is in its **hold** safe state (telemetry code = discriminant).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum SafeCause {
    /// No new joint state for `safety.state_latch_ms`.
    StaleState = 1,
    /// No setpoint for `safety.setpoint_latch_ms`.
    SetpointTimeout = 2,
    /// A persistent stream of non-finite joint states.
    NonFiniteInput = 3,
    /// A joint left its position or velocity limits.
    JointLimit = 4,
    /// |e| beyond `tracking_tolerance`: the trajectory is aborted.
    TrackingError = 5,
    /// SIGINT/SIGTERM: controlled stop, then a final zero torque.
    Shutdown = 6,
    /// The law failed and so did the fallback (or the fallback is `hold`).
    LawFault = 7,
    /// The plant's integration failed: its states are flagged
    /// (`FLAG_PLANT_FAULT`), frozen at the last finite one.
    PlantFault = 8,
}

impl SafeCause {
    pub const ALL: [SafeCause; 8] = [
        Self::StaleState,
        Self::SetpointTimeout,
        Self::NonFiniteInput,
        Self::JointLimit,
        Self::TrackingError,
        Self::Shutdown,
        Self::LawFault,
        Self::PlantFault,
    ];
    pub fn as_str(self) -> &'static str {
        match self {
            Self::StaleState => "stale_state",
            Self::SetpointTimeout => "setpoint_timeout",
            Self::NonFiniteInput => "non_finite_input",
            Self::JointLimit => "joint_limit",
            Self::TrackingError => "tracking_error",
            Self::Shutdown => "shutdown",
            Self::LawFault => "law_fault",
            Self::PlantFault => "plant_fault",
        }
    }
    /// The telemetry code (0 is "running").
    pub fn code(self) -> u32 {
        self as u32
    }
    pub fn from_code(c: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.code() == c)
    }
}

impl core::fmt::Display for SafeCause {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// One parameter of a law as `list` shows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamDescription {
    pub key: &'static str,
    /// Its value in the configuration asked about (TOML text); `None` when the
    /// law has no default and the configuration sets none.
    pub value: Option<String>,
    pub doc: &'static str,
}

/// What a law says of itself: the law registry builds these, the control
/// service's `list` reply carries them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LawDescription {
    pub name: &'static str,
    pub summary: &'static str,
    pub params: Vec<ParamDescription>,
}

/// The stop signal that ended a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopSignal {
    /// `SIGINT` (Ctrl-C).
    Int,
    /// `SIGTERM` (the launcher's stop, a service manager's).
    Term,
    /// A stop asked for some other way (`"signal"`).
    Other,
}

impl StopSignal {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Int => "SIGINT",
            Self::Term => "SIGTERM",
            Self::Other => "signal",
        }
    }
}

/// How a process's run ended: the `exit` of its summary.
///
/// Its serde form is a string, stable, and the same the summaries carried
/// before it was typed: `"completed"`, `"SIGINT"`, `"SIGTERM"`, `"signal"`,
/// `"error: <why>"`. Readers match the variant, never the text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Exit {
    /// The run ended as planned (its duration, or the plant's end of run).
    Completed,
    /// A stop signal ended it (a controlled stop: not a failure).
    Stopped(StopSignal),
    /// It failed; why, for a person.
    Error(String),
}

impl Default for Exit {
    /// A summary never told how its run ended counts as failed.
    fn default() -> Self {
        Exit::Error(String::new())
    }
}

impl Exit {
    /// Whether the run failed (the process then exits non-zero).
    pub fn is_error(&self) -> bool {
        matches!(self, Exit::Error(_))
    }

    pub fn is_completed(&self) -> bool {
        *self == Exit::Completed
    }

    /// Completed, or stopped by `signal` (`rt_timing::shutdown::signal_name`).
    pub fn of_signal(signal: Option<&str>) -> Self {
        match signal {
            None => Exit::Completed,
            Some("SIGINT") => Exit::Stopped(StopSignal::Int),
            Some("SIGTERM") => Exit::Stopped(StopSignal::Term),
            Some(_) => Exit::Stopped(StopSignal::Other),
        }
    }

    /// The summary's text form.
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "completed" => Exit::Completed,
            "SIGINT" => Exit::Stopped(StopSignal::Int),
            "SIGTERM" => Exit::Stopped(StopSignal::Term),
            "signal" => Exit::Stopped(StopSignal::Other),
            "error" => Exit::Error(String::new()),
            _ => Exit::Error(s.strip_prefix("error: ")?.to_string()),
        })
    }
}

impl core::fmt::Display for Exit {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Exit::Completed => f.write_str("completed"),
            Exit::Stopped(s) => f.write_str(s.as_str()),
            Exit::Error(why) if why.is_empty() => f.write_str("error"),
            Exit::Error(why) => write!(f, "error: {why}"),
        }
    }
}

impl serde::Serialize for Exit {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> serde::Deserialize<'de> for Exit {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Exit::parse(&s).ok_or_else(|| {
            serde::de::Error::custom(format!(
                "exit {s:?}: want \"completed\", \"SIGINT\", \"SIGTERM\", \"signal\" or \"error: …\""
            ))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_cause_round_trips_through_its_code_and_zero_is_running() {
        for c in SafeCause::ALL {
            assert_eq!(SafeCause::from_code(c.code()), Some(c));
        }
        assert_eq!(SafeCause::from_code(0), None);
        assert_eq!(SafeCause::from_code(9), None);
        let names: std::collections::BTreeSet<_> =
            SafeCause::ALL.iter().map(|c| c.as_str()).collect();
        assert_eq!(names.len(), SafeCause::ALL.len(), "names are distinct");
    }

    #[test]
    fn an_exit_keeps_the_text_form_the_summaries_always_had() {
        for (e, text) in [
            (Exit::Completed, "completed"),
            (Exit::Stopped(StopSignal::Int), "SIGINT"),
            (Exit::Stopped(StopSignal::Term), "SIGTERM"),
            (Exit::Stopped(StopSignal::Other), "signal"),
            (
                Exit::Error("no setpoint for tick 0".into()),
                "error: no setpoint for tick 0",
            ),
            (Exit::Error(String::new()), "error"),
        ] {
            let json = serde_json::to_string(&e).unwrap();
            assert_eq!(json, format!("{text:?}"));
            assert_eq!(serde_json::from_str::<Exit>(&json).unwrap(), e);
        }
        assert!(Exit::default().is_error());
        assert_eq!(Exit::of_signal(None), Exit::Completed);
        assert_eq!(
            Exit::of_signal(Some("SIGTERM")),
            Exit::Stopped(StopSignal::Term)
        );
        let e = serde_json::from_str::<Exit>("\"finished\"").unwrap_err();
        assert!(e.to_string().contains("exit \"finished\""), "{e}");
    }
}
