//! Recursive Newton-Euler inverse dynamics (Featherstone 2008, table 5.1), in
//! body frames, with gravity as a base acceleration.

use super::{check, DynamicsError};
use crate::data::Data;
use crate::model::Model;
use crate::spatial::Motion;

/// τ = M(q) q̈ + C(q, q̇) q̇ + g(q), armature included (`armature ⊙ q̈`), friction
/// not. The result is also in `data.tau()`.
pub fn rnea<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
    qdd: &[f64],
) -> Result<&'d [f64], DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd), ("qdd", qdd)])?;
    // the base "accelerates upwards": a_0 = −g (Featherstone §5.3)
    let mut v_parent = Motion::ZERO;
    let mut a_parent = Motion::new(nalgebra::Vector3::zeros(), -model.gravity);
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        let s = &model.s[i];
        let vj = s.scale(qd[i]);
        let v = x.act_inv_motion(&v_parent).add(&vj);
        let a = x
            .act_inv_motion(&a_parent)
            .add(&s.scale(qdd[i]))
            .add(&v.cross(&vj));
        let inertia = &model.inertia[i];
        data.f[i] = inertia
            .mul_motion(&a)
            .add(&v.cross_force(&inertia.mul_motion(&v)));
        data.li_m_i[i] = x;
        data.v[i] = v;
        data.a[i] = a;
        v_parent = v;
        a_parent = a;
    }
    backward(model, data, n, Some(qdd));
    Ok(data.tau())
}

/// τ_i = S_iᵀ f_i (+ armature q̈_i), f_{i−1} += X* f_i.
#[inline(always)]
fn backward(model: &Model, data: &mut Data, n: usize, qdd: Option<&[f64]>) {
    for i in (0..n).rev() {
        let f = data.f[i];
        let mut t = model.s[i].dot(&f);
        if let Some(qdd) = qdd {
            t += model.armature[i] * qdd[i];
        }
        data.tau[i] = t;
        if i > 0 {
            let fp = data.li_m_i[i].act_force(&f);
            data.f[i - 1] = data.f[i - 1].add(&fp);
        }
    }
}

/// g(q) = τ(q, 0, 0). The result is also in `data.g()`.
pub fn compute_generalized_gravity<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
) -> Result<&'d [f64], DynamicsError> {
    let n = check(model, data, &[("q", q)])?;
    let mut a_parent = Motion::new(nalgebra::Vector3::zeros(), -model.gravity);
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        let a = x.act_inv_motion(&a_parent);
        data.f[i] = model.inertia[i].mul_motion(&a);
        data.li_m_i[i] = x;
        data.v[i] = Motion::ZERO;
        data.a[i] = a;
        a_parent = a;
    }
    backward(model, data, n, None);
    data.g = data.tau;
    Ok(data.g())
}

/// C(q, q̇) q̇ + g(q) = τ(q, q̇, 0) (Pinocchio's `nonLinearEffects`), in `data.tau()`.
pub fn nonlinear_effects<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
    qd: &[f64],
) -> Result<&'d [f64], DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd)])?;
    let zeros = [0.0; crate::MAX_JOINTS];
    rnea(model, data, q, qd, &zeros[..n])
}
