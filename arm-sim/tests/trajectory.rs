//! The default trajectory stays inside every shipped arm's position limits,
//! at most 30 % of its rated speed, and its derivatives are the sine's.

use std::path::PathBuf;

use arm_sim::{JointSines, RobotChoice, RobotError, SineSpec};

fn robots() -> PathBuf {
    PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"))
}

#[test]
fn default_trajectory_stays_inside_the_limits_at_a_fraction_of_rated_speed() {
    for name in arm_sim::robot::SHIPPED {
        let model = RobotChoice::parse(name, &robots())
            .unwrap()
            .model()
            .unwrap();
        let spec = SineSpec::default();
        let traj = JointSines::within_limits(&model, &spec);
        let mut peak = vec![0.0f64; model.nv()];
        for k in 0..60_000 {
            let sp = traj.at(k as f64 * 1e-3);
            for (j, joint) in model.joints().iter().enumerate() {
                let l = joint.limits;
                assert!(
                    sp.q[j] > l.lower && sp.q[j] < l.upper,
                    "{name} joint {j} at {}: {} outside [{}, {}]",
                    k,
                    sp.q[j],
                    l.lower,
                    l.upper
                );
                assert!(
                    sp.qd[j].abs() <= spec.speed_frac * l.velocity + 1e-12,
                    "{name} joint {j}: {} rad/s",
                    sp.qd[j]
                );
                peak[j] = peak[j].max(sp.qd[j].abs());
            }
        }
        // every joint moves
        assert!(
            peak.iter().all(|v| *v > 0.05),
            "{name}: peak speeds {peak:?}"
        );
        // q̇_d and q̈_d are the derivatives of q_d (central differences)
        let h = 1e-5;
        for t in [0.3, 1.7, 4.1] {
            let (a, b, c) = (traj.at(t - h), traj.at(t), traj.at(t + h));
            for j in 0..model.nv() {
                assert!(((c.q[j] - a.q[j]) / (2.0 * h) - b.qd[j]).abs() < 1e-6);
                assert!(((c.qd[j] - a.qd[j]) / (2.0 * h) - b.qdd[j]).abs() < 1e-5);
            }
        }
    }
}

#[test]
fn robot_names_and_paths_resolve_or_are_refused_naming_them() {
    let dir = robots();
    assert_eq!(
        RobotChoice::parse("paper", &dir).unwrap(),
        RobotChoice::Paper
    );
    assert_eq!(
        RobotChoice::parse("panda", &dir)
            .unwrap()
            .model()
            .unwrap()
            .nv(),
        7
    );
    assert_eq!(
        RobotChoice::parse("ur5", &dir)
            .unwrap()
            .model()
            .unwrap()
            .nv(),
        6
    );
    let urdf = dir.join("xarm7.urdf");
    let m = RobotChoice::parse(urdf.to_str().unwrap(), &dir)
        .unwrap()
        .model()
        .unwrap();
    assert_eq!(m.nv(), 7);
    let e = RobotChoice::parse("kuka", &dir).unwrap_err();
    assert!(
        matches!(e, RobotError::Unknown(_)) && e.to_string().contains("\"kuka\""),
        "{e}"
    );
    let e = RobotChoice::parse("/nonexistent/arm.urdf", &dir).unwrap_err();
    assert_eq!(
        e.to_string(),
        "--robot \"/nonexistent/arm.urdf\": no such file"
    );
}
