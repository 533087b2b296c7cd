//! Gains from a closed-loop bandwidth, not tuned per row.
//!
//! Under computed torque the error obeys ë + K_v ė + K_p e = 0 per joint, a
//! second-order system with natural frequency ω_n = √K_p and damping
//! ζ = K_v / (2ω_n). So K_p = ω_n², K_v = 2ζω_n, the same for every joint.

use dynamics::MAX_JOINTS;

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
