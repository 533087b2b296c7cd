//! Cost of one `update()` per law, in ns, on realistic inputs.
//!
//! Inputs are recorded from the law's own closed loop on the canonical scenario
//! (in-process runner order: sample, input, update, plant step). Each timed
//! stretch starts from a freshly built law that is first replayed, untimed,
//! through the first `WARMUP` ticks of that same recording, so it reaches exactly
//! the state it had in the closed loop (adaptive estimates and networks in steady
//! learning). Then only the law's `update()` calls on the next recorded inputs
//! are timed; the plant is not. The recording is long, so batches rarely need a
//! re-warm, and the re-warm is not timed either.
//!
//!     cargo bench -p paper-table --bench update

use std::hint::black_box;
use std::time::{Duration, Instant};

use arm_model::Plant;
use control_laws::closed_loop::control_input;
use control_laws::{ControlInput, Controller};
use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::Vector2;
use scenario::ScenarioConfig;
use trajectory::tick_time;

/// Ticks replayed before timing starts (0.5 s of closed loop).
const WARMUP: usize = 500;
/// Length of the recording (20 s of closed loop).
const RECORD: usize = 20_000;

fn record(cfg: &ScenarioConfig, law: &str) -> Vec<ControlInput> {
    let spec = cfg.run_spec(RECORD as u64, false);
    let mut l = cfg.build_law(law).expect("law builds");
    let mut plant = Plant::new(spec.plant_model, spec.q0, spec.qd0, spec.dt, spec.substeps);
    let mut out = Vec::with_capacity(RECORD);
    for k in 0..RECORD as u64 {
        let sp = spec.trajectory.sample(tick_time(k, spec.dt));
        let input = control_input(k, spec.dt, &plant.state, &sp);
        if k == 0 {
            l.activate(&input);
        }
        let tau: Vector2<f64> = l
            .update(&input)
            .unwrap_or_else(|e| panic!("{law} failed at tick {k}: {e}"));
        out.push(input);
        plant.step(&tau).expect("plant step");
    }
    out
}

fn warmed(cfg: &ScenarioConfig, law: &str, inputs: &[ControlInput]) -> Box<dyn Controller> {
    let mut l = cfg.build_law(law).unwrap();
    l.activate(&inputs[0]);
    for i in &inputs[..WARMUP] {
        let _ = l.update(i);
    }
    l
}

fn bench_update(c: &mut Criterion) {
    let cfg = ScenarioConfig::load(None).unwrap();
    let mut g = c.benchmark_group("update");
    g.warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_millis(1500))
        .sample_size(30);
    for law in scenario::law_names().into_iter().filter(|l| {
        ![
            control_laws::fault_injector::NAME,
            control_laws::external::NAME,
        ]
        .contains(l)
    }) {
        let inputs = record(&cfg, law);
        g.bench_function(law, |b| {
            b.iter_custom(|iters| {
                let mut total = Duration::ZERO;
                let mut left = iters as usize;
                while left > 0 {
                    let mut l = warmed(&cfg, law, &inputs);
                    let m = left.min(RECORD - WARMUP);
                    let batch = &inputs[WARMUP..WARMUP + m];
                    let t0 = Instant::now();
                    for i in batch {
                        let _ = black_box(l.update(black_box(i)));
                    }
                    total += t0.elapsed();
                    left -= m;
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_update);
criterion_main!(benches);
