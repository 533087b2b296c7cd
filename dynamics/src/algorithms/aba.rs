//! Articulated-body algorithm for forward dynamics (Featherstone 2008, table
//! 7.1), in body frames, with gravity as a base acceleration and the armature
//! added to each joint's `D` (as Pinocchio does).

use super::{check, DynamicsError};
use crate::data::Data;
use crate::model::Model;
use crate::spatial::{Articulated, Motion};

/// q̈ = M(q)⁻¹ (τ − C(q, q̇) q̇ − g(q)), friction not included. The result is also
/// in `data.qdd()`. Refused, naming the joint, if a joint moves nothing with
/// inertia (D ≤ 0: M singular).
pub fn aba<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    tau: &[f64],
) -> Result<&'d [f64], DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd), ("tau", tau)])?;
    // pass 1: velocities, velocity-product accelerations, rigid inertias and bias forces
    let mut v_parent = Motion::ZERO;
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        let vj = model.s[i].scale(qd[i]);
        let v = x.act_inv_motion(&v_parent).add(&vj);
        let inertia = &model.inertia[i];
        data.c_bias[i] = v.cross(&vj);
        data.ia[i] = Articulated::from_inertia(inertia);
        data.pa[i] = v.cross_force(&inertia.mul_motion(&v));
        data.li_m_i[i] = x;
        data.v[i] = v;
        v_parent = v;
    }
    // pass 2: articulated inertias and bias forces, tip to base
    for i in (0..n).rev() {
        let s = &model.s[i];
        let ia = data.ia[i];
        let uc = ia.mul_motion(s);
        let d = s.dot(&uc) + model.armature[i];
        // also catches NaN: d <= 0.0 would not
        if d.is_nan() || d <= 0.0 {
            return Err(DynamicsError::Singular { joint: i, d });
        }
        let d_inv = 1.0 / d;
        let u = tau[i] - s.dot(&data.pa[i]);
        data.u_col[i] = uc;
        data.d_inv[i] = d_inv;
        data.u[i] = u;
        if i > 0 {
            let ia_a = ia.sub_outer(&uc, d_inv);
            let pa = data.pa[i]
                .add(&ia_a.mul_motion(&data.c_bias[i]))
                .add(&uc.scale(u * d_inv));
            let x = data.li_m_i[i];
            let (head, tail) = data.ia.split_at_mut(i);
            let _ = tail;
            ia_a.add_to_parent(&x, &mut head[i - 1]);
            let fp = x.act_force(&pa);
            data.pa[i - 1] = data.pa[i - 1].add(&fp);
        }
    }
    // pass 3: accelerations, base to tip
    let mut a_parent = Motion::new(nalgebra::Vector3::zeros(), -model.gravity);
    for i in 0..n {
        let a = data.li_m_i[i]
            .act_inv_motion(&a_parent)
            .add(&data.c_bias[i]);
        let qdd = data.d_inv[i] * (data.u[i] - a.dot(&data.u_col[i]));
        data.qdd[i] = qdd;
        let a = a.add(&model.s[i].scale(qdd));
        data.a[i] = a;
        a_parent = a;
    }
    Ok(data.qdd())
}
