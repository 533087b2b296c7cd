//! Nothing is lost without a word: outputs that cannot be written fail the
//! run by name, and records the daemon's reporter never got are shown in
//! every view of the run.

use std::time::Duration;

use system_tests::*;

const T: Duration = Duration::from_secs(60);

/// A lockstep system with `ctrl_extra` for the daemon and `plant_summary` as
/// the plant's summary path; returns (statuses, controller log, plant log).
fn lockstep_run(
    test: &str,
    ctrl_extra: &[&str],
    plant_summary: &str,
) -> (Scratch, Vec<(String, bool)>, String, String) {
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let c = common_args(&ns, "lockstep", 0.5, None);
    let ctrl_summary = dir.path("ctrl.json").display().to_string();
    let mut traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    let mut ce = with_args(
        &c,
        &["--status-interval", "0", "--summary-json", &ctrl_summary],
    );
    ce.extend(ctrl_extra.iter().map(|s| s.to_string()));
    let mut ctrl = Proc::spawn("controller-daemon", &ce, dir.path("ctrl.log"));
    let mut plant = Proc::spawn(
        "plant-sim",
        &with_args(&c, &["--summary-json", plant_summary]),
        dir.path("plant.log"),
    );
    let mut st = Vec::new();
    for p in [&mut plant, &mut ctrl, &mut traj] {
        let s = p.wait_ok(T);
        st.push((p.name.clone(), s.success()));
    }
    let (cl, pl) = (ctrl.log_text(), plant.log_text());
    (dir, st, cl, pl)
}

fn ok_of(st: &[(String, bool)], name: &str) -> bool {
    st.iter().find(|(n, _)| n == name).unwrap().1
}

#[test]
fn a_series_csv_on_a_full_disk_fails_the_run_and_names_the_file() {
    let (dir, st, log, _) = lockstep_run(
        "fullcsv",
        &["--series-csv", "/dev/full"],
        &std::env::temp_dir()
            .join(format!("fullcsv-plant-{}.json", std::process::id()))
            .display()
            .to_string(),
    );
    assert!(
        !ok_of(&st, "controller-daemon"),
        "exit 0 after losing output: {log}"
    );
    assert!(
        log.contains("/dev/full") && log.contains("No space left"),
        "{log}"
    );
    let s = read_json(&dir.path("ctrl.json"));
    let failed = s["outputs_failed"].as_array().unwrap();
    assert_eq!(failed.len(), 1, "{s}");
    assert_eq!(failed[0]["path"], "/dev/full");
    assert!(failed[0]["at_tick"].as_u64().is_some(), "{s}");
    // the control itself was not affected
    assert_eq!(s["ticks"], 500, "{s}");
    assert!(std::fs::metadata("/dev/full")
        .unwrap()
        .file_type()
        .is_char_device_like());
}

trait CharDev {
    fn is_char_device_like(&self) -> bool;
}
impl CharDev for std::fs::FileType {
    fn is_char_device_like(&self) -> bool {
        use std::os::unix::fs::FileTypeExt;
        self.is_char_device()
    }
}

#[test]
fn a_summary_on_a_full_disk_fails_the_process_and_leaves_the_device_alone() {
    let (_dir, st, _, plant_log) = lockstep_run("fullsum", &[], "/dev/full");
    assert!(
        !ok_of(&st, "plant-sim"),
        "plant exit 0 without its summary: {plant_log}"
    );
    assert!(
        plant_log.contains("cannot write /dev/full") && plant_log.contains("No space left"),
        "{plant_log}"
    );
    assert!(
        std::fs::metadata("/dev/full")
            .unwrap()
            .file_type()
            .is_char_device_like(),
        "/dev/full was replaced"
    );
}

#[test]
fn the_paper_table_refuses_an_output_directory_it_cannot_create_by_name() {
    let (st, out) = run_to_end(
        "paper-table",
        &["--out-dir", "/dev/full/table", "--horizons", "1"],
        T,
    );
    assert!(!st.success(), "{out}");
    assert!(out.contains("/dev/full/table"), "{out}");
}

