//! Properties every model must have, on the shipped arms: Ṁ − 2C skew and C the
//! Christoffel one, ABA inverts RNEA, CRBA's columns are RNEA's, g = ∂V/∂q,
//! power balance, the payload's regressor columns, runtime payload changes.

mod common;

use common::{model_for, rel_err, root};
use dynamics::{
    aba, compute_coriolis_matrix, compute_generalized_gravity, compute_joint_torque_regressor,
    compute_kinetic_energy, compute_potential_energy, crba, friction_torque, from_urdf_file,
    from_urdf_str, payload_regressor, rnea, ChainSpec, Data, DynamicsError, Model, Payload,
    SetError,
};
use nalgebra::{DMatrix, DVector, Matrix3, Vector3};
use proptest::prelude::*;

fn arm(name: &str) -> Model {
    let fx = common::load_fixture(name);
    model_for(
        &fx.urdf,
        &fx.tip,
        &fx.armature,
        fx.payload.as_ref(),
        fx.gravity,
    )
}

fn state(n: usize) -> impl Strategy<Value = (Vec<f64>, Vec<f64>, Vec<f64>)> {
    (
        prop::collection::vec(-2.5f64..2.5, n),
        prop::collection::vec(-2.0f64..2.0, n),
        prop::collection::vec(-5.0f64..5.0, n),
    )
}

fn mat(v: dynamics::MatView<'_>) -> DMatrix<f64> {
    DMatrix::from_fn(v.nrows(), v.ncols(), |i, j| v[(i, j)])
}

fn flat(m: &DMatrix<f64>) -> Vec<f64> {
    m.iter().copied().collect()
}

