//! The plant's fault handling, with the real processes: a killed controller,
//! malformed and rogue torque streams, joint limits, SIGTERM during motion.

use std::time::Duration;

use system_tests::*;

const T: Duration = Duration::from_secs(60);

/// Trajectory, controller and plant of `ns` in realtime until stopped, on a
/// shared tick 0 (`start`).
fn realtime_system(ns: &str, dir: &Scratch, start: u64) -> (Proc, Proc, Proc) {
    let sys = system_builder(ns, dir)
        .start_at_ns(start)
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .spawn()
        .unwrap_or_else(|e| panic!("start the system: {e}"));
    procs_of(sys)
}

fn sleep_until_ns(t: u64) {
    let now = rt_timing::now_ns();
    if t > now {
        std::thread::sleep(Duration::from_nanos(t - now));
    }
}

/// Slack on the detection time past the latch, and how early it may come
/// (see faults_controller.rs); a plant silence longer than STALL_NS is a
/// stall of the plant itself.
const DETECTION_SLACK_NS: u64 = 5_000_000;
const EARLY_NS: u64 = 2_000_000;
const STALL_NS: u64 = 5_000_000;

#[test]
fn when_controller_is_killed_plant_applies_zero_torque_once_the_command_latch_has_passed() {
    let cfg = canonical();
    let latch = (cfg.plant_sim.command_latch_ms * 1e6) as u64;
    // A VM stall of the plant itself can delay its detection; only then (as
    // its joint-state stream shows) is an attempt repeated, at most three times.
    let ex = exclusive();
    for attempt in 0..3 {
        let test = format!("ctrlkill{attempt}");
        let ns = namespace(&test);
        let dir = Scratch::new(&test);
        let start = rt_timing::now_ns() + 500_000_000;
        let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
        let ctrl_pid = ctrl.pid() as u32;
        let plant_pid = plant.pid() as u32;
        let watch = StateWatch::start(&ns);
        let rec = Recorder::start(&ns);
        // 1.2 s of motion, then the crash.
        sleep_until_ns(start + 1_200_000_000);
        let kill_ns = kill9_at(&mut ctrl);
        // The crash left the controller's node (nothing has cleaned yet).
        ex.assert_node_of(ctrl_pid, "after the controller's SIGKILL");
        wait_for("plant enters its safe state", T, || {
            plant.log_text().contains("no fresh torque")
        });
        std::thread::sleep(Duration::from_millis(300));
        // Stopping the watch drops its node, which removes the dead one.
        let polls = watch.finish();
        let (torques, _) = rec.finish();
        ex.assert_no_node_of(&[ctrl_pid], "after a node of the domain was dropped");
        stop_ok(&mut plant, T);
        ex.assert_no_node_of(&[plant_pid], "after the plant's SIGTERM");
        stop_ok(&mut traj, T);
        ex.assert_nothing_left("after the trajectory's SIGTERM");
        let p = read_json(&dir.path("plant.json"));
        let det = p["command_timeout_detections"].as_array().unwrap();
        let d = det
            .iter()
            .find(|d| d["at_ns"].as_u64().unwrap() >= kill_ns)
            .unwrap_or_else(|| panic!("no detection after the kill: {p}"));
        let at = d["at_ns"].as_u64().unwrap();
        let since_kill = at - kill_ns;
        let since_arrival = d["since_arrival_ns"].as_u64().unwrap();
        println!(
            "attempt {attempt}: controller SIGKILLed; plant zero torque at tick {} {:.2} ms after the kill, \
             {:.2} ms after the last command's arrival ({} plant periods; command_latch_ms {}, slack {} ms)",
            d["tick"],
            since_kill as f64 * 1e-6,
            since_arrival as f64 * 1e-6,
            d["periods"],
            cfg.plant_sim.command_latch_ms,
            DETECTION_SLACK_NS as f64 * 1e-6
        );
        let late = since_kill > latch + DETECTION_SLACK_NS;
        let stalls = StateWatch::plant_silences(&polls, STALL_NS, kill_ns, at);
        if late && !stalls.is_empty() && attempt < 2 {
            println!(
                "attempt {attempt}: detection late, and the plant itself published no state for \
                 {:?} ms between the kill and the detection; again",
                stalls
                    .iter()
                    .map(|(a, b)| (b - a) as f64 * 1e-6)
                    .collect::<Vec<_>>()
            );
            continue;
        }
        assert!(
            !late,
            "zero torque {:.2} ms after the kill: later than the latch {} ms + {} ms (plant silences {stalls:?})",
            since_kill as f64 * 1e-6,
            cfg.plant_sim.command_latch_ms,
            DETECTION_SLACK_NS as f64 * 1e-6
        );
        assert!(
            since_arrival + EARLY_NS >= latch,
            "zero torque only {:.2} ms after the last command: before the latch",
            since_arrival as f64 * 1e-6
        );
        // The plant's last command is the last the controller sent before
        // the kill (the test recorded them): the stream was live up to it.
        // How long before the kill that was is the controller's own stall,
        // measured, not bounded here.
        let last_sent = torques
            .iter()
            .filter(|c| c.stamp_ns <= kill_ns)
            .map(|c| c.stamp_ns)
            .max()
            .expect("torques recorded before the kill");
        let arrival = at - since_arrival;
        println!(
            "last command sent {:.2} ms before the kill, accepted {:.3} ms after it was sent",
            (kill_ns - last_sent) as f64 * 1e-6,
            (arrival as f64 - last_sent as f64) * 1e-6
        );
        assert!(
            arrival + EARLY_NS >= last_sent,
            "the plant's last command arrived {:.2} ms before the controller's last one was sent",
            (last_sent - arrival) as f64 * 1e-6
        );
        assert_eq!(p["safe_state"], "command_timeout", "{p}");
        assert!(p["zero_torque_steps"].as_u64().unwrap() >= 200, "{p}");
        assert_eq!(p["exit"], "SIGTERM");
        assert_eq!(p["command_gaps"]["latched"].as_u64().unwrap(), 1, "{p}");
        // Entered once for the kill, logged once.
        let log = plant.log_text();
        let after_kill: Vec<_> = p["safe_state_events"]
            .as_array()
            .unwrap()
            .iter()
            .filter(|e| e["at_ns"].as_u64().unwrap() >= kill_ns)
            .collect();
        assert_eq!(after_kill.len(), 1, "{after_kill:?}");
        assert!(count_lines(&log, "no fresh torque") >= 1, "{log}");
        return;
    }
    unreachable!()
}

