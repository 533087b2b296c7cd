//! The algorithms, one per file, as free functions over `(&Model, &mut Data)`
//! (Pinocchio's shape). Every one checks the lengths of its inputs and then
//! runs without allocating.

mod aba;
mod coriolis;
mod crba;
mod energy;
mod regressor;
mod rnea;

pub use aba::aba;
pub use coriolis::compute_coriolis_matrix;
pub use crba::crba;
pub use energy::{compute_kinetic_energy, compute_potential_energy};
pub(crate) use regressor::sgn;
pub use regressor::{compute_joint_torque_regressor, payload_regressor, payload_transform};
pub use rnea::{compute_generalized_gravity, nonlinear_effects, rnea};

use crate::data::Data;
use crate::model::Model;

/// An algorithm refused its inputs.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    #[error("{what} has {got} values, the model has {want} joints")]
    WrongLength {
        what: &'static str,
        got: usize,
        want: usize,
    },
    #[error("this Data was made for a model with {data} joints, the model has {model}")]
    DataMismatch { data: usize, model: usize },
    #[error(
        "joint {joint}: articulated inertia about its axis is {d} (not > 0): nothing it moves \
         has inertia (add armature or mass)"
    )]
    Singular { joint: usize, d: f64 },
}

#[inline]
pub(crate) fn check(
    model: &Model,
    data: &Data,
    args: &[(&'static str, &[f64])],
) -> Result<usize, DynamicsError> {
    let n = model.nv();
    if data.nv() != n {
        return Err(DynamicsError::DataMismatch {
            data: data.nv(),
            model: n,
        });
    }
    for (what, x) in args {
        if x.len() != n {
            return Err(DynamicsError::WrongLength {
                what,
                got: x.len(),
                want: n,
            });
        }
    }
    Ok(n)
}
