//! The paper's arm stays bit for bit what it was when the path to any arm
//! began (issue 27): every law of Table 1 at both of its horizons (5 s and
//! 20 s, `scripts/paper-table.sh`'s defaults), on the canonical scenario,
//! through the control core in-process, against the figures committed in
//! `tests/golden/paper-table-bits.json`.
//!
//! The golden file is a regression pin, not an oracle: it is this code's own
//! output at the commit it names, written by
//! `PAPER_GOLDEN_WRITE=1 cargo test --release -p system-tests --test paper_golden`.
//! `core_identity` shows that the processes in lockstep give the in-process
//! core's figures bit for bit, so the pin holds the paper-table rows too.
//! A change that moves any bit of the paper's path fails here, naming the
//! law, horizon and figure; if the change is meant, say why in its commit
//! and rewrite the file.

use std::collections::BTreeMap;

use serde_json::{json, Value};
use system_tests::*;

const HORIZONS: [f64; 2] = [5.0, 20.0];

/// Every float figure of a row, as the hex of its bits (JSON numbers would
/// round-trip too, but hex says "bits" to a reader).
fn figures(law: &str, t: f64) -> BTreeMap<String, String> {
    let r = in_process(law, t);
    let m = &r.metrics;
    let mut out = BTreeMap::new();
    let mut put = |k: &str, v: f64| {
        out.insert(k.to_string(), format!("{:016x}", v.to_bits()));
    };
    for (k, v) in [
        ("i", m.i()),
        ("residual", m.residual()),
        ("max_abs_e", m.max_abs_e()),
        ("rms_tau", m.rms_tau()),
    ] {
        put(&format!("{k}1"), v[0]);
        put(&format!("{k}2"), v[1]);
    }
    if let Some(th) = r.theta_hat {
        for (j, v) in th.iter().enumerate() {
            put(&format!("theta_hat{j}"), *v);
        }
    }
    out.insert("ticks".into(), m.ticks().to_string());
    out.insert("events".into(), format!("{:?}", r.events));
    out
}

fn laws() -> Vec<&'static str> {
    scenario::law_names()
        .into_iter()
        // not the fault-injection law, nor `external` (computed by another
        // process, docs/python.md): no law of the paper's table
        .filter(|l| {
            ![
                control_laws::fault_injector::NAME,
                control_laws::external::NAME,
            ]
            .contains(l)
        })
        .collect()
}

#[test]
fn every_paper_table_row_is_bit_for_bit_the_committed_one() {
    let path = repo_root().join("tests/golden/paper-table-bits.json");
    let mut now = serde_json::Map::new();
    for law in laws() {
        for t in HORIZONS {
            now.insert(format!("{law} T={t}"), json!(figures(law, t)));
        }
    }
    if std::env::var("PAPER_GOLDEN_WRITE").is_ok_and(|v| v == "1") {
        let doc = json!({
            "what": "the paper's arm, every Table 1 law at T = 5 s and 20 s, canonical scenario, in-process core: f64 bits (hex)",
            "written_by": "PAPER_GOLDEN_WRITE=1 cargo test --release -p system-tests --test paper_golden",
            "rows": Value::Object(now),
        });
        std::fs::write(&path, serde_json::to_string_pretty(&doc).unwrap() + "\n").unwrap();
        eprintln!("paper_golden: wrote {}", path.display());
        return;
    }
    let golden = read_json(&path);
    let rows = golden["rows"].as_object().expect("rows");
    let mut bad = Vec::new();
    for (row, figs) in &now {
        let Some(want) = rows.get(row) else {
            bad.push(format!("{row}: not in the golden file"));
            continue;
        };
        for (k, v) in figs.as_object().unwrap() {
            if want.get(k) != Some(v) {
                bad.push(format!(
                    "{row}: {k} is {v}, the golden file has {}",
                    want.get(k).unwrap_or(&Value::Null)
                ));
            }
        }
    }
    for row in rows.keys() {
        if !now.contains_key(row) {
            bad.push(format!("{row}: in the golden file, no longer run"));
        }
    }
    assert!(
        bad.is_empty(),
        "the paper's path moved:\n{}",
        bad.join("\n")
    );
}