#[test]
fn plant_resumes_when_a_new_controller_streams() {
    let ex = exclusive();
    let ns = namespace("ctrlresume");
    let dir = Scratch::new("ctrlresume");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let old_ctrl = ctrl.pid() as u32;
    let plant_pid = plant.pid() as u32;
    sleep_until_ns(start + 1_000_000_000);
    let kill_ns = kill9_at(&mut ctrl);
    ex.assert_node_of(old_ctrl, "after the controller's SIGKILL");
    wait_for("plant enters its safe state", T, || {
        plant.log_text().contains("no fresh torque")
    });
    // The replacement joins the running system on its clock: the launcher
    // starts it again with the same arguments. Its start removes the dead
    // node (no manual step).
    ctrl.restart();
    let new_ctrl = ctrl.pid() as u32;
    let resumes_before = count_lines(&plant.log_text(), "torque resumed");
    wait_for("plant resumes torque", T, || {
        count_lines(&plant.log_text(), "torque resumed") > resumes_before
    });
    ex.assert_no_node_of(&[old_ctrl], "after the new controller started");
    std::thread::sleep(Duration::from_millis(800));
    stop_ok(&mut plant, T);
    ex.assert_no_node_of(&[plant_pid], "after the plant's SIGTERM");
    stop_ok(&mut ctrl, T);
    ex.assert_no_node_of(&[new_ctrl], "after the controller's SIGTERM");
    stop_ok(&mut traj, T);
    ex.assert_nothing_left("after the trajectory's SIGTERM");
    let p = read_json(&dir.path("plant.json"));
    let ev: Vec<_> = p["safe_state_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["at_ns"].as_u64().unwrap() >= kill_ns)
        .cloned()
        .collect();
    println!("safe-state events after the kill: {ev:?}");
    // The kill's timeout, then its end when the new controller streamed, and
    // nothing more: the default watchdogs bridge the stalls of a shared VM.
    assert_eq!(ev.len(), 2, "{p}");
    assert_eq!(ev[0]["event"], "enter", "{ev:?}");
    assert_eq!(ev[0]["cause"], "command_timeout", "{ev:?}");
    assert_eq!(ev[1]["event"], "leave", "{ev:?}");
    let gap = ev[1]["tick"].as_u64().unwrap() - ev[0]["tick"].as_u64().unwrap();
    let zero = p["zero_torque_steps"].as_u64().unwrap();
    assert!(
        zero >= gap,
        "{zero} zero-torque steps, safe state for {gap}"
    );
    println!("safe state for {gap} ticks until the new controller's stream was followed");
    // After resuming, the new controller answers the states again.
    assert!(p["e2e_ns"]["count"].as_u64().unwrap() > 1000, "{p}");
    let last_leave = ev.iter().rposition(|e| e["event"] == "leave").unwrap();
    assert!(
        p["safe_state"].is_null() || last_leave + 2 == ev.len(),
        "still in the safe state long before the end: {p}"
    );
}

/// A plant alone in realtime, with `fault-inject` as its only torque source:
/// the injector sends for 1.2 s from `delay` s after the start, the plant
/// runs `delay` + 1.6 s. Returns the plant summary, its log, the injector's
/// output and the plant's steps.
fn plant_with_injector(
    ex: &Exclusive,
    test: &str,
    fault: &str,
    extra: &[&str],
    plant_cfg: Option<&str>,
    delay: f64,
) -> (serde_json::Value, String, String, u64) {
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let plant_s = delay + 1.6;
    let mut pa = with_args(
        &common_args(&ns, "realtime", plant_s, None),
        &["--summary-json", dir.path("plant.json").to_str().unwrap()],
    );
    if let Some(text) = plant_cfg {
        std::fs::write(dir.path("cfg.toml"), text).unwrap();
        pa = with_args(&pa, &["--config", dir.path("cfg.toml").to_str().unwrap()]);
    }
    let mut plant = Proc::spawn("plant-sim", &pa, dir.path("plant.log"));
    let delay_s = delay.to_string();
    let ia = with_args(
        &[],
        &[
            "--namespace",
            &ns,
            "--topic",
            "torque",
            "--fault",
            fault,
            "--rate-hz",
            "1000",
            "--duration",
            "1.2",
            "--delay",
            &delay_s,
        ],
    );
    let mut inj = Proc::spawn(
        "fault-inject",
        &with_args(&ia, extra),
        dir.path("inject.log"),
    );
    // Before it is reaped: pid() is -1 after.
    let inj_pid = inj.pid() as u32;
    let si = inj.wait_ok(T);
    assert!(si.success(), "fault-inject: {}", inj.log_text());
    ex.assert_no_node_of(&[inj_pid], &format!("{test}: after fault-inject's end"));
    let sp = plant.wait_ok(T);
    let log = plant.log_text();
    assert!(sp.success(), "plant exited {sp}: {log}");
    ex.assert_nothing_left(&format!("{test}: after the plant's end"));
    let p = read_json(&dir.path("plant.json"));
    (p, log, inj.log_text(), (plant_s * 1000.0).round() as u64)
}

/// N of fault-inject's "fault-inject: sent N ... messages" line.
fn sent_by(inj_log: &str) -> u64 {
    inj_log
        .split("sent ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no count in {inj_log:?}"))
}

