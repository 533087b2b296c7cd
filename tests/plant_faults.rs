//! The plant's fault handling, with the real processes: a killed controller,
//! malformed and rogue torque streams, joint limits, SIGTERM during motion.

use std::time::Duration;

use system_tests::*;

const T: Duration = Duration::from_secs(60);
const PERIOD_NS: u64 = 1_000_000;

/// Trajectory, controller and plant of `ns` in realtime until stopped, on a
/// shared tick 0 (`start`).
fn realtime_system(ns: &str, dir: &Scratch, start: u64) -> (Proc, Proc, Proc) {
    let c = common_args(ns, "realtime", 0.0, Some(start));
    let traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    let ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(&c, &["--status-interval", "0"]),
        dir.path("ctrl.log"),
    );
    let plant = Proc::spawn(
        "plant-sim",
        &with_args(
            &c,
            &["--summary-json", dir.path("plant.json").to_str().unwrap()],
        ),
        dir.path("plant.log"),
    );
    (traj, ctrl, plant)
}

fn sleep_until_ns(t: u64) {
    let now = rt_timing::now_ns();
    if t > now {
        std::thread::sleep(Duration::from_nanos(t - now));
    }
}

fn assert_nothing_left(ns: &str, pids: &[u32]) {
    ipc_types::cleanup_dead_nodes();
    let left = ipc_types::services_left(&ipc_types::Namespace::new(ns).unwrap());
    assert!(left.is_empty(), "services left in {ns}: {left:?}");
    let (alive, dead) = nodes_of(pids);
    assert!(
        alive.is_empty() && dead.is_empty(),
        "nodes left: alive {alive:?}, dead {dead:?}"
    );
}

#[test]
fn when_controller_is_killed_plant_applies_zero_torque_within_3_periods() {
    let ns = namespace("ctrlkill");
    let dir = Scratch::new("ctrlkill");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let pids = [traj.pid() as u32, ctrl.pid() as u32, plant.pid() as u32];
    // 1.2 s of motion, then the crash.
    sleep_until_ns(start + 1_200_000_000);
    let kill_ns = rt_timing::now_ns();
    kill9(&mut ctrl);
    wait_for("plant enters its safe state", T, || {
        plant.log_text().contains("no fresh torque")
    });
    std::thread::sleep(Duration::from_millis(300));
    stop_ok(&mut plant, T);
    stop_ok(&mut traj, T);
    let p = read_json(&dir.path("plant.json"));
    let det = p["command_timeout_detections"].as_array().unwrap();
    let d = det
        .iter()
        .find(|d| d["at_ns"].as_u64().unwrap() >= kill_ns)
        .unwrap_or_else(|| panic!("no detection after the kill: {p}"));
    let periods = d["periods"].as_u64().unwrap();
    let since_arrival = f(d, "since_arrival_periods");
    let since_kill = (d["at_ns"].as_u64().unwrap() - kill_ns) as f64 / PERIOD_NS as f64;
    println!(
        "case 3 detection: {periods} periods without a fresh command (plant deadlines), \
         {since_arrival:.2} periods of wall time from the last command's arrival, \
         {since_kill:.2} periods from the SIGKILL; tick {}",
        d["tick"]
    );
    assert!((1..=3).contains(&periods), "{d}");
    assert_eq!(p["safe_state"], "command_timeout", "{p}");
    assert!(p["zero_torque_steps"].as_u64().unwrap() >= 200, "{p}");
    assert_eq!(p["exit"], "SIGTERM");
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
    assert_nothing_left(&ns, &pids);
}

