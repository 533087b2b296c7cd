//! Rigid-body dynamics of a serial arm read from URDF, in Pinocchio's shape:
//! one [`Model`] built once, one [`Data`] workspace holding every buffer, and
//! free functions named as Pinocchio's ([`rnea`], [`crba`], [`aba`],
//! [`compute_generalized_gravity`], [`compute_coriolis_matrix`],
//! [`compute_joint_torque_regressor`], energies). Nothing allocates after
//! [`Data::new`]. Conventions, references and tolerances: docs/dynamics.md.
//!
//! ```no_run
//! use dynamics::{from_urdf_file, ChainSpec, Data, rnea};
//! let model = from_urdf_file("robots/panda.urdf", &ChainSpec::default()).unwrap();
//! let mut data = Data::new(&model);
//! let z = [0.0; 7];
//! let tau = rnea(&model, &mut data, &z, &z, &z).unwrap();
//! ```

// The algorithms index several per-joint arrays (model, data, q, q̇) by the
// joint index, as Featherstone's tables do; iterator zips would hide that.
#![allow(clippy::needless_range_loop)]

pub mod algorithms;
pub mod config;
pub mod data;
pub mod model;
pub mod spatial;
pub mod urdf;

pub use algorithms::*;
pub use config::{load_robot, RobotConfig};
pub use data::{Data, MatView};
pub use model::{
    check_inertia, InertiaError, Joint, JointKind, JointLimits, Model, Payload, SetError,
    DEFAULT_GRAVITY,
};
pub use urdf::{from_urdf_file, from_urdf_str, ChainSpec, ModelError};

/// The most moving joints a model may have (every buffer of [`Data`] is this
/// size; the algorithms loop over the model's own count).
pub const MAX_JOINTS: usize = 12;
/// Regressor columns: 10 inertial parameters per body, plus viscous and Coulomb
/// friction per joint.
pub const MAX_PARAMS: usize = 12 * MAX_JOINTS;

/// Joint friction `viscous_i q̇_i + coulomb_i sign(q̇_i)` (sign(0) = 0, paper eq
/// 44): kept out of M, C, g and [`rnea`], for the plant and the laws that model
/// it to add.
pub fn friction_torque(model: &Model, qd: &[f64], out: &mut [f64]) -> Result<(), DynamicsError> {
    let n = model.nv();
    for (what, len) in [("qd", qd.len()), ("out", out.len())] {
        if len != n {
            return Err(DynamicsError::WrongLength {
                what,
                got: len,
                want: n,
            });
        }
    }
    for i in 0..n {
        out[i] = model.viscous()[i] * qd[i] + model.coulomb()[i] * algorithms::sgn(qd[i]);
    }
    Ok(())
}
