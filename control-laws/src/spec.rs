//! What a law is to the rest of the system: its descriptor ([`LawSpec`]), the
//! error a refused parameter gives ([`ConfigError`]), and the two helpers every
//! law's spec uses to read its typed parameters from TOML and to publish their
//! defaults.
//!
//! A leaf module: it imports no law, so that every law can import it and the
//! registry can import every law without a cycle. A law's defaults live in one
//! place, the `Default` impl of its parameter struct; [`defaults_of`] turns it
//! into the table that the registry, `armctl list`, the daemon's list reply and
//! the generated table of docs/controllers.md all show.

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
    /// Parameter names with a one-line description (units, equation). No
    /// default values here: those come from [`LawSpec::defaults`].
    pub param_docs: &'static [(&'static str, &'static str)],
    /// The parameter table with every default filled in.
    pub defaults: fn() -> toml::Table,
    /// Builds the law from its `[laws.<name>]` table. Runs off the control thread.
    pub build: BuildFn,
}

/// Builds a law from its parameter table and context (off the control thread).
pub type BuildFn = fn(&toml::Table, &LawContext) -> Result<Box<dyn Controller>, ConfigError>;

/// Laws whose only parameters are the shared gains take none of their own.
#[derive(Debug, Default, serde::Deserialize, serde::Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoParams {}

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

/// The defaults of a typed parameter struct as a table: the one source of
/// every default a law has.
pub fn defaults_of<P: serde::Serialize + Default>() -> toml::Table {
    match toml::Value::try_from(P::default()) {
        Ok(toml::Value::Table(t)) => t,
        _ => toml::Table::new(),
    }
}