#[test]
fn plant_resumes_when_a_new_controller_streams() {
    let ns = namespace("ctrlresume");
    let dir = Scratch::new("ctrlresume");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let mut pids = vec![traj.pid() as u32, ctrl.pid() as u32, plant.pid() as u32];
    sleep_until_ns(start + 1_000_000_000);
    let kill_ns = rt_timing::now_ns();
    kill9(&mut ctrl);
    wait_for("plant enters its safe state", T, || {
        plant.log_text().contains("no fresh torque")
    });
    // The replacement joins the running system on its clock (as the launcher would).
    let c = common_args(&ns, "realtime", 0.0, Some(start));
    let mut ctrl2 = Proc::spawn(
        "controller-daemon",
        &with_args(&c, &["--status-interval", "0"]),
        dir.path("ctrl2.log"),
    );
    pids.push(ctrl2.pid() as u32);
    let resumes_before = count_lines(&plant.log_text(), "torque resumed");
    wait_for("plant resumes torque", T, || {
        count_lines(&plant.log_text(), "torque resumed") > resumes_before
    });
    std::thread::sleep(Duration::from_millis(800));
    stop_ok(&mut plant, T);
    stop_ok(&mut ctrl2, T);
    stop_ok(&mut traj, T);
    let p = read_json(&dir.path("plant.json"));
    let ev: Vec<_> = p["safe_state_events"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|e| e["at_ns"].as_u64().unwrap() >= kill_ns)
        .cloned()
        .collect();
    println!("safe-state events after the kill: {ev:?}");
    // The kill's timeout, then its end when the new controller streamed. (On a
    // shared VM a stall of 3 periods can add short enter/leave pairs later.)
    assert!(ev.len() >= 2, "{p}");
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
    assert_nothing_left(&ns, &pids);
}

/// A plant alone in realtime, with `fault-inject` as its only torque source.
fn plant_with_injector(
    test: &str,
    fault: &str,
    extra: &[&str],
    plant_cfg: Option<&str>,
) -> (serde_json::Value, String, String) {
    let ns = namespace(test);
    let dir = Scratch::new(test);
    let mut pa = with_args(
        &common_args(&ns, "realtime", 2.0, None),
        &["--summary-json", dir.path("plant.json").to_str().unwrap()],
    );
    if let Some(text) = plant_cfg {
        std::fs::write(dir.path("cfg.toml"), text).unwrap();
        pa = with_args(&pa, &["--config", dir.path("cfg.toml").to_str().unwrap()]);
    }
    let mut plant = Proc::spawn("plant-sim", &pa, dir.path("plant.log"));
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
            "0.4",
        ],
    );
    let mut inj = Proc::spawn(
        "fault-inject",
        &with_args(&ia, extra),
        dir.path("inject.log"),
    );
    let si = inj.wait_ok(T);
    assert!(si.success(), "fault-inject: {}", inj.log_text());
    let sp = plant.wait_ok(T);
    let log = plant.log_text();
    assert!(sp.success(), "plant exited {sp}: {log}");
    let p = read_json(&dir.path("plant.json"));
    let pids = [plant.pid() as u32, inj.pid() as u32];
    assert_nothing_left(&ns, &pids);
    (p, log, inj.log_text())
}

#[test]
fn malformed_torque_streams_never_reach_the_integrator_and_fall_into_zero_torque() {
    // (fault, extra args, the reject counter it must raise, commands that may be
    // accepted: duplicate/decreasing streams are legitimate for their first one)
    let cases: [(&str, &[&str], &str, u64); 6] = [
        ("nan", &["--value", "50"], "non_finite", 0),
        ("inf", &[], "non_finite", 0),
        ("future-stamp", &["--value", "50"], "future_stamp", 0),
        (
            "future-state-seq",
            &["--value", "50"],
            "future_state_seq",
            0,
        ),
        ("duplicate-seq", &["--value", "50"], "seq_not_increasing", 1),
        (
            "decreasing-seq",
            &["--value", "50", "--start-seq", "100000"],
            "seq_not_increasing",
            1,
        ),
    ];
    for (fault, extra, counter, max_accepted) in cases {
        let (p, _log, inj) = plant_with_injector(&format!("bad-{fault}"), fault, extra, None);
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
        assert_eq!(
            p["rejected_messages"].as_u64().unwrap(),
            p["rejected"]
                .as_object()
                .unwrap()
                .values()
                .map(|v| v.as_u64().unwrap())
                .sum::<u64>()
        );
        let acc = p["accepted_commands"].as_u64().unwrap();
        assert!(
            acc <= max_accepted,
            "{fault}: {acc} commands reached the integrator: {p}"
        );
        // All but the held-over periods of an accepted first command ran on zero torque.
        let steps = p["steps"].as_u64().unwrap();
        assert_eq!(steps, 2000, "{p}");
        assert!(
            p["zero_torque_steps"].as_u64().unwrap() >= steps - 3 * max_accepted,
            "{fault}: {p}"
        );
        assert_eq!(p["safe_state"], "command_timeout", "{fault}: {p}");
        assert_eq!(p["exit"], "completed", "{fault}: {p}");
    }
}

