//! `ct-exact` and `ct-nominal` for any arm: computed torque (paper eqs 3-4)
//! with M, C, g by RNEA and the model's friction.
//!
//! τ = M̂(q) T' + Ĉ(q, q̇) q̇ + ĝ(q) + τ̂_f(q̇),  T' = q̈_d + K_v ė + K_p e,
//! computed as one RNEA at acceleration T' (which is M T' + C q̇ + g), plus
//! friction. With the true model the error obeys ë + K_v ė + K_p e = 0 (eq 6).

use dynamics::{friction_torque, rnea, Data, Model, MAX_JOINTS};

use super::{check_finite, ArmInput, ArmLaw};
use crate::LawError;

pub struct ArmComputedTorque {
    name: &'static str,
    model: Model,
    data: Data,
    gains: arm_sim::Gains,
}

impl ArmComputedTorque {
    pub fn new(name: &'static str, model: Model, gains: arm_sim::Gains) -> Self {
        let data = Data::new(&model);
        Self {
            name,
            model,
            data,
            gains,
        }
    }
}

impl ArmLaw for ArmComputedTorque {
    fn name(&self) -> &'static str {
        self.name
    }
    /// Stateless: nothing to seed.
    fn activate(&mut self, _input: &ArmInput) {}

    fn update(&mut self, i: &ArmInput, tau: &mut [f64]) -> Result<(), LawError> {
        let n = i.dof;
        let g = &self.gains;
        let mut t_prime = [0.0; MAX_JOINTS];
        for j in 0..n {
            t_prime[j] = i.qdd_d[j] + g.kv[j] * i.ed(j) + g.kp[j] * i.e(j);
        }
        let out = rnea(
            &self.model,
            &mut self.data,
            &i.q[..n],
            &i.qd[..n],
            &t_prime[..n],
        )
        .map_err(|_| LawError::NonFinite)?;
        tau[..n].copy_from_slice(out);
        let mut f = [0.0; MAX_JOINTS];
        friction_torque(&self.model, &i.qd[..n], &mut f[..n]).map_err(|_| LawError::NonFinite)?;
        for j in 0..n {
            tau[j] += f[j];
        }
        check_finite(&tau[..n])
    }

    fn gains(&self) -> (&[f64], &[f64]) {
        (self.gains.kp(), self.gains.kv())
    }
}
