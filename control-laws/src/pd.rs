//! `pd`: independent-joint PD with gravity compensation (the paper's Table 1 row
//! "Classical PD controller (exactly known model and manipulator parameters)").
//!
//! τ = J_d (K_p e + K_v ė) + G(q), with J_d the diagonal of the *true* J at q = 0
//! and the true G: each joint is a decoupled servo scaled by its own inertia.

use arm_model::ArmModel;
use nalgebra::{Matrix2, Vector2};

pub use crate::spec::NoParams;
use crate::spec::{defaults_of, parse_params, LawSpec};
use crate::{finite_or_err, ControlInput, Controller, LawContext, LawError};

pub const SPEC: LawSpec = LawSpec {
    name: "pd",
    summary: "independent-joint PD + gravity compensation, true J(0) diagonal and true G",
    param_docs: &[],
    defaults: defaults_of::<NoParams>,
    build: |t, ctx| {
        parse_params::<NoParams>("pd", t)?;
        Ok(Box::new(Pd::new(ctx)))
    },
};

pub struct Pd {
    model: ArmModel,
    j_d: Matrix2<f64>,
    kp: Vector2<f64>,
    kv: Vector2<f64>,
}

impl Pd {
    pub fn new(ctx: &LawContext) -> Self {
        let j0 = ctx.true_model.inertia(&Vector2::zeros());
        Self {
            model: ctx.true_model,
            j_d: Matrix2::from_diagonal(&j0.diagonal()),
            kp: ctx.kp,
            kv: ctx.kv,
        }
    }
}

impl Controller for Pd {
    fn name(&self) -> &'static str {
        "pd"
    }
    fn activate(&mut self, _input: &ControlInput) {}
    fn update(&mut self, i: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let v = self.kp.component_mul(&i.e()) + self.kv.component_mul(&i.ed());
        finite_or_err(self.j_d * v + self.model.gravity(&i.q))
    }
}

#[cfg(test)]
mod tests {
    use crate::testutil::*;

    #[test]
    fn pd_tracks_the_paper_trajectory_with_bounded_error() {
        let r = run_law("pd", 5.0);
        assert!(r.max_abs_e[0] < 0.2 && r.max_abs_e[1] < 0.2, "{r:?}");
        // worse than exact computed torque, which shares its gains
        let ct = run_law("ct-exact", 5.0);
        assert!(r.i[0] > ct.i[0] && r.i[1] > ct.i[1], "pd {r:?} ct {ct:?}");
    }
}
