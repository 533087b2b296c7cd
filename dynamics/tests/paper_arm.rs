//! The paper's arm as a URDF (robots/paper.urdf) against today's closed forms
//! in `arm-model` (eqs 41-44), with the armature, friction and payload of
//! config/canonical.toml: M, C, g, friction, inverse and forward dynamics,
//! regressor and energies agree to 1e-12 relative over random states.

mod common;

use arm_model::{ArmModel, ArmParams};
use common::{rel_err, root};
use dynamics::{
    aba, compute_coriolis_matrix, compute_generalized_gravity, compute_joint_torque_regressor,
    compute_kinetic_energy, compute_potential_energy, crba, friction_torque, from_urdf_file,
    payload_regressor, rnea, ChainSpec, Data, Model, Payload,
};
use nalgebra::{Vector2, Vector3};
use proptest::prelude::*;

const TOL: f64 = 1e-12;

/// `[plant]` (true arm, 2 kg payload, friction) or `[nominal]` of canonical.toml.
fn canonical(table: &str) -> ArmParams {
    let text = std::fs::read_to_string(root().join("config/canonical.toml")).unwrap();
    let doc: toml::Table = toml::from_str(&text).unwrap();
    doc[table].clone().try_into().unwrap()
}

/// robots/paper.urdf configured as `p`: armature J n², the payload m_p at the
/// tip (link 2's end), friction v, C.
fn paper_model(p: &ArmParams) -> Model {
    let spec = ChainSpec {
        base: None,
        tip: Some("tip".into()),
    };
    let mut m = from_urdf_file(root().join("robots/paper.urdf"), &spec).unwrap();
    m.set_armature(&[p.jm1 * p.n1 * p.n1, p.jm2 * p.n2 * p.n2])
        .unwrap();
    m.set_payload(Payload::point(p.mp, Vector3::zeros()))
        .unwrap();
    m.set_friction(&[p.v1, p.v2], &[p.c1, p.c2]).unwrap();
    m.set_gravity(Vector3::new(0.0, 0.0, -p.g)).unwrap();
    m
}

fn v2(x: &[f64]) -> Vector2<f64> {
    Vector2::new(x[0], x[1])
}

fn m2(v: dynamics::MatView<'_>) -> Vec<f64> {
    vec![v[(0, 0)], v[(0, 1)], v[(1, 0)], v[(1, 1)]]
}

fn mat(m: &nalgebra::Matrix2<f64>) -> Vec<f64> {
    vec![m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]]
}

fn check(what: &str, ours: &[f64], theirs: &[f64]) -> Result<(), TestCaseError> {
    let e = rel_err(ours, theirs);
    prop_assert!(
        e <= TOL,
        "{what}: {ours:?} vs closed form {theirs:?}: {e:.3e}"
    );
    Ok(())
}

