//! The figures of docs/controllers-neural.md. Not a check: prints the table.
//! `cargo test -p control-laws --release -- --ignored --nocapture figures_table`
use crate::testutil::run_law_with;
use trajectory::TrajectorySpec;

pub fn trajectories() -> [(&'static str, TrajectorySpec); 3] {
    [
        ("paper", TrajectorySpec::paper()),
        ("sines(0.3,1.0,-0.4,2.0)", TrajectorySpec::sines(0.3, 1.0, -0.4, 2.0)),
        ("sines(0.5,0.7,0.3,1.7)", TrajectorySpec::sines(0.5, 0.7, 0.3, 1.7)),
    ]
}

#[test]
#[ignore]
fn figures_table() {
    let laws = ["ct-exact", "ct-nominal", "pd"];
    for (tn, tr) in trajectories() {
        for law in laws {
            let r = run_law_with(law, &toml::Table::new(), 20.0, tr.clone());
            println!(
                "| {tn} | {law} | {:.3e} | {:.3e} | {:.3e} | {:.3e} |",
                r.i[0], r.i[1], r.residual[0], r.residual[1]
            );
        }
    }
}
