//! The joint-torque regressor Y(q, q̇, q̈) with τ = Y π over the standard
//! inertial parameters (Atkeson, An & Hollerbach 1986), Pinocchio's
//! `computeJointTorqueRegressor` order, plus friction columns.
//!
//! Body j's Newton-Euler force `f_j = I_j a_j + v_j ×* I_j v_j` is linear in its
//! ten parameters, `f_j = A(v_j, a_j) π_j`, and `τ_i = S_iᵀ Σ_{j≥i} X*_{i←j} f_j`,
//! so `Y[i, j] = (X_{j←i} S_i)ᵀ A(v_j, a_j)`. Instead of carrying A's ten columns
//! down to every ancestor (ten force transforms per pair), each joint's axis is
//! carried up to its descendants (one motion transform per pair) and dotted
//! with A in closed form.

use nalgebra::{SMatrix, Vector3};

use super::{check, DynamicsError};
use crate::data::{Data, MatView};
use crate::model::Model;
use crate::spatial::{Inertia, Motion, Se3};

/// Fills `data.y()`: `nv × 12 nv`, columns `[π_0 … π_{nv−1} | viscous | Coulomb]`
/// where π_j = body j's `[m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`
/// about its frame's origin (the payload part of the last body), then q̇_i
/// and sign(q̇_i) (sign(0) = 0) on the diagonals of the friction blocks. With
/// `π = model.parameters()`, `Y π + armature ⊙ q̈ = rnea(q, q̇, q̈) + friction(q̇)`.
pub fn compute_joint_torque_regressor<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<MatView<'d>, DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd), ("qdd", qdd)])?;
    kinematics(model, data, n, q, qd, qdd);
    for i in 0..n {
        let mut s = model.s[i];
        for j in i..n {
            if j > i {
                s = data.li_m_i[j].act_inv_motion(&s);
            }
            let row = body_row(&s, &data.v[j], &data.a[j]);
            for (k, r) in row.iter().enumerate() {
                data.y[(i, 10 * j + k)] = *r;
            }
        }
        // below the diagonal: joint i does not move the bodies before it
        for j in 0..i {
            for k in 0..10 {
                data.y[(i, 10 * j + k)] = 0.0;
            }
        }
        for k in 0..n {
            data.y[(i, 10 * n + k)] = 0.0;
            data.y[(i, 11 * n + k)] = 0.0;
        }
        data.y[(i, 10 * n + i)] = qd[i];
        data.y[(i, 11 * n + i)] = sgn(qd[i]);
    }
    Ok(data.y())
}

/// The tip link's payload columns: `τ(payload π_p) = Y_p π_p`, π_p the payload's
/// ten parameters about the **tip link's** origin in its axes (what
/// [`crate::Payload`] describes). `Y_p = Y_tip_body · T` with T from
/// [`payload_transform`]. Computes only what it needs (n motion transforms).
pub fn payload_regressor<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<
    nalgebra::MatrixView<
        'd,
        f64,
        nalgebra::Dyn,
        nalgebra::Const<10>,
        nalgebra::U1,
        nalgebra::Const<{ crate::MAX_JOINTS }>,
    >,
    DynamicsError,
> {
    let n = check(model, data, &[("q", q), ("qd", qd), ("qdd", qdd)])?;
    kinematics(model, data, n, q, qd, qdd);
    let t = &model.payload_t;
    for i in 0..n {
        let mut s = model.s[i];
        for j in i + 1..n {
            s = data.li_m_i[j].act_inv_motion(&s);
        }
        let row = body_row(&s, &data.v[n - 1], &data.a[n - 1]);
        let row = nalgebra::RowSVector::<f64, 10>::from_row_slice(&row) * t;
        data.y_payload.set_row(i, &row);
    }
    Ok(data.y_payload())
}

/// The 10 × 10 matrix T with `π_body = T π_tip`: ten parameters about the tip
/// link's origin, re-expressed about the last body's origin (linear in π).
pub fn payload_transform(tip_in_body: &Se3) -> SMatrix<f64, 10, 10> {
    let mut t = SMatrix::<f64, 10, 10>::zeros();
    for k in 0..10 {
        let mut e = [0.0; 10];
        e[k] = 1.0;
        let moved = tip_in_body.act_inertia(&Inertia::from_dynamic_parameters(&e));
        t.set_column(
            k,
            &SMatrix::<f64, 10, 1>::from(moved.to_dynamic_parameters()),
        );
    }
    t
}

/// Body velocities and accelerations (gravity as base acceleration), as RNEA's
/// forward pass.
fn kinematics(model: &Model, data: &mut Data, n: usize, q: &[f64], qd: &[f64], qdd: &[f64]) {
    let mut v_parent = Motion::ZERO;
    let mut a_parent = Motion::new(Vector3::zeros(), -model.gravity);
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        let s = &model.s[i];
        let vj = s.scale(qd[i]);
        let v = x.act_inv_motion(&v_parent).add(&vj);
        let a = x
            .act_inv_motion(&a_parent)
            .add(&s.scale(qdd[i]))
            .add(&v.cross(&vj));
        data.li_m_i[i] = x;
        data.v[i] = v;
        data.a[i] = a;
        v_parent = v;
        a_parent = a;
    }
}

/// `sᵀ A(v, a)`: the ten regressor entries of one body for one joint axis `s`
/// (in the body frame). With `a' = l + w × u` the classical linear acceleration:
/// - m: `s_v · a'`
/// - h = m c: `a' × s_w + s_v × α + w × (w × s_v)`
/// - I_o (xx, xy, yy, xz, yz, zz): `L(α)ᵀ s_w + L(w)ᵀ (s_w × w)`, where
///   `I x = L(x) [I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`.
#[inline(always)]
fn body_row(s: &Motion, v: &Motion, a: &Motion) -> [f64; 10] {
    let (sw, sv) = (&s.w, &s.v);
    let (w, u) = (&v.w, &v.v);
    let (alpha, l) = (&a.w, &a.v);
    let a_lin = l + w.cross(u);
    let yh = a_lin.cross(sw) + sv.cross(alpha) + w.cross(&w.cross(sv));
    let r = sw.cross(w);
    let lt = |x: &Vector3<f64>, y: &Vector3<f64>| {
        [
            x.x * y.x,
            x.y * y.x + x.x * y.y,
            x.y * y.y,
            x.z * y.x + x.x * y.z,
            x.z * y.y + x.y * y.z,
            x.z * y.z,
        ]
    };
    let i1 = lt(alpha, sw);
    let i2 = lt(w, &r);
    [
        sv.dot(&a_lin),
        yh.x,
        yh.y,
        yh.z,
        i1[0] + i2[0],
        i1[1] + i2[1],
        i1[2] + i2[2],
        i1[3] + i2[3],
        i1[4] + i2[4],
        i1[5] + i2[5],
    ]
}

/// sign(x) with sign(0) = 0, as arm-model's eq 44.
#[inline(always)]
pub(crate) fn sgn(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}
