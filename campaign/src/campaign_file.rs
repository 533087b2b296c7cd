//! The campaign file (TOML, `deny_unknown_fields`): the laws, the scenarios
//! and their seeds, the duration. Checked before anything runs: every law
//! must exist and every scenario must load, or nothing starts.

use std::path::{Path, PathBuf};

use anyhow::{anyhow, bail, Context, Result};
use serde::{Deserialize, Serialize};

/// What a scenario's seed changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SeedUse {
    /// Nothing: one run per law (the seeds list is ignored; seed 0).
    #[default]
    None,
    /// The trajectory: `--traj-random SEED`.
    Trajectory,
    /// The sensor noise: `[sensor] seed = SEED`.
    Sensor,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScenarioSpec {
    pub name: String,
    #[serde(default)]
    pub about: String,
    /// Scenario TOML, relative to the campaign file (default: canonical).
    #[serde(default)]
    pub config: Option<PathBuf>,
    #[serde(default)]
    pub seed: SeedUse,
    #[serde(default)]
    pub seeds: Vec<u64>,
    /// Check issue 11's targets on this scenario's runs (`targets.rs`).
    #[serde(default)]
    pub targets: bool,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Campaign {
    /// Simulated seconds per run.
    pub duration: f64,
    pub laws: Vec<String>,
    pub scenarios: Vec<ScenarioSpec>,
}

impl Campaign {
    pub fn load(path: &Path) -> Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("read {}", path.display()))?;
        let mut c: Self =
            toml::from_str(&text).map_err(|e| anyhow!("campaign {}: {e}", path.display()))?;
        let base = path.parent().unwrap_or(Path::new("."));
        for s in &mut c.scenarios {
            if let Some(p) = &s.config {
                if p.is_relative() {
                    s.config = Some(base.join(p));
                }
            }
            if s.seed == SeedUse::None || s.seeds.is_empty() {
                if s.seed != SeedUse::None {
                    bail!(
                        "campaign {}: scenario {:?}: seed = {:?} needs a non-empty seeds list",
                        path.display(),
                        s.name,
                        s.seed
                    );
                }
                s.seeds = vec![0];
            }
        }
        Ok(c)
    }

    /// Keeps only the named laws and scenarios, and the first `max_seeds` seeds.
    pub fn restrict(
        &mut self,
        laws: &[String],
        scenarios: &[String],
        max_seeds: Option<usize>,
    ) -> Result<()> {
        if !laws.is_empty() {
            self.laws = laws.to_vec();
        }
        if !scenarios.is_empty() {
            for n in scenarios {
                if !self.scenarios.iter().any(|s| &s.name == n) {
                    let known: Vec<&str> = self.scenarios.iter().map(|s| s.name.as_str()).collect();
                    bail!(
                        "--scenarios: {n:?} is not in the campaign (it has: {})",
                        known.join(", ")
                    );
                }
            }
            self.scenarios.retain(|s| scenarios.contains(&s.name));
        }
        if let Some(n) = max_seeds {
            for s in &mut self.scenarios {
                s.seeds.truncate(n.max(1));
            }
        }
        Ok(())
    }

    /// Every law known, every scenario loads, names unique, a duration > 0.
    pub fn check(&self) -> Result<()> {
        if !(self.duration.is_finite() && self.duration > 0.0) {
            bail!("duration = {}: must be > 0 s", self.duration);
        }
        if self.laws.is_empty() || self.scenarios.is_empty() {
            bail!("the campaign names no law or no scenario");
        }
        let known = scenario::law_names();
        for l in &self.laws {
            if !known.contains(&l.as_str()) {
                bail!("law {l:?}: unknown; known: {}", known.join(", "));
            }
        }
        for (i, s) in self.scenarios.iter().enumerate() {
            if self.scenarios[..i].iter().any(|o| o.name == s.name) {
                bail!("scenario {:?} is named twice", s.name);
            }
            let text = s.with_sensor_seed(s.seeds[0])?;
            scenario::ScenarioConfig::parse(&s.file_name(), &text)
                .map_err(|e| anyhow!("scenario {:?}: {e}", s.name))?;
        }
        Ok(())
    }
}

impl ScenarioSpec {
    fn file_name(&self) -> String {
        self.config
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<canonical>".into())
    }

    fn text(&self) -> Result<String> {
        match &self.config {
            None => Ok(scenario::CANONICAL_TOML.to_string()),
            Some(p) => std::fs::read_to_string(p).with_context(|| format!("read {}", p.display())),
        }
    }

    /// The scenario's text, with `[sensor] seed = SEED` when the seed is the sensor's.
    pub fn with_sensor_seed(&self, seed: u64) -> Result<String> {
        let text = self.text()?;
        if self.seed != SeedUse::Sensor {
            return Ok(text);
        }
        let mut t: toml::Table =
            toml::from_str(&text).map_err(|e| anyhow!("{}: {e}", self.file_name()))?;
        let sensor = t
            .entry("sensor")
            .or_insert_with(|| toml::Value::Table(Default::default()));
        let Some(sensor) = sensor.as_table_mut() else {
            bail!("{}: [sensor] is not a table", self.file_name());
        };
        let seed =
            i64::try_from(seed).map_err(|_| anyhow!("seed {seed}: at most 2^63 - 1 in TOML"))?;
        sensor.insert("seed".into(), toml::Value::Integer(seed));
        Ok(toml::to_string(&t)?)
    }
}
