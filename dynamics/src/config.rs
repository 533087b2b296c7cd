//! A robot as TOML: the URDF plus what URDF has no field for (armature), and
//! the payload and gravity to start with.
//!
//! ```toml
//! urdf = "panda.urdf"           # relative to this file
//! base = "panda_link0"          # optional: the URDF's root
//! tip = "panda_hand"            # optional: the last moving joint's child
//! armature = [0.1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.1]   # n² J_m per joint, kg m²
//! gravity = [0.0, 0.0, -9.81]   # optional, base frame
//! [payload]                     # optional, in the tip link's frame
//! mass = 1.0
//! com = [0.0, 0.0, 0.1]
//! inertia = [0.001, 0.0, 0.0, 0.001, 0.0, 0.001]  # ixx ixy ixz iyy iyz izz about the com
//! ```

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

use crate::model::{Model, Payload, SetError};
use crate::urdf::{from_urdf_file, ChainSpec, ModelError};

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotConfig {
    pub urdf: PathBuf,
    pub base: Option<String>,
    pub tip: Option<String>,
    pub armature: Option<Vec<f64>>,
    pub gravity: Option<[f64; 3]>,
    pub payload: Option<PayloadConfig>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PayloadConfig {
    pub mass: f64,
    #[serde(default)]
    pub com: [f64; 3],
    /// `[ixx, ixy, ixz, iyy, iyz, izz]` about the centre of mass (default: a point mass).
    #[serde(default)]
    pub inertia: [f64; 6],
}

impl PayloadConfig {
    pub fn payload(&self) -> Payload {
        let [xx, xy, xz, yy, yz, zz] = self.inertia;
        Payload {
            mass: self.mass,
            com: Vector3::from(self.com),
            inertia: Matrix3::new(xx, xy, xz, xy, yy, yz, xz, yz, zz),
        }
    }
}

/// Why a robot TOML gave no model.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read {0}: {1}")]
    Read(String, std::io::Error),
    #[error("{0}: {1}")]
    Toml(String, toml::de::Error),
    #[error("{0}: {1}")]
    Model(String, ModelError),
    #[error("{0}: {1}")]
    Value(String, SetError),
}

/// Reads a robot TOML and builds its model.
pub fn load_robot(path: impl AsRef<Path>) -> Result<Model, ConfigError> {
    let path = path.as_ref();
    let shown = path.display().to_string();
    let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read(shown.clone(), e))?;
    let cfg: RobotConfig =
        toml::from_str(&text).map_err(|e| ConfigError::Toml(shown.clone(), e))?;
    let urdf = path.parent().unwrap_or(Path::new(".")).join(&cfg.urdf);
    let spec = ChainSpec {
        base: cfg.base.clone(),
        tip: cfg.tip.clone(),
    };
    let mut model =
        from_urdf_file(&urdf, &spec).map_err(|e| ConfigError::Model(shown.clone(), e))?;
    let value = |e| ConfigError::Value(shown.clone(), e);
    if let Some(a) = &cfg.armature {
        model.set_armature(a).map_err(value)?;
    }
    if let Some(g) = cfg.gravity {
        model.set_gravity(Vector3::from(g)).map_err(value)?;
    }
    if let Some(p) = &cfg.payload {
        model.set_payload(p.payload()).map_err(value)?;
    }
    Ok(model)
}
