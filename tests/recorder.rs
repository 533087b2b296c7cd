//! The recorder through the real processes: a lockstep run recorded from
//! tick 0 inspects to the run's own summary bit for bit, replays
//! bit-identically with the same law, and an open-loop replay of the same
//! law finds no torque difference (another law does); a realtime recording
//! stopped by SIGINT is a complete MCAP file; nothing is lost in a normal
//! run; `armctl record` attached mid-run says that it joined late.
//!
//! Every file is read back with the Rust `mcap` crate (no Python needed).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use recorder::read::{inspect, Recording};
use serde_json::Value;
use system_tests::*;

const SECONDS: f64 = 2.0;
const T: Duration = Duration::from_secs(120);

/// A lockstep run of `law` (with `swaps`), recorded: (scratch, file,
/// controller summary).
fn record_lockstep(
    ex: &Exclusive,
    test: &str,
    law: &str,
    swaps: &[&str],
) -> (Scratch, PathBuf, Value) {
    let dir = Scratch::new(test);
    let ns = namespace(test);
    let path = dir.path("run.mcap");
    let mut b = system_builder(&ns, &dir)
        .mode(launcher::Mode::Lockstep)
        .duration(SECONDS)
        .controller(law)
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .record(&path);
    for s in swaps {
        b = b.swap_at(*s);
    }
    let mut sys = b.spawn().unwrap_or_else(|e| panic!("start: {e}"));
    let outcome = sys.run(
        &launcher::RunOptions {
            deadline: Some(Instant::now() + T),
            ..Default::default()
        },
        &mut |_, _| {},
    );
    assert_eq!(outcome, launcher::Outcome::Finished, "{test}");
    let rexit = sys.recorder_exit().expect("the recorder was stopped");
    assert!(
        rexit.success(),
        "recorder exited with {}: {}",
        rexit.status,
        std::fs::read_to_string(dir.path("recorder.log")).unwrap_or_default()
    );
    ex.assert_nothing_left(&format!("{test}: after the recorded run"));
    let summary = sys.summary(launcher::Process::Controller).unwrap();
    assert_eq!(summary["exit"], "completed", "{summary}");
    (dir, path, summary)
}

fn bits(v: &Value, k: &str) -> u64 {
    f(v, k).to_bits()
}

/// The figures of two controller summaries that must be equal bit for bit.
fn same_figures(a: &Value, b: &Value) -> Vec<String> {
    let mut bad = Vec::new();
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
        if bits(a, k) != bits(b, k) {
            bad.push(format!("{k}: {} vs {}", a[k], b[k]));
        }
    }
    if a["ticks"] != b["ticks"] {
        bad.push(format!("ticks: {} vs {}", a["ticks"], b["ticks"]));
    }
    bad
}

fn lost_total(rec: &Recording) -> u64 {
    rec.metadata("recorder")
        .unwrap()
        .expect("a `recorder` metadata record")["lost_total"]
        .parse()
        .unwrap()
}

/// Reads the whole file with the mcap crate: summary, every message.
fn read_back(path: &Path) -> (mcap::Summary, u64) {
    let bytes = std::fs::read(path).unwrap();
    let summary = mcap::Summary::read(&bytes)
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
        .unwrap_or_else(|| panic!("{}: no summary section", path.display()));
    let mut n = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        m.unwrap_or_else(|e| panic!("{}: message {n}: {e}", path.display()));
        n += 1;
    }
    (summary, n)
}

