//! One plant, one trajectory, one followed stream per input: a second
//! publisher never steers the law.

use std::time::Duration;

use ipc_types::*;
use system_tests::*;

const T: Duration = Duration::from_secs(90);

fn alive(p: &mut Proc) -> bool {
    p.alive()
}

#[test]
fn a_second_plant_and_a_second_trajectory_are_refused_naming_the_namespace_and_the_live_pid() {
    let mut sys = Run::new("twoplants", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("200 ticks", Duration::from_secs(20), || tick_of(&ns) > 200);
    // The reported case: a second plant with --duration 1 ended the real run.
    for (bin, live) in [
        ("plant-sim", sys.plant.pid()),
        ("trajectory-gen", sys.traj.pid()),
    ] {
        let (st, out) = run_to_end(
            bin,
            &["--namespace", &ns, "--mode", "realtime", "--duration", "1"],
            T,
        );
        assert!(!st.success(), "a second {bin} started: {out}");
        assert!(
            out.contains(&format!("another {bin} already runs in namespace \"{ns}\""))
                && out.contains(&format!("pid {live}")),
            "{bin}: {out}"
        );
    }
    // The real system runs on, untouched.
    std::thread::sleep(Duration::from_millis(1500));
    let s = status(&ns);
    assert!(s["safe_state"].is_null(), "{s}");
    for p in [&mut sys.plant, &mut sys.ctrl, &mut sys.traj] {
        assert!(alive(p), "{} ended; log:\n{}", p.name, p.log_text());
    }
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let c = sys.controller_summary();
    assert_eq!(c["exit"], "SIGTERM", "{c}");
}

#[test]
fn a_rogue_publisher_beside_the_live_plant_and_trajectory_never_steers_the_law_and_is_counted() {
    let mut sys = Run::new("rogue", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let rec = Recorder::start(&ns);
    let n = Namespace::new(&ns).unwrap();
    let node = create_node("rogue").unwrap();
    let st_svc = state_service(&node, &n).unwrap();
    let st_pub = publisher(&st_svc, "joint_state").unwrap();
    let st_ev = topic_event(&node, &n, topic::JOINT_STATE, false).unwrap();
    let sp_svc = setpoint_service(&node, &n).unwrap();
    let sp_pub = publisher(&sp_svc, "setpoint").unwrap();
    let sp_ev = topic_event(&node, &n, topic::SETPOINT, false).unwrap();
    const HUGE: u64 = 1 << 60;
    let k0 = tick_of(&ns);
    let t0 = rt_timing::now_ns();
    for i in 0..100u64 {
        // 200 Hz: the daemon (1 kHz) reads each one from its queue.
        rt_timing::sleep_until(t0 + i * 5_000_000);
        // Plausible values (at rest near the start pose), a huge seq, another
        // epoch, and the end-of-run flag on some: none of it may count.
        send(
            &st_pub,
            JointState {
                seq: HUGE + i,
                stamp_ns: rt_timing::now_ns(),
                t: (HUGE + i) as f64 * 1e-3,
                q: [0.1, 0.1],
                qd: [0.0; 2],
                qdd: [0.0; 2],
                flags: if i % 10 == 9 { FLAG_END_OF_RUN } else { 0 },
                epoch: 0xdead,
            },
        );
        let _ = st_ev.notifier.notify();
        // Setpoints for ticks just ahead, half a radian off the trajectory.
        let k = k0 + 200 + i * 5;
        send(
            &sp_pub,
            Setpoint {
                seq: k,
                t: k as f64 * 1e-3,
                q_d: [0.5, -0.5],
                ..Default::default()
            },
        );
        let _ = sp_ev.notifier.notify();
    }
    std::thread::sleep(Duration::from_millis(300));
    let s = status(&ns);
    let (_, tele) = rec.finish();
    drop((st_pub, sp_pub, st_ev, sp_ev, st_svc, sp_svc, node));
    assert!(s["safe_state"].is_null(), "{s}");
    assert!(tele.len() > 500, "{} telemetry records", tele.len());
    assert!(
        tele.iter().all(|r| r.state_seq < HUGE),
        "the daemon used a rogue state"
    );
    let max_e = tele.iter().fold([0.0f64; 2], |m, r| {
        [m[0].max(r.e[0].abs()), m[1].max(r.e[1].abs())]
    });
    assert!(max_e[0] < 0.1 && max_e[1] < 0.15, "max |e| {max_e:?}");
    for p in [&mut sys.plant, &mut sys.ctrl, &mut sys.traj] {
        assert!(alive(p), "{} ended; log:\n{}", p.name, p.log_text());
    }
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let c = sys.controller_summary();
    eprintln!(
        "rejected: states {}, setpoints {}",
        c["rejected_states"], c["rejected_setpoints"]
    );
    assert_eq!(
        c["exit"], "SIGTERM",
        "the rogue's end-of-run flag counted: {c}"
    );
    assert_eq!(c["takeovers"].as_array().map(Vec::len), Some(0), "{c}");
    // Against what the rogue sent: 100 setpoints (the daemon's queue holds
    // them all) and 100 states (one-sample queue: at 200 Hz against 1 kHz
    // ticks it reads most of them).
    assert_eq!(c["rejected_setpoints"]["other_stream"], 100, "{c}");
    let st = c["rejected_states"]["other_stream"].as_u64().unwrap();
    assert!((50..=100).contains(&st), "{c}");
}

#[test]
fn after_the_plant_is_killed_a_new_plant_takes_over_only_past_the_latch_and_the_controller_holds_until_reset(
) {
    let cfg = scenario::ScenarioConfig::load(None).unwrap();
    let latch_ns = (cfg.safety.state_latch_ms * 1e6) as u64;
    let latch = (cfg.safety.state_latch_ms * cfg.timing.rate_hz / 1000.0) as u64;
    let mut sys = Run::new("takeover", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let rec = Recorder::start(&ns);
    let watch = StateWatch::start(&ns);
    std::thread::sleep(Duration::from_millis(200));
    // The plant crashes and is started again at once: the new plant streams
    // well before the old stream has been silent for the latch.
    let kill_ns = kill9_at(&mut sys.plant);
    let last_old_ns = watch.last_fresh_ns();
    sys.plant.restart();
    wait_for(
        "the new plant's first state",
        Duration::from_secs(10),
        || watch.last_fresh_ns() > kill_ns,
    );
    let first_new_ns = watch.last_fresh_ns();
    let early = (last_old_ns + latch_ns).saturating_sub(first_new_ns);
    println!(
        "new plant streaming {:.1} ms after the old one's last state, {:.1} ms before the latch",
        (first_new_ns - last_old_ns) as f64 * 1e-6,
        early as f64 * 1e-6
    );
    // What this test is about: enough of the new stream (three increasing
    // samples would do) came before the latch.
    assert!(
        early > 10_000_000,
        "the restarted plant streamed only {:.1} ms before the latch: nothing to show",
        early as f64 * 1e-6
    );
    wait_for("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    // The new plant's states are used from the takeover on.
    wait_for("a takeover", Duration::from_secs(5), || {
        status(&ns)["takeovers"]
            .as_array()
            .is_some_and(|t| !t.is_empty())
    });
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "left hold without a reset: {s}"
    );
    watch.finish();
    let (_, tele) = rec.finish();
    // The last tick that used a fresh state of the old plant: the last
    // state_seq change before the kill.
    let i_old = tele
        .iter()
        .rposition(|r| r.wake_ns <= kill_ns)
        .expect("ticks before the kill");
    let old_seq = tele[i_old].state_seq;
    let last_old_tick = tele[..=i_old]
        .iter()
        .find(|r| r.state_seq == old_seq)
        .unwrap()
        .tick;
    // The one tick flagged a takeover; before it only the old plant's last
    // state, although the new one streamed from well before the latch.
    let flagged: Vec<&LoopTelemetry> = tele
        .iter()
        .filter(|r| r.flags & TELEMETRY_TAKEOVER != 0)
        .collect();
    assert_eq!(
        flagged.len(),
        1,
        "takeover flags {:?}",
        flagged.iter().map(|r| r.tick).collect::<Vec<_>>()
    );
    let i_take = tele
        .iter()
        .position(|r| r.flags & TELEMETRY_TAKEOVER != 0)
        .unwrap();
    // Once the old stream had gone silent (the first bridged tick after
    // the kill: the kill lands a little after kill_ns), no new state was
    // used until the takeover, although the new plant streamed meanwhile.
    let i_silent = i_old
        + tele[i_old..i_take]
            .iter()
            .position(|r| r.flags & TELEMETRY_STATE_BRIDGED != 0)
            .expect("no bridged tick before the takeover");
    let silent_seq = tele[i_silent].state_seq;
    assert!(
        tele[i_silent..i_take]
            .iter()
            .all(|r| r.state_seq == silent_seq),
        "a state of the new plant was used before the takeover"
    );
    assert!(tele[i_take].state_seq > old_seq, "{:?}", tele[i_take]);
    let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    wait_for("tracking after the reset", Duration::from_secs(5), || {
        status(&ns)["safe_state"].is_null()
    });
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let c = sys.controller_summary();
    let tk = c["takeovers"].as_array().unwrap();
    assert_eq!(tk.len(), 1, "{c}");
    assert_eq!(tk[0]["input"], "joint_state", "{c}");
    assert_ne!(tk[0]["from"], tk[0]["to"], "{c}");
    let at = tk[0]["tick"].as_u64().unwrap();
    // The takeover is reported with the tick before the one it feeds, and
    // flagged on the first tick that ran after it: at + 1 normally, later
    // when a loaded machine made the loop skip periods (a CI run: reported
    // at 989, flagged on 992, ticks 990 and 991 not run).
    let before = tele[i_take - 1].tick;
    assert!(
        tele[i_take].tick >= at && before <= at,
        "takeover at tick {at}, flagged on tick {} (the tick before it ran: {before})",
        tele[i_take].tick
    );
    assert!(
        at + 1 >= last_old_tick + latch,
        "takeover at tick {at}, the old plant's last state used at {last_old_tick}, latch {latch} ticks"
    );
    // The new stream was refused meanwhile (every sample of it before the
    // latch, counted as another stream).
    let refused = c["rejected_states"]["other_stream"].as_u64().unwrap();
    assert!(
        refused >= 3,
        "only {refused} states of the new plant were refused before the takeover: {c}"
    );
    eprintln!(
        "old stream last used at tick {last_old_tick}, takeover at tick {at} (latch {latch} ticks), \
         {refused} states of the new plant refused before"
    );
}

/// The takeover rule end to end, sample by sample: the test plays the old
/// and the new plant. Once the followed stream has been silent past the
/// latch, a new publisher is followed only at its third increasing sample
/// in a row; a repeat starts the count again. Each sample is confirmed
/// counted before the next is sent.
#[test]
fn a_new_stream_is_followed_only_at_its_third_increasing_sample_past_the_latch() {
    let mut run = Run::new("threesamples", "realtime", 0.0, "ct-nominal");
    run.plant_extra = vec!["--peer-timeout".into(), "0.01".into()];
    let mut sys = run.start();
    let ns = sys.ns.clone();
    // The real plant goes before it publishes anything: the test is the plant.
    wait_for("the plant set up", Duration::from_secs(10), || {
        sys.plant.log_text().contains("plant-sim: namespace ")
    });
    sys.plant.signal(libc::SIGKILL);
    sys.plant.wait_ok(Duration::from_secs(5));
    wait_for_daemon(&ns, Duration::from_secs(10));
    let n = Namespace::new(&ns).unwrap();
    let node = create_node("test-plants").unwrap();
    let svc = state_service(&node, &n).unwrap();
    let ev = topic_event(&node, &n, topic::JOINT_STATE, false).unwrap();
    let old = publisher(&svc, "joint_state").unwrap();
    let new = publisher(&svc, "joint_state").unwrap();
    let send_state = |p: &Pub<JointState>, seq: u64, epoch: u32| {
        send(
            p,
            JointState {
                seq,
                stamp_ns: rt_timing::now_ns(),
                t: seq as f64 * 1e-3,
                epoch,
                ..Default::default()
            },
        );
        let _ = ev.notifier.notify();
    };
    // The old plant: followed (the first stream), then silent.
    let k0 = tick_of(&ns) + 5;
    for i in 0..100 {
        rt_timing::sleep_until(rt_timing::now_ns() + 1_000_000);
        send_state(&old, k0 + i, 1);
    }
    wait_for("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    let counters = || {
        let s = status(&ns);
        (
            s["rejected_messages"].as_u64().unwrap(),
            s["takeovers"].as_array().map_or(0, Vec::len),
        )
    };
    let (mut other, takeovers) = counters();
    assert_eq!(takeovers, 0);
    // seq 500, 501, 501 (a repeat), 502: never three increasing in a row.
    for seq in [500, 501, 501, 502] {
        send_state(&new, seq, 2);
        wait_for(
            &format!("state {seq} counted"),
            Duration::from_secs(5),
            || counters().0 > other,
        );
        let (o, t) = counters();
        assert_eq!(o, other + 1, "state {seq}");
        assert_eq!(
            t, 0,
            "followed at state {seq}: before its third increasing sample"
        );
        other = o;
    }
    // 503: the third increasing sample in a row (501, 502, 503).
    send_state(&new, 503, 2);
    wait_for("the takeover", Duration::from_secs(5), || counters().1 == 1);
    assert_eq!(counters().0, other, "the third sample was refused");
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "a takeover is no reset: {s}"
    );
    drop((old, new, ev, svc, node));
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let c = sys.controller_summary();
    assert_eq!(c["takeovers"][0]["input"], "joint_state", "{c}");
}
