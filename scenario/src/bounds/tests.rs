//! The bounds against the simulation itself: each one is checked on both
//! sides with the real plant (arm-model's RK4 step, gravity, friction), not
//! by restating its formula.

use super::*;
use crate::PlantChange;
use arm_model::Plant;

fn canonical() -> ScenarioConfig {
    ScenarioConfig::load(None).unwrap()
}

/// The classical RK4 amplification of y' = λy for z = hλ.
fn rk4_gain(z: f64) -> f64 {
    1.0 + z + z * z / 2.0 + z.powi(3) / 6.0 + z.powi(4) / 24.0
}

#[test]
fn the_rk4_limit_is_where_its_amplification_on_the_real_axis_reaches_one() {
    let x = RK4_REAL_AXIS_LIMIT;
    assert!((rk4_gain(-x) - 1.0).abs() < 1e-12, "{}", rk4_gain(-x));
    assert!(rk4_gain(-0.999 * x).abs() < 1.0);
    assert!(rk4_gain(-1.001 * x).abs() > 1.0);
    // and nowhere closer to the origin on the negative axis
    for i in 1..1000 {
        let z = -x * i as f64 / 1000.0;
        assert!(rk4_gain(z).abs() < 1.0, "unstable at z = {z}");
    }
}

/// Runs `p` from rest at q = `q0` with joint speeds `qd0` on zero torque for
/// `ticks` periods of the canonical rate and substeps; the largest |q̇| of
/// the last tick, or None if a step failed (non-finite).
fn coast(p: ArmParams, q0: [f64; 2], qd0: [f64; 2], ticks: u32) -> Option<f64> {
    let cfg = canonical();
    let mut plant = Plant::new(
        ArmModel::new(p),
        Vector2::from(q0),
        Vector2::from(qd0),
        cfg.dt(),
        cfg.timing.substeps,
    );
    for _ in 0..ticks {
        plant.step(&Vector2::zeros()).ok()?;
        if plant.state.qd.amax() > 1e12 {
            return None;
        }
    }
    Some(plant.state.qd.amax())
}

/// The viscous range is RK4's stability limit against the smallest inertia
/// a joint can have: as m2 → 0 the bound is tight, so 1 % below it the real
/// plant (gravity, Coriolis, the coupled J(q)) coasts down, and 1 % above it
/// the same plant blows up within a second.
#[test]
fn the_viscous_bound_is_where_a_real_rk4_step_turns_unstable() {
    let b = WorldBounds::of(&canonical());
    for j in 0..2 {
        let arm = |f: f64| {
            let mut p = ArmParams::canonical_true();
            (p.m20, p.mp, p.c1, p.c2) = (1e-9, 0.0, 0.0, 0.0);
            (p.v1, p.v2) = (0.0, 0.0);
            if j == 0 {
                p.v1 = f * b.v_max(0);
            } else {
                p.v2 = f * b.v_max(1);
            }
            p
        };
        let mut qd0 = [0.0; 2];
        qd0[j] = 1.0;
        let below = coast(arm(0.99), [0.3, -0.2], qd0, 1000);
        assert!(
            below.is_some_and(|v| v < 1.0),
            "joint {}: 1 % below the bound {}: {below:?}",
            j + 1,
            b.v_max(j)
        );
        let above = coast(arm(1.01), [0.3, -0.2], qd0, 1000);
        eprintln!("joint {}: v at 0.99 of {:.1}: max|qd| after 1 s {below:?}; at 1.01: {above:?} (None: blew up)", j + 1, b.v_max(j));
        assert!(
            above.is_none(),
            "joint {}: 1 % above the bound {}: still {above:?} after 1 s",
            j + 1,
            b.v_max(j)
        );
    }
}

/// On the canonical arm (link 2 and payload present) the bound is sufficient:
/// both joints just below it at once stay stable in every pose.
#[test]
fn both_viscous_frictions_just_below_the_bound_are_stable_on_the_canonical_arm() {
    let b = WorldBounds::of(&canonical());
    let mut p = ArmParams::canonical_true();
    (p.v1, p.v2) = (0.999 * b.v_max(0), 0.999 * b.v_max(1));
    for q2 in [0.0, 0.7, 1.6, 2.5, 3.1] {
        let v = coast(p, [0.5, q2], [2.0, -3.0], 500);
        assert!(v.is_some_and(|v| v < 3.0), "q2 = {q2}: {v:?}");
    }
}

