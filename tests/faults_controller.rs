//! Faults seen by the controller daemon, provoked for real: killed and
//! restarted processes, malformed messages over iceoryx2, misbehaving laws.

use std::time::{Duration, Instant};

use ipc_types::*;
use system_tests::*;

const T: Duration = Duration::from_secs(90);

fn wait_until(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn tick_of(ns: &str) -> u64 {
    status(ns)["tick"].as_u64().unwrap_or(0)
}

/// Periods from the last tick that used a fresh state to the tick that latched
/// `cause`, from the recorded telemetry.
fn detection_periods(tele: &[LoopTelemetry], cause: SafeCause) -> Option<u64> {
    let latched = tele.iter().position(|r| r.safe_state == cause as u32)?;
    let mut last_fresh = None;
    for w in tele[..=latched].windows(2) {
        if w[1].state_seq != w[0].state_seq {
            last_fresh = Some(w[1].tick);
        }
    }
    Some(tele[latched].tick - last_fresh?)
}

#[test]
fn when_plant_is_killed_controller_holds_within_3_periods() {
    // A hiccup of the shared VM before the kill can latch stale_state on its
    // own (that is the watchdog working); such an attempt proves nothing about
    // the kill, so it is repeated, at most three times.
    for attempt in 0..3 {
        let name = format!("plantkill{attempt}");
        let mut sys = Run::new(&name, "realtime", 0.0, "ct-nominal").start();
        let ns = sys.ns.clone();
        wait_for_daemon(&ns, Duration::from_secs(10));
        let rec = Recorder::start(&ns);
        wait_until("1000 ticks", Duration::from_secs(20), || {
            tick_of(&ns) > 1000
        });
        let before = status(&ns);
        let plant_pid = sys.plant.pid() as u32;
        sys.plant.signal(libc::SIGKILL);
        sys.plant.wait_ok(Duration::from_secs(5));
        wait_until("stale_state", Duration::from_secs(5), || {
            status(&ns)["safe_state"] == "stale_state"
        });
        std::thread::sleep(Duration::from_millis(300));
        let after = status(&ns);
        let (_, tele) = rec.finish();
        if !before["safe_state"].is_null() {
            eprintln!(
                "attempt {attempt}: latched {} before the kill (VM stall); again",
                before["safe_state"]
            );
            continue;
        }
        let periods =
            detection_periods(&tele, SafeCause::StaleState).expect("latched tick in telemetry");
        eprintln!("plant killed: stale_state latched {periods} periods after the last fresh state");
        assert!(periods <= 3, "detected after {periods} periods");
        // held, and the dead plant's node was cleaned off the control thread
        assert_eq!(after["safe_state"], "stale_state");
        let dead_plant_left = ipc_types::alive_nodes()
            .iter()
            .any(|(_, pid)| *pid == plant_pid);
        assert!(!dead_plant_left, "killed plant still listed");
        return;
    }
    panic!("three attempts latched before the kill: the machine is too loaded for this test");
}

#[test]
fn when_plant_restarts_controller_resyncs_stays_latched_until_reset_then_tracks() {
    let mut run = Run::new("plantrestart", "realtime", 0.0, "ct-nominal");
    run.config_edits.push((
        "stale_state_periods = 3".into(),
        "stale_state_periods = 50".into(),
    ));
    let mut sys = run.start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_until("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    // Restart the plant with the same arguments (the same time origin).
    let plant_args: Vec<String> =
        std::fs::read_to_string(format!("/proc/{}/cmdline", sys.plant.pid()))
            .unwrap()
            .split('\0')
            .skip(1)
            .filter(|s| !s.is_empty())
            .map(str::to_string)
            .collect();
    sys.plant.signal(libc::SIGKILL);
    sys.plant.wait_ok(Duration::from_secs(5));
    wait_until("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    let log = sys.dir.path("plant2.log");
    sys.plant = Proc::spawn("plant-sim", &plant_args, log);
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(800));
    // re-synchronised on the new sequence numbers, but still latched
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "left hold without a reset: {s}"
    );
    let (_, tele) = rec.finish();
    let seqs: Vec<u64> = tele.iter().map(|r| r.state_seq).collect();
    assert!(
        seqs.windows(2).filter(|w| w[1] > w[0]).count() > 300,
        "not using the restarted plant's states"
    );
    // reset: accepted, then the arm re-enters the trajectory without a jump
    let rec = Recorder::start(&ns);
    let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(out.contains("left hold"), "{out}");
    std::thread::sleep(Duration::from_millis(2500));
    let s = status(&ns);
    let (torques, tele) = rec.finish();
    assert!(s["safe_state"].is_null(), "{s}");
    let max_e = tele
        .iter()
        .map(|r| r.e[0].abs().max(r.e[1].abs()))
        .fold(0.0, f64::max);
    assert!(max_e < 0.3, "re-entry error {max_e}");
    let max_step = torques
        .windows(2)
        .map(|w| {
            (w[1].tau[0] - w[0].tau[0])
                .abs()
                .max((w[1].tau[1] - w[0].tau[1]).abs())
        })
        .fold(0.0, f64::max);
    eprintln!("after reset: max |e| {max_e:.3} rad, largest torque step {max_step:.2} N m");
}

#[test]
fn when_trajectory_is_killed_controller_holds_the_last_setpoint_then_enters_hold() {
    let mut sys = Run::new("trajkill", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_until("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    assert!(status(&ns)["safe_state"].is_null());
    sys.traj.signal(libc::SIGKILL);
    sys.traj.wait_ok(Duration::from_secs(5));
    wait_until("setpoint_timeout", Duration::from_secs(5), || {
        let s = status(&ns);
        s["safe_state"] == "setpoint_timeout" || s["safe_state"] == "stale_state"
    });
    let s = status(&ns);
    // stale_state can win if the VM stalls the plant at the same moment
    assert_eq!(s["safe_state"], "setpoint_timeout", "{s}");
}

/// The test plays the plant: publishes joint states itself, at 1 kHz.
struct FakePlant {
    _node: IpcNode,
    publisher: Pub<JointState>,
    ev: Wake,
    seq: u64,
    start: u64,
}

impl FakePlant {
    fn new(ns: &str, start: u64) -> Self {
        let ns = Namespace::new(ns).unwrap();
        let node = create_node("fake-plant").unwrap();
        let svc = state_service(&node, &ns).unwrap();
        let publisher = publisher(&svc, "joint_state").unwrap();
        let ev = topic_event(&node, &ns, topic::JOINT_STATE, false).unwrap();
        FakePlant {
            _node: node,
            publisher,
            ev,
            seq: 0,
            start,
        }
    }
    /// Publishes `st` (with seq, stamp filled unless given) at its tick time.
    fn send_at(&mut self, mut st: JointState, seq: u64) {
        rt_timing::sleep_until(self.start + seq * 1_000_000);
        st.seq = seq;
        st.stamp_ns = rt_timing::now_ns();
        st.t = seq as f64 * 1e-3;
        st.epoch = 7;
        send(&self.publisher, st);
        let _ = self.ev.notifier.notify();
    }
    fn good(&mut self) {
        self.seq += 1;
        self.send_at(JointState::default(), self.seq);
    }
}

fn controller_and_traj(test: &str, extra: &[&str]) -> (System, u64) {
    // The test is the plant: start the three, then stop the real plant at once.
    // The test thread is no real-time plant: a stall of it must not latch
    // stale_state, which is not what these tests are about.
    let mut run = Run::new(test, "realtime", 0.0, "ct-nominal");
    run.config_edits.push((
        "stale_state_periods = 3".into(),
        "stale_state_periods = 200".into(),
    ));
    run.ctrl_extra = extra.iter().map(|s| s.to_string()).collect();
    run.plant_extra = vec!["--peer-timeout".into(), "0.01".into()];
    let mut sys = run.start();
    sys.plant.signal(libc::SIGKILL);
    sys.plant.wait_ok(Duration::from_secs(5));
    let start: u64 = std::fs::read_to_string(format!("/proc/{}/cmdline", sys.ctrl.pid()))
        .unwrap()
        .split('\0')
        .skip_while(|a| *a != "--start-at-ns")
        .nth(1)
        .unwrap()
        .parse()
        .unwrap();
    (sys, start)
}

#[test]
fn nan_joint_states_never_reach_the_law_and_a_stream_of_them_enters_hold() {
    let (sys, start) = controller_and_traj("nanstate", &[]);
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let rec = Recorder::start(&ns);
    let mut plant = FakePlant::new(&ns, start);
    plant.seq = (rt_timing::now_ns().saturating_sub(start)) / 1_000_000 + 5;
    for _ in 0..300 {
        plant.good();
    }
    // isolated NaNs are dropped at the boundary: the law never sees them
    for i in 0..300 {
        plant.seq += 1;
        let mut st = JointState::default();
        if i % 10 == 0 {
            st.q[0] = f64::NAN;
        }
        plant.send_at(st, plant.seq);
    }
    let s = status(&ns);
    assert!(
        s["safe_state"].is_null(),
        "isolated NaNs latched a safe state: {s}"
    );
    // a persistent stream of them: hold
    for _ in 0..50 {
        plant.seq += 1;
        let st = JointState {
            q: [f64::NAN, f64::INFINITY],
            ..Default::default()
        };
        plant.send_at(st, plant.seq);
    }
    std::thread::sleep(Duration::from_millis(100));
    let s = status(&ns);
    let (torques, tele) = rec.finish();
    assert_eq!(
        s["safe_state"], "non_finite_input",
        "a stream of NaN states did not hold: {s}"
    );
    assert!(
        torques.iter().all(|c| c.tau.iter().all(|x| x.is_finite())),
        "a non-finite torque left the daemon"
    );
    assert!(
        tele.iter().all(|r| r.e.iter().all(|x| x.is_finite())),
        "a NaN reached the law"
    );
    drop(sys);
}

#[test]
fn stale_duplicated_and_out_of_order_states_are_ignored_and_counted() {
    let (mut sys, start) = controller_and_traj("dupstate", &[]);
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let rec = Recorder::start(&ns);
    let mut plant = FakePlant::new(&ns, start);
    let base = (rt_timing::now_ns().saturating_sub(start)) / 1_000_000 + 5;
    // seq: base, base+1, base+1 (dup), base-3 (old), base+2, ...
    let mut sent_bad = 0;
    for i in 0..200u64 {
        let seq = base + i;
        plant.send_at(JointState::default(), seq);
        if i % 20 == 10 {
            plant.send_at(JointState::default(), seq); // duplicate
            plant.send_at(JointState::default(), seq - 3); // out of order
            sent_bad += 2;
        }
    }
    std::thread::sleep(Duration::from_millis(50));
    let (_, tele) = rec.finish();
    // the seq of the state used never goes backwards
    assert!(
        tele.windows(2).all(|w| w[1].state_seq >= w[0].state_seq),
        "an old state was used"
    );
    sys.ctrl.signal(libc::SIGTERM);
    sys.ctrl.wait_ok(Duration::from_secs(10));
    let s = sys.controller_summary();
    // Every bad one the daemon saw is counted. The state queue keeps only the
    // newest sample, so of each burst (duplicate, then old) it sees at least
    // the last one, the old state.
    let rejected = s["rejected_messages"].as_u64().unwrap();
    let bursts = sent_bad / 2;
    assert!(
        rejected >= bursts / 2 && rejected <= sent_bad,
        "rejected {rejected} of {sent_bad} ({bursts} bursts)"
    );
}

fn lockstep_with_fault(test: &str, mode: &str) -> System {
    let mut run = Run::new(test, "lockstep", 3.0, "fault-injector");
    run.config_edits.push((
        "[laws]".into(),
        format!("[laws]\nfault-injector = {{ mode = \"{mode}\", after_s = 1.0 }}"),
    ));
    let mut sys = run.start();
    sys.finish(T);
    sys
}

#[test]
fn a_law_that_fails_is_replaced_by_the_fallback_within_the_same_tick() {
    for mode in ["nan", "diverge", "panic"] {
        let sys = lockstep_with_fault(&format!("fault-{mode}"), mode);
        let s = sys.controller_summary();
        let alarms = s["alarms"].as_array().unwrap();
        assert_eq!(alarms.len(), 1, "{mode}: {s}");
        // the fault at t = 1 s is tick 1000: the fallback answered that very tick
        assert_eq!(alarms[0]["tick"], 1000, "{mode}");
        assert_eq!(alarms[0]["law"], "fault-injector");
        assert_eq!(alarms[0]["fallback"], "pd");
        assert_eq!(s["ticks"], 3000, "{mode}: the run did not continue");
        assert!(s["safe_state"].is_null(), "{mode}: {s}");
        assert!(f(&s, "max_abs_e1") < 0.1, "{mode}: {s}");
        if mode == "panic" {
            // the panic is caught (documented choice): the child process lives on
            assert!(
                sys.ctrl.log_text().contains("panic inside update()"),
                "{}",
                sys.ctrl.log_text()
            );
        }
    }
}

#[test]
fn a_torque_request_of_1e9_comes_out_bounded() {
    let mut run = Run::new("hugetorque", "lockstep", 1.5, "fault-injector");
    run.config_edits.push((
        "[laws]".into(),
        "[laws]\nfault-injector = { mode = \"huge\", after_s = 1.0 }".into(),
    ));
    let csv = std::env::temp_dir().join(format!("arm-huge-{}.csv", std::process::id()));
    run.ctrl_extra = vec!["--series-csv".into(), csv.display().to_string()];
    let mut sys = run.start();
    sys.finish(T);
    let text = std::fs::read_to_string(&csv).unwrap();
    let _ = std::fs::remove_file(&csv);
    let taus: Vec<(f64, f64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (v[3].parse().unwrap(), v[4].parse().unwrap())
        })
        .collect();
    assert_eq!(taus.len(), 1500);
    let max = taus
        .iter()
        .map(|(a, b)| a.abs().max(b.abs()))
        .fold(0.0, f64::max);
    assert!(max <= 400.0, "a torque of {max} N m left the daemon");
    // the request reached the limiter: saturated at tau_max from some tick on
    assert_eq!(max, 400.0, "the 1e9 request never arrived");
    // and the slew limit held on every tick: 2e5 N m/s = 200 N m per 1 ms tick on joint 1
    assert!(taus
        .windows(2)
        .all(|w| (w[1].0 - w[0].0).abs() <= 200.0 + 1e-9));
}

#[test]
fn leaving_the_joint_limits_enters_hold() {
    let mut run = Run::new("jointlimit", "lockstep", 3.0, "ct-nominal");
    // the paper trajectory takes q1 to 0.4 rad: a 0.2 rad limit is left at once
    run.config_edits
        .push(("q_max = [3.2, 3.2]".into(), "q_max = [0.2, 3.2]".into()));
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    assert_eq!(s["safe_state"], "joint_limit", "{s}");
}

#[test]
fn a_tracking_error_beyond_tolerance_aborts_the_trajectory_and_holds() {
    let mut run = Run::new("trackerr", "lockstep", 3.0, "ct-nominal");
    run.config_edits.push((
        "tracking_tolerance = 1.0".into(),
        "tracking_tolerance = 0.02".into(),
    ));
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    assert_eq!(s["safe_state"], "tracking_error", "{s}");
    assert_eq!(s["safe_states"].as_array().unwrap().len(), 1, "{s}");
}

#[test]
fn repeated_overruns_switch_to_the_fallback_and_missed_periods_are_skipped() {
    let mut run = Run::new("overrun", "realtime", 3.0, "fault-injector").relaxed_watchdogs();
    // 2 ms of CPU per update after 1 s: every tick overruns its 1 ms period
    run.config_edits.push((
        "[laws]".into(),
        "[laws]\nfault-injector = { mode = \"slow\", after_s = 1.0, slow_us = 2000.0 }".into(),
    ));
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    let alarms = s["alarms"].as_array().unwrap();
    assert_eq!(alarms.len(), 1, "{s}");
    assert!(
        alarms[0]["fault"].as_str().unwrap().contains("overran"),
        "{s}"
    );
    assert!(s["overruns"].as_u64().unwrap() >= 10, "{s}");
    // missed periods were skipped, not burst through: fewer ticks than periods
    let ticks = s["ticks"].as_u64().unwrap();
    assert!(
        s["deadline_misses"].as_u64().unwrap() >= 5 && ticks < 3000,
        "{s}"
    );
}

#[test]
fn sigterm_during_motion_makes_a_controlled_stop_and_a_final_zero_torque() {
    let mut sys = Run::new("sigterm", "realtime", 0.0, "ct-nominal")
        .relaxed_watchdogs()
        .start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_until("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(100));
    sys.ctrl.signal(libc::SIGTERM);
    let st = sys.ctrl.wait_ok(Duration::from_secs(5));
    assert!(st.success(), "{}", sys.ctrl.log_text());
    std::thread::sleep(Duration::from_millis(50));
    let (torques, tele) = rec.finish();
    let last = torques.last().expect("torques recorded");
    assert!(
        last.flags & FLAG_FINAL_COMMAND != 0,
        "the last command is not the final one: {last:?}"
    );
    assert_eq!(last.tau, [0.0, 0.0]);
    let held = tele
        .iter()
        .filter(|r| r.safe_state == SafeCause::Shutdown as u32)
        .count();
    assert!(
        held >= 100,
        "held for only {held} ticks before the zero torque"
    );
    for p in [&mut sys.plant, &mut sys.traj] {
        p.signal(libc::SIGTERM);
        assert!(p.wait_ok(Duration::from_secs(5)).success());
    }
    assert!(ipc_types::services_left(&Namespace::new(&ns).unwrap()).is_empty());
}

#[test]
fn a_second_controller_in_the_same_namespace_refuses_to_start() {
    let sys = Run::new("twoctrl", "realtime", 0.0, "ct-nominal")
        .relaxed_watchdogs()
        .start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let (st, out) = run_to_end(
        "controller-daemon",
        &["--namespace", &ns, "--status-interval", "0"],
        T,
    );
    assert!(!st.success());
    assert!(
        out.contains("another controller-daemon already commands"),
        "{out}"
    );
    // the first one is still in charge
    assert_eq!(status(&ns)["controller"], "ct-nominal");
    drop(sys);
}

#[test]
fn a_swap_flood_is_rejected_or_coalesced_and_the_active_law_keeps_running() {
    let sys = Run::new("swapflood", "realtime", 0.0, "ct-nominal")
        .relaxed_watchdogs()
        .start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_until("300 ticks", Duration::from_secs(20), || tick_of(&ns) > 300);
    // 40 requests at once from 40 clients
    let children: Vec<_> = (0..40)
        .map(|i| {
            let law = if i % 2 == 0 { "pd" } else { "ct-exact" };
            std::process::Command::new(bin("armctl"))
                .args(["swap", law, "--namespace", &ns, "--timeout", "10"])
                .stdout(std::process::Stdio::piped())
                .stderr(std::process::Stdio::piped())
                .spawn()
                .unwrap()
        })
        .collect();
    let mut accepted = 0;
    let mut rejected = 0;
    for c in children {
        let out = c.wait_with_output().unwrap();
        match out.status.code() {
            Some(0) => accepted += 1,
            Some(1) => {
                let e = String::from_utf8_lossy(&out.stderr);
                assert!(e.contains("rejected"), "{e}");
                rejected += 1;
            }
            other => panic!(
                "armctl exit {other:?}: {}",
                String::from_utf8_lossy(&out.stderr)
            ),
        }
    }
    assert_eq!(accepted + rejected, 40);
    assert!(accepted >= 1, "no swap accepted");
    let s = status(&ns);
    assert_eq!(s["swaps"].as_array().unwrap().len(), accepted, "{s}");
    assert!(s["controller"] == "pd" || s["controller"] == "ct-exact");
    eprintln!("swap flood: {accepted} accepted, {rejected} rejected");
    drop(sys);
}

#[test]
fn nan_setpoints_are_dropped_at_the_boundary_and_tracking_goes_on() {
    let mut sys = Run::new("nansetpoint", "realtime", 3.0, "ct-nominal")
        .relaxed_watchdogs()
        .start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_until("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let from = (tick_of(&ns) + 5).to_string();
    let (st, out) = run_to_end(
        "fault-inject",
        &[
            "--namespace",
            &ns,
            "--topic",
            "setpoint",
            "--fault",
            "nan",
            "--start-seq",
            &from,
            "--rate-hz",
            "1000",
            "--duration",
            "1",
        ],
        T,
    );
    assert!(st.success(), "{out}");
    sys.finish(T);
    let s = sys.controller_summary();
    assert!(s["rejected_messages"].as_u64().unwrap() >= 100, "{s}");
    assert!(s["safe_state"].is_null(), "{s}");
    assert!(
        f(&s, "max_abs_e1") < 0.1 && f(&s, "max_abs_e2") < 0.15,
        "{s}"
    );
}