/// Periods of the plant's command latch (a first command is held this long).
fn latch_periods() -> u64 {
    let c = canonical();
    (c.plant_sim.command_latch_ms * 1e6 / c.period_ns() as f64).ceil() as u64
}

#[test]
fn malformed_torque_streams_never_reach_the_integrator_and_fall_into_zero_torque() {
    // (fault, extra args, the reject counter it must raise, commands that may be
    // accepted: duplicate/decreasing streams are legitimate for their first one)
    // A state_seq older than the command latch: the injector starts after
    // more than the latch, answering state 1 for ever.
    let stale_delay = canonical().plant_sim.command_latch_ms * 1e-3 + 0.8;
    let cases: [(&str, &[&str], &str, u64, f64); 7] = [
        ("nan", &["--value", "50"], "non_finite", 0, 0.4),
        ("inf", &[], "non_finite", 0, 0.4),
        ("future-stamp", &["--value", "50"], "future_stamp", 0, 0.4),
        (
            "future-state-seq",
            &["--value", "50"],
            "future_state_seq",
            0,
            0.4,
        ),
        (
            "duplicate-seq",
            &["--value", "50"],
            "seq_not_increasing",
            1,
            0.4,
        ),
        (
            "decreasing-seq",
            &["--value", "50", "--start-seq", "100000"],
            "seq_not_increasing",
            1,
            0.4,
        ),
        (
            "valid",
            &["--value", "50", "--no-follow", "--state-seq", "1"],
            "stale_state_seq",
            0,
            stale_delay,
        ),
    ];
    let ex = exclusive();
    let latch_p = latch_periods();
    for (fault, extra, counter, max_accepted, delay) in cases {
        let (p, _log, inj, steps_run) =
            plant_with_injector(&ex, &format!("bad-{fault}"), fault, extra, None, delay);
        println!(
            "{fault}: {} | rejected {} accepted {} zero-torque {} of {} | safe {}",
            inj.trim(),
            p["rejected"],
            p["accepted_commands"],
            p["zero_torque_steps"],
            p["steps"],
            p["safe_state"]
        );
        let r = p["rejected"][counter].as_u64().unwrap();
        assert!(r >= 600, "{fault}: only {r} {counter} rejects: {p}");
        let acc = p["accepted_commands"].as_u64().unwrap();
        // Against what the injector says it sent: every command the plant
        // saw was rejected or accepted, and it saw nearly all (its queue may
        // overflow in a stall of the plant).
        let sent = sent_by(&inj);
        assert!(
            r + acc <= sent && (r + acc) * 10 >= sent * 9,
            "{fault}: {r} rejected + {acc} accepted of {sent} sent: {p}"
        );
        assert!(
            acc <= max_accepted,
            "{fault}: {acc} commands reached the integrator: {p}"
        );
        // All but the start-up and the held-over latch of an accepted first
        // command ran on zero torque (a few steps more for the plant's three
        // on-time checks).
        let steps = p["steps"].as_u64().unwrap();
        assert_eq!(steps, steps_run, "{p}");
        assert!(
            p["zero_torque_steps"].as_u64().unwrap() + 5 >= steps - latch_p * (1 + max_accepted),
            "{fault}: {p}"
        );
        // No other reject counter moved (each defect is caught by its own check).
        for (k, v) in p["rejected"].as_object().unwrap() {
            if k != counter {
                assert_eq!(v.as_u64().unwrap(), 0, "{fault}: {k} also counted: {p}");
            }
        }
        assert_eq!(p["safe_state"], "command_timeout", "{fault}: {p}");
        assert_eq!(p["exit"], "completed", "{fault}: {p}");
    }
}

