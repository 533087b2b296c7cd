//! Where the laws' q̈ comes from (issue 28 item 1): with a robot sensor the
//! core estimates q̈ and never reads the state's, whatever it carries.
use crate::control_core::{
    ControlCore, CoreConfig, MonotonicClock, QddSource, SafetyCfg, SetpointSample, StateSample,
    DEFAULT_QDD_CUTOFF_HZ,
};
use crate::testutil::ctx;
use crate::REGISTRY;
use arm_model::Plant;
use nalgebra::Vector2;
use trajectory::{tick_time, TrajectorySpec};

/// Runs `law` for 3 s on the paper trajectory and, beside it, a shadow core
/// with the same law that is offered the same states but with q̈ replaced by
/// a made-up value. Returns the ticks on which the two torques differ.
fn ticks_changed_by_a_forged_qdd(law: &str, qdd: QddSource) -> u64 {
    let c = ctx();
    let cfg = CoreConfig {
        safety: SafetyCfg::unguarded(),
        ctx: c,
        period_ns: 1_000_000,
        residual_from: 0,
        qdd,
    };
    let build = || crate::build(law, &toml::Table::new(), &c).unwrap();
    let mut real = ControlCore::new(&cfg, build(), None, MonotonicClock);
    let mut shadow = ControlCore::new(&cfg, build(), None, MonotonicClock);
    let traj = TrajectorySpec::paper().build().unwrap();
    let mut plant = Plant::new(c.true_model, Vector2::zeros(), Vector2::zeros(), c.dt, 10);
    let mut changed = 0;
    for k in 0..3000u64 {
        let t = tick_time(k, c.dt);
        let sp = SetpointSample {
            tick: k,
            t,
            sp: traj.sample(t),
        };
        let st = StateSample {
            seq: k,
            epoch: 0,
            t,
            stamp_ns: 0,
            state: plant.state,
        };
        let mut forged = st;
        // the plant's own q̈ (noise-free truth) would be the honest value;
        // any value must do nothing
        forged.state.qdd = Vector2::new(3.0 * (k as f64).sin(), -2.0);
        real.offer_setpoint(sp);
        shadow.offer_setpoint(sp);
        real.offer_state(st, false);
        shadow.offer_state(forged, false);
        let a = real.tick(k, 0, 0).unwrap().tau;
        let b = shadow.tick(k, 0, 0).unwrap().tau;
        if a != b {
            changed += 1;
        }
        plant.step(&a).unwrap();
    }
    changed
}

#[test]
fn with_an_estimated_qdd_no_law_reads_the_state_s_acceleration() {
    let est = QddSource::Estimated {
        cutoff_hz: DEFAULT_QDD_CUTOFF_HZ,
    };
    for spec in REGISTRY {
        assert_eq!(
            ticks_changed_by_a_forged_qdd(spec.name, est),
            0,
            "{}: a q̈ in the state changed its torque",
            spec.name
        );
    }
    // the test can fail: with the state's q̈ passed through, the laws that
    // read q̈ (eq 13's regressor, eq 30's training signal) change
    for law in [
        "adaptive-direct",
        "nn-feedforward",
        "nn-feedback",
        "nn-feedback-error",
    ] {
        assert!(
            ticks_changed_by_a_forged_qdd(law, QddSource::Measured) > 1000,
            "{law} does not read q̈ (test broken)"
        );
    }
}
