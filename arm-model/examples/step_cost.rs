//! Wall time of one plant period (`Plant::step`, 1 ms, `timing.substeps` RK4
//! substeps) on the canonical arm: the lockstep loop's floor on the plant side.
//!
//! usage: cargo run --release -p arm-model --example step_cost [-- SUBSTEPS]
use arm_model::{ArmModel, ArmParams, Plant};
use nalgebra::Vector2;
use std::time::Instant;

fn main() {
    let substeps: u32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let model = ArmModel::new(ArmParams::default());
    let mut best = f64::INFINITY;
    let mut check = 0.0;
    for _ in 0..7 {
        let mut plant = Plant::new(
            model,
            Vector2::new(0.1, -0.2),
            Vector2::zeros(),
            1e-3,
            substeps,
        );
        let n = 20_000;
        let t0 = Instant::now();
        for k in 0..n {
            let x = k as f64 * 1e-3;
            let tau = Vector2::new(20.0 * x.sin(), 5.0 * (2.0 * x).cos());
            plant.step(&tau).expect("finite");
        }
        let ns = t0.elapsed().as_nanos() as f64 / n as f64;
        best = best.min(ns);
        check += plant.state.q[0];
    }
    println!("Plant::step, {substeps} RK4 substeps: best of 7 runs {best:.0} ns per period (checksum {check:.17e})");
}
