//! Issue 31 through the real processes: a change of the true arm outside
//! what the plant can simulate or hold (`scenario::WorldBounds`) is refused
//! with its bound from every source (armctl, a raw client of the plant's
//! control service, the zenoh gateway, a scenario's `[[events]]`) and the run
//! goes on unchanged; a plant whose integration fails anyway (forced with
//! plant-sim's test-only `--test-nonfinite-at-tick`) stops in order, and
//! both summaries name the cause.

use std::time::{Duration, Instant};

use system_tests::*;

#[path = "remote_common.rs"]
mod remote_common;
use remote_common::{free_port, spawn_gateway};

const T: Duration = Duration::from_secs(60);

/// The four changes of the issue, each with the key it breaks and its bound
/// from the default config.
fn out_of_range() -> Vec<(String, &'static str, f64)> {
    let b = scenario::WorldBounds::of(&canonical());
    let p = canonical().plant;
    let (m2_max, _) = b.m2_max();
    let payload_bound = m2_max - p.m20;
    vec![
        ("mp=1e308".into(), "mp", payload_bound),
        ("v1=1e9".into(), "v1", b.v_max(0)),
        (
            format!("c1={}", 1.01 * b.drive_limit[0]),
            "c1",
            b.drive_limit[0],
        ),
        (format!("mp={}", 1.05 * payload_bound), "mp", payload_bound),
    ]
}

/// The refusal names the key, the value and the bound.
fn assert_refused(what: &str, code: i32, err: &str, key: &str, bound: f64) {
    eprintln!("{what}: exit {code}: {}", err.trim());
    assert_eq!(code, 1, "{what}: not refused: {err}");
    assert!(err.contains("plant-sim: refused:"), "{what}: {err}");
    assert!(err.contains(&format!("{key} = ")), "{what}: {err}");
    assert!(
        err.contains(&scenario::show(bound)),
        "{what}: the bound {} is not in: {err}",
        scenario::show(bound)
    );
}

/// The true arm as the plant reports it: (mp, m20, v, c).
fn plant_arm(get: &str) -> (f64, f64, Vec<f64>, Vec<f64>) {
    let v: serde_json::Value =
        serde_json::from_str(get.trim()).unwrap_or_else(|e| panic!("plant get {get:?}: {e}"));
    let list = |k: &str| {
        v[k].as_array()
            .unwrap_or_else(|| panic!("{k} in {v}"))
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect::<Vec<_>>()
    };
    (f(&v, "mp"), f(&v, "m20"), list("v"), list("c"))
}

