//! `armctl model` on the Panda, checked against Pinocchio's numbers for the
//! same state (a committed fixture of dynamics/tests/fixtures), and its
//! refusals of bad values.

use std::process::Command;

use serde_json::Value;

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn csv(v: &Value) -> String {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| format!("{:?}", x.as_f64().unwrap()))
        .collect::<Vec<_>>()
        .join(",")
}

fn flat(v: &Value) -> Vec<f64> {
    match v {
        Value::Array(a) => a.iter().flat_map(flat).collect(),
        x => vec![x.as_f64().unwrap()],
    }
}

fn rel(ours: &[f64], theirs: &[f64]) -> f64 {
    assert_eq!(ours.len(), theirs.len());
    let scale = theirs.iter().fold(1e-3f64, |m, x| m.max(x.abs()));
    ours.iter()
        .zip(theirs)
        .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
        / scale
}

fn armctl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armctl"))
        .current_dir(root())
        .arg("model")
        .args(args)
        .output()
        .unwrap()
}

/// The CLI on state `k` of a fixture whose configuration it can express (a
/// point-mass payload at the tip), every printed quantity against Pinocchio's.
fn check_fixture(arm: &str, extra: &[&str]) {
    let text = std::fs::read_to_string(root().join(format!("dynamics/tests/fixtures/{arm}.json")))
        .unwrap();
    let fx: Value = serde_json::from_str(&text).unwrap();
    for k in [0, 57, 199] {
        let s = &fx["states"][k];
        let (q, qd, qdd) = (csv(&s["q"]), csv(&s["qd"]), csv(&s["qdd"]));
        let urdf = fx["urdf"].as_str().unwrap();
        let tip = fx["tip"].as_str().unwrap();
        let mut args = vec![
            "--urdf", urdf, "--tip", tip, "--q", &q, "--qd", &qd, "--qdd", &qdd, "--json",
        ];
        args.extend_from_slice(extra);
        let out = armctl(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let ours: Value = serde_json::from_slice(&out.stdout).unwrap();
        assert_eq!(ours["dof"], fx["nv"]);
        assert_eq!(ours["joints"], fx["joints"]);
        for (o, t) in [
            ("M", "M"),
            ("tau", "tau"),
            ("g", "g"),
            ("C_qd", "cqd"),
            ("Y", "Y"),
        ] {
            let e = rel(&flat(&ours[o]), &flat(&s[t]));
            assert!(
                e < 1e-10,
                "{arm} state {k}: {o} differs from Pinocchio by {e:.2e}"
            );
        }
        assert!(
            rel(&flat(&ours["pi"]), &flat(&fx["pi"])) < 1e-10,
            "{arm}: pi"
        );
        // q̈ = ABA(q, q̇, RNEA(q, q̇, q̈)) = q̈
        assert!(rel(&flat(&ours["qdd_aba"]), &flat(&s["qdd"])) < 1e-9);
    }
}

#[test]
fn xarm7_output_matches_pinocchio_fixtures() {
    check_fixture("xarm7", &[]);
}

#[test]
fn paper_arm_with_payload_and_armature_matches_pinocchio_fixtures() {
    check_fixture("paper", &["--payload", "2", "--armature", "0.625,0.625"]);
}

#[test]
fn panda_prints_text_with_every_quantity() {
    let out = armctl(&[
        "--urdf",
        "robots/panda.urdf",
        "--q",
        "0.1,-0.4,0.2,-2.0,0.3,1.6,0.5",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    for want in [
        "7 dof",
        "panda_joint7",
        "M = crba(q)",
        "C qd",
        "tau = rnea",
        "qdd = aba",
        "Y(q, qd, qdd)",
        "pi (",
    ] {
        assert!(text.contains(want), "no {want:?} in:\n{text}");
    }
}

#[test]
fn bad_values_are_refused_naming_them() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["--urdf", "robots/panda.urdf", "--q", "0,0,0"],
            "--q has 3 values, the model has 7 joints",
        ),
        (
            &["--urdf", "robots/panda.urdf", "--q", "0,0,0,0,0,0,nan"],
            "--q: value 7 (panda_joint7) = NaN is not finite",
        ),
        (
            &[
                "--urdf",
                "robots/panda.urdf",
                "--q",
                "0,0,0,0,0,0,0",
                "--payload",
                "-1",
            ],
            "--payload -1",
        ),
        (
            &["--urdf", "robots/nope.urdf", "--q", "0"],
            "robots/nope.urdf",
        ),
        (
            &[
                "--urdf",
                "robots/panda.urdf",
                "--tip",
                "gripper",
                "--q",
                "0",
            ],
            "tip link 'gripper' is not in the URDF",
        ),
    ];
    for (args, want) in cases {
        let out = armctl(args);
        assert!(!out.status.success(), "{args:?} accepted");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(want), "{args:?}: {err}");
    }
}
