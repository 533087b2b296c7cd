//! A default trajectory for any arm: one sine per joint about the middle of
//! its position range, sized from the URDF's limits so that it stays inside
//! them at speeds a real arm of that kind reaches.
//!
//! Joint j: q_d,j(t) = c_j + a_j sin(ω_j t), with
//! - c_j the middle of [lower, upper] (0 for an unlimited joint);
//! - a_j = min(`amplitude_frac` · half-range, `max_amplitude`);
//! - ω_j = 2π `base_hz` (1 + j/dof) (distinct, so the joints do not move in
//!   lockstep and excite the couplings), lowered if needed so that the peak
//!   speed a_j ω_j is at most `speed_frac` of the joint's velocity limit.

use dynamics::{Model, MAX_JOINTS};

/// How much of each joint's range and speed the default trajectory uses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SineSpec {
    /// Fraction of the half-range used as amplitude.
    pub amplitude_frac: f64,
    /// Amplitude cap, rad (or m for a prismatic joint).
    pub max_amplitude: f64,
    /// Fraction of the velocity limit the peak speed may reach.
    pub speed_frac: f64,
    /// Frequency of joint 0, Hz.
    pub base_hz: f64,
}

impl Default for SineSpec {
    /// A quarter of each range, at most 0.5 rad, at most 30 % of the rated
    /// speed, from 0.25 Hz: a slow, wide exercise of every joint.
    fn default() -> Self {
        Self {
            amplitude_frac: 0.25,
            max_amplitude: 0.5,
            speed_frac: 0.3,
            base_hz: 0.25,
        }
    }
}

/// The default trajectory of one arm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointSines {
    pub dof: usize,
    pub centre: [f64; MAX_JOINTS],
    pub amplitude: [f64; MAX_JOINTS],
    /// rad/s.
    pub omega: [f64; MAX_JOINTS],
}

/// A setpoint: q_d, q̇_d, q̈_d, the first `dof` entries used.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Setpoint {
    pub q: [f64; MAX_JOINTS],
    pub qd: [f64; MAX_JOINTS],
    pub qdd: [f64; MAX_JOINTS],
}

impl JointSines {
    /// The sines for `model`'s joints under `spec`.
    pub fn within_limits(model: &Model, spec: &SineSpec) -> Self {
        let n = model.nv();
        let mut s = JointSines {
            dof: n,
            centre: [0.0; MAX_JOINTS],
            amplitude: [0.0; MAX_JOINTS],
            omega: [0.0; MAX_JOINTS],
        };
        for (j, joint) in model.joints().iter().enumerate() {
            let l = joint.limits;
            let bounded = l.lower.is_finite() && l.upper.is_finite();
            let (centre, half) = if bounded {
                (0.5 * (l.lower + l.upper), 0.5 * (l.upper - l.lower))
            } else {
                (0.0, f64::INFINITY)
            };
            let a = (spec.amplitude_frac * half).min(spec.max_amplitude);
            let mut w = std::f64::consts::TAU * spec.base_hz * (1.0 + j as f64 / n as f64);
            if l.velocity.is_finite() && a > 0.0 {
                w = w.min(spec.speed_frac * l.velocity / a);
            }
            s.centre[j] = centre;
            s.amplitude[j] = a;
            s.omega[j] = w;
        }
        s
    }

    /// The setpoint at time `t` (s).
    pub fn at(&self, t: f64) -> Setpoint {
        let mut sp = Setpoint {
            q: [0.0; MAX_JOINTS],
            qd: [0.0; MAX_JOINTS],
            qdd: [0.0; MAX_JOINTS],
        };
        for j in 0..self.dof {
            let (a, w) = (self.amplitude[j], self.omega[j]);
            let (s, c) = (w * t).sin_cos();
            sp.q[j] = self.centre[j] + a * s;
            sp.qd[j] = a * w * c;
            sp.qdd[j] = -a * w * w * s;
        }
        sp
    }
}
