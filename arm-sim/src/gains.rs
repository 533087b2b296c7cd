//! Gains from a closed-loop bandwidth, not tuned per row.
//!
//! Under computed torque the error obeys ë + K_v ė + K_p e = 0 per joint, a
//! second-order system with natural frequency ω_n = √K_p and damping
//! ζ = K_v / (2ω_n). So K_p = ω_n², K_v = 2ζω_n, the same for every joint.

use dynamics::MAX_JOINTS;
use nalgebra::{Matrix2, Matrix4, Vector2, Vector4};

/// The default closed-loop bandwidth, Hz: 2 Hz, four times the default
/// trajectory's fastest joint (trajectory::SineSpec: ≤ 0.5 Hz) and 1/500 of
/// the 1 kHz control rate (well under the rate/20 rule for a sampled loop).
pub const DEFAULT_BANDWIDTH_HZ: f64 = 2.0;
/// Critical damping: no overshoot in the error.
pub const DEFAULT_ZETA: f64 = 1.0;

/// Per-joint K_p, K_v (first `dof` entries).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gains {
    pub dof: usize,
    pub kp: [f64; MAX_JOINTS],
    pub kv: [f64; MAX_JOINTS],
}

impl Gains {
    /// K_p = (2π f)², K_v = 2ζ (2π f) on every joint.
    pub fn from_bandwidth(dof: usize, bandwidth_hz: f64, zeta: f64) -> Self {
        let w = std::f64::consts::TAU * bandwidth_hz;
        let mut g = Gains {
            dof,
            kp: [0.0; MAX_JOINTS],
            kv: [0.0; MAX_JOINTS],
        };
        for j in 0..dof {
            g.kp[j] = w * w;
            g.kv[j] = 2.0 * zeta * w;
        }
        g
    }

    pub fn kp(&self) -> &[f64] {
        &self.kp[..self.dof]
    }
    pub fn kv(&self) -> &[f64] {
        &self.kv[..self.dof]
    }
}

/// The closed form of the error metric under exact computed torque:
/// (1/N) Σ_{k<N} e(k·dt)² for ë + K_v ė + K_p e = 0 from x0 = (e0, ė0),
/// sampled at the ticks as the controllers' metric samples it (eq 45 as a
/// sum over ticks). With Φ = e^{A dt}, A = [[0, 1], [−K_p, −K_v]]:
/// Σ_k x_kᵀ Q x_k = x0ᵀ (P − Φ^Nᵀ P Φ^N) x0, P solving the discrete
/// Lyapunov equation Φᵀ P Φ − P = −Q, Q = diag(1, 0).
pub fn sampled_error_integral(kp: f64, kv: f64, e0: f64, ed0: f64, dt: f64, n: u32) -> f64 {
    let phi = (Matrix2::new(0.0, 1.0, -kp, -kv) * dt).exp();
    // vec(ΦᵀPΦ) = (Φᵀ ⊗ Φᵀ) vec(P), column-major
    let k = phi.transpose().kronecker(&phi.transpose()) - Matrix4::identity();
    let v = k
        .lu()
        .solve(&Vector4::new(-1.0, 0.0, 0.0, 0.0))
        .unwrap_or_else(Vector4::zeros);
    let p = Matrix2::new(v[0], v[2], v[1], v[3]);
    let x0 = Vector2::new(e0, ed0);
    let xn = phi.pow(n) * x0;
    (x0.dot(&(p * x0)) - xn.dot(&(p * xn))) / f64::from(n.max(1))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The closed form against the sum taken sample by sample.
    #[test]
    fn the_sampled_closed_form_is_the_sum_over_samples() {
        let (kp, kv, e0, ed0, dt) = (158.0, 25.1, 0.05, 0.4, 1e-3);
        let phi = (Matrix2::new(0.0, 1.0, -kp, -kv) * dt).exp();
        let mut x = Vector2::new(e0, ed0);
        let mut sum = 0.0;
        for _ in 0..3000 {
            sum += x[0] * x[0];
            x = phi * x;
        }
        let cf = sampled_error_integral(kp, kv, e0, ed0, dt, 3000);
        assert!(
            (sum / 3000.0 - cf).abs() < 1e-12 * cf,
            "{} vs {cf}",
            sum / 3000.0
        );
    }

    #[test]
    fn gains_are_the_bandwidth_s() {
        let g = Gains::from_bandwidth(3, 2.0, 1.0);
        let w = std::f64::consts::TAU * 2.0;
        assert_eq!(g.kp(), &[w * w; 3]);
        assert_eq!(g.kv(), &[2.0 * w; 3]);
    }
}
