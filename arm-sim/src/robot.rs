//! `--robot NAME|PATH`: the arms that ship and any URDF or robot TOML.
//!
//! - `panda`, `ur5`: `robots/NAME.toml` (URDF + armature, dynamics::config);
//! - `paper`: the paper's two-link arm, whose path stays `arm-model`'s closed
//!   forms (Table 1 bit for bit); it is not built from here;
//! - `PATH.toml`: a robot TOML; `PATH.urdf`: a URDF from its root link to its
//!   one leaf, no armature, no payload.

use std::path::{Path, PathBuf};

use dynamics::{from_urdf_file, load_robot, ChainSpec, Model};

/// The arms that ship, by name, beside the paper's.
pub const SHIPPED: [&str; 2] = ["panda", "ur5"];

/// What `--robot` named.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum RobotChoice {
    /// The paper's arm: the closed forms of `arm-model`.
    Paper,
    /// A robot TOML (a shipped arm's, or the user's).
    Toml(PathBuf),
    /// A bare URDF.
    Urdf(PathBuf),
}

#[derive(Debug, thiserror::Error)]
pub enum RobotError {
    #[error(
        "--robot {0:?}: not a shipped arm (paper, panda, ur5) nor a path ending in .toml or .urdf"
    )]
    Unknown(String),
    #[error("--robot {0:?}: no such file")]
    Missing(String),
    #[error("--robot {0}: {1}")]
    Config(String, Box<dynamics::config::ConfigError>),
    #[error("--robot {0}: {1}")]
    Urdf(String, Box<dynamics::ModelError>),
    #[error("--robot paper is the closed-form arm (arm-model), not a dynamics::Model")]
    Paper,
}

impl RobotChoice {
    /// Resolves `arg` against the repository's `robots/` directory.
    pub fn parse(arg: &str, robots_dir: &Path) -> Result<Self, RobotError> {
        if arg == "paper" {
            return Ok(RobotChoice::Paper);
        }
        if SHIPPED.contains(&arg) {
            return Ok(RobotChoice::Toml(robots_dir.join(format!("{arg}.toml"))));
        }
        let p = PathBuf::from(arg);
        let kind = match p.extension().and_then(|e| e.to_str()) {
            Some("toml") => RobotChoice::Toml(p.clone()),
            Some("urdf") => RobotChoice::Urdf(p.clone()),
            _ => return Err(RobotError::Unknown(arg.to_string())),
        };
        if !p.is_file() {
            return Err(RobotError::Missing(arg.to_string()));
        }
        Ok(kind)
    }

    /// The model of a URDF or TOML choice.
    pub fn model(&self) -> Result<Model, RobotError> {
        match self {
            RobotChoice::Paper => Err(RobotError::Paper),
            RobotChoice::Toml(p) => {
                load_robot(p).map_err(|e| RobotError::Config(p.display().to_string(), Box::new(e)))
            }
            RobotChoice::Urdf(p) => from_urdf_file(p, &ChainSpec::default())
                .map_err(|e| RobotError::Urdf(p.display().to_string(), Box::new(e))),
        }
    }
}
