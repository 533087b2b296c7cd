use serde::{Deserialize, Serialize};

use crate::Theta;

/// Names of the entries of θ, in order (section 2.2).
pub const THETA_NAMES: [&str; 5] = ["mp", "v1", "v2", "c1", "c2"];

/// Physical parameters of the two-link arm (SI units), the symbols of section 4.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ArmParams {
    /// Mass of link 1, kg (m1).
    pub m1: f64,
    /// Mass of link 2 without payload, kg (m20).
    pub m20: f64,
    /// Payload mass at the end of link 2, kg (m_p).
    pub mp: f64,
    /// Link lengths, m.
    pub l1: f64,
    pub l2: f64,
    /// Gravity, m/s².
    pub g: f64,
    /// Motor rotor inertias, kg·m² (the paper's J1, J2).
    pub jm1: f64,
    pub jm2: f64,
    /// Gear reduction ratios (n1, n2).
    pub n1: f64,
    pub n2: f64,
    /// Viscous friction, N·m·s/rad (v1, v2).
    pub v1: f64,
    pub v2: f64,
    /// Coulomb friction, N·m (C1, C2).
    pub c1: f64,
    pub c2: f64,
}

/// A parameter set that no physical arm can have.
#[derive(Debug, Clone, PartialEq)]
pub struct ParamError {
    pub key: &'static str,
    pub value: f64,
    pub reason: &'static str,
}

impl core::fmt::Display for ParamError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "{} = {}: {}", self.key, self.value, self.reason)
    }
}
impl std::error::Error for ParamError {}

impl ArmParams {
    /// The canonical scenario's true arm (foundation issue, point 7).
    pub const fn canonical_true() -> Self {
        Self {
            m1: 10.0,
            m20: 2.5,
            mp: 2.0,
            l1: 1.0,
            l2: 0.5,
            g: 9.81,
            jm1: 2.5e-4,
            jm2: 2.5e-4,
            n1: 50.0,
            n2: 50.0,
            v1: 4.0,
            v2: 2.0,
            c1: 1.5,
            c2: 0.8,
        }
    }

    /// The canonical nominal model: no payload, no friction.
    pub const fn canonical_nominal() -> Self {
        let mut p = Self::canonical_true();
        p.mp = 0.0;
        p.v1 = 0.0;
        p.v2 = 0.0;
        p.c1 = 0.0;
        p.c2 = 0.0;
        p
    }

    /// θ = [m_p, v1, v2, C1, C2].
    pub fn theta(&self) -> Theta {
        Theta::from([self.mp, self.v1, self.v2, self.c1, self.c2])
    }

    pub fn with_theta(&self, t: &Theta) -> Self {
        Self {
            mp: t[0],
            v1: t[1],
            v2: t[2],
            c1: t[3],
            c2: t[4],
            ..*self
        }
    }

    /// Rejects values that make no physical sense (and would make J singular or
    /// the integrator meaningless). Masses and lengths must be positive, the
    /// rest non-negative; everything finite.
    pub fn validate(&self) -> Result<(), ParamError> {
        let positive = [
            ("m1", self.m1),
            ("m20", self.m20),
            ("l1", self.l1),
            ("l2", self.l2),
        ];
        let non_negative = [
            ("mp", self.mp),
            ("g", self.g),
            ("jm1", self.jm1),
            ("jm2", self.jm2),
            ("n1", self.n1),
            ("n2", self.n2),
            ("v1", self.v1),
            ("v2", self.v2),
            ("c1", self.c1),
            ("c2", self.c2),
        ];
        for (key, value) in positive {
            if !value.is_finite() || value <= 0.0 {
                return Err(ParamError {
                    key,
                    value,
                    reason: "must be finite and > 0",
                });
            }
        }
        for (key, value) in non_negative {
            if !value.is_finite() || value < 0.0 {
                return Err(ParamError {
                    key,
                    value,
                    reason: "must be finite and >= 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for ArmParams {
    fn default() -> Self {
        Self::canonical_true()
    }
}