/// Sends one set request with a raw client of the plant control service.
fn raw_set(ns: &str, text: &str) -> (bool, String) {
    use ipc_types::{PlantRequest, PlantRequestKind};
    let ns = ipc_types::Namespace::new(ns).unwrap();
    let node = ipc_types::create_node("test-raw-plant-set").unwrap();
    let svc = ipc_types::plant_control_service(&node, &ns).unwrap();
    let client = svc.client_builder().create().unwrap();
    let pending = client
        .send_copy(PlantRequest::new(PlantRequestKind::Set, text))
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(5);
    loop {
        if let Ok(Some(r)) = pending.receive() {
            return (r.ok == 1, r.text().unwrap_or("?").to_string());
        }
        assert!(Instant::now() < deadline, "{text}: no reply");
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// mp = 1e308, v1 = 1e9, C1 above the drive limit and a payload above the
/// holding limit are each refused with their bound: by `armctl plant set`, by
/// a raw client on the bus and through an authenticated zenoh gateway; the
/// arm, the controller and the plant carry on as before (no change applied,
/// no safe state, the run completes).
#[test]
fn out_of_range_changes_are_refused_with_their_bound_locally_on_the_bus_and_through_the_gateway() {
    let mut sys = Run::new("wb-refuse", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    let dir = sys.dir.0.clone();
    wait_for_daemon(&ns, Duration::from_secs(20));
    let (code, before, err) = armctl(&["plant", "get", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{err}");
    let arm0 = plant_arm(&before);
    let cases = out_of_range();

    // locally, through armctl
    for (set, key, bound) in &cases {
        let (code, out, err) = armctl(&["plant", "set", set, "--namespace", &ns, "--timeout", "5"]);
        assert_refused(
            &format!("armctl plant set {set}"),
            code,
            &format!("{out}{err}"),
            key,
            *bound,
        );
    }
    // a foreign client on the bus
    let (ok, text) = raw_set(&ns, "mp=1e308");
    assert!(!ok, "raw mp=1e308 accepted: {text}");
    assert_refused("raw mp=1e308", 1, &text, "mp", cases[0].2);

    // through the gateway, authenticated (user and password over loopback)
    remote_common::write(&dir, "users.txt", "alice:correct-horse\n");
    let auth = remote_common::write(&dir, "gateway-auth.toml", "users_file = \"users.txt\"\n");
    let creds = remote_common::write(
        &dir,
        "alice.toml",
        "user = \"alice\"\npassword = \"correct-horse\"\n",
    );
    let ep = format!("tcp/127.0.0.1:{}", free_port());
    // user/password over loopback tcp: authenticated, not encrypted
    let mut gw = spawn_gateway(
        &ns,
        &ep,
        &auth,
        &["--insecure-plaintext"],
        dir.join("gateway.log"),
    );
    let remote = |args: &[&str]| {
        let mut a = vec![
            "--remote",
            ep.as_str(),
            "--remote-auth",
            creds.to_str().unwrap(),
        ];
        a.extend(args);
        a.extend(["--namespace", ns.as_str(), "--timeout", "3"]);
        armctl(&a)
    };
    let t0 = Instant::now();
    let remote_before = loop {
        let (code, out, err) = remote(&["plant", "get"]);
        if code == 0 {
            break out;
        }
        assert!(
            t0.elapsed() < T,
            "no remote plant get: {err}\n{}",
            gw.log_text()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    assert_eq!(plant_arm(&remote_before), arm0);
    for (set, key, bound) in &cases {
        let (code, out, err) = remote(&["plant", "set", set]);
        assert_refused(
            &format!("remote plant set {set}"),
            code,
            &format!("{out}{err}"),
            key,
            *bound,
        );
    }

    // the run goes on unchanged
    let (code, after, err) = armctl(&["plant", "get", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{err}");
    assert_eq!(plant_arm(&after), arm0, "the arm changed");
    let st = status(&ns);
    assert!(st["safe_state"].is_null(), "{st}");
    let tick = st["tick"].as_u64().unwrap();
    wait_for("the loop goes on", T, || tick_of(&ns) > tick + 200);

    gw.signal(libc::SIGINT);
    assert!(gw.wait_ok(T).success(), "{}", gw.log_text());
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        stop_ok(p, T);
    }
    let plant = sys.json("plant.json");
    assert_eq!(
        plant["plant_events"].as_array().unwrap().len(),
        0,
        "{plant}"
    );
    assert_eq!(
        plant["plant_requests_refused"]["out_of_range"],
        (2 * cases.len() + 1) as u64,
        "{plant}"
    );
    assert!(plant["safe_state"].is_null(), "{plant}");
    assert!(plant["plant_fault"].is_null(), "{plant}");
    // the only safe state of the run is the controlled stop's (SIGTERM)
    let ctrl = sys.controller_summary();
    let causes: Vec<&str> = ctrl["safe_states"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["cause"].as_str().unwrap())
        .collect();
    assert_eq!(causes, ["shutdown"], "{ctrl}");
}

/// A scenario whose `[[events]]` leave the ranges is refused at start, by
/// the launcher and by the plant, naming the file, the event, the value and
/// the bound; nothing runs.
#[test]
fn a_scenario_with_an_out_of_range_event_is_refused_at_start_naming_the_event_and_the_bound() {
    let dir = Scratch::new("wb-events");
    let b = scenario::WorldBounds::of(&canonical());
    let cases = [
        (
            "[[events]]\nat = 1.0\nplant = { mp = 5.0 }\n[[events]]\nat = 2.0\nplant = { mp = 1e308 }\n",
            "events[1].plant.mp = 1.0000e308".to_string(),
            scenario::show(b.m2_max().0 - canonical().plant.m20),
        ),
        (
            "[[events]]\nat = 1.0\nplant = { v1 = 1e9 }\n",
            "events[0].plant.v1 = 1.0000e9".to_string(),
            scenario::show(b.v_max(0)),
        ),
        (
            "[[events]]\nat = 1.0\nplant = { c2 = 151.0 }\n",
            "events[0].plant.c2 = 151".to_string(),
            scenario::show(b.drive_limit[1]),
        ),
    ];
    for (i, (text, named, bound)) in cases.iter().enumerate() {
        let file = format!("events{i}.toml");
        let p = dir.path(&file);
        std::fs::write(&p, format!("base = \"canonical\"\n{text}")).unwrap();
        let ns = namespace(&format!("wb-events-{i}"));
        // each process refuses it at load, before it opens anything; the
        // launcher (which leaves the checks to them) fails with their words
        for b in [
            "plant-sim",
            "controller-daemon",
            "trajectory-gen",
            "arm-launch",
        ] {
            let args = [
                "--namespace",
                &ns,
                "--config",
                p.to_str().unwrap(),
                "--mode",
                "lockstep",
                "--duration",
                "3",
            ];
            let (st, out) = run_to_end(b, &args, T);
            assert!(!st.success(), "{b} accepted {text:?}: {out}");
            assert!(
                out.contains(named.as_str()) && out.contains(bound.as_str()) && out.contains(&file),
                "{b} on {text:?}: want {named:?} and the bound {bound}: {out}"
            );
            if b != "arm-launch" {
                assert!(!out.contains(&format!("{b}: namespace")), "{b} ran: {out}");
            }
        }
    }
}

/// The joint states' `q` as the controller used them, from its telemetry:
/// q = q_d(t_tick) − e (per record: (state_seq, q, safe-state code)).
fn q_seen(tele: &[ipc_types::LoopTelemetry]) -> Vec<(u64, [f64; 2], u32)> {
    let cfg = canonical();
    let traj = cfg.build_trajectory();
    tele.iter()
        .map(|r| {
            let sp = traj.sample(r.tick as f64 * cfg.dt());
            (
                r.state_seq,
                [sp.q[0] - r.e[0], sp.q[1] - r.e[1]],
                r.safe_state,
            )
        })
        .collect()
}

const FAULT_TICK: u64 = 1500;

/// Realtime, the processes held by hand: the plant's integration fails at
/// tick 1500 (forced); it keeps its last finite state and publishes it
/// flagged (the controller sees state 1501 = state 1500, frozen), the
/// controller holds (`plant_fault`, in its status, status line and summary),
/// the plant logs cause and tick once and exits non-zero once the controller
/// has answered, naming the cause in its summary.
#[test]
fn a_forced_non_finite_step_keeps_the_last_state_flags_it_and_the_controller_holds() {
    let dir = Scratch::new("wb-fault-rt");
    let ns = namespace("wb-fault-rt");
    let b = system_builder(&ns, &dir)
        .mode(launcher::Mode::Realtime)
        .controller("ct-nominal")
        .args(launcher::Process::Controller, ["--status-interval", "0.2"])
        .args(
            launcher::Process::Plant,
            ["--test-nonfinite-at-tick", &FAULT_TICK.to_string()],
        );
    let sys = b.spawn().unwrap_or_else(|e| panic!("start: {e}"));
    let (mut traj, mut ctrl, mut plant) = procs_of(sys);
    wait_for_daemon(&ns, Duration::from_secs(20));
    let rec = Recorder::start(&ns);
    let st = plant.wait_ok(T);
    assert!(
        !st.success(),
        "the plant exited 0 after its fault: {}",
        plant.log_text()
    );
    // the controller holds, and says why, while it runs on
    wait_for("status names plant_fault", T, || {
        status(&ns)["safe_state"] == "plant_fault"
    });
    let (code, text, _) = armctl(&["status", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0);
    assert!(text.contains("hold (plant_fault)"), "{text}");
    wait_for("the status line names plant_fault", T, || {
        ctrl.log_text().contains("SAFE STATE: hold (plant_fault)")
    });
    let (_, tele) = rec.finish();
    stop_ok(&mut ctrl, T);
    stop_ok(&mut traj, T);

    let p = read_json(&dir.path("plant.json"));
    let fault = &p["plant_fault"];
    assert_eq!(p["safe_state"], "plant_fault", "{p}");
    assert_eq!(fault["tick"], FAULT_TICK, "{p}");
    assert_eq!(fault["cause"], "non_finite", "{p}");
    assert_eq!(fault["forced"], true, "{p}");
    assert_eq!(fault["flagged_from"], FAULT_TICK + 1, "{p}");
    assert_eq!(fault["answered"], true, "{p}");
    let exit = p["exit"].as_str().unwrap();
    assert!(
        exit.starts_with(&format!(
            "error: plant fault: step {FAULT_TICK}: integration produced a non-finite state"
        )),
        "{exit}"
    );
    let log = plant.log_text();
    assert_eq!(
        count_lines(&log, "stops integrating"),
        1,
        "logged once: {log}"
    );
    assert!(log.contains(&format!("step {FAULT_TICK}")), "{log}");
    // It stopped right after the controller's answer: at the first tick
    // boundary after the tick whose torque answered the flagged state (a
    // tick or two later on a loaded machine, whose controller answers late;
    // the controller's tick numbers are the plant's, one time origin).
    let answered_at = tele
        .iter()
        .find(|r| r.state_seq > FAULT_TICK)
        .map(|r| r.tick)
        .expect("the controller answered the flagged state");
    let steps = p["steps"].as_u64().unwrap();
    assert!(
        steps > FAULT_TICK && steps <= answered_at + 3,
        "{steps} steps; the controller answered the flagged state at tick {answered_at}: {p}"
    );

    // the states the controller used: 1500 as it was, 1501 the same state
    // (kept), flagged; hold from the tick that used 1501
    let seen = q_seen(&tele);
    // The newest state used before the fault, and the first flagged one
    // (a loaded machine's loop may skip the tick that would have used state
    // 1500 or 1501; the flagged states all carry the kept state).
    let last = seen
        .iter()
        .rev()
        .find(|s| s.0 <= FAULT_TICK)
        .expect("telemetry before the fault");
    let kept = seen
        .iter()
        .find(|s| s.0 > FAULT_TICK)
        .expect("telemetry of a flagged state");
    let kept_q: Vec<f64> = fault["q"]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    for j in 0..2 {
        // the state kept is the last finite one, state 1500 itself
        if last.0 == FAULT_TICK {
            assert!(
                (last.1[j] - kept.1[j]).abs() < 1e-9,
                "not kept: {last:?} {kept:?}"
            );
        }
        assert!(
            (kept.1[j] - kept_q[j]).abs() < 1e-9,
            "{kept:?} against {kept_q:?}"
        );
    }
    assert_eq!(last.2, 0, "held before the flagged state");
    assert_eq!(
        kept.2,
        ipc_types::SafeCause::PlantFault.code(),
        "not holding on the flagged state"
    );
    let c = read_json(&dir.path("controller.json"));
    assert_eq!(c["safe_state"], "plant_fault", "{c}");
    let first = &c["safe_states"][0];
    assert_eq!(first["cause"], "plant_fault", "{c}");
    assert!(first["tick"].as_u64().unwrap() > FAULT_TICK, "{c}");
}

/// Lockstep, under the launcher's policy (the default `never`): the plant's
/// fault is a process failure, the launcher stops the others in order
/// (nothing killed), and both summaries, and the merged human summary,
/// name the cause.
#[test]
fn a_plant_fault_stops_the_system_the_way_a_failure_does_and_both_summaries_name_it() {
    let dir = Scratch::new("wb-fault-ls");
    let ns = namespace("wb-fault-ls");
    let mut sys = system_builder(&ns, &dir)
        .mode(launcher::Mode::Lockstep)
        .duration(5.0)
        .controller("adaptive-indirect")
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .args(
            launcher::Process::Plant,
            ["--test-nonfinite-at-tick", &FAULT_TICK.to_string()],
        )
        .spawn()
        .unwrap_or_else(|e| panic!("start: {e}"));
    let mut events = Vec::new();
    let outcome = sys.run(
        &launcher::RunOptions {
            deadline: Some(Instant::now() + T),
            ..Default::default()
        },
        &mut |e, _| events.push(e.clone()),
    );
    assert_eq!(
        outcome,
        launcher::Outcome::Failed(launcher::Process::Plant),
        "{events:?}"
    );
    assert!(
        events.iter().any(|e| matches!(
            e,
            launcher::Event::Failed { process: launcher::Process::Plant, exit } if exit.code() == 1
        )),
        "{events:?}"
    );
    assert!(
        !events
            .iter()
            .any(|e| matches!(e, launcher::Event::Killed { .. })),
        "not an ordered stop: {events:?}"
    );
    let ctrl_exit = sys.exit(launcher::Process::Controller).unwrap();
    assert!(ctrl_exit.success(), "controller: {ctrl_exit:?}");
    let p = sys.summary(launcher::Process::Plant).unwrap();
    let c = sys.summary(launcher::Process::Controller).unwrap();
    assert_eq!(p["safe_state"], "plant_fault", "{p}");
    assert_eq!(p["plant_fault"]["tick"], FAULT_TICK, "{p}");
    assert_eq!(p["plant_fault"]["answered"], true, "{p}");
    assert!(
        p["exit"]
            .as_str()
            .unwrap()
            .starts_with("error: plant fault"),
        "{p}"
    );
    assert_eq!(c["safe_state"], "plant_fault", "{c}");
    // in lockstep the controller answers every state: it held from the
    // first flagged one
    assert_eq!(c["safe_states"][0]["tick"], FAULT_TICK + 1, "{c}");
    assert_eq!(c["ticks"], FAULT_TICK + 2, "{c}");
    // what the launcher prints at the end of such a run
    let (st, out) = run_to_end(
        "armctl",
        &[
            "summary",
            "--controller",
            sys.summary_path(launcher::Process::Controller)
                .to_str()
                .unwrap(),
            "--plant",
            sys.summary_path(launcher::Process::Plant).to_str().unwrap(),
        ],
        T,
    );
    assert!(st.success(), "{out}");
    assert!(
        out.contains("safe state at the end: hold (plant_fault)"),
        "{out}"
    );
    assert!(
        out.contains("plant safe state at the end: plant_fault"),
        "{out}"
    );
    assert!(
        out.contains(&format!(
            "PLANT FAULT at step {FAULT_TICK}: integration produced a non-finite state"
        )),
        "{out}"
    );
    sys.cleanup().unwrap();
}
