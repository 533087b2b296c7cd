//! The figures of docs/controllers-neural.md. Not a check: prints the table.
//! `CARGO_TARGET_DIR=/tmp/target-neural cargo test -p control-laws --release -- --ignored --nocapture figures_table`
use crate::nn_nonmodel::{pretrain, save_weights, NnNonmodelParams};
use crate::testutil::{ctx, run_raw, three_trajectories};
use trajectory::TrajectorySpec;

fn row(traj: &str, label: &str, law: &str, t: &toml::Table, tr: TrajectorySpec) {
    let r = run_raw(law, t, 20.0, tr);
    let m = r.metrics;
    let err = r.error.map(|(k, e)| format!(" (stopped at tick {k}: {e})")).unwrap_or_default();
    println!(
        "| {traj} | {label} | {:.3e} | {:.3e} | {:.3e} | {:.3e} |{err}",
        m.i()[0],
        m.i()[1],
        m.residual()[0],
        m.residual()[1]
    );
}

#[test]
#[ignore]
fn figures_table() {
    let none = toml::Table::new();
    let mut actual = toml::Table::new();
    actual.insert("model_state".into(), "actual".into());
    // nn-nonmodel pretrained offline: 20 s of online learning on the paper trajectory
    let w = pretrain(&NnNonmodelParams::default(), &ctx(), &TrajectorySpec::paper(), 20.0).unwrap();
    let path = std::env::temp_dir().join(format!("nn-nonmodel-figures-{}.toml", std::process::id()));
    save_weights(&path, &w).unwrap();
    let mut pre = toml::Table::new();
    pre.insert("weights_file".into(), path.to_string_lossy().into_owned().into());
    let mut frozen = pre.clone();
    frozen.insert("online".into(), false.into());
    println!("| trajectory | law | I1 | I2 | residual1 | residual2 |");
    println!("|---|---|---|---|---|---|");
    for (tn, tr) in three_trajectories() {
        for law in [
            "ct-exact",
            "ct-nominal",
            "pd",
            "nn-feedforward",
            "nn-feedback",
            "nn-feedback-error",
            "nn-nonmodel",
        ] {
            row(tn, law, law, &none, tr.clone());
        }
        row(tn, "nn-feedforward, model_state = actual", "nn-feedforward", &actual, tr.clone());
        row(tn, "nn-nonmodel, pretrained on paper, online", "nn-nonmodel", &pre, tr.clone());
        row(tn, "nn-nonmodel, pretrained on paper, frozen", "nn-nonmodel", &frozen, tr.clone());
    }
    std::fs::remove_file(&path).ok();
}
