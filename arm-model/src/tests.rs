//! Identities the model must satisfy for any state (property tests).
use super::*;
use proptest::prelude::*;

fn arm() -> ArmModel {
    ArmModel::new(ArmParams::canonical_true())
}

fn v2(a: f64, b: f64) -> Vector2<f64> {
    Vector2::new(a, b)
}

prop_compose! {
    fn state()(q1 in -3.2f64..3.2, q2 in -3.2f64..3.2, v1 in -4.0f64..4.0, v2_ in -4.0f64..4.0,
               a1 in -20.0f64..20.0, a2 in -20.0f64..20.0) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        (v2(q1, q2), v2(v1, v2_), v2(a1, a2))
    }
}

prop_compose! {
    fn theta()(mp in 0.0f64..10.0, v1 in 0.0f64..10.0, v2 in 0.0f64..10.0, c1 in 0.0f64..5.0, c2 in 0.0f64..5.0) -> Theta {
        Theta::from([mp, v1, v2, c1, c2])
    }
}

proptest! {
    /// The plant's written-out forward dynamics is the composition of the
    /// named terms bit for bit (lockstep runs and their recordings stay
    /// identical), for any state, torque and θ.
    #[test]
    fn forward_dynamics_is_bit_identical_to_its_reference((q, qd, qdd) in state(), th in theta()) {
        let m = arm().with_theta(&th);
        let tau = qdd * 10.0;
        let a = m.forward_dynamics(&q, &qd, &tau).unwrap();
        let b = m.forward_dynamics_reference(&q, &qd, &tau).unwrap();
        prop_assert_eq!(a[0].to_bits(), b[0].to_bits());
        prop_assert_eq!(a[1].to_bits(), b[1].to_bits());
    }

    /// eq 8: T(θ) = T_C + R θ for every θ.
    #[test]
    fn regressor_times_theta_is_inverse_dynamics_minus_theta_free_part((q, qd, qdd) in state(), th in theta()) {
        let m = arm().with_theta(&th);
        let lhs = m.regressor(&q, &qd, &qdd) * th;
        let rhs = m.inverse_dynamics(&q, &qd, &qdd) - m.known_part(&q, &qd, &qdd);
        prop_assert!((lhs - rhs).norm() <= 1e-9 * (1.0 + rhs.norm()), "{lhs} vs {rhs}");
    }

    #[test]
    fn inertia_is_symmetric_positive_definite((q, _, _) in state(), th in theta()) {
        let j = arm().with_theta(&th).inertia(&q);
        prop_assert_eq!(j[(0, 1)], j[(1, 0)]);
        prop_assert!(j.cholesky().is_some(), "J not positive definite: {j}");
    }

    /// With the Christoffel factorisation, xᵀ(J̇ − 2C)x = 0 (skew-symmetry).
    #[test]
    fn jdot_minus_two_christoffel_is_skew((q, qd, _) in state()) {
        let m = arm();
        let n = m.inertia_dot(&q, &qd) - m.coriolis_christoffel(&q, &qd) * 2.0;
        prop_assert!((n + n.transpose()).norm() <= 1e-12 * (1.0 + n.norm()), "not skew: {n}");
    }

    /// Eq 42's matrix and the Christoffel one give the same torque V q̇.
    #[test]
    fn paper_and_christoffel_coriolis_give_same_torque((q, qd, _) in state()) {
        let m = arm();
        let a = m.coriolis_paper(&q, &qd) * qd;
        let b = m.coriolis_christoffel(&q, &qd) * qd;
        let c = m.coriolis_torque(&q, &qd);
        prop_assert!((a - c).norm() < 1e-12 * (1.0 + c.norm()));
        prop_assert!((b - c).norm() < 1e-12 * (1.0 + c.norm()));
    }

    /// V q̇ = J̇ q̇ − ∂KE/∂q (Lagrange), checked with a central difference.
    #[test]
    fn coriolis_torque_follows_from_lagrange((q, qd, _) in state()) {
        let m = arm();
        let eps = 1e-6;
        let mut dke = Vector2::zeros();
        for i in 0..2 {
            let mut dq = Vector2::zeros();
            dq[i] = eps;
            dke[i] = (m.kinetic_energy(&(q + dq), &qd) - m.kinetic_energy(&(q - dq), &qd)) / (2.0 * eps);
        }
        let expected = m.inertia_dot(&q, &qd) * qd - dke;
        let got = m.coriolis_torque(&q, &qd);
        prop_assert!((expected - got).norm() < 1e-5 * (1.0 + got.norm()), "{expected} vs {got}");
    }

    /// G = ∂P/∂q.
    #[test]
    fn gravity_is_gradient_of_potential((q, _, _) in state()) {
        let m = arm();
        let eps = 1e-6;
        for i in 0..2 {
            let mut dq = Vector2::zeros();
            dq[i] = eps;
            let fd = (m.potential_energy(&(q + dq)) - m.potential_energy(&(q - dq))) / (2.0 * eps);
            prop_assert!((fd - m.gravity(&q)[i]).abs() < 1e-5 * (1.0 + fd.abs()));
        }
    }

    #[test]
    fn forward_dynamics_inverts_inverse_dynamics((q, qd, qdd) in state()) {
        let m = arm();
        let tau = m.inverse_dynamics(&q, &qd, &qdd);
        let back = m.forward_dynamics(&q, &qd, &tau).unwrap();
        prop_assert!((back - qdd).norm() < 1e-9 * (1.0 + qdd.norm()));
    }

    /// Without torque and friction the energy is conserved: RK4 at the default
    /// schedule (1 ms, 10 substeps) drifts less than 1e-8 relative over 2 s.
    #[test]
    fn rk4_conserves_energy_without_torque_or_friction((q, qd, _) in state()) {
        let mut p = ArmParams::canonical_true();
        p.v1 = 0.0; p.v2 = 0.0; p.c1 = 0.0; p.c2 = 0.0;
        let m = ArmModel::new(p);
        let e0 = m.kinetic_energy(&q, &qd) + m.potential_energy(&q);
        let mut plant = Plant::new(m, q, qd, 1e-3, 10);
        for _ in 0..2000 {
            plant.step(&Vector2::zeros()).unwrap();
        }
        let s = plant.state;
        let e1 = m.kinetic_energy(&s.q, &s.qd) + m.potential_energy(&s.q);
        prop_assert!((e1 - e0).abs() <= 1e-8 * e0.max(1.0), "E0 {e0} E1 {e1}");
    }
}

#[test]
fn hanging_arm_at_rest_stays_at_rest() {
    let mut plant = Plant::new(arm(), Vector2::zeros(), Vector2::zeros(), 1e-3, 10);
    for _ in 0..1000 {
        plant.step(&Vector2::zeros()).unwrap();
    }
    assert_eq!(plant.state.q, Vector2::zeros());
}

#[test]
fn friction_dissipates_energy() {
    let m = arm();
    let (q, qd) = (v2(0.5, -0.3), v2(1.0, 2.0));
    let e0 = m.kinetic_energy(&q, &qd) + m.potential_energy(&q);
    let mut plant = Plant::new(m, q, qd, 1e-3, 10);
    for _ in 0..500 {
        plant.step(&Vector2::zeros()).unwrap();
    }
    let s = plant.state;
    assert!(m.kinetic_energy(&s.q, &s.qd) + m.potential_energy(&s.q) < e0);
}

#[test]
fn validate_names_the_bad_key() {
    let mut p = ArmParams::canonical_true();
    p.l2 = -1.0;
    let e = p.validate().unwrap_err();
    assert_eq!(e.key, "l2");
    assert!(e.to_string().contains("-1"));
}
