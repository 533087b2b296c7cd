//! `ct-exact` and `ct-nominal`: computed torque, eqs 3-4.
//!
//! T = Ĵ(q) T' + Ĥ(q, q̇),  T' = q̈_d + K_v ė + K_p e.
//! With the exact model the closed loop is ë + K_v ė + K_p e = 0 (eq 6); with the
//! nominal one the modelling error drives eq 5.

use arm_model::ArmModel;
use nalgebra::Vector2;

use crate::pd::NoParams;
use crate::registry::{parse_params, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const EXACT_SPEC: LawSpec = LawSpec {
    name: "ct-exact",
    summary: "computed torque (eqs 3-4) with the true model: the paper's ideal reference",
    param_docs: &[],
    defaults: toml::Table::new,
    build: |t, ctx| {
        parse_params::<NoParams>("ct-exact", t)?;
        Ok(Box::new(ComputedTorque::new(
            "ct-exact",
            ctx.true_model,
            ctx,
        )))
    },
};

pub const NOMINAL_SPEC: LawSpec = LawSpec {
    name: "ct-nominal",
    summary: "computed torque (eqs 3-4) with the nominal model (no payload, no friction)",
    param_docs: &[],
    defaults: toml::Table::new,
    build: |t, ctx| {
        parse_params::<NoParams>("ct-nominal", t)?;
        Ok(Box::new(ComputedTorque::new(
            "ct-nominal",
            ctx.nominal,
            ctx,
        )))
    },
};

pub struct ComputedTorque {
    name: &'static str,
    model: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
}

impl ComputedTorque {
    pub fn new(name: &'static str, model: ArmModel, ctx: &LawContext) -> Self {
        Self {
            name,
            model,
            kp: ctx.kp,
            kv: ctx.kv,
        }
    }
}

/// T' of eq 4.
#[inline]
pub fn t_prime(i: &ControlInput, kp: &Vector2<f64>, kv: &Vector2<f64>) -> Vector2<f64> {
    i.qdd_d + kv.component_mul(&i.ed()) + kp.component_mul(&i.e())
}

impl Controller for ComputedTorque {
    fn name(&self) -> &'static str {
        self.name
    }
    fn activate(&mut self, _input: &ControlInput) {}
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let tp = t_prime(i, &self.kp, &self.kv);
        finite_or_err(self.model.inertia(&i.q) * tp + self.model.h_vec(&i.q, &i.qd))
    }
}

#[cfg(test)]
mod tests {
    use crate::testutil::*;

    #[test]
    fn ct_exact_matches_the_closed_form_error_integral() {
        let r = run_law("ct-exact", 5.0);
        let (i1, i2) = closed_form_i(5.0);
        assert!((r.i[0] / i1 - 1.0).abs() < 0.02, "I1 {} vs {i1}", r.i[0]);
        assert!((r.i[1] / i2 - 1.0).abs() < 0.02, "I2 {} vs {i2}", r.i[1]);
    }

    #[test]
    fn ct_nominal_is_worse_than_ct_exact() {
        let ex = run_law("ct-exact", 10.0);
        let nom = run_law("ct-nominal", 10.0);
        assert!(
            nom.i[0] > 2.0 * ex.i[0] && nom.i[1] > 2.0 * ex.i[1],
            "{nom:?} vs {ex:?}"
        );
        assert!(
            nom.residual[0] > 100.0 * ex.residual[0],
            "{nom:?} vs {ex:?}"
        );
    }
}