fn agree(p: &ArmParams, q: [f64; 2], qd: [f64; 2], qdd: [f64; 2]) -> Result<(), TestCaseError> {
    let model = paper_model(p);
    let arm = ArmModel::new(*p);
    let mut data = Data::new(&model);
    let (vq, vqd, vqdd) = (v2(&q), v2(&qd), v2(&qdd));
    check(
        "M",
        &m2(crba(&model, &mut data, &q).unwrap()),
        &mat(&arm.inertia(&vq)),
    )?;
    check(
        "C",
        &m2(compute_coriolis_matrix(&model, &mut data, &q, &qd).unwrap()),
        &mat(&arm.coriolis_christoffel(&vq, &vqd)),
    )?;
    check(
        "g",
        compute_generalized_gravity(&model, &mut data, &q).unwrap(),
        arm.gravity(&vq).as_slice(),
    )?;
    let mut fr = [0.0; 2];
    friction_torque(&model, &qd, &mut fr).unwrap();
    check("friction", &fr, arm.friction(&vqd).as_slice())?;
    let tau = rnea(&model, &mut data, &q, &qd, &qdd).unwrap();
    let with_friction = [tau[0] + fr[0], tau[1] + fr[1]];
    check(
        "tau + friction",
        &with_friction,
        arm.inverse_dynamics(&vq, &vqd, &vqdd).as_slice(),
    )?;
    // forward dynamics: arm-model's includes friction, ours leaves it to the caller
    let t = [30.0 * qdd[0], -20.0 * qdd[1]];
    let qdd_aba = aba(&model, &mut data, &q, &qd, &[t[0] - fr[0], t[1] - fr[1]])
        .unwrap()
        .to_vec();
    let fd = arm.forward_dynamics(&vq, &vqd, &v2(&t)).unwrap();
    check("ABA", &qdd_aba, fd.as_slice())?;
    // the full regressor: Y π + armature q̈ = τ + friction
    let pi = model.parameters();
    let y = compute_joint_torque_regressor(&model, &mut data, &q, &qd, &qdd).unwrap();
    let ypi = y * nalgebra::DVector::from_vec(pi);
    let arm_t = arm.inverse_dynamics(&vq, &vqd, &vqdd);
    let a = model.armature();
    check(
        "Y pi + armature qdd",
        &[ypi[0] + a[0] * qdd[0], ypi[1] + a[1] * qdd[1]],
        arm_t.as_slice(),
    )?;
    // eq 8's columns: friction ones are ours verbatim, the payload's is the
    // mass column of the payload at the tip
    let r = arm.regressor(&vq, &vqd, &vqdd);
    for (k, name) in [(1, "v1"), (2, "v2"), (3, "C1"), (4, "C2")] {
        let col = 20 + (k - 1) % 2 + 2 * ((k - 1) / 2);
        check(name, &[y[(0, col)], y[(1, col)]], r.column(k).as_slice())?;
    }
    let yp = payload_regressor(&model, &mut data, &q, &qd, &qdd).unwrap();
    check(
        "payload column",
        &[yp[(0, 0)], yp[(1, 0)]],
        r.column(0).as_slice(),
    )?;
    let ke = compute_kinetic_energy(&model, &mut data, &q, &qd).unwrap();
    check("kinetic", &[ke], &[arm.kinetic_energy(&vq, &vqd)])?;
    let pe = compute_potential_energy(&model, &mut data, &q).unwrap()
        - compute_potential_energy(&model, &mut data, &[0.0, 0.0]).unwrap();
    check("potential", &[pe], &[arm.potential_energy(&vq)])?;
    Ok(())
}

#[test]
fn urdf_holds_canonical_masses_lengths_and_friction() {
    let p = canonical("plant");
    let m = from_urdf_file(root().join("robots/paper.urdf"), &ChainSpec::default()).unwrap();
    assert_eq!(m.viscous(), &[p.v1, p.v2]);
    assert_eq!(m.coulomb(), &[p.c1, p.c2]);
    let pi = m.parameters();
    assert_eq!(pi[0], p.m1);
    assert_eq!(pi[10], p.m20);
    // point masses at the link ends: h = m c along −z
    assert_eq!(pi[3], -p.m1 * p.l1);
    assert_eq!(pi[13], -p.m20 * p.l2);
    assert_eq!(m.joints()[1].placement.p.z, -p.l1);
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(512))]

    #[test]
    fn true_arm_agrees_with_closed_forms(
        q in prop::array::uniform2(-3.2f64..3.2),
        qd in prop::array::uniform2(-10.0f64..10.0),
        qdd in prop::array::uniform2(-50.0f64..50.0),
    ) {
        agree(&canonical("plant"), q, qd, qdd)?;
    }

    #[test]
    fn nominal_arm_agrees_with_closed_forms(
        q in prop::array::uniform2(-3.2f64..3.2),
        qd in prop::array::uniform2(-10.0f64..10.0),
        qdd in prop::array::uniform2(-50.0f64..50.0),
    ) {
        agree(&canonical("nominal"), q, qd, qdd)?;
    }
}
