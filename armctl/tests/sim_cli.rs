//! `armctl sim`: any arm in-process, as a user runs it. The Done-means run of
//! issue 27 in-process: Panda and UR5 under ct-exact for 5 s, each joint's I
//! within 2 % of its closed form, the summary JSON with the fields the issue
//! names; and bad input refused naming it.

use std::process::Command;

use serde_json::Value;

fn armctl(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_armctl"))
        .args(args)
        .current_dir(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(".."))
        .output()
        .unwrap()
}

#[test]
fn ct_exact_on_panda_and_ur5_for_5_s_gives_the_closed_form_and_a_full_summary() {
    let dir = std::env::temp_dir().join(format!("armctl-sim-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (robot, dof) in [("panda", 7), ("ur5", 6)] {
        let json = dir.join(format!("{robot}.json"));
        let out = armctl(&[
            "sim",
            "--robot",
            robot,
            "--controller",
            "ct-exact",
            "--duration",
            "5",
            "--summary-json",
            json.to_str().unwrap(),
        ]);
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "{robot}: {stdout}\n{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(stdout.contains("clean: no saturation"), "{stdout}");
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        assert_eq!(s["robot"], robot);
        assert_eq!(s["dof"], dof);
        assert_eq!(s["ticks"], 5000);
        for key in [
            "i",
            "residual",
            "kp",
            "kv",
            "q_d0",
            "q0",
            "qd_d0",
            "qd0",
            "i_closed_form",
        ] {
            assert_eq!(
                s[key].as_array().map(Vec::len),
                Some(dof),
                "{robot}: {key} in {s}"
            );
        }
        for j in 0..dof {
            let (i, cf) = (
                s["i"][j].as_f64().unwrap(),
                s["i_closed_form"][j].as_f64().unwrap(),
            );
            assert!(
                (i / cf - 1.0).abs() < 0.02,
                "{robot} joint {j}: I {i:.4e} vs closed form {cf:.4e}"
            );
        }
        assert_eq!(s["clean"], true);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_robot_law_and_values_are_refused_naming_them() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["sim", "--robot", "kuka"],
            "--robot \"kuka\": not a shipped arm",
        ),
        (&["sim", "--robot", "paper"], "scripts/launch.sh"),
        (
            &["sim", "--robot", "panda", "--controller", "nn-feedback"],
            "\"nn-feedback\" is not available for an n-joint arm",
        ),
        (
            &["sim", "--robot", "ur5", "--set", "kp=[1.0]"],
            "1 values for 6 joints",
        ),
        (
            &["sim", "--robot", "panda", "--payload", "-2"],
            "--payload -2",
        ),
    ];
    for (args, want) in cases {
        let out = armctl(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} succeeded");
        assert!(err.contains(want), "{args:?}: {err}");
    }
}