fn check_state(model: &Model, q: &[f64], qd: &[f64], qdd: &[f64]) -> Result<(), TestCaseError> {
    let n = model.nv();
    let mut d = Data::new(model);
    let m = mat(crba(model, &mut d, q).unwrap());
    let c = mat(compute_coriolis_matrix(model, &mut d, q, qd).unwrap());
    // Ṁ by central differences along q̇
    let h = 1e-6;
    let shift = |s: f64| -> Vec<f64> { q.iter().zip(qd).map(|(a, b)| a + s * h * b).collect() };
    let mp = mat(crba(model, &mut d, &shift(1.0)).unwrap());
    let mm = mat(crba(model, &mut d, &shift(-1.0)).unwrap());
    let mdot = (mp - mm) / (2.0 * h);
    let n_skew = &mdot - 2.0 * &c;
    let sym = &n_skew + n_skew.transpose();
    let e = sym.amax() / mdot.amax().max(1e-3);
    prop_assert!(e < 1e-7, "Mdot - 2C is not skew: {e:.2e}");
    // the Christoffel C: C(x) y = C(y) x
    let x = DVector::from_fn(n, |i, _| (i as f64 + 1.0).sin());
    let y = DVector::from_column_slice(qd);
    let cx = mat(compute_coriolis_matrix(model, &mut d, q, x.as_slice()).unwrap());
    let lhs = &cx * &y;
    let rhs = &c * &x;
    prop_assert!(
        rel_err(lhs.as_slice(), rhs.as_slice()) < 1e-12,
        "C is not Christoffel"
    );
    // ABA inverts RNEA
    let tau = rnea(model, &mut d, q, qd, qdd).unwrap().to_vec();
    let back = aba(model, &mut d, q, qd, &tau).unwrap().to_vec();
    prop_assert!(
        rel_err(&back, qdd) < 1e-9,
        "aba(rnea(qdd)) = {back:?} != {qdd:?}"
    );
    // M's columns are RNEA's: τ(q, 0, e_j) − g
    let g = compute_generalized_gravity(model, &mut d, q)
        .unwrap()
        .to_vec();
    let zero = vec![0.0; n];
    for j in 0..n {
        let mut e = zero.clone();
        e[j] = 1.0;
        let col: Vec<f64> = rnea(model, &mut d, q, &zero, &e)
            .unwrap()
            .iter()
            .zip(&g)
            .map(|(a, b)| a - b)
            .collect();
        // the subtraction cancels g: measure against g's size too
        let scale = g
            .iter()
            .chain(m.column(j).iter())
            .fold(1e-3f64, |a, b| a.max(b.abs()));
        let e = col
            .iter()
            .zip(m.column(j).iter())
            .fold(0.0f64, |a, (x, y)| a.max((x - y).abs()))
            / scale;
        prop_assert!(e < 1e-12, "M column {j}: {e:.2e}");
    }
    // τ = M q̈ + C q̇ + g
    let sum = &m * DVector::from_column_slice(qdd) + &c * &y + DVector::from_column_slice(&g);
    prop_assert!(
        rel_err(&tau, sum.as_slice()) < 1e-12,
        "tau != M qdd + C qd + g"
    );
    // g = ∂V/∂q
    for j in 0..n {
        let mut qp = q.to_vec();
        let mut qm = q.to_vec();
        qp[j] += 1e-6;
        qm[j] -= 1e-6;
        let dv = (compute_potential_energy(model, &mut d, &qp).unwrap()
            - compute_potential_energy(model, &mut d, &qm).unwrap())
            / 2e-6;
        prop_assert!(
            (dv - g[j]).abs() < 1e-6 * g.iter().fold(1.0f64, |a, b| a.max(b.abs())),
            "dV/dq{j} {dv} vs g {}",
            g[j]
        );
    }
    // kinetic energy is ½ q̇ᵀ M q̇
    let ke = compute_kinetic_energy(model, &mut d, q, qd).unwrap();
    prop_assert!(rel_err(&[ke], &[0.5 * y.dot(&(&m * &y))]) < 1e-12);
    // Y [π, v, c] + armature ⊙ q̈ = τ + friction
    let yfull = mat(compute_joint_torque_regressor(model, &mut d, q, qd, qdd).unwrap());
    let ypi = &yfull * DVector::from_vec(model.parameters());
    let mut fr = vec![0.0; n];
    friction_torque(model, qd, &mut fr).unwrap();
    let lhs: Vec<f64> = (0..n)
        .map(|i| ypi[i] + model.armature()[i] * qdd[i])
        .collect();
    let rhs: Vec<f64> = (0..n).map(|i| tau[i] + fr[i]).collect();
    prop_assert!(rel_err(&lhs, &rhs) < 1e-12, "Y pi");
    let _ = flat;
    Ok(())
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn panda_properties(s in state(7)) { check_state(&arm("panda"), &s.0, &s.1, &s.2)?; }

    #[test]
    fn ur5_properties(s in state(6)) { check_state(&arm("ur5"), &s.0, &s.1, &s.2)?; }

    #[test]
    fn xarm7_properties(s in state(7)) { check_state(&arm("xarm7"), &s.0, &s.1, &s.2)?; }

    /// The payload's ten columns (parameters in the tip link's frame) give
    /// exactly the torque the payload adds, so part 2 can estimate them.
    #[test]
    fn payload_columns_give_the_payload_torque(
        s in state(7),
        mass in 0.0f64..5.0,
        com in prop::array::uniform3(-0.1f64..0.1),
    ) {
        let mut model = arm("panda");
        model.set_payload(Payload::NONE).unwrap();
        let mut d = Data::new(&model);
        let bare = rnea(&model, &mut d, &s.0, &s.1, &s.2).unwrap().to_vec();
        let p = Payload {
            mass,
            com: Vector3::from(com),
            inertia: Matrix3::new(0.01, 0.001, 0.0, 0.001, 0.02, 0.0, 0.0, 0.0, 0.015) * mass,
        };
        model.set_payload(p).unwrap();
        let loaded = rnea(&model, &mut d, &s.0, &s.1, &s.2).unwrap().to_vec();
        let pi_p = dynamics::spatial::Inertia::from_com(p.mass, p.com, p.inertia).to_dynamic_parameters();
        let yp = payload_regressor(&model, &mut d, &s.0, &s.1, &s.2).unwrap();
        let added = yp * nalgebra::SVector::<f64, 10>::from(pi_p);
        let diff: Vec<f64> = loaded.iter().zip(&bare).map(|(a, b)| a - b).collect();
        // the difference is as exact as the two torques it is taken from: the
        // error is held against their size (a light payload's ~1e-4 N·m out of
        // ~10 N·m is rounding at 1e-12 of itself; a 5000-case run found one)
        let scale = loaded.iter().chain(&bare).fold(1e-3f64, |m, x| m.max(x.abs()));
        let err = added.iter().zip(&diff).map(|(a, b)| (a - b).abs()).fold(0.0f64, |m, e| {
            if e.is_nan() { f64::INFINITY } else { m.max(e) }
        });
        prop_assert!(err / scale < 1e-12, "{added:?} vs {diff:?}: {:.3e}", err / scale);
        // and they are the tip body's columns of the full regressor, moved to the tip frame
        let y = mat(compute_joint_torque_regressor(&model, &mut d, &s.0, &s.1, &s.2).unwrap());
        let t = dynamics::payload_transform(model.tip_placement());
        let tip = model.tip_body();
        let cols = y.columns(10 * tip, 10) * DMatrix::from_fn(10, 10, |i, j| t[(i, j)]);
        let yp = payload_regressor(&model, &mut d, &s.0, &s.1, &s.2).unwrap();
        let yp = DMatrix::from_fn(7, 10, |i, j| yp[(i, j)]);
        prop_assert!(rel_err(&flat(&cols), &flat(&yp)) < 1e-12);
    }
}

