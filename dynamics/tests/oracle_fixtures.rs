//! Our dynamics against Pinocchio 4.1.0's, on fixtures it generated
//! (tests/oracle/make_fixtures.py): every shipped arm, 200 random states each
//! within the joint limits, every quantity to 1e-10 relative (common::rel_err).

mod common;

use common::{compare, load_fixture, model_for, ours, rel_err, TOL};
use dynamics::Data;

fn check_arm(arm: &str) {
    let fx = load_fixture(arm);
    assert!(
        fx.states.len() >= 200,
        "{arm}: only {} states",
        fx.states.len()
    );
    assert_eq!(
        fx.pinocchio, "4.1.0",
        "{arm}: fixtures from another Pinocchio"
    );
    let model = model_for(
        &fx.urdf,
        &fx.tip,
        &fx.armature,
        fx.payload.as_ref(),
        fx.gravity,
    );
    assert_eq!(model.nv(), fx.nv, "{arm}: dof");
    let names: Vec<&str> = model.joint_names().collect();
    assert_eq!(names, fx.joints, "{arm}: joint names and order");
    // the inertial parameters read from the URDF (links merged, payload added)
    let pi = model.parameters();
    let e = rel_err(&pi[..10 * fx.nv], &fx.pi);
    assert!(
        e <= TOL,
        "{arm}: parameters differ from Pinocchio's by {e:.3e}"
    );
    let mut data = Data::new(&model);
    let mut worst = ("", 0.0f64, 0usize);
    for (k, s) in fx.states.iter().enumerate() {
        let o = ours(&model, &mut data, &s.q, &s.qd, &s.qdd, &s.tau_in);
        for (what, e) in compare(&o, s) {
            assert!(
                e <= TOL,
                "{arm} state {k}: {what} differs from Pinocchio's by {e:.3e} relative (> {TOL:e})\n  q = {:?}\n  qd = {:?}",
                s.q,
                s.qd
            );
            if e > worst.1 {
                worst = (what, e, k);
            }
        }
    }
    println!(
        "{arm}: {} states, worst {} at {:.2e} (state {})",
        fx.states.len(),
        worst.0,
        worst.1,
        worst.2
    );
}

#[test]
fn panda_matches_pinocchio_fixtures() {
    check_arm("panda");
}

#[test]
fn ur5_matches_pinocchio_fixtures() {
    check_arm("ur5");
}

#[test]
fn xarm7_matches_pinocchio_fixtures() {
    check_arm("xarm7");
}

#[test]
fn paper_arm_matches_pinocchio_fixtures() {
    check_arm("paper");
}

/// Continuous joints: one angle for us, (cos q, sin q) for Pinocchio (the
/// fixture script converts); the xArm7 with four joints made continuous.
#[test]
fn continuous_joints_match_pinocchio_fixtures() {
    let fx = load_fixture("xarm7_continuous");
    let model = model_for(
        &fx.urdf,
        &fx.tip,
        &fx.armature,
        fx.payload.as_ref(),
        fx.gravity,
    );
    for j in [0, 2, 4, 6] {
        let l = model.joints()[j].limits;
        assert_eq!((l.lower, l.upper), (f64::NEG_INFINITY, f64::INFINITY));
    }
    check_arm("xarm7_continuous");
}
