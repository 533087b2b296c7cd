//! The figures of docs/controllers.md (adaptive laws), printed by
//! `cargo test -p control-laws --release adaptive_figures -- --nocapture`.

use crate::testutil::*;
use trajectory::TrajectorySpec;

pub(crate) fn trajectories() -> [(&'static str, TrajectorySpec); 3] {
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

#[test]
fn adaptive_figures_table() {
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
            let r = run_law_with(law, &none, 20.0, traj.clone());
            let th = r
                .theta_hat
                .map(|t| {
                    format!(
                        "[{:.4}, {:.4}, {:.4}, {:.4}, {:.4}]",
                        t[0], t[1], t[2], t[3], t[4]
                    )
                })
                .unwrap_or_else(|| "—".into());
            println!(
                "| {tname} | {law} | {:.3e} | {:.3e} | {:.3e} | {:.3e} | {th} |",
                r.i[0], r.i[1], r.residual[0], r.residual[1]
            );
        }
    }
    // eq 13 with the printed sign, on the paper trajectory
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
    println!(
        "adaptive-direct with the printed sign of eq 13: error {:?} after {} ticks, I {:?}, θ̂ {:?}",
        r.error,
        r.metrics.ticks(),
        r.metrics.i(),
        r.theta_hat.map(|t| t.as_slice().to_vec())
    );
}

/// Tuning aid: `ADAPT_LAW=<law> ADAPT_PARAMS='<toml>' cargo test -p control-laws
/// --release tune_env -- --ignored --nocapture` prints the figures on the three
/// trajectories for a parameter set.
#[test]
#[ignore]
fn tune_env() {
    let Ok(law) = std::env::var("ADAPT_LAW") else {
        return;
    };
    let params: toml::Table =
        toml::from_str(&std::env::var("ADAPT_PARAMS").unwrap_or_default()).unwrap();
    let t: f64 = std::env::var("ADAPT_T")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    for (tname, traj) in trajectories() {
        let r = run_law_with(&law, &params, t, traj.clone());
        let nom = run_law_with("ct-nominal", &toml::Table::new(), t, traj.clone());
        println!(
            "{tname}: I {:.3e} {:.3e} res {:.3e} {:.3e} ratio {:.1} {:.1} th {:?}",
            r.i[0],
            r.i[1],
            r.residual[0],
            r.residual[1],
            nom.residual[0] / r.residual[0],
            nom.residual[1] / r.residual[1],
            r.theta_hat.map(|t| t.as_slice().to_vec())
        );
    }
}
