//! A hostile or foreign peer on the bus: raw bytes (not our Rust types) written
//! into every service of a live system by the `hostile-peer` tool.

use std::time::{Duration, Instant};

use system_tests::*;

const T: Duration = Duration::from_secs(90);

/// `hostile-peer request` against `ns`: (exit ok, output).
fn raw_request(ns: &str, args: &[&str]) -> (bool, String) {
    let mut a = vec!["request", "--namespace", ns];
    a.extend_from_slice(args);
    let (st, out) = run_to_end("hostile-peer", &a, T);
    (st.success(), out)
}

#[test]
fn a_raw_request_of_kind_99_and_malformed_text_get_rejections_naming_them_and_the_daemon_keeps_running(
) {
    let mut sys = Run::new("hpkind", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));

    // The reported crash: kind = 99 from a client that is not ours.
    let (ok, out) = raw_request(&ns, &["--kind", "99"]);
    assert!(ok, "no reply to kind 99: {out}");
    assert!(
        out.contains("ok=0") && out.contains("unknown request kind 99"),
        "{out}"
    );
    // Invalid UTF-8 overrides on a swap: refused, not a swap with no overrides.
    let (ok, out) = raw_request(
        &ns,
        &[
            "--kind",
            "1",
            "--law",
            "nn-feedforward",
            "--text-hex",
            "ff6574613d302e31",
        ],
    );
    assert!(ok, "{out}");
    assert!(
        out.contains("ok=0") && out.contains("not valid UTF-8"),
        "{out}"
    );
    // text_len far beyond the buffer, and a law name that is not ASCII.
    let (ok, out) = raw_request(
        &ns,
        &["--kind", "1", "--law", "pd", "--text-len", "1000000000"],
    );
    assert!(
        ok && out.contains("ok=0") && out.contains("text_len 1000000000"),
        "{out}"
    );
    let (ok, out) = raw_request(&ns, &["--kind", "1", "--law", "pd\u{e9}"]);
    assert!(
        ok && out.contains("ok=0") && out.contains("law name"),
        "{out}"
    );
    // A well-formed raw request is still served.
    let (ok, out) = raw_request(&ns, &["--kind", "3"]);
    assert!(ok && out.contains("ok=1"), "{out}");

    // Alive, still running the law it had, nothing swapped; every rejection
    // counted by cause.
    assert!(
        sys.ctrl.alive(),
        "the daemon died; log:\n{}",
        sys.ctrl.log_text()
    );
    let s = status(&ns);
    assert_eq!(s["controller"], "ct-nominal", "{s}");
    assert_eq!(s["swaps"].as_array().map(Vec::len), Some(0), "{s}");
    let by = &s["rejected_requests_by_cause"];
    assert_eq!(by["unknown_kind"], 1, "{s}");
    assert_eq!(by["text_not_utf8"], 1, "{s}");
    assert_eq!(by["text_too_long"], 1, "{s}");
    assert_eq!(by["bad_law_name"], 1, "{s}");
    drop(sys);
}

/// Messages per service: `HOSTILE_PEER_COUNT` (CI default 2000; the long run
/// uses 10000 or more).
fn fuzz_count() -> u64 {
    std::env::var("HOSTILE_PEER_COUNT")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(2000)
}

