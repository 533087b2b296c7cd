//! What plant-sim's runaway test (`WorldBounds::runaway`, two energy
//! evaluations per period) adds to a plant period: 7 interleaved pairs of
//! 20 000 canonical periods without and with it, the median of the ratios.
//!
//! usage: cargo run --release -p scenario --example runaway_cost
use arm_model::{ArmModel, ArmParams, Plant};
use nalgebra::Vector2;
use std::time::Instant;
fn main() {
    let cfg = scenario::ScenarioConfig::load(None).unwrap();
    let b = scenario::WorldBounds::of(&cfg);
    let model = ArmModel::new(ArmParams::default());
    let mut r = [Vec::new(), Vec::new()];
    for rep in 0..14 {
        let with = rep % 2 == 1;
        let mut plant = Plant::new(model, Vector2::new(0.1, -0.2), Vector2::zeros(), 1e-3, 10);
        let n = 20_000;
        let mut flagged = 0;
        let t0 = Instant::now();
        for k in 0..n {
            let x = k as f64 * 1e-3;
            let tau = Vector2::new(20.0 * x.sin(), 5.0 * (2.0 * x).cos());
            let before = plant.state;
            plant.step(&tau).expect("finite");
            if with
                && b.runaway(&plant.model, &before, &plant.state, &tau)
                    .is_some()
            {
                flagged += 1;
            }
        }
        r[with as usize].push(t0.elapsed().as_nanos() as f64 / n as f64);
        assert_eq!(flagged, 0);
    }
    let ratios: Vec<f64> = r[1].iter().zip(&r[0]).map(|(a, b)| a / b).collect();
    let mut s = ratios.clone();
    s.sort_by(|a, b| a.partial_cmp(b).unwrap());
    println!(
        "step only {:?}\nstep+runaway {:?}\nmedian ratio {:.3}",
        r[0],
        r[1],
        s[s.len() / 2]
    );
}
