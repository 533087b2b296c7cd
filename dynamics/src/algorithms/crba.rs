//! Composite rigid-body algorithm for M(q) (Featherstone 2008, table 6.2), in
//! body frames: one backward sweep of composite inertias; each column's force
//! `F = I^c_i S_i` is carried down to the base to fill its row.

use super::{check, DynamicsError};
use crate::data::{Data, MatView};
use crate::model::Model;

/// The joint-space inertia matrix M(q), armature on the diagonal, both triangles
/// filled. The result is also in `data.m()`.
pub fn crba<'d>(
    model: &Model,
    data: &'d mut Data,
    q: &[f64],
) -> Result<MatView<'d>, DynamicsError> {
    let n = check(model, data, &[("q", q)])?;
    for i in 0..n {
        data.li_m_i[i] = model.joint_placement(i, q[i]);
        data.ic[i] = model.inertia[i];
    }
    for i in (0..n).rev() {
        let ic = data.ic[i];
        let mut f = ic.mul_motion(&model.s[i]);
        data.m[(i, i)] = model.s[i].dot(&f) + model.armature[i];
        for j in (0..i).rev() {
            f = data.li_m_i[j + 1].act_force(&f);
            let mji = model.s[j].dot(&f);
            data.m[(j, i)] = mji;
            data.m[(i, j)] = mji;
        }
        if i > 0 {
            let moved = data.li_m_i[i].act_inertia(&ic);
            data.ic[i - 1] = data.ic[i - 1].add(&moved);
        }
    }
    Ok(data.m())
}