#[test]
fn inspect_of_a_lockstep_recording_equals_the_run_summary_bit_for_bit() {
    let ex = exclusive();
    let (dir, path, summary) = record_lockstep(&ex, "rec-inspect", "ct-nominal", &["1:pd"]);
    let rec = Recording::open(&path).unwrap();
    let i = inspect(&rec).unwrap();
    // Bit for bit: the errors go through serde_json's round-trip float
    // formatting, and inspect sums e² in tick order as the daemon's metrics do.
    assert_eq!(i.ticks, summary["ticks"].as_u64().unwrap());
    assert_eq!(
        i.i1.to_bits(),
        bits(&summary, "i1"),
        "{} vs {}",
        i.i1,
        summary["i1"]
    );
    assert_eq!(
        i.i2.to_bits(),
        bits(&summary, "i2"),
        "{} vs {}",
        i.i2,
        summary["i2"]
    );
    assert_eq!(i.max_abs_e1.to_bits(), bits(&summary, "max_abs_e1"));
    assert_eq!(i.max_abs_e2.to_bits(), bits(&summary, "max_abs_e2"));
    // The swap, where the summary has it.
    let swaps: Vec<&Value> = i.events.iter().filter(|e| e["kind"] == "swap").collect();
    assert_eq!(swaps.len(), 1, "{:?}", i.events);
    assert_eq!(swaps[0]["tick"], summary["swaps"][0]["tick"]);
    assert_eq!(swaps[0]["from"], "ct-nominal");
    assert_eq!(swaps[0]["to"], "pd");
    // The CLI says the same, and exits 0 only when they agree.
    let (code, out, err) = armctl(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.contains("equal, bit for bit"), "{out}");
    assert!(out.contains("swap ct-nominal -> pd"), "{out}");
    for topic in [
        "/joint_state",
        "/setpoint",
        "/torque",
        "/telemetry",
        "/joint_states",
    ] {
        assert!(out.contains(topic), "{topic} missing: {out}");
    }
    drop(dir);
}

#[test]
fn no_message_is_lost_in_a_normal_run_and_every_topic_is_in_the_file() {
    let ex = exclusive();
    let (_dir, path, summary) = record_lockstep(&ex, "rec-lost", "pd", &[]);
    let (s, n) = read_back(&path);
    let rec = Recording::open(&path).unwrap();
    assert_eq!(lost_total(&rec), 0);
    let i = inspect(&rec).unwrap();
    for (topic, g) in &i.gaps {
        assert_eq!(g.missing, 0, "{topic}: {g:?}");
    }
    let ticks = summary["ticks"].as_u64().unwrap();
    let count = |t: &str| {
        i.channels
            .iter()
            .find(|c| c.topic == t)
            .unwrap_or_else(|| panic!("no channel {t}"))
            .messages
    };
    assert_eq!(count("/telemetry"), ticks);
    assert_eq!(count("/torque"), ticks);
    // The plant's states 0..=ticks (the last one flags the end of the run).
    assert_eq!(count("/joint_state"), ticks + 1);
    assert_eq!(count("/joint_states"), ticks + 1);
    assert!(count("/setpoint") >= ticks);
    assert_eq!(s.stats.unwrap().message_count, n);
    // Our own messages are JSON with a JSON Schema; the joints also
    // foxglove.JointStates in protobuf.
    let ch = |t: &str| i.channels.iter().find(|c| c.topic == t).unwrap().clone();
    assert_eq!(ch("/telemetry").encoding, "json");
    assert_eq!(ch("/telemetry").schema, "arm.LoopTelemetry");
    assert_eq!(ch("/joint_states").encoding, "protobuf");
    assert_eq!(ch("/joint_states").schema, "foxglove.JointStates");
    let run = rec.run().unwrap();
    let params: Value = serde_json::from_str(&run["law_params"]).unwrap();
    assert!(params.is_object(), "{params}");
    for k in ["scenario_toml", "version", "machine", "controller"] {
        assert!(
            run.get(k).is_some_and(|v| !v.is_empty()),
            "run.{k} missing: {run:?}"
        );
    }
    assert_eq!(run["controller"], "pd");
    assert_eq!(run["joined_late"], "false");
}