/// A realtime system with a torque injector (`fault`) beside its live
/// controller for 1.5 s; everything stopped and checked left clean. Returns
/// the plant's summary and the injector's log.
fn torque_injector_beside_a_live_system(test: &str, fault: &str) -> (serde_json::Value, String) {
    let ex = exclusive();
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let pids = [plant.pid() as u32, ctrl.pid() as u32];
    sleep_until_ns(start + 300_000_000);
    let mut inj = Proc::spawn(
        "fault-inject",
        &with_args(
            &[],
            &[
                "--namespace",
                &ns,
                "--topic",
                "torque",
                "--fault",
                fault,
                "--value",
                "80",
                "--duration",
                "1.5",
            ],
        ),
        dir.path("inject.log"),
    );
    let inj_pid = inj.pid() as u32;
    assert!(inj.wait_ok(T).success(), "{}", inj.log_text());
    ex.assert_no_node_of(&[inj_pid], "after fault-inject's end");
    stop_ok(&mut plant, T);
    ex.assert_no_node_of(&pids[..1], "after the plant's SIGTERM");
    stop_ok(&mut ctrl, T);
    ex.assert_no_node_of(&pids[1..], "after the controller's SIGTERM");
    stop_ok(&mut traj, T);
    ex.assert_nothing_left("after the trajectory's SIGTERM");
    (read_json(&dir.path("plant.json")), inj.log_text())
}

