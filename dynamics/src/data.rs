//! [`Data`]: every buffer the algorithms write, made once per model
//! (Pinocchio's `pinocchio::Data`). Nothing is allocated after [`Data::new`].

use nalgebra::{Const, Dyn, MatrixView, SMatrix, SVector, U1};

use crate::model::Model;
use crate::spatial::{Articulated, Force, Inertia, Motion, Se3};
use crate::{MAX_JOINTS, MAX_PARAMS};

/// A view of the top-left `rows × cols` of one of [`Data`]'s fixed buffers.
pub type MatView<'a> = MatrixView<'a, f64, Dyn, Dyn, U1, Const<MAX_JOINTS>>;

/// The workspace of one model: outputs (`tau`, `qdd`, `g`, `m`, `c`, `y`) and the
/// intermediate quantities of the last call.
#[derive(Debug, Clone)]
pub struct Data {
    pub(crate) nv: usize,
    /// Joint placement in its parent at the last q (Pinocchio's `liMi`).
    pub(crate) li_m_i: [Se3; MAX_JOINTS],
    /// Body placement in the base frame (`oMi`).
    pub(crate) o_m_i: [Se3; MAX_JOINTS],
    /// Body twist, spatial acceleration and net force, in the body frame.
    pub(crate) v: [Motion; MAX_JOINTS],
    pub(crate) a: [Motion; MAX_JOINTS],
    pub(crate) f: [Force; MAX_JOINTS],
    /// ABA: velocity-product acceleration, articulated inertia and bias force,
    /// `U = I^A S`, `1 / D` and `u`.
    pub(crate) c_bias: [Motion; MAX_JOINTS],
    pub(crate) ia: [Articulated; MAX_JOINTS],
    pub(crate) pa: [Force; MAX_JOINTS],
    pub(crate) u_col: [Force; MAX_JOINTS],
    pub(crate) d_inv: [f64; MAX_JOINTS],
    pub(crate) u: [f64; MAX_JOINTS],
    /// Composite rigid-body inertias (CRBA; world-frame ones for C).
    pub(crate) ic: [Inertia; MAX_JOINTS],
    /// Motion subspaces and their derivatives in the base frame (Coriolis).
    pub(crate) s_o: [Motion; MAX_JOINTS],
    pub(crate) ds_o: [Motion; MAX_JOINTS],
    pub(crate) bc: [SMatrix<f64, 6, 6>; MAX_JOINTS],
    pub(crate) tau: SVector<f64, MAX_JOINTS>,
    pub(crate) qdd: SVector<f64, MAX_JOINTS>,
    pub(crate) g: SVector<f64, MAX_JOINTS>,
    pub(crate) m: SMatrix<f64, MAX_JOINTS, MAX_JOINTS>,
    pub(crate) c: SMatrix<f64, MAX_JOINTS, MAX_JOINTS>,
    /// Joint-torque regressor, `nv × (10 nv + 2 nv)`.
    pub(crate) y: SMatrix<f64, MAX_JOINTS, MAX_PARAMS>,
    /// The payload's regressor columns (see [`crate::payload_regressor`]).
    pub(crate) y_payload: SMatrix<f64, MAX_JOINTS, 10>,
    pub kinetic_energy: f64,
    pub potential_energy: f64,
}

impl Data {
    /// The workspace for `model` (the one allocation, done here).
    pub fn new(model: &Model) -> Data {
        Data {
            nv: model.nv(),
            li_m_i: [Se3::IDENTITY; MAX_JOINTS],
            o_m_i: [Se3::IDENTITY; MAX_JOINTS],
            v: [Motion::ZERO; MAX_JOINTS],
            a: [Motion::ZERO; MAX_JOINTS],
            f: [Force::ZERO; MAX_JOINTS],
            c_bias: [Motion::ZERO; MAX_JOINTS],
            ia: [Articulated::default(); MAX_JOINTS],
            pa: [Force::ZERO; MAX_JOINTS],
            u_col: [Force::ZERO; MAX_JOINTS],
            d_inv: [0.0; MAX_JOINTS],
            u: [0.0; MAX_JOINTS],
            ic: [Inertia::ZERO; MAX_JOINTS],
            s_o: [Motion::ZERO; MAX_JOINTS],
            ds_o: [Motion::ZERO; MAX_JOINTS],
            bc: [SMatrix::zeros(); MAX_JOINTS],
            tau: SVector::zeros(),
            qdd: SVector::zeros(),
            g: SVector::zeros(),
            m: SMatrix::zeros(),
            c: SMatrix::zeros(),
            y: SMatrix::zeros(),
            y_payload: SMatrix::zeros(),
            kinetic_energy: 0.0,
            potential_energy: 0.0,
        }
    }

    pub fn nv(&self) -> usize {
        self.nv
    }

    /// τ of the last [`crate::rnea`].
    pub fn tau(&self) -> &[f64] {
        &self.tau.as_slice()[..self.nv]
    }

    /// q̈ of the last [`crate::aba`].
    pub fn qdd(&self) -> &[f64] {
        &self.qdd.as_slice()[..self.nv]
    }

    /// g(q) of the last [`crate::compute_generalized_gravity`].
    pub fn g(&self) -> &[f64] {
        &self.g.as_slice()[..self.nv]
    }

    /// M(q) of the last [`crate::crba`] (both triangles filled).
    pub fn m(&self) -> MatView<'_> {
        self.m.view((0, 0), (self.nv, self.nv))
    }

    /// C(q, q̇) of the last [`crate::compute_coriolis_matrix`].
    pub fn c(&self) -> MatView<'_> {
        self.c.view((0, 0), (self.nv, self.nv))
    }

    /// Y of the last [`crate::compute_joint_torque_regressor`]:
    /// `nv × 12 nv`, columns `[π_0 … π_{nv−1} | viscous | Coulomb]`.
    pub fn y(&self) -> MatView<'_> {
        self.y.view((0, 0), (self.nv, 12 * self.nv))
    }

    /// Body `j`'s ten columns of Y.
    pub fn y_body(&self, j: usize) -> MatView<'_> {
        self.y.view((0, 10 * j), (self.nv, 10))
    }

    /// The payload's ten columns (parameters in the tip link's frame), from the
    /// last [`crate::payload_regressor`].
    pub fn y_payload(&self) -> MatrixView<'_, f64, Dyn, Const<10>, U1, Const<MAX_JOINTS>> {
        self.y_payload.rows(0, self.nv)
    }
}
