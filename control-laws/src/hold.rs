//! The **hold** safe state (IEC 60204-1 category 2 style controlled stop):
//! computed torque with the nominal model toward the last good position, with
//! a zero velocity reference:
//!
//! τ = Ĵ(q) (K_p (q_hold − q) − K_v q̇) + Ĥ(q, q̇)
//!
//! Not a registry law: the daemon engages it when it latches a safe state.

use arm_model::ArmModel;
use nalgebra::Vector2;

use crate::{finite_or_err, ControlInput, LawContext, LawError};

#[derive(Debug, Clone, Copy)]
pub struct Hold {
    model: ArmModel,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
    /// The position being held.
    pub target: Vector2<f64>,
}

impl Hold {
    pub fn new(ctx: &LawContext) -> Self {
        Self {
            model: ctx.nominal,
            kp: ctx.kp,
            kv: ctx.kv,
            target: Vector2::zeros(),
        }
    }

    /// Starts holding at `q` (the last good measured position).
    pub fn engage(&mut self, q: Vector2<f64>) {
        self.target = q;
    }

    #[inline]
    pub fn update(&self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let a = self.kp.component_mul(&(self.target - i.q)) - self.kv.component_mul(&i.qd);
        finite_or_err(self.model.inertia(&i.q) * a + self.model.h_vec(&i.q, &i.qd))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::testutil::ctx;
    use arm_model::Plant;

    #[test]
    fn hold_brings_a_moving_arm_to_rest_near_the_held_position() {
        let c = ctx();
        let mut plant = Plant::new(
            c.true_model,
            Vector2::new(0.3, -0.2),
            Vector2::new(1.0, -1.5),
            c.dt,
            10,
        );
        let mut h = Hold::new(&c);
        h.engage(plant.state.q);
        for _ in 0..5000 {
            let s = plant.state;
            let i = ControlInput {
                q: s.q,
                qd: s.qd,
                qdd: s.qdd,
                dt: c.dt,
                ..Default::default()
            };
            plant.step(&h.update(&i).unwrap()).unwrap();
        }
        // at rest; the nominal model misses the payload's gravity, so a small offset stays
        assert!(plant.state.qd.norm() < 1e-3, "{:?}", plant.state);
        assert!(
            (plant.state.q - h.target).norm() < 0.3,
            "{:?} vs {:?}",
            plant.state.q,
            h.target
        );
    }
}