#[test]
fn a_bad_payload_is_refused_and_the_model_kept() {
    let mut model = arm("panda");
    let before = model.clone();
    let e = model
        .set_payload(Payload::point(-1.0, Vector3::zeros()))
        .unwrap_err();
    assert!(e.to_string().contains("negative mass -1"), "{e}");
    let e = model
        .set_payload(Payload::point(1.0, Vector3::new(f64::NAN, 0.0, 0.0)))
        .unwrap_err();
    assert!(matches!(e, SetError::PayloadCom(_)), "{e}");
    assert_eq!(model, before);
    let e = model.set_armature(&[0.1; 3]).unwrap_err();
    assert!(
        e.to_string().contains("3 values given, the model has 7"),
        "{e}"
    );
    let e = model
        .set_armature(&[0.1, 0.1, -0.1, 0.1, 0.1, 0.1, 0.1])
        .unwrap_err();
    assert!(e.to_string().contains("panda_joint3"), "{e}");
}

#[test]
fn wrong_input_lengths_are_errors_not_panics() {
    let model = arm("ur5");
    let mut d = Data::new(&model);
    let z6 = [0.0; 6];
    let e = rnea(&model, &mut d, &[0.0; 5], &z6, &z6).unwrap_err();
    assert_eq!(
        e,
        DynamicsError::WrongLength {
            what: "q",
            got: 5,
            want: 6
        }
    );
    let other = arm("panda");
    let e = crba(&other, &mut d, &[0.0; 7]).unwrap_err();
    assert_eq!(e, DynamicsError::DataMismatch { data: 6, model: 7 });
}

#[test]
fn a_joint_that_moves_nothing_is_a_named_aba_error() {
    let urdf = r#"<robot name="t"><link name="base"/><link name="a"/>
      <joint name="j" type="revolute"><parent link="base"/><child link="a"/>
      <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint></robot>"#;
    let model = from_urdf_str(urdf, &ChainSpec::default()).unwrap();
    let mut d = Data::new(&model);
    let e = aba(&model, &mut d, &[0.0], &[0.0], &[1.0]).unwrap_err();
    assert!(matches!(e, DynamicsError::Singular { joint: 0, .. }), "{e}");
}

#[test]
fn gravity_is_pinocchios_default_and_configurable() {
    let mut model = from_urdf_file(root().join("robots/ur5.urdf"), &ChainSpec::default()).unwrap();
    assert_eq!(model.gravity(), Vector3::new(0.0, 0.0, -9.81));
    let mut d = Data::new(&model);
    let q = [0.3, -1.0, 0.5, 0.2, 0.1, 0.0];
    let g1 = compute_generalized_gravity(&model, &mut d, &q)
        .unwrap()
        .to_vec();
    model
        .set_gravity(Vector3::new(0.0, 0.0, -2.0 * 9.81))
        .unwrap();
    let g2 = compute_generalized_gravity(&model, &mut d, &q)
        .unwrap()
        .to_vec();
    for (a, b) in g1.iter().zip(&g2) {
        assert!((2.0 * a - b).abs() < 1e-12);
    }
    assert!(g1.iter().any(|x| x.abs() > 1.0));
}
