//! Pieces the computed-torque family shares (`ct-*`, `fault-injector`, the
//! adaptive and the model-based network laws): T' of eq 4 and computed torque
//! with a fixed model. A helper module, not a law: laws import it instead of
//! importing each other.

use arm_model::ArmModel;
use nalgebra::Vector2;

use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

/// T' of eq 4: q̈_d + K_v ė + K_p e.
#[inline]
pub fn t_prime(i: &ControlInput, kp: &Vector2<f64>, kv: &Vector2<f64>) -> Vector2<f64> {
    i.qdd_d + kv.component_mul(&i.ed()) + kp.component_mul(&i.e())
}

/// T = Ĵ(q) T' + Ĥ(q, q̇) with a fixed model (eqs 3-4).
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
