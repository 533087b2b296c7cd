//! The Coriolis matrix C(q, q̇) with Ṁ − 2C skew-symmetric, in the base frame
//! (the factorisation Pinocchio's `computeCoriolisMatrix` uses):
//!
//! `C = Σ_i J_iᵀ (I_i J̇_i + B_i J_i)`, `B_i = ½ (v_i ×* I_i − I_i v_i× + (I_i v_i)×̄*)`,
//!
//! with J_i, I_i, v_i body i's Jacobian, inertia and twist in the base frame, and
//! `(h)×̄*` the matrix of `x ↦ x ×* h`. Because `İ_i = v_i ×* I_i − I_i v_i×`,
//! `Ṁ − 2C = Σ J̇ᵀIJ − JᵀIJ̇ − Jᵀ(h)×̄*J`, a sum of skew matrices. In the base
//! frame a joint's column of J is the same for every body it moves, so the
//! sums over bodies become composite sums (as CRBA's).

use nalgebra::{Matrix3, Matrix6, Vector6};

use super::{check, DynamicsError};
use crate::data::{Data, MatView};
use crate::model::Model;
use crate::spatial::{skew, Inertia, Motion, Se3};

fn m6(m: &Motion) -> Vector6<f64> {
    Vector6::new(m.w.x, m.w.y, m.w.z, m.v.x, m.v.y, m.v.z)
}

fn set_block(m: &mut Matrix6<f64>, r: usize, c: usize, b: &Matrix3<f64>) {
    m.fixed_view_mut::<3, 3>(r, c).copy_from(b);
}

/// `[[I_o, [h]×], [−[h]×, m 1]]`.
fn inertia6(i: &Inertia) -> Matrix6<f64> {
    let mut m = Matrix6::zeros();
    let sh = skew(&i.h);
    set_block(&mut m, 0, 0, &i.i_o);
    set_block(&mut m, 0, 3, &sh);
    set_block(&mut m, 3, 0, &(-sh));
    set_block(&mut m, 3, 3, &Matrix3::from_diagonal_element(i.m));
    m
}

/// B = ½ (v×* I − I v× + (I v)×̄*).
fn coriolis_b(v: &Motion, i6: &Matrix6<f64>) -> Matrix6<f64> {
    let (sw, su) = (skew(&v.w), skew(&v.v));
    let mut vx = Matrix6::zeros(); // motion cross v×
    set_block(&mut vx, 0, 0, &sw);
    set_block(&mut vx, 3, 0, &su);
    set_block(&mut vx, 3, 3, &sw);
    let vxf = -vx.transpose(); // force cross v×*
    let h = i6 * m6(v);
    let (sn, sf) = (
        skew(&h.fixed_rows::<3>(0).into_owned()),
        skew(&h.fixed_rows::<3>(3).into_owned()),
    );
    let mut hbar = Matrix6::zeros();
    set_block(&mut hbar, 0, 0, &(-sn));
    set_block(&mut hbar, 0, 3, &(-sf));
    set_block(&mut hbar, 3, 0, &(-sf));
    0.5 * (vxf * i6 - i6 * vx + hbar)
}

/// Fills `data.c()` with C(q, q̇) (C q̇ is the Coriolis/centrifugal torque).
pub fn compute_coriolis_matrix<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
) -> Result<MatView<'d>, DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd)])?;
    let mut o = Se3::IDENTITY;
    let mut v = Motion::ZERO;
    let mut ic6 = [Matrix6::zeros(); crate::MAX_JOINTS];
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        o = o.compose(&x);
        let s = o.act_motion(&model.s[i]);
        v = v.add(&s.scale(qd[i]));
        let io = inertia6(&o.act_inertia(&model.inertia[i]));
        data.li_m_i[i] = x;
        data.o_m_i[i] = o;
        data.s_o[i] = s;
        data.ds_o[i] = v.cross(&s);
        data.bc[i] = coriolis_b(&v, &io);
        ic6[i] = io;
    }
    for i in (1..n).rev() {
        let (b, ic) = (data.bc[i], ic6[i]);
        data.bc[i - 1] += b;
        ic6[i - 1] += ic;
    }
    for k in 0..n {
        let (s_k, ds_k) = (m6(&data.s_o[k]), m6(&data.ds_o[k]));
        // rows j < k: only the bodies from k on see both columns
        let f_k = ic6[k] * ds_k + data.bc[k] * s_k;
        for j in 0..k {
            data.c[(j, k)] = m6(&data.s_o[j]).dot(&f_k);
        }
        // rows j >= k: the bodies from j on
        for j in k..n {
            let s_j = m6(&data.s_o[j]);
            data.c[(j, k)] = (ic6[j] * s_j).dot(&ds_k) + (data.bc[j].transpose() * s_j).dot(&s_k);
        }
    }
    Ok(data.c())
}
