//! The learned-state hand-over every law offers to the daemon.
use crate::closed_loop::control_input;
use crate::testutil::ctx;
use crate::{ControlInput, MAX_STATE, REGISTRY};
use arm_model::{Plant, PlantState};
use nalgebra::Vector2;
use trajectory::{tick_time, TrajectorySpec};

/// Runs `law` for `ticks` on the canonical scenario, returning the last input.
fn drive(law: &mut dyn crate::Controller, ticks: u64) -> ControlInput {
    let c = ctx();
    let traj = TrajectorySpec::paper().build().unwrap();
    let mut plant = Plant::new(c.true_model, Vector2::zeros(), Vector2::zeros(), c.dt, 10);
    let mut last = ControlInput::default();
    for k in 0..ticks {
        let input = control_input(k, c.dt, &plant.state, &traj.sample(tick_time(k, c.dt)));
        if k == 0 {
            law.activate(&input);
        }
        let tau = law.update(&input).unwrap();
        plant.step(&tau).unwrap();
        last = input;
    }
    let _: PlantState = plant.state;
    last
}

#[test]
fn learned_state_moves_to_a_fresh_instance_exactly() {
    let c = ctx();
    for spec in REGISTRY {
        if spec.name == crate::external::NAME {
            // computed by another process: nothing of it is learned here
            continue;
        }
        let mut a = (spec.build)(&toml::Table::new(), &c).unwrap();
        let input = drive(a.as_mut(), 1500);
        let mut buf = vec![0.0; MAX_STATE];
        let n = a.write_state(&mut buf);
        let mut b = (spec.build)(&toml::Table::new(), &c).unwrap();
        b.read_state(&buf[..n])
            .unwrap_or_else(|e| panic!("{}: {e}", spec.name));
        let mut buf2 = vec![0.0; MAX_STATE];
        assert_eq!(b.write_state(&mut buf2), n, "{}", spec.name);
        assert_eq!(&buf[..n], &buf2[..n], "{}", spec.name);
        assert_eq!(a.theta_hat(), b.theta_hat(), "{}", spec.name);
        if n > 0 {
            // learned laws must have learned something in 1.5 s
            let fresh = (spec.build)(&toml::Table::new(), &c).unwrap();
            let mut buf3 = vec![0.0; MAX_STATE];
            fresh.write_state(&mut buf3);
            assert_ne!(&buf[..n], &buf3[..n], "{}: state did not change", spec.name);
            // and a state of the wrong length or with NaN is refused, leaving it as it was
            assert!(b.read_state(&buf[..n - 1]).is_err(), "{}", spec.name);
            let mut bad = buf[..n].to_vec();
            bad[0] = f64::NAN;
            assert!(b.read_state(&bad).is_err(), "{}", spec.name);
            let mut buf4 = vec![0.0; MAX_STATE];
            b.write_state(&mut buf4);
            assert_eq!(
                &buf[..n],
                &buf4[..n],
                "{}: a refused state changed the law",
                spec.name
            );
        } else {
            assert!(b.read_state(&[1.0]).is_err(), "{}", spec.name);
        }
        let _ = input;
    }
}

/// Only `pd` and `ct-exact` may read the true plant (`LawContext::true_model`):
/// every other law, built against a context whose true model is wildly
/// different, gives bit-identical torques on the same inputs.
#[test]
fn only_pd_and_ct_exact_read_the_true_model() {
    let c = ctx();
    let mut other = c;
    other.true_model = c
        .nominal
        .with_theta(&arm_model::Theta::from([7.0, 30.0, 11.0, 9.0, 5.0]));
    let traj = TrajectorySpec::paper().build().unwrap();
    for spec in REGISTRY {
        if spec.name == crate::external::NAME {
            // answers from another process; what that process is sent (the
            // nominal model only) is tested where it is built, in
            // controller-daemon's `external` module
            continue;
        }
        let mut a = (spec.build)(&toml::Table::new(), &c).unwrap();
        let mut b = (spec.build)(&toml::Table::new(), &other).unwrap();
        let mut plant = Plant::new(c.true_model, Vector2::zeros(), Vector2::zeros(), c.dt, 10);
        let mut differs = false;
        for k in 0..2000 {
            let input = control_input(k, c.dt, &plant.state, &traj.sample(tick_time(k, c.dt)));
            if k == 0 {
                a.activate(&input);
                b.activate(&input);
            }
            let ta = a.update(&input).unwrap();
            let tb = b.update(&input).unwrap();
            differs |= ta != tb;
            plant.step(&ta).unwrap();
        }
        let may_read = ["pd", "ct-exact"].contains(&spec.name);
        assert_eq!(
            differs, may_read,
            "{}: reads the true model: {differs}",
            spec.name
        );
    }
}

/// A finite input that makes the raw θ̂ update overflow (issue 28 item 4):
/// the projection would map ±∞ to the edge of Θ and NaN to a bound, so the
/// law must report it before projecting. `shape` writes the extreme input
/// over a normal one taken after 500 ticks of the paper's run.
fn raw_update_overflows(
    law: &str,
    shape: impl Fn(&mut ControlInput),
) -> Result<(), crate::LawError> {
    let c = ctx();
    let spec = crate::find(law).unwrap();
    let mut a = (spec.build)(&toml::Table::new(), &c).unwrap();
    let mut input = drive(a.as_mut(), 500);
    shape(&mut input);
    assert!(input.is_finite(), "{law}: the input itself must be finite");
    a.update(&input).map(|tau| {
        assert!(
            a.theta_hat().unwrap().iter().all(|x| x.is_finite()),
            "{law}: a non-finite θ̂ was kept"
        );
        let _ = tau;
    })
}

#[test]
fn adaptive_direct_reports_a_non_finite_update_instead_of_projecting_it() {
    // q̈ near f64::MAX: the regressor's inertia columns overflow, so does θ̂̇;
    // the torque (eq 9 reads q and q̇ only) stays finite
    let r = raw_update_overflows("adaptive-direct", |i| {
        i.qdd = Vector2::new(1.7e308, -1.7e308)
    });
    assert_eq!(r, Err(crate::LawError::Diverged));
}

#[test]
fn slotine_li_reports_a_non_finite_update_instead_of_projecting_it() {
    // ė = s = 1e200: the torque Y θ̂ + K_d s is finite, Yᵀ s is not
    let r = raw_update_overflows("slotine-li", |i| {
        i.qd_d = i.qd + Vector2::new(1e200, 1e200);
        i.q_d = i.q;
    });
    assert_eq!(r, Err(crate::LawError::Diverged));
}