#[test]
fn replay_with_the_same_law_is_bit_identical_and_another_law_is_compared() {
    let ex = exclusive();
    let test = "rec-replay";
    let (dir, path, summary) = record_lockstep(&ex, test, "adaptive-indirect", &["1:ct-nominal"]);
    let p = path.to_str().unwrap();
    let bin = bin_dir();
    let replay = |law: &str, tag: &str| {
        let out = dir.path(&format!("replay-{tag}.json"));
        let ns = format!("{}-{tag}", namespace(test));
        let (code, o, e) = armctl(&[
            "replay",
            p,
            "--controller",
            law,
            "--summary-json",
            out.to_str().unwrap(),
            "--namespace",
            &ns,
            "--bin-dir",
            bin.to_str().unwrap(),
            "--out-dir",
            dir.path(&format!("replay-{tag}")).to_str().unwrap(),
        ]);
        assert_eq!(code, 0, "replay {law}: {o}{e}");
        ex.assert_nothing_left(&format!("after the replay with {law}"));
        (read_json(&out), o)
    };
    let (same, out) = replay("adaptive-indirect", "same");
    let bad = same_figures(&summary, &same);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
    assert_eq!(same["swaps"][0]["tick"], summary["swaps"][0]["tick"]);
    assert!(out.contains("bit-identical"), "{out}");
    let (other, out) = replay("pd", "other");
    assert_eq!(other["controller"], "pd");
    assert_ne!(bits(&other, "i1"), bits(&summary, "i1"));
    assert!(
        out.contains("recorded (adaptive-indirect)") && out.contains("replay (pd)"),
        "{out}"
    );
    assert!(out.contains(&format!("{:e}", f(&other, "i1"))), "{out}");
}