#[test]
fn nan_torques_beside_a_live_controller_are_dropped_and_the_arm_keeps_tracking() {
    let (p, _) = torque_injector_beside_a_live_system("nanlive", "nan");
    println!(
        "plant: rejected {} accepted {} zero {} safe {} events {}",
        p["rejected"],
        p["accepted_commands"],
        p["zero_torque_steps"],
        p["safe_state"],
        p["safe_state_events"]
    );
    assert!(p["rejected"]["non_finite"].as_u64().unwrap() >= 1000, "{p}");
    assert!(p["accepted_commands"].as_u64().unwrap() >= 1000, "{p}");
    assert_eq!(p["safe_state"], serde_json::Value::Null, "{p}");
    assert_eq!(p["joint_limit"], serde_json::Value::Null, "{p}");
}

#[test]
fn a_second_well_formed_torque_stream_beside_a_live_controller_is_rejected_as_another_stream() {
    // The injector's commands are valid in every other respect (they answer
    // the newest state, stamped now): only the publisher is not the followed one.
    let (p, inj_log) = torque_injector_beside_a_live_system("otherstream", "valid");
    let sent = sent_by(&inj_log);
    println!(
        "plant: injector sent {sent}; rejected {} accepted {} safe {} events {}",
        p["rejected"], p["accepted_commands"], p["safe_state"], p["safe_state_events"]
    );
    let other = p["rejected"]["other_stream"].as_u64().unwrap();
    // Every injected command the plant saw was dropped as another stream (the
    // plant's queue may overflow in a stall, so it may not see all of them).
    assert!(
        other * 10 >= sent * 9,
        "{other} of {sent} rejected as other_stream: {p}"
    );
    // Before its first joint state the injector answers state 0: those few
    // are (rightly) stale_state_seq; nothing else is rejected.
    let stale = p["rejected"]["stale_state_seq"].as_u64().unwrap();
    assert!(stale <= 50, "{p}");
    assert!(other + stale <= sent, "{p}");
    assert!(p["accepted_commands"].as_u64().unwrap() >= 1000, "{p}");
    assert_eq!(p["safe_state"], serde_json::Value::Null, "{p}");
    assert_eq!(p["joint_limit"], serde_json::Value::Null, "{p}");
}

/// A joint state as (plant stamp, q̇).
type StampedQd = (u64, [f64; 2]);

/// Records every joint state of a namespace in a thread.
struct StateLog {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    handle: Option<std::thread::JoinHandle<Vec<StampedQd>>>,
}

