//! The plant for any arm against closed forms: exact computed torque gives
//! the error integrals of ë + K_v ė + K_p e = 0; RK4 converges at order 4;
//! energy is kept without torque and friction and lost with friction; the
//! effort limit saturates; bad input is refused with the state kept.

#![allow(clippy::needless_range_loop)] // joint-indexed maths reads as the equations

use std::path::PathBuf;

use arm_sim::gains::sampled_error_integral;
use arm_sim::{Gains, JointSines, Plant, PlantError, RobotChoice, SineSpec};
use dynamics::{
    compute_kinetic_energy, compute_potential_energy, friction_torque, rnea, Data, Model, Payload,
    MAX_JOINTS,
};
use nalgebra::Vector3;

fn robots() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"))
}

fn arm(name: &str) -> Model {
    RobotChoice::parse(name, &robots())
        .unwrap()
        .model()
        .unwrap()
}

/// The arm with a 1.5 kg payload off the tip's axis and viscous friction on
/// every joint, so that the plant's payload and friction are on the path.
/// No Coulomb friction: a law's sgn q̇ compensation, taken at the tick, is
/// stale for the rest of a period in which q̇ crosses zero, and with C = 0.3
/// N m that alone moves the Panda's joint 5 to 3.9 % off the closed form
/// (measured; the zero-crossing question of issue 28 item 5).
fn loaded(name: &str) -> Model {
    let mut m = arm(name);
    let n = m.nv();
    m.set_payload(Payload::point(1.5, Vector3::new(0.02, 0.0, 0.05)))
        .unwrap();
    m.set_friction(&vec![0.5; n], &vec![0.0; n]).unwrap();
    m
}

/// Exact computed torque from the plant's own model (the test's law, not a
/// shipped one): τ = RNEA(q, q̇, q̈_d + K_v ė + K_p e) + τ_f(q̇).
fn computed_torque(
    m: &Model,
    d: &mut Data,
    g: &Gains,
    q: &[f64],
    qd: &[f64],
    sp: &arm_sim::trajectory::Setpoint,
    out: &mut [f64],
) {
    let n = m.nv();
    let mut a = [0.0; MAX_JOINTS];
    for j in 0..n {
        a[j] = sp.qdd[j] + g.kv[j] * (sp.qd[j] - qd[j]) + g.kp[j] * (sp.q[j] - q[j]);
    }
    let tau = rnea(m, d, q, qd, &a[..n]).unwrap();
    out[..n].copy_from_slice(tau);
    let mut f = [0.0; MAX_JOINTS];
    friction_torque(m, qd, &mut f[..n]).unwrap();
    for j in 0..n {
        out[j] += f[j];
    }
}

#[test]
fn exact_computed_torque_on_panda_and_ur5_gives_the_closed_form_error_integrals() {
    for name in ["panda", "ur5"] {
        let model = loaded(name);
        let n = model.nv();
        let traj = JointSines::within_limits(&model, &SineSpec::default());
        let gains = Gains::from_bandwidth(n, arm_sim::gains::DEFAULT_BANDWIDTH_HZ, 1.0);
        let sp0 = traj.at(0.0);
        // start off the trajectory by ±0.05 rad, at rest
        let q0: Vec<f64> = (0..n)
            .map(|j| sp0.q[j] + if j % 2 == 0 { 0.05 } else { -0.05 })
            .collect();
        let qd0 = vec![0.0; n];
        let (dt, ticks) = (1e-3, 5000u32);
        let mut plant = Plant::new(model.clone(), &q0, &qd0, dt, 10).unwrap();
        let mut d = Data::new(&model);
        let mut sum_e2 = [0.0; MAX_JOINTS];
        let mut tau = [0.0; MAX_JOINTS];
        for k in 0..ticks {
            let sp = traj.at(f64::from(k) * dt);
            let st = *plant.state();
            for j in 0..n {
                sum_e2[j] += (sp.q[j] - st.q[j]).powi(2);
            }
            computed_torque(&model, &mut d, &gains, st.q(), st.qd(), &sp, &mut tau[..n]);
            let r = plant.step(&tau[..n]).unwrap();
            assert_eq!(
                r.saturated, 0,
                "{name} tick {k}: the law saturated ({:b})",
                r.saturated
            );
            assert_eq!(
                r.position_beyond, 0,
                "{name} tick {k}: a joint left its range"
            );
        }
        let mut worst = 0.0f64;
        for j in 0..n {
            let ours = sum_e2[j] / f64::from(ticks);
            let want = sampled_error_integral(
                gains.kp[j],
                gains.kv[j],
                sp0.q[j] - q0[j],
                sp0.qd[j] - qd0[j],
                dt,
                ticks,
            );
            let rel = (ours - want).abs() / want;
            worst = worst.max(rel);
            assert!(
                rel < 0.02,
                "{name} joint {j}: I = {ours:.6e}, closed form {want:.6e} ({:.2} %)",
                100.0 * rel
            );
        }
        println!(
            "{name}: I_j within {:.3} % of the closed form",
            100.0 * worst
        );
    }
}

