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
    assert_eq!(c["rejected_setpoints"]["other_stream"], 100, "{c}");
    let st = c["rejected_states"]["other_stream"].as_u64().unwrap();
    assert!((50..=100).contains(&st), "{c}");
    assert_eq!(
        c["rejected"]["other_stream"].as_u64().unwrap(),
        st + 100,
        "{c}"
    );
}

#[test]
fn after_the_plant_is_killed_a_new_plant_takes_over_only_past_the_latch_and_the_controller_holds_until_reset(
) {
    // the default latch, in ticks
    let cfg = scenario::ScenarioConfig::load(None).unwrap();
    let latch = (cfg.safety.state_latch_ms * cfg.timing.rate_hz / 1000.0) as u64;
    let mut sys = Run::new("takeover", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(200));
    kill9(&mut sys.plant);
    wait_for("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    sys.plant.restart();
    std::thread::sleep(Duration::from_millis(800));
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "left hold without a reset: {s}"
    );
    let (_, tele) = rec.finish();
    // The new plant's states are used...
    let n = tele.len();
    assert!(
        tele[n / 2..]
            .windows(2)
            .filter(|w| w[1].state_seq > w[0].state_seq)
            .count()
            > 200,
        "the new plant's states are not used"
    );
    // ...only after the old stream had been silent for the latch: find the
    // last tick that used a fresh state of the old plant (the start of the
    // longest run of an unchanged state_seq).
    let (mut best, mut run_start, mut best_start) = (0usize, 0usize, 0usize);
    for i in 1..n {
        if tele[i].state_seq != tele[i - 1].state_seq {
            run_start = i;
        } else if i - run_start > best {
            best = i - run_start;
            best_start = run_start;
        }
    }
    let last_old_tick = tele[best_start].tick;
    let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    std::thread::sleep(Duration::from_millis(500));
    assert!(status(&ns)["safe_state"].is_null());
    stop_ok(&mut sys.ctrl, Duration::from_secs(10));
    let c = sys.controller_summary();
    let tk = c["takeovers"].as_array().unwrap();
    assert_eq!(tk.len(), 1, "{c}");
    assert_eq!(tk[0]["input"], "joint_state", "{c}");
    assert_ne!(tk[0]["from"], tk[0]["to"], "{c}");
    let at = tk[0]["tick"].as_u64().unwrap();
    // (+1: the takeover is reported with the tick before the one it feeds.)
    assert!(
        at + 1 >= last_old_tick + latch,
        "takeover at tick {at}, the old plant's last state used at {last_old_tick}"
    );
    eprintln!("old stream last used at tick {last_old_tick}, takeover at tick {at}");
}
