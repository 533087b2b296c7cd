//! The errors of loading a scenario and of the shared command-line options.
//! Each names what a user has to change: the file, the key, the bad value.

/// A scenario that cannot be used, naming the file and the problem.
#[derive(Debug, thiserror::Error)]
#[error("config {file}: {kind}")]
pub struct ConfigFileError {
    /// The path as given, or `<canonical>` for the compiled-in scenario.
    pub file: String,
    pub kind: ConfigFileErrorKind,
}

/// What was wrong with a scenario file.
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileErrorKind {
    /// The file could not be read.
    #[error("cannot read: {0}")]
    Read(#[source] std::io::Error),
    /// Not TOML, an unknown key or a value of the wrong type (the TOML
    /// parser's message, on one line, with the key and its line).
    #[error("{}", one_line(.0))]
    Syntax(#[source] toml::de::Error),
    /// `base = ...` names something other than the canonical scenario.
    #[error("base = {0}: the only base a scenario can name is \"canonical\"")]
    UnknownBase(String),
    /// The file could not be laid over the canonical scenario.
    #[error("cannot lay this file over the canonical scenario: {0}")]
    Merge(#[source] toml::ser::Error),
    /// Every key parsed, but a value breaks its rule.
    #[error(transparent)]
    Invalid(#[from] InvalidConfig),
    /// A command-line option that overrides a key (`--rate-hz`) made the
    /// scenario invalid.
    #[error("{option}: {error}")]
    Override {
        option: &'static str,
        error: InvalidConfig,
    },
}

/// The TOML parser's message (which points at the line with a caret) on one line.
fn one_line(e: &toml::de::Error) -> String {
    e.to_string().trim_end().replace('\n', " | ")
}

impl ConfigFileError {
    /// The problem without the file, as one line.
    pub fn message(&self) -> String {
        self.kind.to_string()
    }
}

/// A scenario value that breaks its rule ([`crate::ScenarioConfig::validate`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InvalidConfig {
    /// `[plant]` or `[nominal]`: a parameter no physical arm can have.
    #[error("{table}.{error}")]
    Arm {
        table: &'static str,
        error: arm_model::ParamError,
    },
    /// One key's value breaks its rule.
    #[error("{key} = {value}: {rule}")]
    Value {
        key: String,
        value: String,
        rule: String,
    },
    /// Keys that must agree with each other (limits, a state inside them) do not.
    #[error("{}: {rule}", pairs.iter().map(|(k, v)| format!("{k} = {v}")).collect::<Vec<_>>().join(", "))]
    Values {
        pairs: Vec<(String, String)>,
        rule: String,
    },
    /// A joint's gains make the sampled error dynamics unstable at the rate.
    #[error(
        "gains.kp[{joint}] = {kp}, gains.kv[{joint}] = {kv} at timing.rate_hz = {rate_hz}: {bound} \
         (docs/controllers.md, \"Gains at the control rate\")"
    )]
    SampledGains {
        joint: usize,
        kp: f64,
        kv: f64,
        rate_hz: f64,
        bound: GainBoundError,
    },
    /// The `[trajectory]` cannot be built.
    #[error(transparent)]
    Trajectory(#[from] trajectory::TrajectoryError),
    /// A `[laws.<name>]` table for a law that does not exist.
    #[error("laws.{name}: unknown law; known: {known}")]
    UnknownLawTable { name: String, known: String },
    /// `[laws.<name>]` is not a table.
    #[error("laws.{name}: must be a table of parameters, got {got}")]
    NotATable { name: String, got: String },
    /// A law refused one of its parameters.
    #[error(transparent)]
    Law(#[from] control_laws::ConfigError),
}

impl InvalidConfig {
    pub(crate) fn value(
        key: impl Into<String>,
        value: impl core::fmt::Display,
        rule: impl Into<String>,
    ) -> Self {
        Self::Value {
            key: key.into(),
            value: value.to_string(),
            rule: rule.into(),
        }
    }

    pub(crate) fn values<const N: usize>(
        pairs: [(String, String); N],
        rule: impl Into<String>,
    ) -> Self {
        Self::Values {
            pairs: pairs.into(),
            rule: rule.into(),
        }
    }

    /// The dotted key at fault (the first one when several must agree).
    pub fn key(&self) -> String {
        match self {
            Self::Arm { table, error } => format!("{table}.{}", error.key),
            Self::Value { key, .. } => key.clone(),
            Self::Values { pairs, .. } => pairs.first().map(|p| p.0.clone()).unwrap_or_default(),
            Self::SampledGains { joint, .. } => format!("gains.kp[{joint}]"),
            Self::Trajectory(_) => "trajectory".into(),
            Self::UnknownLawTable { name, .. } | Self::NotATable { name, .. } => {
                format!("laws.{name}")
            }
            Self::Law(e) => e.key.clone(),
        }
    }
}

/// Why gains K_p, K_v make the sampled error dynamics unstable at period dt
/// ([`crate::discrete_error_dynamics_stable`]).
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum GainBoundError {
    /// Jury's condition 1 + tr + det > 0 fails: K_v·dt ≥ 2.
    #[error("K_v·dt = {kv_dt:.4} must be below 2: the sampled loop is unstable")]
    KvDt { kv_dt: f64 },
    /// Jury's condition |det| < 1 fails: K_p·dt ≥ 2·K_v.
    #[error("K_p·dt = {kp_dt:.4} must be below 2·K_v = {two_kv:.4}: the sampled loop is unstable")]
    KpDt { kp_dt: f64, two_kv: f64 },
}

/// A shared command-line option with a value that cannot work
/// ([`crate::cli::CommonArgs::check`]).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ArgError {
    #[error("--duration {0}: must be >= 0")]
    Duration(f64),
    #[error("--duration 0 (until Ctrl-C) is only for realtime; lockstep needs a duration")]
    LockstepNeedsDuration,
    #[error("--peer-timeout {0}: must be > 0")]
    PeerTimeout(f64),
    #[error("--handshake-spin-us {0}: at most 1000 (a spin is a bounded wait)")]
    HandshakeSpin(u64),
}