impl StateLog {
    fn start(ns: &str) -> Self {
        let ns = ipc_types::Namespace::new(ns).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let (tx, rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let node = ipc_types::create_node("test-state-log").unwrap();
            let svc = ipc_types::state_service(&node, &ns).unwrap();
            let sub = ipc_types::subscriber(&svc, "joint_state", 1).unwrap();
            tx.send(()).unwrap();
            let mut v = Vec::new();
            while !s2.load(std::sync::atomic::Ordering::Relaxed) {
                while let Ok(Some(st)) = sub.receive() {
                    v.push((st.stamp_ns, st.qd));
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            v
        });
        rx.recv_timeout(Duration::from_secs(10))
            .expect("state log started");
        Self {
            stop,
            handle: Some(handle),
        }
    }
    fn finish(mut self) -> Vec<StampedQd> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

/// README row 3: once the command latch has passed, the plant applies zero
/// torque, or, with `plant_sim.brake_damping` set, the brake −b·q̇. The arm
/// is swung by a torque stream that then stops; half a second into the safe
/// state the braked arm has all but stopped, the unbraked one still swings.
#[test]
fn past_the_command_latch_the_plant_brakes_when_a_brake_is_configured() {
    let ex = exclusive();
    let mut peak = Vec::new();
    for b in [0.0, 100.0] {
        let test = format!("brake{b}");
        let ns = namespace(&test);
        let dir = Scratch::new(&test);
        let cfg = scenario::CANONICAL_TOML
            .replace("brake_damping = 0.0", &format!("brake_damping = {b:?}"));
        std::fs::write(dir.path("cfg.toml"), cfg).unwrap();
        let summary = dir.path("plant.json");
        let mut plant = Proc::spawn(
            "plant-sim",
            &with_args(
                &common_args(&ns, "realtime", 3.0, None),
                &[
                    "--summary-json",
                    summary.to_str().unwrap(),
                    "--config",
                    dir.path("cfg.toml").to_str().unwrap(),
                ],
            ),
            dir.path("plant.log"),
        );
        wait_for("the plant set up", T, || {
            plant.log_text().contains("plant-sim: namespace ")
        });
        let log = StateLog::start(&ns);
        // 15 N m on both joints for 1 s, then nothing: the arm swings as a
        // pendulum. (Below joint 2's largest gravity torque, about 22 N m:
        // more, e.g. 50, drives it over the top into its joint limit, a
        // safe state of its own.)
        let (st, out) = run_to_end(
            "fault-inject",
            &[
                "--namespace",
                &ns,
                "--topic",
                "torque",
                "--fault",
                "valid",
                "--value",
                "15",
                "--duration",
                "1.0",
                "--delay",
                "0.3",
            ],
            T,
        );
        assert!(st.success(), "{out}");
        assert!(plant.wait_ok(T).success(), "{}", plant.log_text());
        let states = log.finish();
        let p = read_json(&summary);
        assert_eq!(p["safe_state"], "command_timeout", "{p}");
        assert_eq!(f(&p, "brake_damping"), b, "{p}");
        let at = p["command_timeout_detections"][0]["at_ns"]
            .as_u64()
            .unwrap_or_else(|| panic!("no detection: {p}"));
        // from half a second into the safe state to the end of the run
        let late: Vec<f64> = states
            .iter()
            .filter(|(t, _)| *t > at + 500_000_000)
            .map(|(_, qd)| qd[0].abs().max(qd[1].abs()))
            .collect();
        assert!(late.len() > 500, "{} states after the timeout", late.len());
        let before = states
            .iter()
            .filter(|(t, _)| *t <= at)
            .map(|(_, qd)| qd[0].abs().max(qd[1].abs()))
            .fold(0.0, f64::max);
        let m = late.iter().copied().fold(0.0, f64::max);
        println!("brake_damping {b}: max |qd| {before:.3} rad/s before the timeout, {m:.4} from 0.5 s into it");
        assert!(before > 1.0, "the arm hardly moved: {before} rad/s");
        peak.push(m);
        ex.assert_nothing_left(&format!("{test}: after the plant's end"));
    }
    assert!(
        peak[1] * 10.0 < peak[0],
        "braked {} rad/s against {} without the brake",
        peak[1],
        peak[0]
    );
}

const LIMITS_CFG_EXTRA: &str = "brake_damping = 5.0";

#[test]
fn huge_torque_drives_a_joint_past_its_limit_and_latches_the_brake_once() {
    let cfg = scenario::CANONICAL_TOML.replace("brake_damping = 0.0", LIMITS_CFG_EXTRA);
    assert!(cfg.contains(LIMITS_CFG_EXTRA));
    let ex = exclusive();
    let (p, log, inj, _) =
        plant_with_injector(&ex, "limits", "huge", &["--value", "5000"], Some(&cfg), 0.4);
    println!(
        "{} | joint_limit {} violations {} zero {} events {}",
        inj.trim(),
        p["joint_limit"],
        p["joint_limit_violations"],
        p["zero_torque_steps"],
        p["safe_state_events"]
    );
    assert_eq!(p["safe_state"], "joint_limit", "{p}");
    let jl = &p["joint_limit"];
    assert_eq!(jl["quantity"], "qd", "{p}");
    assert!(f(jl, "value").abs() > 10.0, "{p}");
    assert!(p["joint_limit_violations"].as_u64().unwrap() >= 1);
    let ev = p["safe_state_events"].as_array().unwrap();
    let enters: Vec<_> = ev.iter().filter(|e| e["cause"] == "joint_limit").collect();
    assert_eq!(enters.len(), 1, "{ev:?}");
    assert_eq!(count_lines(&log, "beyond its limit"), 1, "{log}");
    // Latched: every step after the hit ran on the brake, although huge but
    // well-formed commands kept coming.
    let hit = jl["tick"].as_u64().unwrap();
    let steps = p["steps"].as_u64().unwrap();
    assert!(
        p["zero_torque_steps"].as_u64().unwrap() >= steps - hit,
        "{p}"
    );
    assert!(p["accepted_commands"].as_u64().unwrap() > 500, "{p}");
    assert_eq!(f(&p, "brake_damping"), 5.0);
}

#[test]
fn sigterm_to_the_plant_during_motion_exits_0_promptly_writes_its_summary_and_leaves_nothing() {
    let ex = exclusive();
    let ns = namespace("plantterm");
    let dir = Scratch::new("plantterm");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let plant_pid = plant.pid() as u32;
    let ctrl_pid = ctrl.pid() as u32;
    // A probe that cleans nothing, with the state service open before the
    // stop: it sees the plant's publisher, and later whether it is gone.
    let probe = probe_node();
    let nsv = ipc_types::Namespace::new(&ns).unwrap();
    let svc = ipc_types::state_service(&probe, &nsv).unwrap();
    sleep_until_ns(start + 1_500_000_000);
    use iceoryx2::prelude::PortFactory;
    assert_eq!(svc.dynamic_config().number_of_publishers(), 1);
    ex.assert_node_of(plant_pid, "while the plant runs");
    let t0 = std::time::Instant::now();
    plant.signal(libc::SIGTERM);
    let st = plant.wait_ok(Duration::from_secs(5));
    let took = t0.elapsed();
    // Promptly: within the grace after which the launcher gives up on a
    // process and kills it.
    println!(
        "plant exited {st} {took:?} after SIGTERM (the launcher kills after {:?})",
        launcher::system::STOP_GRACE
    );
    assert!(st.success(), "{}", plant.log_text());
    assert!(
        took < launcher::system::STOP_GRACE,
        "the plant took {took:?} to stop"
    );
    let p = read_json(&dir.path("plant.json"));
    assert_eq!(p["exit"], "SIGTERM", "{p}");
    assert!(p["steps"].as_u64().unwrap() > 1000, "{p}");
    // Nothing of the plant is left, as listed in iceoryx2's root (nothing
    // has cleaned since): no node, and its state publisher is gone.
    ex.assert_no_node_of(&[plant_pid], "after the plant's SIGTERM");
    assert_eq!(svc.dynamic_config().number_of_publishers(), 0);
    drop(svc);
    drop(probe);
    stop_ok(&mut ctrl, T);
    ex.assert_no_node_of(&[ctrl_pid], "after the controller's SIGTERM");
    stop_ok(&mut traj, T);
    ex.assert_nothing_left("after the trajectory's SIGTERM");
}
