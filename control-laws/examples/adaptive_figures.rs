//! The figures of docs/controllers.md, "Adaptive laws, measured figures":
//! each adaptive law and the two computed-torque references on the paper's
//! trajectory and two it was not tuned on, in-process, T = 20 s.
//!
//!     cargo run -p control-laws --release --example adaptive_figures
//!
//! With `ADAPT_LAW=<law>` (and optionally `ADAPT_PARAMS='<toml>'`,
//! `ADAPT_T=<s>`) it prints, instead, that law with those parameters on the
//! three trajectories against `ct-nominal` (a tuning aid).

use arm_model::{ArmModel, ArmParams};
use control_laws::closed_loop::{run, RunResult, RunSpec};
use control_laws::LawContext;
use nalgebra::Vector2;
use trajectory::TrajectorySpec;

fn ctx() -> LawContext {
    LawContext {
        true_model: ArmModel::new(ArmParams::canonical_true()),
        nominal: ArmModel::new(ArmParams::canonical_nominal()),
        kp: Vector2::new(50.0, 50.0),
        kv: Vector2::new(6.0, 15.0),
        dt: 1e-3,
    }
}

/// `law` with `params` on `traj` for `t` s from rest; the residual over the
/// last 5 s.
fn run_law(law: &str, params: &toml::Table, t: f64, traj: &TrajectorySpec) -> RunResult {
    let c = ctx();
    let mut l = control_laws::build(law, params, &c).unwrap_or_else(|e| panic!("{law}: {e}"));
    let ticks = (t / c.dt).round() as u64;
    let spec = RunSpec {
        plant_model: c.true_model,
        q0: Vector2::zeros(),
        qd0: Vector2::zeros(),
        dt: c.dt,
        substeps: 10,
        ticks,
        residual_from: ticks.saturating_sub(5000),
        trajectory: traj.build().unwrap(),
        record_series: false,
    };
    let r = run(l.as_mut(), &spec);
    if let Some(e) = &r.error {
        eprintln!("{law}: failed: {e:?}");
    }
    r
}

fn trajectories() -> [(&'static str, TrajectorySpec); 3] {
    [
        ("paper", TrajectorySpec::paper()),
        (
            "sines(0.3,1.0,-0.4,2.0)",
            TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0),
        ),
        (
            "sines(0.5,0.7,0.3,1.7)",
            TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7),
        ),
    ]
}

fn main() {
    if let Ok(law) = std::env::var("ADAPT_LAW") {
        return tune(&law);
    }
    let laws = [
        "ct-exact",
        "ct-nominal",
        "adaptive-direct",
        "adaptive-indirect",
        "slotine-li",
    ];
    let none = toml::Table::new();
    println!("| trajectory | law | I1 | I2 | residual1 | residual2 | θ̂ = [m_p, v1, v2, C1, C2] |");
    println!("|---|---|---|---|---|---|---|");
    for (tname, traj) in trajectories() {
        for law in laws {
            let r = run_law(law, &none, 20.0, &traj);
            let th = r
                .theta_hat
                .map(|t| {
                    format!(
                        "[{:.4}, {:.4}, {:.4}, {:.4}, {:.4}]",
                        t[0], t[1], t[2], t[3], t[4]
                    )
                })
                .unwrap_or_else(|| "—".into());
            let (i, res) = (r.metrics.i(), r.metrics.residual());
            println!(
                "| {tname} | {law} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {th} |",
                i[0], i[1], res[0], res[1]
            );
        }
    }
}

fn tune(law: &str) {
    let params: toml::Table = toml::from_str(&std::env::var("ADAPT_PARAMS").unwrap_or_default())
        .unwrap_or_else(|e| panic!("ADAPT_PARAMS: {e}"));
    let t: f64 = std::env::var("ADAPT_T")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    for (tname, traj) in trajectories() {
        let r = run_law(law, &params, t, &traj);
        let nom = run_law("ct-nominal", &toml::Table::new(), t, &traj);
        let (i, res, nres) = (r.metrics.i(), r.metrics.residual(), nom.metrics.residual());
        println!(
            "{tname}: I {:.3e} {:.3e} res {:.3e} {:.3e} ratio {:.1} {:.1} th {:?}",
            i[0],
            i[1],
            res[0],
            res[1],
            nres[0] / res[0],
            nres[1] / res[1],
            r.theta_hat.map(|t| t.as_slice().to_vec())
        );
    }
}