#[test]
fn dropped_records_show_in_the_status_line_armctl_stats_and_the_summary() {
    let test = "drops";
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let start = rt_timing::now_ns() + 500_000_000;
    let c = common_args(&ns, "realtime", 4.0, Some(start));
    let ctrl_summary = dir.path("ctrl.json").display().to_string();
    let mut traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    // A supervisor that sleeps 100 ms a round behind a 64-record channel
    // cannot keep up with 1000 records a second.
    let mut ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(
            &c,
            &[
                "--status-interval",
                "1",
                "--test-report-capacity",
                "64",
                "--test-supervisor-stall-ms",
                "100",
                "--summary-json",
                &ctrl_summary,
            ],
        ),
        dir.path("ctrl.log"),
    );
    let mut plant = Proc::spawn("plant-sim", &c, dir.path("plant.log"));
    wait_for("a status line with dropped records", T, || {
        ctrl.log_text().contains("DROPPED RECORDS=")
    });
    let (code, out, err) = armctl(&["stats", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(out.contains("DROPPED RECORDS"), "armctl stats: {out}");
    let (code, out, err) = armctl(&["stats", "--json", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{out} {err}");
    let v: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert!(v["dropped_records"].as_u64().unwrap() > 0, "{v}");
    for p in [&mut plant, &mut ctrl, &mut traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
    let s = read_json(&dir.path("ctrl.json"));
    assert!(s["dropped_records"].as_u64().unwrap() > 100, "{s}");
}

#[test]
fn a_lockstep_run_behind_a_stalled_supervisor_loses_no_telemetry() {
    // The telemetry is published by the supervisor thread from the loop's
    // records. A supervisor that sleeps 20 ms a round behind a 64-record
    // channel cannot keep up with a lockstep loop; the loop then waits for
    // room (lockstep has no deadline), so every tick still reaches the topic.
    let test = "lockstall";
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let rec = Recorder::start(&ns);
    let c = common_args(&ns, "lockstep", 1.0, None);
    let ctrl_summary = dir.path("ctrl.json").display().to_string();
    let mut traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    let mut ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(
            &c,
            &[
                "--status-interval",
                "0",
                "--test-report-capacity",
                "64",
                "--test-supervisor-stall-ms",
                "20",
                "--summary-json",
                &ctrl_summary,
            ],
        ),
        dir.path("ctrl.log"),
    );
    let mut plant = Proc::spawn("plant-sim", &c, dir.path("plant.log"));
    for p in [&mut plant, &mut ctrl, &mut traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
    let (_, tele) = rec.finish();
    let s = read_json(&dir.path("ctrl.json"));
    assert_eq!(s["dropped_records"], 0, "{s}");
    let ticks = s["ticks"].as_u64().unwrap();
    assert_eq!(tele.len() as u64, ticks, "telemetry samples vs ticks: {s}");
    let gaps = tele
        .windows(2)
        .filter(|w| w[1].tick != w[0].tick + 1)
        .count();
    assert_eq!(gaps, 0, "telemetry out of order or with gaps");
}

/// A run that lost output fails all the way up: the daemon, `armctl
/// summary` (which the launcher runs, and which says OUTPUT LOST), and the
/// launcher's own exit status; the merged summary lists the output.
#[test]
fn a_lost_output_fails_armctl_summary_and_the_launcher() {
    let test = "lostlaunch";
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let merged = dir.path("merged.json");
    let mut l = Proc::program(
        &bin("arm-launch"),
        &[
            "--mode",
            "lockstep",
            "--duration",
            "0.5",
            "--namespace",
            &ns,
            "--out-dir",
            dir.path("run").to_str().unwrap(),
            "--summary-json",
            merged.to_str().unwrap(),
            "--",
            "--series-csv",
            "/dev/full",
        ],
        dir.path("launch.log"),
    );
    let st = l.wait_ok(T);
    let log = l.log_text();
    assert!(
        !st.success(),
        "the launcher exited 0 after losing output:\n{log}"
    );
    assert!(
        log.contains("OUTPUT LOST") && log.contains("/dev/full"),
        "{log}"
    );
    let m = read_json(&merged);
    assert_eq!(m["outputs_failed"][0]["path"], "/dev/full", "{m}");
    // armctl summary alone says the same with its exit status
    let ctrl = dir.path("run/controller.json");
    let (code, out, err) = armctl(&["summary", "--controller", ctrl.to_str().unwrap()]);
    assert_eq!(
        code, 1,
        "armctl summary of a run that lost output: {out} {err}"
    );
    assert!(out.contains("OUTPUT LOST"), "{out}");
}

/// Input messages the daemon rejects show in every view, counted as the
/// rogue sent them: the status line, `armctl stats` and `armctl status`,
/// the summary. (Unpublished samples cannot be provoked for real: iceoryx2
/// sizes each publisher's memory for all its subscribers; their rendering
/// is covered by the status line's and armctl's unit tests.)
#[test]
fn rejected_inputs_show_in_the_status_line_armctl_stats_status_and_the_summary() {
    let test = "rejectviews";
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let start = rt_timing::now_ns() + 500_000_000;
    let c = common_args(&ns, "realtime", 0.0, Some(start));
    let ctrl_summary = dir.path("ctrl.json").display().to_string();
    let mut traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    let mut ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(
            &c,
            &["--status-interval", "1", "--summary-json", &ctrl_summary],
        ),
        dir.path("ctrl.log"),
    );
    let mut plant = Proc::spawn("plant-sim", &c, dir.path("plant.log"));
    wait_for_daemon(&ns, T);
    wait_for("200 ticks", T, || tick_of(&ns) > 200);
    // a second setpoint stream: every message of it is another stream's
    let (st, out) = run_to_end(
        "fault-inject",
        &[
            "--namespace",
            &ns,
            "--topic",
            "setpoint",
            "--fault",
            "valid",
            "--rate-hz",
            "200",
            "--duration",
            "0.5",
        ],
        T,
    );
    assert!(st.success(), "{out}");
    let sent: u64 = out
        .split("sent ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{out}"));
    let line = format!(" rejected={sent}");
    wait_for("the status line with the count", T, || {
        ctrl.log_text().contains(&line)
    });
    // the stats topic is published once a second
    let want = format!("rejected input messages {sent}");
    let mut last = String::new();
    wait_for("armctl stats with the count", T, || {
        let (code, out, err) = armctl(&["stats", "--namespace", &ns, "--timeout", "5"]);
        assert_eq!(code, 0, "{out} {err}");
        last = out;
        last.contains(&want)
    });
    assert_eq!(status(&ns)["rejected_messages"], sent);
    stop_ok(&mut ctrl, T);
    stop_ok(&mut plant, T);
    stop_ok(&mut traj, T);
    let s = read_json(&dir.path("ctrl.json"));
    assert_eq!(s["rejected_messages"], sent, "{s}");
    assert_eq!(s["rejected_setpoints"]["other_stream"], sent, "{s}");
}
