//! `pd` for any arm: independent-joint PD with gravity compensation, as the
//! paper's `pd` (crate::pd): τ = D (K_p e + K_v ė) + g(q), D the diagonal of
//! the true M(q) at q = 0.
//!
//! D makes K_p, K_v the same bandwidth gains as computed torque's (per joint,
//! ë + K_v ė + K_p e ≈ 0 where M(q) ≈ D); the couplings and the change of
//! M with q are what PD leaves uncompensated. D and g come from the true
//! model, which `pd` may read (the paper's rule: only pd and ct-exact do).

use dynamics::{compute_generalized_gravity, crba, Data, Model, MAX_JOINTS};

use super::{check_finite, ArmContext, ArmInput, ArmLaw};
use crate::LawError;

pub struct PdGravity {
    model: Model,
    data: Data,
    gains: arm_sim::Gains,
    /// diag M(0) of the true model.
    d: [f64; MAX_JOINTS],
}

impl PdGravity {
    pub fn new(gains: arm_sim::Gains, ctx: &ArmContext) -> Self {
        let model = ctx.true_model.clone();
        let mut data = Data::new(&model);
        let n = model.nv();
        let zero = [0.0; MAX_JOINTS];
        let mut d = [0.0; MAX_JOINTS];
        let m = crba(&model, &mut data, &zero[..n]).expect("q = 0 has the model's length");
        for (j, dj) in d.iter_mut().enumerate().take(n) {
            *dj = m[(j, j)];
        }
        Self {
            model,
            data,
            gains,
            d,
        }
    }
}

impl ArmLaw for PdGravity {
    fn name(&self) -> &'static str {
        "pd"
    }
    fn activate(&mut self, _input: &ArmInput) {}

    fn update(&mut self, i: &ArmInput, tau: &mut [f64]) -> Result<(), LawError> {
        let n = i.dof;
        let g = compute_generalized_gravity(&self.model, &mut self.data, &i.q[..n])
            .map_err(|_| LawError::NonFinite)?;
        for j in 0..n {
            let v = self.gains.kp[j] * i.e(j) + self.gains.kv[j] * i.ed(j);
            tau[j] = self.d[j] * v + g[j];
        }
        check_finite(&tau[..n])
    }

    fn gains(&self) -> (&[f64], &[f64]) {
        (self.gains.kp(), self.gains.kv())
    }
}
