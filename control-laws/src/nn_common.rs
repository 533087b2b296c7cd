//! What the four network laws share besides the network itself (`mlp.rs`):
//! the training signal of eq 30, the desired-state input, the input scaling,
//! and the validation of the training parameters with the learning-rate
//! bound. A helper module, not a law: the `nn_*` laws import it instead of
//! importing each other.

use nalgebra::{SVector, Vector2};

use crate::spec::ConfigError;
use crate::ControlInput;

/// Eq 30 at tick k: u = ë + K_v ė + K_p e with ë = q̈_d − q̈ (measured).
#[inline]
pub fn training_signal(i: &ControlInput, kp: &Vector2<f64>, kv: &Vector2<f64>) -> Vector2<f64> {
    (i.qdd_d - i.qdd) + kv.component_mul(&i.ed()) + kp.component_mul(&i.e())
}

#[inline]
pub fn desired_input(i: &ControlInput) -> SVector<f64, 6> {
    SVector::<f64, 6>::from([
        i.q_d[0], i.q_d[1], i.qd_d[0], i.qd_d[1], i.qdd_d[0], i.qdd_d[1],
    ])
}

/// The per-input scale factors of a network on (x, ẋ, ẍ)-like pairs of joints.
#[inline]
pub fn scale6(scale_q: f64, scale_qd: f64, scale_qdd: f64) -> SVector<f64, 6> {
    SVector::<f64, 6>::from([scale_q, scale_q, scale_qd, scale_qd, scale_qdd, scale_qdd])
}

/// Checks shared by every neural law's parameters; `law` names the table.
/// `eta_out_bias` (the output-bias learning-rate multiplier) of a network law.
pub fn validate_out_bias(law: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.eta_out_bias"),
            v,
            "must be finite and >= 0",
        ))
    }
}

/// The largest learning rate with which the output layer's gradient step
/// (eq 35) can be stable: LMS with momentum α on the normalised hidden signal
/// (H tanh outputs in (−1, 1) and a bias input of 1, scaled by
/// `eta_out_bias`) converges only if η (H + eta_out_bias) < 2 (1 + α)
/// (docs/controllers.md, "Learning-rate bound"). A necessary condition, not a
/// sufficient one: below it the divergence guard still stands.
pub fn eta_bound(hidden: usize, alpha: f64, eta_out_bias: f64) -> f64 {
    2.0 * (1.0 + alpha) / (hidden as f64 + eta_out_bias)
}

pub fn validate_training(
    law: &str,
    hidden: usize,
    eta: f64,
    alpha: f64,
    eta_out_bias: f64,
    init_scale: f64,
    weight_bound: f64,
) -> Result<(), ConfigError> {
    let key = |k: &str| format!("laws.{law}.{k}");
    if !(eta.is_finite() && eta > 0.0) {
        return Err(ConfigError::new(
            key("eta"),
            eta,
            "learning rate must be finite and > 0",
        ));
    }
    if !(alpha.is_finite() && (0.0..1.0).contains(&alpha)) {
        return Err(ConfigError::new(
            key("alpha"),
            alpha,
            "momentum must be in [0, 1)",
        ));
    }
    validate_out_bias(law, eta_out_bias)?;
    let bound = eta_bound(hidden, alpha, eta_out_bias);
    if eta >= bound {
        return Err(ConfigError::new(
            key("eta"),
            eta,
            format!(
                "learning rate must be below {bound:.4} = 2(1 + alpha)/(H + eta_out_bias) with H = {hidden}, \
                 alpha = {alpha}, eta_out_bias = {eta_out_bias}: beyond it the output layer's update diverges \
                 (docs/controllers.md, \"Learning-rate bound\")"
            ),
        ));
    }
    if !(init_scale.is_finite() && init_scale >= 0.0) {
        return Err(ConfigError::new(
            key("init_scale"),
            init_scale,
            "initial weight scale must be finite and >= 0",
        ));
    }
    if !(weight_bound.is_finite() && weight_bound > 0.0) {
        return Err(ConfigError::new(
            key("weight_bound"),
            weight_bound,
            "weight-norm bound must be finite and > 0",
        ));
    }
    Ok(())
}

/// Checks one input scale factor.
pub fn validate_scale(law: &str, name: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(ConfigError::new(
            format!("laws.{law}.{name}"),
            v,
            "input scale must be finite and > 0",
        ))
    }
}