/// The range must hold for every arm a change can make, m20 → 0 included,
/// so on an arm with a heavy link 2 it is conservative. How much, on the
/// canonical arm: the v2 at which its real RK4 steps turn unstable, found
/// by bisection (stable: every pose coasts down for 1 s).
#[test]
fn on_the_canonical_arm_the_viscous_bound_is_sufficient_and_this_conservative() {
    let b = WorldBounds::of(&canonical());
    let stable = |v2: f64| {
        let mut p = ArmParams::canonical_true();
        p.v2 = v2;
        [0.0, 1.6, 3.1]
            .iter()
            .all(|&q2| coast(p, [0.5, q2], [0.0, 1.0], 1000).is_some_and(|v| v < 1.0))
    };
    let (mut lo, mut hi) = (b.v_max(1), 10.0 * b.v_max(1));
    assert!(stable(lo) && !stable(hi));
    while hi - lo > 1e-4 * lo {
        let mid = 0.5 * (lo + hi);
        if stable(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    eprintln!(
        "canonical arm (m2 = 4.5 kg): v2 turns unstable at {lo:.0} N·m·s/rad, {:.2}× the bound {:.0}",
        lo / b.v_max(1),
        b.v_max(1)
    );
    assert!(lo > b.v_max(1));
}

/// The holding range: with m2 a hair below the bound, gravity at every pose
/// of a fine grid (which contains the worst ones) is within both drive
/// limits; a hair above, some pose needs more than the binding joint's drive.
#[test]
fn the_payload_bound_is_where_gravity_outgrows_a_drive_at_the_worst_pose() {
    let cfg = canonical();
    let b = WorldBounds::of(&cfg);
    let (m2_max, joint) = b.m2_max();
    let worst = |m2: f64| {
        let mut p = ArmParams::canonical_true();
        (p.m20, p.mp) = (m2, 0.0);
        let m = ArmModel::new(p);
        let mut g = [0.0f64; 2];
        for a in -200..=200 {
            for c in -200..=200 {
                let q = Vector2::new(
                    a as f64 * core::f64::consts::PI / 200.0,
                    c as f64 * core::f64::consts::PI / 200.0,
                );
                let t = m.gravity(&q);
                g[0] = g[0].max(t[0].abs());
                g[1] = g[1].max(t[1].abs());
            }
        }
        g
    };
    let lim = cfg.safety.tau_max;
    let g = worst(m2_max * (1.0 - 1e-9));
    assert!(g[0] <= lim[0] && g[1] <= lim[1], "below: {g:?} > {lim:?}");
    let g = worst(m2_max * (1.0 + 1e-6));
    assert!(g[joint] > lim[joint], "above: {g:?} within {lim:?}");
    // the canonical drives: joint 1 binds, at m2 = (400/g − m1 l1)/(l1 + l2)
    assert_eq!(joint, 0);
    assert!(
        (m2_max - 20.5165).abs() < 1e-3,
        "m2_max = {m2_max} kg (payload {} kg)",
        m2_max - 2.5
    );
}

/// Coulomb friction against a drive at its limit (no gravity, so nothing
/// else acts): 1 % below the limit the joint moves off (½ a t² ≈ 0.4 rad for
/// joint 1 in 2 s), 1 % above it stays.
#[test]
fn coulomb_friction_above_the_drive_limit_holds_a_joint_the_drive_pushes_at_its_limit() {
    let cfg = canonical();
    let b = WorldBounds::of(&cfg);
    for j in 0..2 {
        let travel = |f: f64| {
            let mut p = ArmParams::canonical_true();
            p.g = 0.0;
            (p.v1, p.v2, p.c1, p.c2) = (0.0, 0.0, 0.0, 0.0);
            if j == 0 {
                p.c1 = f * b.drive_limit[0];
            } else {
                p.c2 = f * b.drive_limit[1];
            }
            let mut tau = Vector2::zeros();
            tau[j] = b.drive_limit[j];
            let mut plant = Plant::new(
                ArmModel::new(p),
                Vector2::zeros(),
                Vector2::zeros(),
                cfg.dt(),
                cfg.timing.substeps,
            );
            for _ in 0..2000 {
                plant.step(&tau).unwrap();
            }
            plant.state.q[j].abs()
        };
        let (moved, held) = (travel(0.99), travel(1.01));
        eprintln!("joint {}: C at 0.99 of the drive limit: moved {moved:.4} rad in 2 s; at 1.01: {held:.4} rad", j + 1);
        assert!(moved > 0.1, "joint {}: 1 % below: moved {moved} rad", j + 1);
        // the sgn(q̇) chatter of an explicit integrator at rest creeps a little
        assert!(held < 5e-2, "joint {}: 1 % above: moved {held} rad", j + 1);
        assert!(
            moved > 30.0 * held,
            "joint {}: {moved} against {held} rad",
            j + 1
        );
    }
}

#[test]
fn the_canonical_arm_is_inside_every_range_with_margin() {
    let b = WorldBounds::of(&canonical());
    let p = ArmParams::canonical_true();
    assert!(b.check(&p, &[]).is_ok());
    assert!(
        p.v1 < 1e-3 * b.v_max(0) && p.v2 < 1e-3 * b.v_max(1),
        "{b:?}"
    );
    assert!(p.m20 + p.mp < 0.25 * b.m2_max().0, "{b:?}");
    assert!(p.c1 < 1e-2 * b.drive_limit[0] && p.c2 < 1e-2 * b.drive_limit[1]);
    // and so are the shipped scenarios' payload steps (5 kg, 0 kg)
    let mut q = p;
    q.mp = 5.0;
    assert!(b.check(&q, &["mp"]).is_ok());
}

/// The bounds come from the configured rate, substeps, drives and brake.
#[test]
fn the_bounds_follow_the_rate_substeps_drives_and_brake() {
    let base = WorldBounds::of(&canonical());
    let mut cfg = canonical();
    cfg.timing.substeps = 1;
    let one = WorldBounds::of(&cfg);
    assert!((one.v_max(1) * 10.0 - base.v_max(1)).abs() < 1e-6 * base.v_max(1));
    let mut cfg = canonical();
    cfg.plant_sim.brake_damping = 1000.0;
    assert_eq!(WorldBounds::of(&cfg).v_max(0), base.v_max(0) - 1000.0);
    let mut cfg = canonical();
    cfg.actuator.tau_max = Some([1000.0, 50.0]);
    let a = WorldBounds::of(&cfg);
    assert_eq!(
        a.drive_limit,
        [400.0, 50.0],
        "the smaller of the two per joint"
    );
    assert_eq!(a.drive_source, ["safety.tau_max[0]", "actuator.tau_max[1]"]);
    assert!(a.m2_max().0 < base.m2_max().0);
    assert_eq!(a.m2_max().1, 1, "a weak joint-2 drive binds");
}

#[test]
fn a_refusal_names_the_key_the_value_and_the_bound() {
    let b = WorldBounds::of(&canonical());
    let p = ArmParams::canonical_true();
    let refuse = |text: &str| {
        PlantChange::parse(text)
            .unwrap()
            .check_within(&p, &b)
            .unwrap_err()
    };
    let e = refuse("mp=1e308");
    assert_eq!(e.key(), "mp");
    let m = e.to_string();
    assert!(
        m.starts_with("mp = 1.0000e308: above its bound 18.0165 kg"),
        "{m}"
    );
    assert!(m.contains("400 N·m (safety.tau_max[0])"), "{m}");
    let m = refuse("v1=1e9").to_string();
    assert!(
        m.starts_with("v1 = 1.0000e9: must be below 2.9594e5 N·m·s/rad"),
        "{m}"
    );
    assert!(m.contains("1000 Hz × 10 substeps"), "{m}");
    let m = refuse("v2=20000").to_string();
    assert!(m.contains("below 17408.0848 N·m·s/rad"), "{m}");
    let m = refuse("c1=400").to_string();
    assert!(m.starts_with("c1 = 400: must be below 400 N·m"), "{m}");
    let m = refuse("m20=30").to_string();
    assert!(m.starts_with("m20 = 30: above its bound 18.5165 kg"), "{m}");
    // a key the change names is reported, not another one already out
    let mut q = p;
    q.v2 = 1e9;
    let e = PlantChange::parse("mp=100")
        .unwrap()
        .check_within(&q, &b)
        .unwrap_err();
    assert_eq!(e.key(), "mp");
    // inside every range: accepted
    assert!(PlantChange::parse("mp=18 v1=2e5 c2=149")
        .unwrap()
        .check_within(&p, &b)
        .is_ok());
}

/// A scenario whose `[plant]` or `[[events]]` leave the ranges is refused at
/// load, naming the table or the event, the key, the value and the bound.
#[test]
fn a_scenario_outside_the_ranges_is_refused_at_load_naming_the_event() {
    let msg = |extra: &str| {
        ScenarioConfig::parse("w.toml", &format!("base = \"canonical\"\n{extra}"))
            .unwrap_err()
            .to_string()
    };
    let m = msg("[[events]]\nat = 1.0\nplant = { mp = 3.0 }\n[[events]]\nat = 2.0\nplant = { mp = 1e308 }\n");
    assert!(
        m.contains("w.toml")
            && m.contains("events[1].plant.mp = 1.0000e308: above its bound 18.0165 kg"),
        "{m}"
    );
    let m = msg("[[events]]\nat = 1.0\nplant = { v2 = 1e9 }\n");
    assert!(
        m.contains("events[0].plant.v2 = 1.0000e9: must be below 17408.0848"),
        "{m}"
    );
    let m = msg("[plant]\nc2 = 200.0\n");
    assert!(m.contains("plant.c2 = 200: must be below 150 N·m"), "{m}");
    // the brake adds to the friction RK4 must carry
    let m = msg("[plant_sim]\nbrake_damping = 17407.0\n");
    assert!(
        m.contains("plant.v2 = 2: must be below 1.08") && m.contains("brake_damping 17407"),
        "{m}"
    );
    // fewer substeps, smaller range
    let m = msg(
        "[timing]\nrate_hz = 1000.0\nsubsteps = 1\n[[events]]\nat = 1.0\nplant = { v2 = 2000.0 }\n",
    );
    assert!(
        m.contains("events[0].plant.v2 = 2000: must be below 1740.8"),
        "{m}"
    );
}

/// A healthy run never looks like a runaway: the canonical arm under a large
/// torque that reverses every joint many times (Coulomb friction switching
/// sign, at the top of its range too) stays within the energy balance.
#[test]
fn a_healthy_plant_never_trips_the_runaway_test() {
    let cfg = canonical();
    let b = WorldBounds::of(&cfg);
    // frictionless (what is left is RK4's own error), canonical, Coulomb at
    // the top of its range
    for (v, c) in [
        ((0.0, 0.0), (0.0, 0.0)),
        ((4.0, 2.0), (1.5, 0.8)),
        ((4.0, 2.0), (0.99 * 400.0, 0.99 * 150.0)),
    ] {
        let mut p = ArmParams::canonical_true();
        (p.v1, p.v2, p.c1, p.c2) = (v.0, v.1, c.0, c.1);
        let model = ArmModel::new(p);
        let mut plant = Plant::new(
            model,
            Vector2::zeros(),
            Vector2::zeros(),
            cfg.dt(),
            cfg.timing.substeps,
        );
        let mut worst = f64::NEG_INFINITY;
        for k in 0..20_000 {
            let t = k as f64 * cfg.dt();
            let tau = Vector2::new(390.0 * (3.0 * t).sin(), 140.0 * (5.0 * t).cos());
            let before = plant.state;
            plant.step(&tau).unwrap();
            let e =
                |s: &PlantState| model.kinetic_energy(&s.q, &s.qd) + model.potential_energy(&s.q);
            worst = worst.max(e(&plant.state) - e(&before) - tau.dot(&(plant.state.q - before.q)));
            assert_eq!(
                b.runaway(&model, &before, &plant.state, &tau),
                None,
                "C = {c:?}: tick {k} looks like a runaway"
            );
        }
        eprintln!(
            "C = {c:?}: worst energy excess of a step {worst:.3e} J (runaway slack floor {:.3} J)",
            b.runaway_energy_j
        );
        assert!(
            worst < 0.1 * b.runaway_energy_j,
            "C = {c:?}: worst excess {worst} J"
        );
    }
}

/// Viscous friction just past the bound: the runaway test sees the step
/// that creates energy before the state stops being finite.
#[test]
fn an_unstable_integration_is_a_runaway_before_it_is_non_finite() {
    let cfg = canonical();
    let b = WorldBounds::of(&cfg);
    let mut p = ArmParams::canonical_true();
    (p.m20, p.mp, p.v2) = (1e-9, 0.0, 1.01 * b.v_max(1));
    let model = ArmModel::new(p);
    let mut plant = Plant::new(
        model,
        Vector2::zeros(),
        Vector2::new(0.0, 1.0),
        cfg.dt(),
        cfg.timing.substeps,
    );
    let tau = Vector2::zeros();
    for k in 0..1000 {
        let before = plant.state;
        plant.step(&tau).expect("non-finite before any runaway");
        if let Some(excess) = b.runaway(&model, &before, &plant.state, &tau) {
            eprintln!(
                "runaway seen at tick {k}: excess {excess:.3e} J, max|qd| {:.3e}",
                plant.state.qd.amax()
            );
            assert!(excess > b.runaway_energy_j && k > 0, "tick {k}: {excess}");
            assert!(plant.state.qd.amax() < 1e6, "seen late: {:?}", plant.state);
            return;
        }
    }
    panic!("no runaway in 1000 ticks: {:?}", plant.state);
}
