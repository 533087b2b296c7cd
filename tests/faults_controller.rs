//! Faults seen by the controller daemon, provoked for real: killed and
//! restarted processes, malformed messages over iceoryx2, misbehaving laws.

use std::time::{Duration, Instant};

use ipc_types::*;
use system_tests::*;

const T: Duration = Duration::from_secs(90);

/// Slack on a detection time, past the latch: one daemon period for the
/// check itself, the rest for the wake-up of a loaded (not stalled) machine.
const DETECTION_SLACK_NS: u64 = 5_000_000;
/// A detection must not come earlier than this before the latch (the
/// watchdog measures its gap from the wake of the last fresh tick; the kill
/// instant and that wake differ by at most a period).
const EARLY_NS: u64 = 2_000_000;
/// A tick period longer than this means the daemon itself was stalled.
const STALL_NS: i64 = 5_000_000;

const MS: f64 = 1e-6;

/// One latch of `cause`, from recorded telemetry: the first record that
/// shows it, and the wake of the last tick before it whose input was fresh
/// (not flagged `bridged_flag`): where the watchdog's gap started.
struct Latch {
    tick: u64,
    wake_ns: u64,
    last_fresh_ns: u64,
}

fn latch_in(tele: &[LoopTelemetry], cause: SafeCause, bridged_flag: u32) -> Option<Latch> {
    let i = tele.iter().position(|r| r.safe_state == cause as u32)?;
    let fresh = tele[..i]
        .iter()
        .rev()
        .find(|r| r.flags & bridged_flag == 0)?;
    Some(Latch {
        tick: tele[i].tick,
        wake_ns: tele[i].wake_ns,
        last_fresh_ns: fresh.wake_ns,
    })
}

/// Ticks of the daemon itself that came more than [`STALL_NS`] after the
/// previous one, with their wake in (from, to]: (tick, period ns).
fn daemon_stalls(tele: &[LoopTelemetry], from: u64, to: u64) -> Vec<(u64, i64)> {
    tele.iter()
        .filter(|r| r.wake_ns > from && r.wake_ns <= to && r.period_ns > STALL_NS)
        .map(|r| (r.tick, r.period_ns))
        .collect()
}

/// The longest stall measured in [from, to]: a silence of the plant (no new
/// state, as a [`StateWatch`] polled it) or a period of the daemon (a tick
/// that woke late), ns.
fn stall_before(polls: &[(u64, u64, bool)], tele: &[LoopTelemetry], from: u64, to: u64) -> u64 {
    let plant = StateWatch::plant_silences(polls, 0, from, to)
        .iter()
        .map(|(a, b)| b - a)
        .max()
        .unwrap_or(0);
    let daemon = tele
        .iter()
        .filter(|r| r.wake_ns > from && r.wake_ns <= to + 2_000_000)
        .map(|r| r.period_ns.max(0) as u64)
        .max()
        .unwrap_or(0);
    plant.max(daemon)
}

#[test]
fn when_plant_is_killed_controller_holds_once_the_state_latch_has_passed() {
    let cfg = canonical();
    let latch = (cfg.safety.state_latch_ms * 1e6) as u64;
    // A VM stall of the daemon itself can delay its detection; only then (as
    // the telemetry shows) is an attempt repeated, at most three times. The
    // same for fresh states that ended before the kill with no stall
    // measured to explain it (seen once on an idle 2-vCPU machine: 6.56 ms
    // before the kill): the plant was not running, which is the machine's,
    // not the daemon's; every attempt failing still fails the test.
    let ex = exclusive();
    for attempt in 0..3 {
        let name = format!("plantkill{attempt}");
        let mut sys = Run::new(&name, "realtime", 0.0, "ct-nominal").start();
        let ns = sys.ns.clone();
        wait_for_daemon(&ns, Duration::from_secs(10));
        let rec = Recorder::start(&ns);
        let watch = StateWatch::start(&ns);
        wait_for("1000 ticks", Duration::from_secs(20), || {
            tick_of(&ns) > 1000
        });
        let before = status(&ns);
        assert!(
            before["safe_state"].is_null(),
            "latched before the kill on the default watchdogs: {before}"
        );
        let plant_pid = sys.plant.pid() as u32;
        let kill_ns = kill9_at(&mut sys.plant);
        // The crash left the plant's node. From here until the last look
        // nothing of the test makes or drops a node (that would clean the
        // dead plant itself), and no other test of this binary runs: only
        // the daemon's supervisor can remove it.
        ex.assert_node_of(plant_pid, "after the plant's SIGKILL");
        std::thread::sleep(Duration::from_nanos(latch) + Duration::from_millis(300));
        // The supervisor cleans the dead plant's node when stale_state
        // latches: the root, listed (bounded).
        let deadline = Instant::now() + Duration::from_secs(3);
        let left = || {
            Leftovers::now()
                .nodes
                .into_iter()
                .filter(|n| n.pid == plant_pid)
                .collect::<Vec<_>>()
        };
        let mut plant_left = left();
        while !plant_left.is_empty() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(20));
            plant_left = left();
        }
        let (_, tele) = rec.finish();
        let polls = watch.finish();
        let after = status(&ns);
        let l = latch_in(&tele, SafeCause::StaleState, TELEMETRY_STATE_BRIDGED)
            .unwrap_or_else(|| panic!("no stale_state in the telemetry; status {after}"));
        let since_kill = l.wake_ns as i64 - kill_ns as i64;
        let since_fresh = l.wake_ns - l.last_fresh_ns;
        println!(
            "attempt {attempt}: plant SIGKILLed; stale_state latched at tick {} {:.2} ms after the kill, \
             {:.2} ms after the last fresh state (state_latch_ms {}, slack {} ms)",
            l.tick,
            since_kill as f64 * MS,
            since_fresh as f64 * MS,
            cfg.safety.state_latch_ms,
            DETECTION_SLACK_NS as f64 * MS
        );
        let late = since_kill > (latch + DETECTION_SLACK_NS) as i64;
        let stalls = daemon_stalls(&tele, kill_ns, l.wake_ns);
        if late && !stalls.is_empty() && attempt < 2 {
            println!(
                "attempt {attempt}: detection late, and the daemon itself was stalled between the kill \
                 and the detection (tick, period ns): {stalls:?}; again"
            );
            continue;
        }
        assert!(
            !late,
            "stale_state {:.2} ms after the kill: later than the latch {} ms + {} ms (daemon stalls {stalls:?})",
            since_kill as f64 * MS,
            cfg.safety.state_latch_ms,
            DETECTION_SLACK_NS as f64 * MS
        );
        assert!(
            since_fresh + EARLY_NS >= latch,
            "stale_state only {:.2} ms after the last fresh state: before the latch {} ms",
            since_fresh as f64 * MS,
            cfg.safety.state_latch_ms
        );
        // The state was fresh up to the kill: the last fresh tick is no
        // further before the kill than a stall measured in this very run
        // explains (the plant publishing nothing, as the watch saw, or the
        // daemon not ticking, as its periods show), plus a period.
        let explained = stall_before(&polls, &tele, l.last_fresh_ns, kill_ns);
        if l.last_fresh_ns + EARLY_NS + explained < kill_ns && attempt < 2 {
            println!(
                "attempt {attempt}: the last fresh state came {:.2} ms before the kill, no stall \
                 measured explains it; again",
                (kill_ns - l.last_fresh_ns) as f64 * MS
            );
            continue;
        }
        assert!(
            l.last_fresh_ns + EARLY_NS + explained >= kill_ns,
            "the last fresh state came {:.2} ms before the kill; measured stalls explain {:.2} ms",
            (kill_ns - l.last_fresh_ns) as f64 * MS,
            explained as f64 * MS
        );
        assert_eq!(after["safe_state"], "stale_state", "{after}");
        assert_eq!(after["state_gaps"]["latched"], 1, "{after}");
        assert!(
            plant_left.is_empty(),
            "the dead plant's node was not cleaned: {plant_left:?}"
        );
        assert!(
            sys.ctrl
                .log_text()
                .contains("removed the resources of 1 dead node(s)"),
            "the supervisor did not say it cleaned: {}",
            sys.ctrl.log_text()
        );
        return;
    }
    unreachable!()
}

