//! Kinetic and potential energy.

use super::{check, DynamicsError};
use crate::data::Data;
use crate::model::Model;
use crate::spatial::{Motion, Se3};

/// ½ q̇ᵀ M(q) q̇: the bodies' ½ vᵀ I v plus the rotors' ½ armature q̇², in
/// `data.kinetic_energy` too.
pub fn compute_kinetic_energy(
    model: &Model,
    data: &mut Data,
    q: &[f64],
    qd: &[f64],
) -> Result<f64, DynamicsError> {
    let n = check(model, data, &[("q", q), ("qd", qd)])?;
    let mut v_parent = Motion::ZERO;
    let mut e = 0.0;
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        let v = x.act_inv_motion(&v_parent).add(&model.s[i].scale(qd[i]));
        e += model.inertia[i].kinetic_energy(&v) + 0.5 * model.armature[i] * qd[i] * qd[i];
        data.li_m_i[i] = x;
        data.v[i] = v;
        v_parent = v;
    }
    data.kinetic_energy = e;
    Ok(e)
}

/// −Σ m_i g·c_i, the centres of mass in the base frame: zero with every centre
/// of mass at the base origin, and ∂V/∂q = g(q).
pub fn compute_potential_energy(
    model: &Model,
    data: &mut Data,
    q: &[f64],
) -> Result<f64, DynamicsError> {
    let n = check(model, data, &[("q", q)])?;
    let mut o = Se3::IDENTITY;
    let mut e = 0.0;
    for i in 0..n {
        let x = model.joint_placement(i, q[i]);
        o = o.compose(&x);
        let body = &model.inertia[i];
        // m c in the base frame = R h + m p
        let mc = o.r * body.h + body.m * o.p;
        e -= model.gravity.dot(&mc);
        data.li_m_i[i] = x;
        data.o_m_i[i] = o;
    }
    data.potential_energy = e;
    Ok(e)
}
