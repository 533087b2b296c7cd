//! Pieces the three adaptive laws share: parameter validation that names the
//! key, the divergence guard, and computed torque with an estimated θ̂.

use arm_model::{ArmModel, Theta};
use nalgebra::Vector2;

use crate::spec::ConfigError;
use crate::LawError;

/// Every entry finite and > 0.
pub(crate) fn check_positive<const N: usize>(
    law: &str,
    key: &str,
    v: &[f64; N],
) -> Result<(), ConfigError> {
    if v.iter().all(|x| x.is_finite() && *x > 0.0) {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.{key}"),
            format!("{v:?}"),
            "every entry must be finite and > 0 (a positive definite diagonal)",
        ))
    }
}

/// One finite value > 0.
pub(crate) fn check_positive_scalar(law: &str, key: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.{key}"),
            v,
            "must be finite and > 0",
        ))
    }
}

/// θ̂ must stay finite and inside |θ̂_i| ≤ bound; otherwise the law reports
/// divergence and the manager falls back.
#[inline]
pub(crate) fn check_theta(theta: &Theta, bound: f64) -> Result<(), LawError> {
    if theta.iter().all(|x| x.is_finite() && x.abs() <= bound) {
        Ok(())
    } else {
        Err(LawError::Diverged)
    }
}

/// The inertia of the model with θ̂, refused if it is not positive definite
/// (a negative payload estimate can make it so long before it is singular).
#[inline]
pub(crate) fn inertia_pd(
    model: &ArmModel,
    q: &Vector2<f64>,
) -> Result<nalgebra::Matrix2<f64>, LawError> {
    let j = model.inertia(q);
    let det = j[(0, 0)] * j[(1, 1)] - j[(0, 1)] * j[(1, 0)];
    if j[(0, 0)] > 0.0 && det > 0.0 && det.is_finite() {
        Ok(j)
    } else {
        Err(LawError::SingularInertia)
    }
}