/// Zero torque, friction off: the state after 0.2 s with 2, 4, 8 substeps
/// per period against 256. RK4's error falls 16-fold per halving.
#[test]
fn rk4_substeps_converge_at_fourth_order() {
    let mut model = arm("panda");
    model.set_friction(&[0.0; 7], &[0.0; 7]).unwrap();
    let q0 = [0.3, -0.5, 0.2, -1.8, 0.4, 1.2, 0.1];
    let qd0 = [1.0, -0.8, 0.6, 0.9, -1.2, 1.1, -0.7];
    let run = |substeps: u32| {
        let mut p = Plant::new(model.clone(), &q0, &qd0, 0.02, substeps).unwrap();
        for _ in 0..10 {
            p.step(&[0.0; 7]).unwrap();
        }
        let s = *p.state();
        s.q().iter().chain(s.qd()).copied().collect::<Vec<f64>>()
    };
    let reference = run(256);
    let err = |s| {
        run(s)
            .iter()
            .zip(&reference)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
    };
    let (e2, e4, e8) = (err(2), err(4), err(8));
    for (coarse, fine) in [(e2, e4), (e4, e8)] {
        let ratio = coarse / fine;
        assert!(
            (12.0..20.0).contains(&ratio),
            "errors {e2:.3e} {e4:.3e} {e8:.3e}: ratio {ratio:.2}, want ≈ 16"
        );
    }
}

/// Kinetic (½ q̇ᵀ M q̇, M with the armature, as Pinocchio's) plus potential energy.
fn energy(m: &Model, d: &mut Data, q: &[f64], qd: &[f64]) -> f64 {
    compute_kinetic_energy(m, d, q, qd).unwrap() + compute_potential_energy(m, d, q).unwrap()
}

#[test]
fn energy_is_kept_without_torque_and_friction_and_lost_with_friction() {
    for name in ["panda", "ur5"] {
        let mut model = arm(name);
        let n = model.nv();
        model
            .set_payload(Payload::point(1.0, Vector3::new(0.0, 0.0, 0.05)))
            .unwrap();
        let q0: Vec<f64> = (0..n).map(|j| 0.3 - 0.2 * j as f64).collect();
        let qd0: Vec<f64> = (0..n)
            .map(|j| if j % 2 == 0 { 0.8 } else { -0.6 })
            .collect();
        let zero = vec![0.0; n];
        let mut d = Data::new(&model);
        // conservative: E(1 s) = E(0)
        model.set_friction(&zero, &zero).unwrap();
        let mut p = Plant::new(model.clone(), &q0, &qd0, 1e-3, 10).unwrap();
        let e0 = energy(&model, &mut d, &q0, &qd0);
        let mut drift = 0.0f64;
        for _ in 0..1000 {
            p.step(&zero).unwrap();
            let s = *p.state();
            drift = drift.max((energy(&model, &mut d, s.q(), s.qd()) - e0).abs());
        }
        assert!(
            drift < 1e-7 * e0.abs().max(1.0),
            "{name}: energy drifted by {drift:.3e} J of {e0:.3} J"
        );
        // with friction: E falls at every period, by at least the viscous work
        let mut fm = model.clone();
        fm.set_friction(&vec![2.0; n], &vec![0.5; n]).unwrap();
        let mut p = Plant::new(fm.clone(), &q0, &qd0, 1e-3, 10).unwrap();
        let mut last = e0;
        for k in 0..1000 {
            p.step(&zero).unwrap();
            let s = *p.state();
            let e = energy(&fm, &mut d, s.q(), s.qd());
            assert!(
                e < last || s.qd().iter().all(|v| *v == 0.0),
                "{name} tick {k}: energy rose {last} -> {e}"
            );
            last = e;
        }
        assert!(
            last < e0 - 0.1,
            "{name}: friction took {:.3} J only",
            e0 - last
        );
    }
}

