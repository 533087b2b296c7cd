//! The paper's arm as a URDF (robots/paper.urdf) against today's closed forms
//! in `arm-model` (eqs 41-44), with the armature, friction and payload of
//! config/canonical.toml: M, C, g, friction, inverse and forward dynamics,
//! regressor and energies agree to 1e-12 relative over random states.
//!
//! "Relative" is against the size of the terms that sum to a quantity at that
//! state ([`Scales`]), not against the sum alone: C at q2 = π, where sin q2 = 0,
//! cancels to ~1e-16 in both codes, and holding that to 1e-12 of itself would
//! test the rounding of nothing (a CI run drew such a state).

mod common;

use arm_model::{ArmModel, ArmParams};
use common::{root, SCALE_FLOOR};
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

/// The largest term each quantity is a sum of, at one state, from the closed
/// forms and the parameters (∞-norms): what its rounding is proportional to.
struct Scales {
    m: f64,
    c: f64,
    g: f64,
    friction: f64,
    tau: f64,
    aba: f64,
    payload: f64,
    kinetic: f64,
    potential: f64,
}

fn max_abs(x: &[f64]) -> f64 {
    x.iter().fold(0.0f64, |m, v| m.max(v.abs()))
}

impl Scales {
    fn at(
        p: &ArmParams,
        arm: &ArmModel,
        q: &Vector2<f64>,
        qd: &[f64; 2],
        qdd: &[f64; 2],
        t: &[f64; 2],
    ) -> Self {
        let mq = arm.inertia(q);
        let m = max_abs(mq.as_slice());
        let minv = max_abs(mq.try_inverse().unwrap().as_slice());
        let (qd_max, qdd_max) = (max_abs(qd), max_abs(qdd));
        let c = m * qd_max;
        // gravity's terms are largest with the links level: |g(q)| ≤ this
        let length = p.l1 + p.l2;
        let mass = p.m1 + p.m20 + p.mp;
        let g = p.g * mass * length;
        let friction = (p.v1 * qd[0].abs() + p.c1).max(p.v2 * qd[1].abs() + p.c2);
        let bias = c * qd_max + g + friction;
        Scales {
            m,
            c,
            g,
            friction,
            tau: m * qdd_max + bias,
            aba: minv * (max_abs(t) + bias),
            payload: length * length * (qdd_max + qd_max * qd_max) + p.g * length,
            kinetic: m * qd_max * qd_max,
            potential: g,
        }
    }
}

/// `max_k |ours_k − ref_k| / max(max_k |ref_k|, scale, SCALE_FLOOR)` ≤ TOL
/// (the floor for a state where every term is zero, e.g. friction at rest).
fn check(what: &str, ours: &[f64], theirs: &[f64], scale: f64) -> Result<(), TestCaseError> {
    assert_eq!(ours.len(), theirs.len(), "{what}: length differs");
    let err = ours
        .iter()
        .zip(theirs)
        .map(|(a, b)| (a - b).abs())
        .fold(
            0.0f64,
            |m, e| if e.is_nan() { f64::INFINITY } else { m.max(e) },
        );
    let e = err / max_abs(theirs).max(scale).max(SCALE_FLOOR);
    prop_assert!(
        e <= TOL,
        "{what}: {ours:?} vs closed form {theirs:?}: {e:.3e} (of a scale {scale:.3e})"
    );
    Ok(())
}

fn agree(p: &ArmParams, q: [f64; 2], qd: [f64; 2], qdd: [f64; 2]) -> Result<(), TestCaseError> {
    let model = paper_model(p);
    let arm = ArmModel::new(*p);
    let mut data = Data::new(&model);
    let (vq, vqd, vqdd) = (v2(&q), v2(&qd), v2(&qdd));
    let t = [30.0 * qdd[0], -20.0 * qdd[1]];
    let s = Scales::at(p, &arm, &vq, &qd, &qdd, &t);
    check(
        "M",
        &m2(crba(&model, &mut data, &q).unwrap()),
        &mat(&arm.inertia(&vq)),
        s.m,
    )?;
    check(
        "C",
        &m2(compute_coriolis_matrix(&model, &mut data, &q, &qd).unwrap()),
        &mat(&arm.coriolis_christoffel(&vq, &vqd)),
        s.c,
    )?;
    check(
        "g",
        compute_generalized_gravity(&model, &mut data, &q).unwrap(),
        arm.gravity(&vq).as_slice(),
        s.g,
    )?;
    let mut fr = [0.0; 2];
    friction_torque(&model, &qd, &mut fr).unwrap();
    check("friction", &fr, arm.friction(&vqd).as_slice(), s.friction)?;
    let tau = rnea(&model, &mut data, &q, &qd, &qdd).unwrap();
    let with_friction = [tau[0] + fr[0], tau[1] + fr[1]];
    check(
        "tau + friction",
        &with_friction,
        arm.inverse_dynamics(&vq, &vqd, &vqdd).as_slice(),
        s.tau,
    )?;
    // forward dynamics: arm-model's includes friction, ours leaves it to the caller
    let qdd_aba = aba(&model, &mut data, &q, &qd, &[t[0] - fr[0], t[1] - fr[1]])
        .unwrap()
        .to_vec();
    let fd = arm.forward_dynamics(&vq, &vqd, &v2(&t)).unwrap();
    check("ABA", &qdd_aba, fd.as_slice(), s.aba)?;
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
        s.tau,
    )?;
    // eq 8's columns: friction ones are ours verbatim, the payload's is the
    // mass column of the payload at the tip
    let r = arm.regressor(&vq, &vqd, &vqdd);
    for (k, name) in [(1, "v1"), (2, "v2"), (3, "C1"), (4, "C2")] {
        let col = 20 + (k - 1) % 2 + 2 * ((k - 1) / 2);
        // exact: q̇ and sgn q̇ themselves
        check(
            name,
            &[y[(0, col)], y[(1, col)]],
            r.column(k).as_slice(),
            1.0,
        )?;
    }
    let yp = payload_regressor(&model, &mut data, &q, &qd, &qdd).unwrap();
    check(
        "payload column",
        &[yp[(0, 0)], yp[(1, 0)]],
        r.column(0).as_slice(),
        s.payload,
    )?;
    let ke = compute_kinetic_energy(&model, &mut data, &q, &qd).unwrap();
    check(
        "kinetic",
        &[ke],
        &[arm.kinetic_energy(&vq, &vqd)],
        s.kinetic,
    )?;
    let pe = compute_potential_energy(&model, &mut data, &q).unwrap()
        - compute_potential_energy(&model, &mut data, &[0.0, 0.0]).unwrap();
    check(
        "potential",
        &[pe],
        &[arm.potential_energy(&vq)],
        s.potential,
    )?;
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

/// The two states a CI run drew (q2 at π and at 0, where C's entries cancel to
/// rounding): held to the same tolerance as every other state.
#[test]
fn states_where_c_cancels_to_rounding_agree() {
    let q1 = 2.2497459148580483;
    let qd1 = -7.399467967737101;
    agree(
        &canonical("nominal"),
        [q1, 3.141677443920249],
        [qd1, -4.821106865724479],
        [0.0, 0.0],
    )
    .unwrap();
    agree(&canonical("plant"), [q1, 0.0], [qd1, 0.0], [0.0, 0.0]).unwrap();
}