#[test]
fn fuzzing_every_service_with_raw_bytes_leaves_all_three_alive_tracking_and_every_rejection_counted(
) {
    let count = fuzz_count();
    let seed: u64 = std::env::var("HOSTILE_PEER_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(1);
    let mut sys = Run::new("hpfuzz", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let deadline = Instant::now() + Duration::from_secs(20);
    while tick_of(&ns) < 1000 {
        assert!(
            Instant::now() < deadline,
            "the system did not start ticking"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let rec = Recorder::start(&ns);
    let (st, out) = run_to_end(
        "hostile-peer",
        &[
            "fuzz",
            "--namespace",
            &ns,
            "--count",
            &count.to_string(),
            "--seed",
            &seed.to_string(),
        ],
        Duration::from_secs(60 + count / 50),
    );
    assert!(st.success(), "{out}");
    let sent: serde_json::Value = serde_json::from_str(out.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("{e}: {out}"));
    eprintln!("hostile-peer: {sent}");
    for svc in ["JointState", "Setpoint", "Torque", "Control"] {
        assert_eq!(sent[svc]["sent"], count, "{svc}: {sent}");
    }
    // Every request got an answer, and no fuzzed request was a valid command
    // (the generator never builds a known law with well-formed overrides, and
    // the few it could accept are no-ops: status, list, reset, set with none).
    assert_eq!(sent["Control"]["no_reply"], 0, "{sent}");
    assert!(sent["Control"]["reasons"]["unknown request kind"].as_u64() > Some(0));
    assert!(sent["Control"]["reasons"]["text not UTF-8"].as_u64() > Some(0));
    let s = status(&ns);
    let (_, tele) = rec.finish();
    assert!(s["safe_state"].is_null(), "a safe state latched: {s}");
    // The arm stays within its normal tracking bound (ct-nominal on the
    // paper's trajectory stays below 0.1 / 0.15 rad).
    let max_e = tele.iter().fold([0.0f64; 2], |m, r| {
        [m[0].max(r.e[0].abs()), m[1].max(r.e[1].abs())]
    });
    assert!(
        tele.len() > 1000 && max_e[0] < 0.1 && max_e[1] < 0.15,
        "{} records, max |e| {max_e:?}",
        tele.len()
    );
    // All three alive, then stopped cleanly, with the rejections by cause.
    for p in [&mut sys.plant, &mut sys.ctrl, &mut sys.traj] {
        assert!(p.alive(), "{} died; log:\n{}", p.name, p.log_text());
    }
    let by_cause = s["rejected_requests_by_cause"].clone();
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    stop_ok(&mut sys.plant, Duration::from_secs(10));
    stop_ok(&mut sys.traj, Duration::from_secs(10));
    let c = sys.controller_summary();
    let p = sys.json("plant.json");
    eprintln!(
        "daemon: rejected {} (states {}, setpoints {}), requests by cause {by_cause}; plant: rejected {} ({})",
        c["rejected"], c["rejected_states"], c["rejected_setpoints"], p["rejected_messages"],
        p["rejected"]
    );
    // Nothing from the foreign publisher was followed.
    assert_eq!(c["takeovers"].as_array().map(Vec::len), Some(0), "{c}");
    // Each foreign setpoint is read (the queue holds SETPOINT_BUFFER); each foreign state
    // is read unless a newer one overwrote it in the latest-value queue.
    let sp = c["rejected_setpoints"]["other_stream"].as_u64().unwrap();
    let stt = c["rejected_states"]["other_stream"].as_u64().unwrap();
    assert_eq!(sp, count, "{c}");
    assert!(stt >= count / 2 && stt <= count, "{c}");
    let req_total: u64 = by_cause
        .as_object()
        .unwrap()
        .values()
        .map(|v| v.as_u64().unwrap())
        .sum();
    assert_eq!(
        req_total,
        sent["Control"]["rejected"].as_u64().unwrap(),
        "{by_cause} {sent}"
    );
    assert!(p["rejected_messages"].as_u64().unwrap() > 0, "{p}");
}

#[test]
fn after_sigkill_of_the_daemon_during_a_request_cleanup_finds_nothing_and_a_new_daemon_starts() {
    let ex = exclusive();
    // A daemon alone: a reset waits for the loop's next tick, which never comes
    // without a plant, so the request is in flight when the daemon is killed.
    let ns = namespace("hpcrash");
    let dir = Scratch::new("hpcrash");
    let args = |log: &str| -> (Vec<String>, std::path::PathBuf) {
        (
            vec![
                "--namespace".into(),
                ns.clone(),
                "--status-interval".into(),
                "0".into(),
            ],
            dir.path(log),
        )
    };
    let (a, log) = args("ctrl1.log");
    let mut ctrl = Proc::spawn("controller-daemon", &a, log);
    wait_for_daemon(&ns, Duration::from_secs(10));
    let mut req = Proc::spawn(
        "armctl",
        &[
            "reset".to_string(),
            "--namespace".into(),
            ns.clone(),
            "--timeout".into(),
            "60".into(),
        ],
        dir.path("armctl.log"),
    );
    std::thread::sleep(Duration::from_millis(500));
    assert!(
        req.alive(),
        "the reset was answered without a tick: {}",
        req.log_text()
    );
    let ctrl_pid = ctrl.pid() as u32;
    kill9(&mut ctrl);
    // The client notices the death instead of keeping the service open for
    // its whole timeout, and removes what the daemon left (nothing else of
    // this binary runs meanwhile).
    let st = req.wait_ok(Duration::from_secs(10));
    assert_eq!(st.code(), Some(2), "{}", req.log_text());
    assert!(req.log_text().contains("went away"), "{}", req.log_text());
    ex.assert_no_node_of(&[ctrl_pid], "after armctl noticed the daemon's death");
    // So `armctl cleanup` finds nothing to remove: exit 0, 0 removed.
    let (code, out, err) = armctl(&["cleanup", "--namespace", &ns, "--json"]);
    assert_eq!(code, 0, "cleanup: {out} {err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(
        (j["removed"].as_u64(), j["failed"].as_u64()),
        (Some(0), Some(0)),
        "{j}"
    );
    assert!(err.contains("no dead node to remove"), "{err}");
    ex.assert_nothing_left("after armctl cleanup");
    // A new daemon starts in the namespace without manual steps.
    let (a, log) = args("ctrl2.log");
    let mut ctrl2 = Proc::spawn("controller-daemon", &a, log);
    wait_for_daemon(&ns, Duration::from_secs(10));
    assert_eq!(status(&ns)["controller"], "ct-nominal");
    // A crash with no client to notice it leaves the daemon's node and its
    // services, until `armctl cleanup` removes them: exit 3, the count.
    let pid2 = ctrl2.pid() as u32;
    kill9(&mut ctrl2);
    ex.assert_node_of(pid2, "after the second daemon's SIGKILL");
    // The daemon has two nodes (the control loop's and the supervisor's):
    // count them in the root, as cleanup will find them.
    let dead = ex
        .leftovers()
        .nodes
        .iter()
        .filter(|n| n.pid == pid2)
        .count() as u64;
    let left = ipc_types::services_left(&ipc_types::Namespace::new(&ns).unwrap());
    assert!(!left.is_empty(), "the crash left no service");
    let (code, out, err) = armctl(&["cleanup", "--namespace", &ns, "--json"]);
    assert_eq!(code, 3, "cleanup after a crash: {out} {err}");
    let j: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(
        (j["removed"].as_u64(), j["failed"].as_u64()),
        (Some(dead), Some(0)),
        "{j}"
    );
    assert_eq!(j["services_left"].as_array().map(Vec::len), Some(0), "{j}");
    assert!(
        err.contains(&format!("removed {dead} dead node(s), 0 failed")),
        "{err}"
    );
    ex.assert_nothing_left("after armctl cleanup removed the crashed daemon");
    // and once more: nothing to remove
    let (code, out, err) = armctl(&["cleanup", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
}

#[test]
fn when_every_client_slot_is_taken_armctl_says_busy_and_works_once_one_frees() {
    let sys = Run::new("hpbusy", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    // A peer holding every client slot of the control service.
    let node = ipc_types::create_node("slot-hog").unwrap();
    let svc = ipc_types::control_service(&node, &ipc_types::Namespace::new(&ns).unwrap()).unwrap();
    let mut held = Vec::new();
    while let Ok(c) = svc.client_builder().create() {
        held.push(c);
        assert!(held.len() <= 64, "no client limit");
    }
    assert!(!held.is_empty());
    let (code, out, err) = armctl(&["status", "--namespace", &ns, "--timeout", "0.5"]);
    assert_eq!(code, 1, "busy is a refusal, not 'no daemon': {out} {err}");
    assert!(out.contains("busy") || err.contains("busy"), "{out} {err}");
    held.pop();
    let (code, out, err) = armctl(&["status", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{out} {err}");
    drop(held);
    drop(sys);
}