#[test]
fn nan_torques_beside_a_live_controller_are_dropped_and_the_arm_keeps_tracking() {
    let ns = namespace("nanlive");
    let dir = Scratch::new("nanlive");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let mut pids = vec![traj.pid() as u32, ctrl.pid() as u32, plant.pid() as u32];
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
                "nan",
                "--value",
                "80",
                "--duration",
                "1.5",
            ],
        ),
        dir.path("inject.log"),
    );
    pids.push(inj.pid() as u32);
    assert!(inj.wait_ok(T).success(), "{}", inj.log_text());
    stop_ok(&mut plant, T);
    stop_ok(&mut ctrl, T);
    stop_ok(&mut traj, T);
    let p = read_json(&dir.path("plant.json"));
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
    assert_nothing_left(&ns, &pids);
}

const LIMITS_CFG_EXTRA: &str = "brake_damping = 5.0";

#[test]
fn huge_torque_drives_a_joint_past_its_limit_and_latches_the_brake_once() {
    let cfg = scenario::CANONICAL_TOML.replace("brake_damping = 0.0", LIMITS_CFG_EXTRA);
    assert!(cfg.contains(LIMITS_CFG_EXTRA));
    let (p, log, inj) = plant_with_injector("limits", "huge", &["--value", "5000"], Some(&cfg));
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
    let ns = namespace("plantterm");
    let dir = Scratch::new("plantterm");
    let start = rt_timing::now_ns() + 500_000_000;
    let (mut traj, mut ctrl, mut plant) = realtime_system(&ns, &dir, start);
    let plant_pid = plant.pid() as u32;
    let pids = [traj.pid() as u32, ctrl.pid() as u32, plant_pid];
    sleep_until_ns(start + 1_500_000_000);
    let t0 = std::time::Instant::now();
    plant.signal(libc::SIGTERM);
    let st = plant.wait_ok(Duration::from_secs(5));
    let took = t0.elapsed();
    println!("plant exited {st} {took:?} after SIGTERM");
    assert!(st.success(), "{}", plant.log_text());
    let p = read_json(&dir.path("plant.json"));
    assert_eq!(p["exit"], "SIGTERM", "{p}");
    assert!(p["steps"].as_u64().unwrap() > 1000, "{p}");
    // Nothing of the plant is left: no node, and its state publisher is gone.
    let (alive, dead) = nodes_of(&[plant_pid]);
    assert!(alive.is_empty() && dead.is_empty(), "{alive:?} {dead:?}");
    {
        let node = ipc_types::create_node("test-probe").unwrap();
        let nsv = ipc_types::Namespace::new(&ns).unwrap();
        let svc = ipc_types::state_service(&node, &nsv).unwrap();
        use iceoryx2::prelude::PortFactory;
        assert_eq!(svc.dynamic_config().number_of_publishers(), 0);
    }
    stop_ok(&mut ctrl, T);
    stop_ok(&mut traj, T);
    assert_nothing_left(&ns, &pids);
}
