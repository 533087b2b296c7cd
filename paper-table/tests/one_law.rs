//! The table tool end to end on one law at T = 1 s: it starts the real three
//! processes (in a namespace unique to its pid), and the JSON row, the series CSV
//! and the PNG plots must come out. Run after `cargo build --release --workspace
//! --bins` (scripts/test.sh does this): the binaries are looked up next to this
//! test's executable (target/<profile>/deps/..).

use std::path::{Path, PathBuf};
use std::time::Duration;

use launcher::{Child, ChildSpec};

fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().unwrap();
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps")
        .to_path_buf()
}

/// Starts `paper-table ARGS` (stdout and stderr into `log`) as a
/// `launcher::Child`: it dies with this test and is stopped if the test
/// fails first. Waits at most 120 s (then SIGTERM, after which the tool
/// stops its children and cleans its namespace, then SIGKILL); returns its
/// exit code and the log.
fn run_paper_table(args: &[std::ffi::OsString], log: &Path) -> (i32, String) {
    let spec = ChildSpec::new_tool(bin_dir().join("paper-table"))
        .args(args)
        .log(log);
    let mut child = Child::spawn(spec).expect("spawn paper-table");
    let exit = child.wait_timeout(Duration::from_secs(120));
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let exit = exit.unwrap_or_else(|| {
        child.stop(Duration::from_secs(8));
        panic!("paper-table did not finish in 120 s; output:\n{text}")
    });
    (exit.code(), text)
}

fn os(args: &[&str]) -> Vec<std::ffi::OsString> {
    args.iter().map(Into::into).collect()
}

#[test]
fn table_tool_runs_one_law_through_the_three_processes_and_writes_json_csv_and_png() {
    let bins = bin_dir();
    for b in [
        "paper-table",
        "trajectory-gen",
        "controller-daemon",
        "plant-sim",
        "armctl",
    ] {
        assert!(
            bins.join(b).is_file(),
            "{} missing: run `cargo build --release --workspace --bins` first (scripts/test.sh)",
            bins.join(b).display()
        );
    }
    let dir = std::env::temp_dir().join(format!("paper-table-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let json = dir.join("rows.json");
    let mut args = os(&[
        "--controllers",
        "ct-exact",
        "--horizons",
        "1",
        "--jobs",
        "1",
        "--timeout",
        "60",
    ]);
    args.extend([
        "--bin-dir".into(),
        bins.clone().into(),
        "--out-dir".into(),
        dir.join("out").into(),
        "--json".into(),
        json.clone().into(),
    ]);
    let (code, text) = run_paper_table(&args, &dir.join("paper-table.log"));
    assert_eq!(code, 0, "paper-table exited with {code}; output:\n{text}");

    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let rows = v["rows"].as_array().expect("rows");
    assert_eq!(rows.len(), 1, "{v}");
    let r = &rows[0];
    assert_eq!(r["controller"], "ct-exact");
    assert_eq!(r["T"].as_f64(), Some(1.0));
    for k in [
        "i1",
        "i2",
        "residual_i1",
        "residual_i2",
        "max_abs_e1",
        "max_abs_e2",
        "rms_tau1",
        "rms_tau2",
    ] {
        let x = r[k].as_f64().unwrap_or(f64::NAN);
        assert!(x.is_finite() && x > 0.0, "{k} = {x} in {r}");
    }
    assert!(r["theta_hat"].is_null(), "ct-exact has no θ̂: {r}");
    // a clean row: no alarms, no fallback
    assert_eq!(r["clean"], true, "{r}");
    assert_eq!(r["alarms"].as_array().map(|a| a.len()), Some(0), "{r}");
    assert!(r["fallback_tick"].is_null(), "{r}");
    // exact computed torque in lockstep is the closed form of its error dynamics
    let cf = &v["closed_form_ct_exact"][0];
    for k in ["i1", "i2"] {
        let (got, want) = (r[k].as_f64().unwrap(), cf[k].as_f64().unwrap());
        assert!(
            (got / want - 1.0).abs() < 0.05,
            "{k}: {got} vs closed form {want}"
        );
    }
    assert!(
        text.contains("ct-exact") && text.contains("paper I1"),
        "table not printed:\n{text}"
    );

    let out = dir.join("out");
    let csv = std::fs::read_to_string(out.join("series/ct-exact-T1.csv")).unwrap();
    assert!(csv.starts_with("t,e1,e2,tau1,tau2,law"));
    assert_eq!(
        csv.lines().count(),
        1001,
        "one line per tick plus the header"
    );
    for png in ["plots/errors-ct-exact-T1.png", "plots/criterion-T1.png"] {
        let bytes = std::fs::read(out.join(png)).unwrap_or_else(|e| panic!("{png}: {e}"));
        assert!(
            bytes.len() > 1000 && bytes.starts_with(b"\x89PNG"),
            "{png} is not a PNG"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A law that fails is replaced by the fallback; its row must say so
/// everywhere: exit text, `alarms`, `fallback_tick`, `clean = false`; and
/// `--strict` exits 2.
#[test]
fn a_row_whose_law_fell_back_says_so_and_strict_exits_non_zero() {
    let bins = bin_dir();
    assert!(
        bins.join("paper-table").is_file(),
        "build the binaries first"
    );
    let dir = std::env::temp_dir().join(format!("paper-table-strict-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let cfg = dir.join("nan.toml");
    std::fs::write(
        &cfg,
        "base = \"canonical\"\n[laws.fault-injector]\nmode = \"nan\"\nafter_s = 0.2\n",
    )
    .unwrap();
    let json = dir.join("rows.json");
    let mut args = os(&[
        "--controllers",
        "fault-injector",
        "--horizons",
        "1",
        "--jobs",
        "1",
        "--timeout",
        "60",
        "--strict",
        "--no-plots",
    ]);
    args.extend([
        "--config".into(),
        cfg.clone().into(),
        "--bin-dir".into(),
        bins.clone().into(),
        "--out-dir".into(),
        dir.join("out").into(),
        "--json".into(),
        json.clone().into(),
    ]);
    let (code, text) = run_paper_table(&args, &dir.join("paper-table.log"));
    assert_eq!(code, 2, "--strict must exit 2; output:\n{text}");
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let r = &v["rows"][0];
    assert_eq!(r["clean"], false, "{r}");
    let tick = r["fallback_tick"].as_u64().unwrap_or_else(|| panic!("{r}"));
    assert!((195..=205).contains(&tick), "{r}");
    assert_eq!(r["alarms"][0]["law"], "fault-injector", "{r}");
    assert_eq!(r["alarms"][0]["fallback"], "pd", "{r}");
    let exit = r["exit"].as_str().unwrap();
    assert!(
        exit.contains(&format!("fallback at tick {tick}: ")),
        "{exit}"
    );
    assert!(text.contains("fallback at tick"), "table:\n{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
