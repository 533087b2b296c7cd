//! The laws for any arm in the in-process run: ct-exact against the error
//! dynamics' closed form on the Panda and the UR5, ct-nominal and pd against
//! it, configure-time refusals naming what is wrong, and the effort limit.

use std::path::PathBuf;

use arm_sim::gains::sampled_error_integral;
use arm_sim::{JointSines, RobotChoice, SineSpec};
use dynamics::{Model, Payload};
use nalgebra::Vector3;

use super::run::{run, ArmRunResult, ArmRunSpec};
use super::{build, ArmContext, ArmLawError};

fn model(robot: &str) -> Model {
    let dir = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../robots"));
    RobotChoice::parse(robot, &dir).unwrap().model().unwrap()
}

/// The robot with a payload of `mp` kg at the tip and viscous friction, the
/// default trajectory, started 0.05 rad off it at rest.
fn spec(robot: &str, mp: f64, seconds: f64) -> ArmRunSpec {
    let mut m = model(robot);
    let n = m.nv();
    m.set_payload(Payload::point(mp, Vector3::new(0.0, 0.0, 0.05)))
        .unwrap();
    m.set_friction(&vec![0.5; n], &vec![0.0; n]).unwrap();
    let trajectory = JointSines::within_limits(&m, &SineSpec::default());
    let sp0 = trajectory.at(0.0);
    let q0 = (0..n)
        .map(|j| sp0.q[j] + if j % 2 == 0 { 0.05 } else { -0.05 })
        .collect();
    let ticks = (seconds * 1000.0) as u64;
    ArmRunSpec {
        robot: robot.into(),
        ctx: ArmContext::new(m, 1e-3),
        trajectory,
        q0,
        qd0: vec![0.0; n],
        ticks,
        substeps: 10,
        residual_from: ticks / 2,
    }
}

fn run_law(s: &ArmRunSpec, law: &str, params: &toml::Table) -> ArmRunResult {
    let mut l = build(law, params, &s.ctx).unwrap();
    run(s, l.as_mut()).unwrap()
}

#[test]
fn ct_exact_on_panda_and_ur5_gives_each_joint_s_closed_form_within_2_percent() {
    for robot in ["panda", "ur5"] {
        // 1.5 kg: with 3 kg the Panda's 12 N m wrist drives saturate in the
        // first 20 ms of the start off the trajectory (seen), and the closed
        // form is that of an unsaturated loop
        let s = spec(robot, 1.5, 5.0);
        let r = run_law(&s, "ct-exact", &toml::Table::new());
        assert!(r.clean, "{robot}: {r:?}");
        for j in 0..r.dof {
            let want = sampled_error_integral(
                r.kp[j],
                r.kv[j],
                r.q_d0[j] - r.q0[j],
                r.qd_d0[j] - r.qd0[j],
                r.dt,
                r.ticks as u32,
            );
            assert_eq!(r.i_closed_form[j], want, "the summary's closed form");
            let rel = (r.i[j] / want - 1.0).abs();
            assert!(
                rel < 0.02,
                "{robot} joint {j}: I = {:.4e}, closed form {want:.4e}",
                r.i[j]
            );
        }
    }
}

/// The nominal model has no payload and no friction: with 1.5 kg at the tip,
/// ct-nominal's residual is far above ct-exact's, and pd's (no model of the
/// couplings) above ct-exact's too.
#[test]
fn ct_nominal_and_pd_track_worse_than_ct_exact() {
    let s = spec("panda", 1.5, 6.0);
    let none = toml::Table::new();
    let exact = run_law(&s, "ct-exact", &none);
    let nominal = run_law(&s, "ct-nominal", &none);
    let pd = run_law(&s, "pd", &none);
    let sum = |r: &ArmRunResult| r.residual.iter().sum::<f64>();
    assert!(
        sum(&nominal) > 100.0 * sum(&exact),
        "nominal {:?} exact {:?}",
        nominal.residual,
        exact.residual
    );
    assert!(sum(&pd) > 10.0 * sum(&exact), "pd {:?}", pd.residual);
    // and they stay stable: no saturation, no limit, the error well inside
    // the motion (0.5 rad; with 3 kg ct-nominal lets joint 6 sag 0.2 rad, and
    // pd saturates the wrist for 30 ticks: seen)
    for r in [&nominal, &pd] {
        assert!(r.clean, "{}: {r:?}", r.law);
        assert!(
            r.max_abs_e.iter().all(|e| *e < 0.5),
            "{}: {:?}",
            r.law,
            r.max_abs_e
        );
    }
}

#[test]
fn a_law_not_built_for_n_joints_and_bad_gains_are_refused_naming_them() {
    let s = spec("ur5", 0.0, 0.1);
    let e = build("adaptive-indirect", &toml::Table::new(), &s.ctx)
        .err()
        .unwrap();
    assert_eq!(e, ArmLawError::NotForThisArm("adaptive-indirect".into()));
    assert!(e.to_string().contains("\"adaptive-indirect\""), "{e}");
    let t: toml::Table = toml::from_str("kp = [1.0, 2.0]").unwrap();
    let e = build("ct-exact", &t, &s.ctx).err().unwrap();
    assert!(
        e.to_string().contains("kp = [1.0, 2.0]")
            && e.to_string().contains("2 values for 6 joints"),
        "{e}"
    );
    let t: toml::Table = toml::from_str("bandwidth_hz = -1.0").unwrap();
    let e = build("pd", &t, &s.ctx).err().unwrap();
    assert!(e.to_string().contains("bandwidth_hz = -1.0"), "{e}");
    let t: toml::Table = toml::from_str("gain = 1.0").unwrap();
    let e = build("pd", &t, &s.ctx).err().unwrap();
    assert!(e.to_string().contains("\"gain\""), "{e}");
}

/// Gains far beyond what the Panda's wrist drives give: the torque saturates
/// at the URDF's effort limit, and the run says so (not clean).
#[test]
fn a_torque_beyond_the_urdf_effort_limit_saturates_and_the_run_says_so() {
    let s = spec("panda", 0.0, 0.5);
    let t: toml::Table = toml::from_str("bandwidth_hz = 60.0").unwrap();
    let r = run_law(&s, "ct-exact", &t);
    assert!(r.saturated_ticks > 0, "{r:?}");
    assert!(!r.clean);
    // the default gains do not saturate on the same start
    let r = run_law(&s, "ct-exact", &toml::Table::new());
    assert_eq!(r.saturated_ticks, 0);
}
