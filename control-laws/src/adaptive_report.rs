//! docs/controllers.md's claim about eq 13 with the sign as printed in the
//! paper (the table of figures is `examples/adaptive_figures.rs`).

use crate::testutil::*;
use trajectory::TrajectorySpec;

/// With the printed sign, the projection keeps θ̂ in its box: it is driven
/// into the corner [0, 20, 20, 20, 20] and stays there, the inertia stays
/// positive definite (the run completes, where it failed with
/// `SingularInertia` before the projection), and the tracking is poor: I1,
/// I2 four orders above the derived sign's.
#[test]
fn the_printed_sign_of_eq_13_is_held_in_the_box_corner_and_tracks_poorly() {
    let c = ctx();
    let p = crate::adaptive_direct::AdaptiveDirectParams::default();
    let mut law = crate::adaptive_direct::AdaptiveDirect::new(&p, &c, -1.0).unwrap();
    let spec = crate::closed_loop::RunSpec {
        plant_model: c.true_model,
        q0: nalgebra::Vector2::zeros(),
        qd0: nalgebra::Vector2::zeros(),
        dt: c.dt,
        substeps: 10,
        ticks: 20000,
        residual_from: 15000,
        trajectory: TrajectorySpec::paper().build().unwrap(),
        record_series: false,
    };
    let r = crate::closed_loop::run(&mut law, &spec);
    let derived = run_law("adaptive-direct", 20.0);
    let i = r.metrics.i();
    let th = r.theta_hat.expect("a θ̂");
    println!(
        "printed sign: error {:?}, I {i:?} (derived sign {:?}), θ̂ {:?}",
        r.error,
        derived.i,
        th.as_slice()
    );
    assert!(r.error.is_none(), "{:?}", r.error);
    assert_eq!(r.metrics.ticks(), 20000);
    let corner = [0.0, 20.0, 20.0, 20.0, 20.0];
    for (k, (got, want)) in th.iter().zip(corner).enumerate() {
        assert!((got - want).abs() < 1e-6, "θ̂[{k}] = {got}, not {want}");
    }
    for (j, (got, derived)) in i.iter().zip(derived.i.iter()).enumerate() {
        assert!(
            *got > 1e3 * derived,
            "I{} = {got} with the printed sign, {derived} with the derived one",
            j + 1,
        );
    }
}