#[test]
fn when_plant_restarts_controller_resyncs_stays_latched_until_reset_then_tracks() {
    let mut sys = Run::new("plantrestart", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    // Restart the plant with the same arguments (the same time origin).
    kill9(&mut sys.plant);
    wait_for("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    sys.plant.restart();
    let rec = Recorder::start(&ns);
    // re-synchronised on the new sequence numbers (bounded wait), but still latched
    wait_for(
        "300 ticks on new states of the restarted plant",
        Duration::from_secs(10),
        || rec.state_steps() > 300,
    );
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "left hold without a reset: {s}"
    );
    rec.finish();
    // reset: accepted, then the arm re-enters the trajectory without a jump
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(200));
    // Reset only while the trajectory is far from the held position: how far
    // it is at a given moment depends on when the steps above finished (the
    // machine's load), and a reset close to it would prove nothing. |q2_d| =
    // 0.5 |sin(pi t / 2)| alone is above 0.25 rad two thirds of the time.
    wait_for(
        "the trajectory 0.25 rad away from the held position",
        Duration::from_secs(10),
        || rec.latest_error() > 0.25,
    );
    let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(out.contains("left hold"), "{out}");
    let reset_tick: u64 = out
        .split("accepted at tick ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or_else(|| panic!("no tick in {out:?}"));
    std::thread::sleep(Duration::from_millis(2500));
    let s = status(&ns);
    let (torques, tele) = rec.finish();
    assert!(s["safe_state"].is_null(), "{s}");
    // Without a jump: the reset tick re-enters from the measured position, so
    // the tracking error (q_d - q in the telemetry) restarts from zero and
    // grows only as the trajectory moves on, while the trajectory itself was
    // far away (a reset onto it would jump by that distance).
    let at = tele
        .iter()
        .position(|r| r.tick == reset_tick)
        .unwrap_or_else(|| panic!("reset tick {reset_tick} not recorded"));
    assert!(at > 50, "too little recorded before the reset");
    let norm = |e: [f64; 2]| e[0].abs().max(e[1].abs());
    let e_before = norm(tele[at - 1].e);
    let e_at = norm(tele[at].e);
    let e_after = tele[at..(at + 20).min(tele.len())]
        .iter()
        .map(|r| norm(r.e))
        .fold(0.0, f64::max);
    // The re-entry's own error, from the reset tick on. Before it the error is
    // the distance from the held position to the trajectory, which keeps
    // growing while `armctl reset` starts (longer on a loaded machine).
    let max_e = tele[at..].iter().map(|r| norm(r.e)).fold(0.0, f64::max);
    assert!(max_e < 0.3, "re-entry error {max_e} rad after the reset");
    let tq_step = |a: &TorqueCommand, b: &TorqueCommand| {
        (b.tau[0] - a.tau[0]).abs().max((b.tau[1] - a.tau[1]).abs())
    };
    let ti = torques
        .iter()
        .position(|c| c.seq == reset_tick)
        .unwrap_or_else(|| panic!("torque of the reset tick {reset_tick} not recorded"));
    let step_at = tq_step(&torques[ti - 1], &torques[ti]);
    let hold_steps = torques[ti.saturating_sub(100)..ti]
        .windows(2)
        .map(|w| tq_step(&w[0], &w[1]))
        .fold(0.0, f64::max);
    let max_step = torques
        .windows(2)
        .map(|w| tq_step(&w[0], &w[1]))
        .fold(0.0, f64::max);
    println!(
        "reset at tick {reset_tick}: |e| {e_before:.4} rad on the tick before, {e_at:.2e} on the reset \
         tick, at most {e_after:.4} over the next 20 ticks; torque step at the reset {step_at:.2} N m \
         (largest while holding {hold_steps:.2}, over the recording {max_step:.2}); max |e| {max_e:.3} rad"
    );
    assert!(
        e_before > 0.15,
        "the trajectory was only {e_before} rad away: this reset proves nothing"
    );
    // The reset tick starts from the hold's reference (the held position, at
    // rest): the error there is only the hold's sag, and ct-nominal asks for
    // the hold's own torque, so the command does not step.
    assert!(
        e_at < 0.05,
        "the reset tick did not start from the held position: |e| {e_at}"
    );
    assert!(
        step_at < 1.0,
        "the torque jumped by {step_at} N m at the reset (holding: {hold_steps} N m per tick)"
    );
    // After the reset tick the error may only grow as the trajectory moves on
    // (20 ms of it), never by a sizeable part of the distance to it. Measured
    // from the reset tick's own error, which is the hold's sag (about 0.03 rad
    // for ct-nominal with the payload), not part of any jump.
    assert!(
        e_after - e_at < 0.25 * e_before,
        "the error jumped after the reset: {e_at} -> {e_after} rad within 20 ticks (the \
         trajectory was {e_before} rad away)"
    );
}

#[test]
fn when_trajectory_is_killed_controller_holds_the_last_setpoint_then_enters_hold() {
    // The test plays the plant (constant q = 0), so the telemetry's error
    // e = q_d - q is the setpoint the law was given, exactly.
    let cfg = canonical();
    let latch = (cfg.safety.setpoint_latch_ms * 1e6) as u64;
    let (mut sys, start) = controller_and_traj("trajkill", &[]);
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let rec = Recorder::start(&ns);
    let mut plant = FakePlant::new(&ns, start);
    plant.seq = (rt_timing::now_ns().saturating_sub(start)) / 1_000_000 + 5;
    for _ in 0..500 {
        plant.good();
    }
    let kill_ns = rt_timing::now_ns();
    sys.traj.signal(libc::SIGKILL);
    // keep the states coming past the setpoint latch
    let until = kill_ns + latch + 300_000_000;
    while rt_timing::now_ns() < until {
        plant.good();
    }
    sys.traj.wait_ok(Duration::from_secs(5));
    let s = status(&ns);
    let (_, tele) = rec.finish();
    assert_eq!(s["safe_state"], "setpoint_timeout", "{s}");
    assert_eq!(s["setpoint_gaps"]["latched"], 1, "{s}");
    let l = latch_in(
        &tele,
        SafeCause::SetpointTimeout,
        TELEMETRY_SETPOINT_BRIDGED,
    )
    .expect("setpoint_timeout in the telemetry");
    let i_latch = tele.iter().position(|r| r.tick == l.tick).unwrap();
    let i_fresh = tele[..i_latch]
        .iter()
        .rposition(|r| r.flags & TELEMETRY_SETPOINT_BRIDGED == 0)
        .unwrap();
    let held = &tele[i_fresh + 1..i_latch];
    let last = tele[i_fresh].e;
    println!(
        "trajectory SIGKILLed: last setpoint at tick {}, {} ticks bridged on it, setpoint_timeout at \
         tick {} {:.2} ms after the last setpoint (setpoint_latch_ms {})",
        tele[i_fresh].tick,
        held.len(),
        l.tick,
        (l.wake_ns - l.last_fresh_ns) as f64 * MS,
        cfg.safety.setpoint_latch_ms
    );
    // The setpoint moved before (holding it is a visible choice)...
    let moving = tele[i_fresh.saturating_sub(50)..i_fresh]
        .windows(2)
        .filter(|w| w[0].e != w[1].e)
        .count();
    assert!(moving > 10, "the setpoint did not move before the kill");
    // ...and every bridged tick used the last one, unchanged, in no safe state.
    assert!(held.len() >= 3, "{} bridged ticks", held.len());
    for r in held {
        assert_eq!(r.e, last, "tick {} did not hold the last setpoint", r.tick);
        assert_eq!(
            r.safe_state, 0,
            "tick {} latched before the setpoint latch",
            r.tick
        );
    }
    assert!(
        l.wake_ns - l.last_fresh_ns + EARLY_NS >= latch,
        "setpoint_timeout {:.2} ms after the last setpoint: before the latch",
        (l.wake_ns - l.last_fresh_ns) as f64 * MS
    );
    assert!(
        l.last_fresh_ns + EARLY_NS >= kill_ns,
        "setpoints stopped before the kill"
    );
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
    // The test is the plant: start the three, then stop the real plant at once
    // (before its tick 0, so it never published a state). The test thread is
    // no real-time plant; the default watchdogs (state_latch_ms 250) bridge
    // its stalls.
    let mut run = Run::new(test, "realtime", 0.0, "ct-nominal");
    run.ctrl_extra = extra.iter().map(|s| s.to_string()).collect();
    run.plant_extra = vec!["--peer-timeout".into(), "0.01".into()];
    let mut sys = run.start();
    // Not before its node and services are complete: a process killed while
    // iceoryx2 creates them leaves their files half made (e.g. write-only
    // node monitor files), which no later cleanup tells from a live node's,
    // so they would stay in /dev/shm for good. The plant logs its
    // "namespace ..." line once everything is open; killed after it, and
    // before tick 0 (it publishes nothing before its start time, 500 ms
    // after the spawn), it leaves a dead node, which the next node created
    // cleans with its services.
    wait_for("the plant set up", Duration::from_secs(10), || {
        sys.plant.log_text().contains("plant-sim: namespace ")
    });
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
            // Nothing newer for 10 ms, so the daemon (1 ms ticks) takes the
            // old state before the next good one replaces it in the
            // one-sample queue (a gap well below the grace).
            std::thread::sleep(Duration::from_millis(10));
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
    // Every bad one the daemon saw is counted, and none it did not see. How
    // many of a burst it sees depends on when its tick falls against the
    // one-sample queue: on a loaded machine (a stall of 10 ms or more) the
    // next good state can replace a burst before any tick, so the count per
    // burst is not asserted. What is: some were seen and counted (the
    // counter works), no more than were sent, and none was used (above).
    let rejected = s["rejected_messages"].as_u64().unwrap();
    let not_newer = s["rejected_states"]["not_newer"].as_u64().unwrap();
    println!("rejected {rejected} of {sent_bad} bad states");
    assert!(
        rejected >= 1 && rejected <= sent_bad && not_newer == rejected,
        "rejected {rejected} ({not_newer} not newer) of {sent_bad}: {s}"
    );
}

/// Duplicated and out-of-order setpoints on the stream the controller
/// follows (fault-inject, the only setpoint publisher of a controller and a
/// plant): each is dropped and counted as not newer, exactly as many as the
/// injector sent, and none takes the place of a setpoint still to come.
#[test]
fn duplicated_and_out_of_order_setpoints_are_ignored_and_counted_as_not_newer() {
    let ns = namespace("dupsetpoint");
    let dir = Scratch::new("dupsetpoint");
    let start = rt_timing::now_ns() + 500_000_000;
    let c = common_args(&ns, "realtime", 0.0, Some(start));
    let summary = dir.path("ctrl.json");
    let mut ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(
            &c,
            &[
                "--status-interval",
                "0",
                "--summary-json",
                summary.to_str().unwrap(),
            ],
        ),
        dir.path("ctrl.log"),
    );
    let mut plant = Proc::spawn("plant-sim", &c, dir.path("plant.log"));
    wait_for_daemon(&ns, Duration::from_secs(10));
    // No setpoint has come yet, so no tick runs a law (its status tick
    // stays 0): wait for the run's clock instead, past tick 0, and start the
    // injector's stream 50 ticks ahead of it, as trajectory-gen leads.
    let now = rt_timing::now_ns();
    std::thread::sleep(Duration::from_nanos(
        (start + 100_000_000).saturating_sub(now),
    ));
    let from = ((rt_timing::now_ns() - start) / 1_000_000 + 50).to_string();
    let (st, out) = run_to_end(
        "fault-inject",
        &[
            "--namespace",
            &ns,
            "--topic",
            "setpoint",
            "--fault",
            "reordered",
            "--start-seq",
            &from,
            "--rate-hz",
            "1000",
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
    // of every five, the third repeats a seq and the fifth goes three back
    let bad = (0..sent).filter(|i| i % 5 == 2 || i % 5 == 4).count() as u64;
    stop_ok(&mut ctrl, T);
    stop_ok(&mut plant, T);
    let s = read_json(&summary);
    println!(
        "injector sent {sent} ({bad} not newer): {}",
        s["rejected_setpoints"]
    );
    assert_eq!(s["rejected_setpoints"]["not_newer"], bad, "{s}");
    assert_eq!(s["rejected_setpoints"]["non_finite"], 0, "{s}");
    assert_eq!(s["rejected_setpoints"]["other_stream"], 0, "{s}");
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
    // The limits from the scenario: saturation per joint, and the slew
    // limit per 1 ms tick (2e5 and 1e5 N m/s: 200 and 100 N m a tick).
    let c = canonical();
    let (tau_max, dt) = (c.safety.tau_max, c.dt());
    let slew = [c.safety.slew_max[0] * dt, c.safety.slew_max[1] * dt];
    for j in 0..2 {
        let tau = |t: &(f64, f64)| if j == 0 { t.0 } else { t.1 };
        let max = taus.iter().map(|t| tau(t).abs()).fold(0.0, f64::max);
        assert!(
            max <= tau_max[j],
            "joint {}: a torque of {max} N m left the daemon",
            j + 1
        );
        // the request reached the limiter: saturated at tau_max from some tick on
        assert_eq!(
            max,
            tau_max[j],
            "joint {}: the 1e9 request never arrived",
            j + 1
        );
        let steepest = taus
            .windows(2)
            .map(|w| (tau(&w[1]) - tau(&w[0])).abs())
            .fold(0.0, f64::max);
        println!(
            "joint {}: |tau| <= {max} N m, steepest step {steepest} N m",
            j + 1
        );
        // the slew limit held on every tick, and was reached (the step to
        // saturation takes several ticks)
        assert!(
            steepest <= slew[j] + 1e-9,
            "joint {}: a step of {steepest} N m in one tick, slew limit {}",
            j + 1,
            slew[j]
        );
        assert!(
            (steepest - slew[j]).abs() < 1e-6,
            "joint {}: the slew limit {} was never reached ({steepest})",
            j + 1,
            slew[j]
        );
    }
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
    let csv = std::env::temp_dir().join(format!("arm-trackerr-{}.csv", std::process::id()));
    run.ctrl_extra = vec!["--series-csv".into(), csv.display().to_string()];
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    assert_eq!(s["safe_state"], "tracking_error", "{s}");
    assert_eq!(s["safe_states"].as_array().unwrap().len(), 1, "{s}");
    // The trajectory is aborted: from the latch on the arm is held where it
    // was (the error is the hold's, toward that position), while the
    // trajectory itself goes on moving, by more than 0.4 rad in the last
    // second (q1_d = 0.4 sin(0.4 pi t) from t = 2 s to 3 s).
    let text = std::fs::read_to_string(&csv).unwrap();
    let _ = std::fs::remove_file(&csv);
    let rows: Vec<(f64, f64, f64)> = text
        .lines()
        .skip(1)
        .map(|l| {
            let v: Vec<&str> = l.split(',').collect();
            (
                v[0].parse().unwrap(),
                v[1].parse().unwrap(),
                v[2].parse().unwrap(),
            )
        })
        .collect();
    let latch = s["safe_states"][0]["tick"].as_u64().unwrap() as usize;
    assert!(latch < 2000, "latched only at tick {latch}");
    // The series' e1 is against the trajectory (q1_d - q1): with the arm
    // held at q1_held, e1 follows q1_d(t) - q1_held.
    let q1d = |t: f64| 0.4 * (0.4 * std::f64::consts::PI * t).sin();
    let q1_held = q1d(rows[latch].0) - rows[latch].1;
    let last_second = &rows[2000..];
    let off_hold = last_second
        .iter()
        .map(|r| (r.1 - (q1d(r.0) - q1_held)).abs())
        .fold(0.0, f64::max);
    let max_e1 = last_second.iter().map(|r| r.1.abs()).fold(0.0, f64::max);
    let moved = (q1d(2.0) - q1d(3.0)).abs();
    println!(
        "tracking_error at tick {latch}; last second: |e1| up to {max_e1:.4} rad, within \
         {off_hold:.4} rad of the held position's, while the trajectory moved {moved:.3} rad"
    );
    assert!(moved > 0.4);
    assert!(
        off_hold < 0.05 && max_e1 > 0.2,
        "the arm was not held after the abort: e1 {off_hold} rad off the hold's, |e1| <= {max_e1}"
    );
}

#[test]
fn repeated_overruns_switch_to_the_fallback_and_missed_periods_are_skipped() {
    let mut run = Run::new("overrun", "realtime", 3.0, "fault-injector");
    // 2 ms of CPU per update after 1 s: every tick overruns its 1 ms period
    run.config_edits.push((
        "[laws]".into(),
        "[laws]\nfault-injector = { mode = \"slow\", after_s = 1.0, slow_us = 2000.0 }".into(),
    ));
    let mut sys = run.start();
    wait_for_daemon(&sys.ns, Duration::from_secs(10));
    let rec = Recorder::start(&sys.ns);
    sys.finish(T);
    let (_, tele) = rec.finish();
    let s = sys.controller_summary();
    let slow: Vec<&LoopTelemetry> = tele.iter().filter(|r| r.t >= 1.0).collect();
    assert!(slow.len() > 100, "{} ticks recorded after 1 s", slow.len());
    let closest = slow
        .windows(2)
        .map(|w| w[1].wake_ns as i64 - w[0].wake_ns as i64)
        .min()
        .unwrap();
    let overran = slow
        .windows(2)
        .filter(|w| w[1].wake_ns - w[0].wake_ns > 1_500_000)
        .count();
    println!(
        "after the slow law: {} ticks, {overran} after an overrun, closest wakes {closest} ns apart",
        slow.len()
    );
    assert!(
        overran >= 5,
        "only {overran} overruns seen in the telemetry"
    );
    // Never burst: no tick runs whose deadline had already passed when the
    // tick before it finished (wake + work, which ends before the loop picks
    // its next deadline). Two wakes may still be close: a late wake is
    // followed by an on-time one (0.21 ms apart was seen), which is no burst.
    // A loop that caught up tick by tick would run each next tick at once,
    // its deadline one period after a deadline 2 ms in the past.
    let burst: Vec<(u64, u64, i64)> = slow
        .windows(2)
        .filter_map(|w| {
            let end_a = (w[0].wake_ns + w[0].work_ns) as i64;
            let deadline_b = w[1].wake_ns as i64 - w[1].wake_lateness_ns;
            (deadline_b <= end_a).then_some((w[0].tick, w[1].tick, end_a - deadline_b))
        })
        .collect();
    assert!(
        burst.is_empty(),
        "{} ticks ran with their deadline already past when the tick before ended \
         (tick before, tick, ns past): {:?}",
        burst.len(),
        &burst[..burst.len().min(10)]
    );
    let skipped = slow
        .windows(2)
        .filter(|w| w[1].tick > w[0].tick + 1)
        .count();
    assert!(skipped >= 5, "only {skipped} skips of missed periods seen");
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
    let ex = exclusive();
    let mut sys = Run::new("sigterm", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    let pids: Vec<u32> = [&sys.traj, &sys.ctrl, &sys.plant]
        .iter()
        .map(|p| p.pid() as u32)
        .collect();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(100));
    sys.ctrl.signal(libc::SIGTERM);
    let st = sys.ctrl.wait_ok(Duration::from_secs(5));
    assert!(st.success(), "{}", sys.ctrl.log_text());
    ex.assert_no_node_of(&pids[1..2], "after the controller's SIGTERM");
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
    for (p, pid) in [(&mut sys.plant, pids[2]), (&mut sys.traj, pids[0])] {
        p.signal(libc::SIGTERM);
        assert!(p.wait_ok(Duration::from_secs(5)).success());
        ex.assert_no_node_of(&[pid], &format!("after {}'s SIGTERM", p.name));
    }
    ex.assert_nothing_left("after all three stopped");
}

#[test]
fn a_second_controller_in_the_same_namespace_refuses_to_start() {
    let sys = Run::new("twoctrl", "realtime", 0.0, "ct-nominal").start();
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

/// Concurrent armctl clients per wave of the swap flood: below the control
/// service's `max_clients` (16, ipc-types), minus room for a status client.
/// Past that limit armctl cannot even create its client and exits 2 ("cannot
/// create client: ExceedsMaxSupportedClients"), which is not the daemon's
/// answer to a flood.
const FLOOD_CLIENTS: usize = 12;
const FLOOD_WAVES: usize = 4;

#[test]
fn a_swap_flood_is_rejected_or_coalesced_and_the_active_law_keeps_running() {
    let sys = Run::new("swapflood", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("300 ticks", Duration::from_secs(20), || tick_of(&ns) > 300);
    let rec = Recorder::start(&ns);
    // Waves of simultaneous requests from FLOOD_CLIENTS clients each.
    let mut accepted: Vec<(u64, String)> = Vec::new();
    let mut rejected = 0;
    for wave in 0..FLOOD_WAVES {
        let children: Vec<_> = (0..FLOOD_CLIENTS)
            .map(|i| {
                let law = if (i + wave) % 2 == 0 {
                    "pd"
                } else {
                    "ct-exact"
                };
                let c = armctl_start(&["swap", law, "--namespace", &ns, "--timeout", "10"]);
                (law, c)
            })
            .collect();
        for (law, c) in children {
            let (code, so, se) = c.finish(Duration::from_secs(30));
            match Some(code) {
                Some(0) => {
                    let tick: u64 = so
                        .split("accepted at tick ")
                        .nth(1)
                        .and_then(|r| r.split(':').next())
                        .and_then(|t| t.trim().parse().ok())
                        .unwrap_or_else(|| panic!("no tick in {so:?}"));
                    assert!(so.contains(&format!("-> {law}")), "{so}");
                    accepted.push((tick, law.to_string()));
                }
                Some(1) => {
                    // coalesced: one pending at a time, the others are told so
                    assert!(
                        se.contains("rejected: a swap is already pending")
                            || se.contains("rejected: the loop is busy"),
                        "{se}"
                    );
                    rejected += 1;
                }
                other => panic!("armctl exit {other:?}: {so} {se}"),
            }
        }
    }
    std::thread::sleep(Duration::from_millis(100));
    let s = status(&ns);
    let (_, tele) = rec.finish();
    let n = FLOOD_CLIENTS * FLOOD_WAVES;
    println!("swap flood: {n} requests in {FLOOD_WAVES} waves of {FLOOD_CLIENTS}: {} accepted, {rejected} rejected", accepted.len());
    assert_eq!(accepted.len() + rejected, n);
    assert!(!accepted.is_empty(), "no swap accepted");
    assert!(
        rejected > 0,
        "nothing was coalesced: {} accepted",
        accepted.len()
    );
    // One pending at a time: every accepted swap took effect on a tick of its
    // own, and the telemetry marks exactly those ticks.
    accepted.sort();
    assert!(
        accepted.windows(2).all(|w| w[0].0 < w[1].0),
        "two swaps on one tick: {accepted:?}"
    );
    let marked: Vec<u64> = tele
        .iter()
        .filter(|r| r.flags & TELEMETRY_SWAP != 0)
        .map(|r| r.tick)
        .collect();
    let ticks: Vec<u64> = accepted.iter().map(|a| a.0).collect();
    assert_eq!(marked, ticks, "swap ticks in the telemetry");
    assert_eq!(s["swaps"].as_array().unwrap().len(), accepted.len(), "{s}");
    // The last accepted swap's law is the one running, and it kept running.
    let last = &accepted.last().unwrap().1;
    assert_eq!(s["controller"], last.as_str(), "{s}");
    assert!(s["safe_state"].is_null(), "{s}");
    let end = tele.last().unwrap();
    assert_eq!(end.controller.as_str(), last.as_str());
    drop(sys);
}

/// NaN setpoints on the stream the controller follows (trajectory-gen's
/// hidden `--test-nan-setpoints`): each is dropped at the boundary and
/// counted, its tick runs on the last good setpoint, and tracking goes on.
#[test]
fn nan_setpoints_on_the_followed_stream_are_dropped_counted_and_bridged() {
    nan_setpoints_bridged("realtime");
}

/// The same in lockstep, where the controller waits for each tick's
/// setpoint: it must not wait for one that was dropped (it did, and the run
/// stalled until the plant's --peer-timeout).
#[test]
fn in_lockstep_a_dropped_nan_setpoint_is_bridged_and_the_run_completes() {
    nan_setpoints_bridged("lockstep");
}

fn nan_setpoints_bridged(mode: &str) {
    // 30 setpoints, every 10th tick from tick 1000.
    let name = format!("nansp{}", &mode[..2]);
    let mut run = Run::new(&name, mode, 3.0, "ct-nominal");
    run.traj_extra = vec!["--test-nan-setpoints".into(), "1000,10,30".into()];
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    println!(
        "rejected setpoints {}, missing setpoints {}, safe {}, alarms {}",
        s["rejected_setpoints"], s["missing_setpoints"], s["safe_state"], s["alarms"]
    );
    assert!(
        sys.traj.log_text().contains("--test-nan-setpoints"),
        "{}",
        sys.traj.log_text()
    );
    assert_eq!(s["rejected_setpoints"]["non_finite"], 30, "{s}");
    assert_eq!(s["rejected_setpoints"]["other_stream"], 0, "{s}");
    // each of those ticks held the last good setpoint
    let missing = s["missing_setpoints"].as_u64().unwrap();
    if mode == "lockstep" {
        assert_eq!(missing, 30, "{s}");
        assert_eq!(s["exit"], "completed", "{s}");
        assert_eq!(s["ticks"], 3000, "{s}");
    } else {
        // realtime: a tick the loaded machine skipped may be one of the 30,
        // and a setpoint that came late adds one; lockstep gives the count
        assert!(missing >= 1, "{s}");
    }
    assert!(s["safe_state"].is_null(), "{s}");
    assert_eq!(s["alarms"].as_array().map(Vec::len), Some(0), "{s}");
    // tracking as on the clean run, within a hundredth of a radian
    let clean = in_process("ct-nominal", 3.0).metrics.max_abs_e();
    for (k, c) in [("max_abs_e1", clean[0]), ("max_abs_e2", clean[1])] {
        assert!((f(&s, k) - c).abs() < 0.01, "{k} {} vs clean {c}", f(&s, k));
    }
}

/// A stream of NaN setpoints on the followed stream: every one dropped, the
/// last good setpoint held, then hold (`setpoint_timeout`) once the stream
/// has brought nothing usable for the setpoint latch.
#[test]
fn a_persistent_stream_of_nan_setpoints_holds_the_last_setpoint_then_enters_hold() {
    let cfg = canonical();
    let latch = (cfg.safety.setpoint_latch_ms * 1e6) as u64;
    let mut run = Run::new("nanstream", "realtime", 0.0, "ct-nominal");
    // every setpoint from tick 1500 on
    run.traj_extra = vec!["--test-nan-setpoints".into(), "1500,1,1000000000".into()];
    let mut sys = run.start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let rec = Recorder::start(&ns);
    wait_for("setpoint_timeout", Duration::from_secs(20), || {
        status(&ns)["safe_state"] == "setpoint_timeout"
    });
    std::thread::sleep(Duration::from_millis(100));
    let (torques, tele) = rec.finish();
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let s = sys.controller_summary();
    let l = latch_in(
        &tele,
        SafeCause::SetpointTimeout,
        TELEMETRY_SETPOINT_BRIDGED,
    )
    .expect("setpoint_timeout in the telemetry");
    println!(
        "setpoint_timeout at tick {}, {:.1} ms after the last good setpoint; rejected {}",
        l.tick,
        (l.wake_ns - l.last_fresh_ns) as f64 * MS,
        s["rejected_setpoints"]
    );
    // the last good setpoint was tick 1499's; the hold came after the latch
    let i_fresh = tele
        .iter()
        .rposition(|r| r.wake_ns == l.last_fresh_ns)
        .unwrap();
    // (a period the machine skipped may make it a tick or two earlier)
    let last_good = tele[i_fresh].tick;
    assert!(
        last_good <= 1499 && last_good + 20 > 1499,
        "the last fresh setpoint was tick {last_good}'s"
    );
    assert!(l.wake_ns - l.last_fresh_ns + EARLY_NS >= latch);
    let non_finite = s["rejected_setpoints"]["non_finite"].as_u64().unwrap();
    assert!(
        non_finite >= l.tick - 1500,
        "{non_finite} NaN setpoints counted up to tick {}",
        l.tick
    );
    assert_eq!(s["rejected_setpoints"]["other_stream"], 0, "{s}");
    assert_eq!(s["safe_state"], "setpoint_timeout", "{s}");
    assert_eq!(s["alarms"].as_array().map(Vec::len), Some(0), "{s}");
    assert!(
        torques.iter().all(|c| c.tau.iter().all(|x| x.is_finite())),
        "a non-finite torque left the daemon"
    );
    assert!(
        tele.iter().all(|r| r.e.iter().all(|x| x.is_finite())),
        "a NaN setpoint reached the law"
    );
}

/// Stops the plant (SIGSTOP) for `ms`, then lets it go on (SIGCONT): a
/// scheduler stall of the plant, for real. Returns the instants of both signals.
fn stall_plant(sys: &System, ms: u64) -> (u64, u64) {
    let stop_ns = rt_timing::now_ns();
    sys.plant.signal(libc::SIGSTOP);
    std::thread::sleep(Duration::from_millis(ms));
    let cont_ns = rt_timing::now_ns();
    sys.plant.signal(libc::SIGCONT);
    (stop_ns, cont_ns)
}

const STALL_MS: u64 = 100;

#[test]
fn a_plant_stall_past_the_grace_but_short_of_the_latch_is_bridged_and_counted_not_latched() {
    let cfg = canonical();
    let (grace, latch) = (
        (cfg.safety.state_grace_ms * 1e6) as u64,
        (cfg.safety.state_latch_ms * 1e6) as u64,
    );
    assert!(
        grace < STALL_MS * 1_000_000 && STALL_MS * 1_000_000 < latch / 2,
        "the defaults changed: grace {grace} ns, latch {latch} ns; pick another stall"
    );
    for attempt in 0..3 {
        let mut sys = Run::new(&format!("stall{attempt}"), "realtime", 0.0, "ct-nominal").start();
        let ns = sys.ns.clone();
        wait_for_daemon(&ns, Duration::from_secs(10));
        wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
        let rec = Recorder::start(&ns);
        let before = status(&ns);
        assert!(before["safe_state"].is_null(), "{before}");
        let (stop_ns, cont_ns) = stall_plant(&sys, STALL_MS);
        let stalled = cont_ns - stop_ns;
        if stalled + 30_000_000 > latch && attempt < 2 {
            // the test thread itself overslept: the stall is not the one meant
            println!(
                "attempt {attempt}: the plant stayed stopped {:.1} ms, not {STALL_MS}; again",
                stalled as f64 * MS
            );
            continue;
        }
        std::thread::sleep(Duration::from_millis(300));
        let after = status(&ns);
        let (_, tele) = rec.finish();
        // Controller first (its summary), then the plant, which by then has the
        // commander's final command, then the trajectory.
        for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
            stop_ok(p, Duration::from_secs(10));
        }
        let cs = sys.controller_summary();
        let ps = sys.json("plant.json");
        let g = &after["state_gaps"];
        println!(
            "plant stopped {:.1} ms: controller state gaps before {} after {}; summary {}; plant \
             command gaps {}, plant safe state {}",
            stalled as f64 * MS,
            before["state_gaps"],
            g,
            cs["state_gaps"],
            ps["command_gaps"],
            ps["safe_state"]
        );
        assert!(after["safe_state"].is_null(), "the stall latched: {after}");
        assert_eq!(g["latched"], 0, "{after}");
        assert!(
            g["over_grace"].as_u64().unwrap()
                > before["state_gaps"]["over_grace"].as_u64().unwrap(),
            "the stall was not counted as a gap over the grace: {after}"
        );
        let max_ns = g["max_ns"].as_u64().unwrap();
        assert!(
            max_ns + 2_000_000 >= stalled && max_ns < latch,
            "longest state gap {max_ns} ns for a stall of {stalled} ns"
        );
        // The summary agrees; the telemetry marks the bridged ticks, past the grace.
        assert_eq!(cs["state_gaps"]["latched"], 0, "{cs}");
        assert!(
            cs["state_gaps"]["over_grace"].as_u64().unwrap() >= 1,
            "{cs}"
        );
        let window: Vec<&LoopTelemetry> = tele
            .iter()
            .filter(|r| r.wake_ns > stop_ns && r.wake_ns < cont_ns)
            .collect();
        assert!(
            window.iter().any(|r| r.flags & TELEMETRY_OVER_GRACE != 0),
            "no tick of the stall flagged over the grace"
        );
        assert!(window.iter().all(|r| r.safe_state == 0));
        assert!(
            window
                .iter()
                .filter(|r| r.flags & TELEMETRY_STATE_BRIDGED != 0)
                .count()
                > 50,
            "the daemon did not keep ticking on the last state"
        );
        // The plant: whatever gap it saw on its side was bridged, not latched.
        assert_eq!(ps["command_gaps"]["latched"], 0, "{ps}");
        assert!(ps["safe_state"].is_null(), "{ps}");
        return;
    }
    unreachable!()
}

#[test]
fn the_same_plant_stall_under_the_strict_rt_profile_latches_stale_state() {
    // About the strict profile itself: config/strict-rt.toml (3 ms latch,
    // meant for PREEMPT_RT) must latch hold on a stall the defaults bridge.
    // On this shared VM the strict watchdog also trips on its own now and then
    // (that is what the profile does there), so a latch is cleared with
    // `armctl reset` right before the stall, and only a transition from "not
    // latched" at the stop to stale_state during the stop counts. An attempt
    // already latched when the plant is stopped proves nothing and is
    // repeated (at most 3).
    let strict = scenario::ScenarioConfig::load(Some(&strict_rt_config())).unwrap();
    let latch = (strict.safety.state_latch_ms * 1e6) as u64;
    assert!(latch < STALL_MS * 1_000_000 / 10, "strict latch {latch} ns");
    for attempt in 0..3 {
        let sys = Run::new(
            &format!("strictstall{attempt}"),
            "realtime",
            0.0,
            "ct-nominal",
        )
        .with_config(&strict_rt_config())
        .start();
        let ns = sys.ns.clone();
        wait_for_daemon(&ns, Duration::from_secs(10));
        wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
        let rec = Recorder::start(&ns);
        let spurious = status(&ns)["state_gaps"]["latched"].clone();
        let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
        let (stop_ns, cont_ns) = stall_plant(&sys, STALL_MS);
        std::thread::sleep(Duration::from_millis(200));
        let after = status(&ns);
        let (_, tele) = rec.finish();
        let at_stop = tele.iter().find(|r| r.wake_ns >= stop_ns);
        if at_stop.is_none_or(|r| r.safe_state != 0) {
            println!(
                "attempt {attempt}: latched {:?} when the plant was stopped (strict watchdog tripped \
                 by the VM: {spurious} latches before; reset said {code}: {}{}); again",
                at_stop.map(|r| SafeCause::from_code(r.safe_state)),
                out.trim(),
                err.trim()
            );
            assert!(
                attempt < 2,
                "three attempts were latched when the stall began"
            );
            continue;
        }
        let i0 = tele.iter().position(|r| r.wake_ns >= stop_ns).unwrap();
        let l = tele[i0..]
            .iter()
            .find(|r| r.safe_state != 0)
            .unwrap_or_else(|| panic!("the stall latched nothing: {after}"));
        let fresh = tele[..i0]
            .iter()
            .rev()
            .find(|r| r.flags & TELEMETRY_STATE_BRIDGED == 0)
            .map_or(0, |r| r.wake_ns);
        println!(
            "strict-rt: plant stopped {:.1} ms; {:?} latched at tick {} {:.2} ms after the stop, \
             {:.2} ms after the last fresh state (state_latch_ms {}); status state_gaps {}",
            (cont_ns - stop_ns) as f64 * MS,
            SafeCause::from_code(l.safe_state),
            l.tick,
            (l.wake_ns as i64 - stop_ns as i64) as f64 * MS,
            (l.wake_ns - fresh) as f64 * MS,
            strict.safety.state_latch_ms,
            after["state_gaps"]
        );
        assert_eq!(l.safe_state, SafeCause::StaleState as u32, "{after}");
        assert!(l.wake_ns < cont_ns, "latched only after the plant went on");
        assert_eq!(after["safe_state"], "stale_state", "{after}");
        drop(sys);
        return;
    }
    unreachable!()
}
