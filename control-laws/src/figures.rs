//! The figures of docs/controllers.md (neural laws). Not a check: prints the table.
//! `cargo test -p control-laws --release -- --ignored --nocapture figures_table`
use crate::nn_nonmodel::{pretrain, save_weights, NnNonmodelParams};
use crate::testutil::{ctx, run_raw, three_trajectories};
use trajectory::TrajectorySpec;

fn row(traj: &str, label: &str, law: &str, t: &toml::Table, tr: TrajectorySpec) {
    let r = run_raw(law, t, 20.0, tr);
    let m = r.metrics;
    let err = r
        .error
        .map(|(k, e)| format!(" (stopped at tick {k}: {e})"))
        .unwrap_or_default();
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
    let w = pretrain(
        &NnNonmodelParams::default(),
        &ctx(),
        &TrajectorySpec::paper(),
        20.0,
    )
    .unwrap();
    let path =
        std::env::temp_dir().join(format!("nn-nonmodel-figures-{}.toml", std::process::id()));
    save_weights(&path, &w).unwrap();
    let mut pre = toml::Table::new();
    pre.insert(
        "weights_file".into(),
        path.to_string_lossy().into_owned().into(),
    );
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
        row(
            tn,
            "nn-feedforward, model_state = actual",
            "nn-feedforward",
            &actual,
            tr.clone(),
        );
        row(
            tn,
            "nn-nonmodel, pretrained on paper, online",
            "nn-nonmodel",
            &pre,
            tr.clone(),
        );
        row(
            tn,
            "nn-nonmodel, pretrained on paper, frozen",
            "nn-nonmodel",
            &frozen,
            tr.clone(),
        );
    }
    std::fs::remove_file(&path).ok();
}

/// Seed robustness and final weight norms (the basis of `weight_bound`).
#[test]
#[ignore]
fn figures_seeds_and_norms() {
    use crate::closed_loop::{run, RunSpec};
    use crate::Controller;
    let c = ctx();
    for (tn, tr) in three_trajectories() {
        for law in [
            "nn-feedforward",
            "nn-feedback",
            "nn-feedback-error",
            "nn-nonmodel",
        ] {
            let mut line = format!("| {tn} | {law} |");
            for seed in [1i64, 2, 3] {
                let mut t = toml::Table::new();
                t.insert("seed".into(), seed.into());
                let m = run_raw(law, &t, 20.0, tr.clone()).metrics;
                line += &format!(
                    " {:.3e} {:.3e} {:.2e} {:.2e} |",
                    m.i()[0],
                    m.i()[1],
                    m.residual()[0],
                    m.residual()[1]
                );
            }
            println!("{line}");
        }
        let spec = RunSpec {
            plant_model: c.true_model,
            q0: Default::default(),
            qd0: Default::default(),
            dt: c.dt,
            substeps: 10,
            ticks: 20000,
            residual_from: 15000,
            trajectory: tr.build().unwrap(),
            record_series: false,
        };
        let mut a = crate::nn_feedforward::NnFeedforward::new(&Default::default(), &c);
        let mut b = crate::nn_feedback::NnFeedback::new(&Default::default(), &c);
        let mut d = crate::nn_feedback_error::NnFeedbackError::new(&Default::default(), &c);
        let mut e = crate::nn_nonmodel::NnNonmodel::new(&Default::default(), &c).unwrap();
        run(&mut a as &mut dyn Controller, &spec);
        run(&mut b as &mut dyn Controller, &spec);
        run(&mut d as &mut dyn Controller, &spec);
        run(&mut e as &mut dyn Controller, &spec);
        println!(
            "norms {tn}: ff {:.2} fb {:.2} fe {:.2} nonmodel {:.2}",
            a.net().weight_norm(),
            b.net().weight_norm(),
            d.net().weight_norm(),
            e.net().weight_norm()
        );
    }
}