fn open_loop(path: &Path, law: &str, out: &Path) -> Value {
    let (code, o, e) = armctl(&[
        "replay",
        "--open-loop",
        path.to_str().unwrap(),
        "--controller",
        law,
        "--summary-json",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{o}{e}");
    read_json(out)
}

#[test]
fn open_loop_replay_finds_no_difference_with_the_same_law_and_one_with_another() {
    let ex = exclusive();
    let (dir, path, summary) = record_lockstep(&ex, "rec-open", "ct-nominal", &["1.5:pd"]);
    let ticks = summary["ticks"].as_u64().unwrap();
    let same = open_loop(&path, "ct-nominal", &dir.path("same.json"));
    assert_eq!(same["ticks"].as_u64(), Some(ticks), "{same}");
    assert_eq!(same["differing_ticks"], 0, "{same}");
    assert_eq!(f(&same, "max_abs_diff"), 0.0, "{same}");
    assert_eq!(f(&same, "rms_diff"), 0.0, "{same}");
    assert!(same["first_differing_tick"].is_null(), "{same}");
    let other = open_loop(&path, "ct-exact", &dir.path("other.json"));
    assert!(f(&other, "max_abs_diff") > 0.0, "{other}");
    assert!(f(&other, "rms_diff") > 0.0, "{other}");
    assert_eq!(other["first_differing_tick"], 0, "{other}");
    // After the scheduled swap both runs are pd on the same inputs.
    assert_eq!(other["differing_ticks"].as_u64(), Some(1500), "{other}");
}

#[test]
fn a_realtime_recording_stopped_by_sigint_is_a_complete_mcap_file() {
    let ex = exclusive();
    let test = "rec-sigint";
    let dir = Scratch::new(test);
    let ns = namespace(test);
    let path = dir.path("rt.mcap");
    let out = dir.path("out");
    let mut launch = Proc::program(
        &bin("arm-launch"),
        &[
            "--namespace",
            &ns,
            "--no-probe",
            "--bin-dir",
            bin_dir().to_str().unwrap(),
            "--out-dir",
            out.to_str().unwrap(),
            "--record",
            path.to_str().unwrap(),
        ],
        dir.path("launch.log"),
    );
    // Until the controller has run a second of ticks (bounded).
    wait_for_daemon(&ns, Duration::from_secs(30));
    wait_for("1000 ticks", Duration::from_secs(30), || {
        tick_of(&ns) > 1000
    });
    launch.signal(libc::SIGINT);
    let status = launch.wait_ok(Duration::from_secs(60));
    let text = std::fs::read_to_string(dir.path("launch.log")).unwrap();
    assert!(status.success(), "{status}: {text}");
    assert!(text.contains("recorded"), "{text}");
    let (s, n) = read_back(&path);
    assert!(n > 3000, "only {n} messages");
    let stats = s.stats.unwrap();
    assert_eq!(stats.message_count, n);
    let rec = Recording::open(&path).unwrap();
    // Skipped controller periods (a loaded machine) are gaps, not losses.
    assert_eq!(lost_total(&rec), 0, "{:?}", rec.metadata("recorder"));
    let i = inspect(&rec).unwrap();
    let summary = read_json(&dir.path("out/controller.json"));
    assert_eq!(i.ticks, summary["ticks"].as_u64().unwrap());
    assert_eq!(i.i1.to_bits(), bits(&summary, "i1"));
    assert_eq!(i.i2.to_bits(), bits(&summary, "i2"));
    assert!(
        i.events.iter().any(|e| e["cause"] == "shutdown"),
        "the controlled stop is a safe state: {:?}",
        i.events
    );
    ex.assert_nothing_left("after the launcher's exit");
}

#[test]
fn armctl_record_attached_mid_run_says_it_joined_late() {
    let test = "rec-late";
    let dir = Scratch::new(test);
    let ns = namespace(test);
    // Realtime until this test stops it, once the recorder has the ticks it
    // needs.
    let mut sys = system_builder(&ns, &dir)
        .mode(launcher::Mode::Realtime)
        .duration(0.0)
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .spawn()
        .unwrap();
    wait_for("tick 300", Duration::from_secs(30), || tick_of(&ns) > 300);
    let path = dir.path("late.mcap");
    let errlog = dir.path("record.log");
    let subscribers = || {
        use iceoryx2::prelude::PortFactory;
        let node = probe_node();
        let nsv = ipc_types::Namespace::new(&ns).unwrap();
        let svc = ipc_types::telemetry_service(&node, &nsv).unwrap();
        svc.dynamic_config().number_of_subscribers()
    };
    let before = subscribers();
    let mut rec = Proc::spawn(
        "armctl",
        &["record", "--namespace", &ns, path.to_str().unwrap()].map(String::from),
        errlog.clone(),
    );
    wait_for("the recorder subscribed", Duration::from_secs(30), || {
        subscribers() > before
    });
    let attached = tick_of(&ns);
    wait_for("1200 ticks recorded", Duration::from_secs(60), || {
        tick_of(&ns) > attached + 1200
    });
    let killed = sys.stop();
    assert!(killed.is_empty(), "killed: {killed:?}");
    // It ends by itself once the system is gone (bounded).
    let status = rec.wait_ok(Duration::from_secs(30));
    let err = std::fs::read_to_string(&errlog).unwrap();
    assert!(status.success(), "{err}");
    assert!(err.contains("joined late"), "{err}");
    let r = Recording::open(&path).unwrap();
    assert_eq!(r.run().unwrap()["joined_late"], "true");
    let i = inspect(&r).unwrap();
    let tele = r.telemetry().unwrap();
    let (first, last) = (tele[0].tick, tele[tele.len() - 1].tick);
    assert!(first > 300, "first recorded tick {first}");
    // It recorded the run from where it joined to the end: over 1200 ticks
    // of the loop, without losing what it received (a loaded machine's loop
    // skips periods, which leaves gaps in the tick numbers, not losses).
    let recorder = r.metadata("recorder").unwrap().unwrap();
    let lost: serde_json::Value = serde_json::from_str(&recorder["lost"]).unwrap();
    assert_eq!(lost["/telemetry"], 0, "{recorder:?}");
    assert!(last - first >= 1200, "recorded ticks {first}..{last}");
    assert!(i.ticks > 0, "{} ticks", i.ticks);
    sys.cleanup().unwrap();
}

/// `armctl ARGS --namespace NS`, which must succeed.
fn operator(ns: &str, args: &[&str]) -> String {
    let mut all = args.to_vec();
    all.extend(["--namespace", ns]);
    let (code, out, err) = armctl(&all);
    assert_eq!(code, 0, "armctl {args:?}: {out}{err}");
    out
}

#[test]
fn replay_re_applies_the_operators_swap_set_reset_and_plant_set_at_their_ticks_bit_for_bit() {
    let ex = exclusive();
    let test = "rec-cmds";
    let dir = Scratch::new(test);
    let ns = namespace(test);
    let path = dir.path("run.mcap");
    // A report channel of 4 makes the lockstep loop wait for the supervisor's
    // 5 ms rounds (about 800 ticks a second), so that commands typed during
    // the run land in its middle; the tick each lands at is whatever it is,
    // and the replay must repeat it.
    let mut sys = system_builder(&ns, &dir)
        .mode(launcher::Mode::Lockstep)
        .duration(6.0)
        .controller("ct-nominal")
        .args(
            launcher::Process::Controller,
            ["--status-interval", "0", "--test-report-capacity", "4"],
        )
        .record(&path)
        .spawn()
        .unwrap_or_else(|e| panic!("start: {e}"));
    wait_for_daemon(&ns, T);
    let past = |k: u64| wait_for(&format!("tick {k}"), T, || tick_of(&ns) >= k);
    past(800);
    let swap = operator(&ns, &["swap", "adaptive-indirect"]);
    let swap_tick = tick_of(&ns);
    past(swap_tick + 500);
    operator(&ns, &["set", "omega_f=25.0"]);
    operator(&ns, &["plant", "set", "mp=3.0"]);
    past(tick_of(&ns) + 300);
    operator(&ns, &["reset"]);
    let outcome = sys.run(
        &launcher::RunOptions {
            deadline: Some(Instant::now() + T),
            ..Default::default()
        },
        &mut |_, _| {},
    );
    assert_eq!(outcome, launcher::Outcome::Finished, "{test}");
    ex.assert_nothing_left(&format!("{test}: after the recorded run"));
    let summary = sys.summary(launcher::Process::Controller).unwrap();
    assert_eq!(summary["exit"], "completed", "{summary}");
    let swaps = summary["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2, "the swap and the set: {summary}\n{swap}");
    assert!(
        swaps[1]["tick"].as_u64() < summary["ticks"].as_u64(),
        "{summary}"
    );

    let p = path.to_str().unwrap();
    let bin = bin_dir();
    let replay = |tag: &str, extra: &[&str]| {
        let out = dir.path(&format!("replay-{tag}.json"));
        let ns = format!("{}-{tag}", namespace(test));
        let mut args = vec![
            "replay",
            p,
            "--summary-json",
            out.to_str().unwrap(),
            "--namespace",
            &ns,
            "--bin-dir",
            bin.to_str().unwrap(),
        ];
        let logs = dir.path(&format!("replay-{tag}"));
        args.extend(["--out-dir", logs.to_str().unwrap()]);
        args.extend(extra);
        let (code, o, e) = armctl(&args);
        assert_eq!(code, 0, "replay {tag}: {o}{e}");
        ex.assert_nothing_left(&format!("after the replay {tag}"));
        (read_json(&out), format!("{o}{e}"))
    };
    // Without --controller: the recorded law, every command at its tick.
    let again = dir.path("replay.mcap");
    let (same, out) = replay("recorded", &["--record", again.to_str().unwrap()]);
    let bad = same_figures(&summary, &same);
    assert!(bad.is_empty(), "{}\n{out}", bad.join("\n"));
    assert_eq!(same["controller"], "ct-nominal", "{same}");
    assert_eq!(same["swaps"], summary["swaps"], "{out}");
    assert!(out.contains("4 recorded, 4 re-applied, 0 skipped"), "{out}");
    assert!(
        out.contains("replay vs recording: identical (bit-identical"),
        "{out}"
    );
    // The torques too, tick by tick: the replay's own recording.
    let tau = |p: &Path| -> Vec<(u64, [u64; 2])> {
        Recording::open(p)
            .unwrap()
            .telemetry()
            .unwrap()
            .iter()
            .map(|t| (t.tick, t.tau.map(f64::to_bits)))
            .collect()
    };
    let (a, b) = (tau(&path), tau(&again));
    assert_eq!(a.len(), b.len());
    let first = a.iter().zip(&b).find(|(x, y)| x != y);
    assert!(first.is_none(), "first differing torque: {first:?}");
    // With --commands none: the recorded scenario only, and it says so.
    let (none, out) = replay("none", &["--commands", "none"]);
    assert!(none["swaps"].as_array().unwrap().is_empty(), "{none}");
    assert_ne!(bits(&none, "i1"), bits(&summary, "i1"), "{out}");
    assert!(
        out.contains("replay vs recording: different: 4 recorded commands skipped")
            && out.contains("swap adaptive-indirect (--commands none)")
            && out.contains("plant set mp=3 (--commands none)"),
        "{out}"
    );
}
