//! The table of laws: names, parameters with their defaults, constructors.

use crate::{Controller, LawContext};

/// A configuration value a law refused, named as the user wrote it.
#[derive(Debug, Clone, PartialEq)]
pub struct ConfigError {
    /// Dotted path of the key, e.g. `laws.adaptive-direct.eta`.
    pub key: String,
    /// The offending value as written (or empty if the key is unknown).
    pub value: String,
    pub reason: String,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        if self.value.is_empty() {
            write!(f, "{}: {}", self.key, self.reason)
        } else {
            write!(f, "{} = {}: {}", self.key, self.value, self.reason)
        }
    }
}
impl std::error::Error for ConfigError {}

impl ConfigError {
    pub fn new(
        key: impl Into<String>,
        value: impl core::fmt::Display,
        reason: impl Into<String>,
    ) -> Self {
        Self {
            key: key.into(),
            value: value.to_string(),
            reason: reason.into(),
        }
    }
}

/// One entry of the registry.
pub struct LawSpec {
    /// The name used on command lines, in the configuration and in messages.
    pub name: &'static str,
    /// One line for `--help` and `armctl list`.
    pub summary: &'static str,
    /// Parameter names with a one-line description (units, equation).
    pub param_docs: &'static [(&'static str, &'static str)],
    /// The parameter table with every default filled in.
    pub defaults: fn() -> toml::Table,
    /// Builds the law from its `[laws.<name>]` table. Runs off the control thread.
    pub build: BuildFn,
}

/// Builds a law from its parameter table and context (off the control thread).
pub type BuildFn = fn(&toml::Table, &LawContext) -> Result<Box<dyn Controller>, ConfigError>;

/// Every law, in the order of the paper's Table 1 (then the additions).
pub static REGISTRY: &[LawSpec] = &[
    crate::pd::SPEC,
    crate::ct::EXACT_SPEC,
    crate::ct::NOMINAL_SPEC,
    crate::adaptive_direct::SPEC,
    crate::adaptive_indirect::SPEC,
    crate::nn_nonmodel::SPEC,
    crate::nn_feedforward::SPEC,
    crate::nn_feedback::SPEC,
    crate::nn_feedback_error::SPEC,
    crate::slotine_li::SPEC,
    crate::fault_injector::SPEC,
];

pub fn find(name: &str) -> Option<&'static LawSpec> {
    REGISTRY.iter().find(|s| s.name == name)
}

/// Builds law `name` from its parameter table (missing keys take defaults).
pub fn build(
    name: &str,
    params: &toml::Table,
    ctx: &LawContext,
) -> Result<Box<dyn Controller>, ConfigError> {
    let spec = find(name).ok_or_else(|| {
        let known: Vec<&str> = REGISTRY.iter().map(|s| s.name).collect();
        ConfigError::new(
            "controller",
            name,
            format!("unknown law; known: {}", known.join(", ")),
        )
    })?;
    (spec.build)(params, ctx)
}

/// Deserialises a law's typed parameters from its table, naming the law in
/// errors (unknown keys, wrong types).
pub fn parse_params<P: serde::de::DeserializeOwned>(
    law: &str,
    t: &toml::Table,
) -> Result<P, ConfigError> {
    P::deserialize(toml::Value::Table(t.clone())).map_err(|e| ConfigError {
        key: format!("laws.{law}"),
        value: String::new(),
        reason: e.to_string().trim().to_string(),
    })
}

/// The defaults of a typed parameter struct as a table.
pub fn defaults_of<P: serde::Serialize + Default>() -> toml::Table {
    match toml::Value::try_from(P::default()) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    }
}