#[test]
fn a_torque_beyond_the_effort_limit_saturates_at_it() {
    let model = arm("panda");
    let effort = model.joints()[4].limits.effort;
    assert_eq!(effort, 12.0, "robots/panda.urdf joint 5");
    let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.6, 0.7];
    let step = |tau5: f64| {
        let mut p = Plant::new(model.clone(), &q0, &[0.0; 7], 1e-3, 10).unwrap();
        let mut tau = [0.0; 7];
        tau[4] = tau5;
        let r = p.step(&tau).unwrap();
        (r, *p.state())
    };
    let (asked, s_asked) = step(100.0);
    let (at_limit, s_limit) = step(effort);
    let (_, s_below) = step(effort - 1.0);
    assert_eq!(asked.saturated, 1 << 4, "joint 5 flagged");
    assert_eq!(at_limit.saturated, 0);
    assert_eq!(
        s_asked, s_limit,
        "100 N m on joint 5 acts as its 12 N m limit"
    );
    assert_ne!(
        s_limit, s_below,
        "and the limit is not below the torque that moves it"
    );
}

#[test]
fn bad_input_is_refused_naming_it_and_the_state_is_kept() {
    let model = arm("ur5");
    let q0 = [0.0; 6];
    let mut p = Plant::new(model.clone(), &q0, &q0, 1e-3, 10).unwrap();
    let before = *p.state();
    let e = p.step(&[0.0; 5]).unwrap_err();
    assert_eq!(
        e,
        PlantError::WrongLength {
            what: "tau",
            got: 5,
            want: 6
        }
    );
    let mut tau = [0.0; 6];
    tau[3] = f64::NAN;
    let e = p.step(&tau).unwrap_err();
    assert!(
        matches!(
            e,
            PlantError::NotFinite {
                what: "tau",
                joint: 3,
                ..
            }
        ),
        "{e}"
    );
    assert_eq!(*p.state(), before);
    assert!(Plant::new(model.clone(), &q0, &q0, 0.0, 10)
        .unwrap_err()
        .to_string()
        .contains("0 s"));
    assert!(Plant::new(model.clone(), &q0, &q0, 1e-3, 0).is_err());
    let e = Plant::new(model, &[0.0; 7], &q0, 1e-3, 10).unwrap_err();
    assert_eq!(e.to_string(), "q0 has 7 values, the arm has 6 joints");
}

/// A payload set on a running plant acts from its next period exactly as on a
/// plant built with it, and changes the motion.
#[test]
fn a_payload_change_acts_from_the_next_period() {
    let model = arm("panda");
    let q0 = [0.0, -0.3, 0.0, -2.0, 0.0, 1.6, 0.7];
    let p3 = Payload::point(3.0, Vector3::new(0.0, 0.0, 0.1));
    let mut changed = Plant::new(model.clone(), &q0, &[0.0; 7], 1e-3, 10).unwrap();
    let mut unchanged = changed.clone();
    changed.set_payload(p3).unwrap();
    let mut with = model.clone();
    with.set_payload(p3).unwrap();
    let mut built = Plant::new(with, &q0, &[0.0; 7], 1e-3, 10).unwrap();
    for _ in 0..100 {
        changed.step(&[0.0; 7]).unwrap();
        unchanged.step(&[0.0; 7]).unwrap();
        built.step(&[0.0; 7]).unwrap();
    }
    assert_eq!(changed.state(), built.state());
    let moved = (changed.state().q[1] - unchanged.state().q[1]).abs();
    assert!(
        moved > 1e-3,
        "3 kg at the tip moved the shoulder by {moved:.2e} rad only"
    );
    let e = changed
        .set_payload(Payload::point(-1.0, Vector3::zeros()))
        .unwrap_err();
    assert!(e.to_string().contains("-1"), "{e}");
    assert_eq!(
        changed.model().payload().mass,
        3.0,
        "a refused payload changes nothing"
    );
}
