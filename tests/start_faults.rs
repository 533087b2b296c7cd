//! Faults at start: bad configuration, an incompatible peer, stale resources of
//! crashed processes, and a plant restart storm.

use std::time::Duration;

use system_tests::*;

const T: Duration = Duration::from_secs(60);
const BINARIES: [&str; 3] = ["controller-daemon", "plant-sim", "trajectory-gen"];

fn ns_of(s: &str) -> ipc_types::Namespace {
    ipc_types::Namespace::new(s).unwrap()
}

/// Runs `bin` with `args` in a fresh namespace and asserts that it refused to
/// start: non-zero exit, the output names every `needle`, and nothing is in
/// iceoryx2's domain afterwards (no service, no node, no shared memory).
fn assert_refused(ex: &Exclusive, bin_name: &str, test: &str, args: &[&str], needles: &[&str]) {
    let ns = namespace(test);
    let mut a: Vec<String> = vec!["--namespace".into(), ns.clone()];
    a.extend(args.iter().map(|s| s.to_string()));
    let dir = Scratch::new(test);
    let mut p = Proc::spawn(bin_name, &a, dir.path("out.log"));
    let st = p.wait_ok(T);
    let out = p.log_text();
    assert!(!st.success(), "{bin_name} {args:?} started anyway:\n{out}");
    for n in needles {
        assert!(
            out.contains(n),
            "{bin_name} {args:?}: output does not name {n:?}:\n{out}"
        );
    }
    ex.assert_nothing_left(&format!("{bin_name} {args:?} refused"));
}

#[test]
fn bad_configs_are_refused_by_every_binary_naming_file_key_and_value_before_anything_starts() {
    let ex = exclusive();
    let dir = Scratch::new("badcfg-classes");
    // The watchdog keys as the canonical file has them (their defaults may be tuned).
    let latch_line = format!(
        "command_latch_ms = {:?}",
        canonical().plant_sim.command_latch_ms
    );
    // (class, text replaced, replacement, what the message must name)
    let classes: [(&str, &str, &str, &[&str]); 8] = [
        (
            "wrong-type",
            "rate_hz = 1000.0",
            "rate_hz = \"fast\"",
            &["rate_hz", "fast"],
        ),
        (
            "negative-timeout",
            &latch_line,
            "command_latch_ms = -3.0",
            &["plant_sim.command_latch_ms = -3"],
        ),
        (
            "zero-timeout",
            &latch_line,
            "command_latch_ms = 0.0",
            &["plant_sim.command_latch_ms = 0"],
        ),
        (
            "latch-below-grace",
            "state_latch_ms = ",
            "state_latch_ms = 5.0 # ",
            &["safety.state_latch_ms = 5"],
        ),
        (
            "negative-gain",
            "kp = [50.0, 50.0]",
            "kp = [50.0, -1.0]",
            &["gains.kp[1] = -1"],
        ),
        (
            "zero-gain",
            "kv = [6.0, 15.0]",
            "kv = [0.0, 15.0]",
            &["gains.kv[0] = 0"],
        ),
        (
            "negative-brake",
            "brake_damping = 0.0",
            "brake_damping = -2.5",
            &["plant_sim.brake_damping = -2.5"],
        ),
        (
            "empty-limits",
            "qd_max = [10.0, 10.0]",
            "qd_max = [10.0, 0.0]",
            &["plant_sim.qd_max[1] = 0"],
        ),
    ];
    for (class, from, to, needles) in classes {
        assert!(scenario::CANONICAL_TOML.contains(from), "{from}");
        let file = dir.path(&format!("{class}.toml"));
        std::fs::write(&file, scenario::CANONICAL_TOML.replacen(from, to, 1)).unwrap();
        let fname = file.to_str().unwrap();
        for b in BINARIES {
            let mut n: Vec<&str> = needles.to_vec();
            n.push(fname);
            assert_refused(&ex, b, &format!("cfg-{class}"), &["--config", fname], &n);
        }
        println!("{class}: refused by all three");
    }
    // A missing file.
    let missing = dir.path("does-not-exist.toml");
    for b in BINARIES {
        assert_refused(
            &ex,
            b,
            "cfg-missing",
            &["--config", missing.to_str().unwrap()],
            &[missing.to_str().unwrap()],
        );
    }
    // Zero and negative timeouts on the command line.
    for v in ["0", "-1"] {
        for b in BINARIES {
            assert_refused(
                &ex,
                b,
                "cfg-peer-timeout",
                &[&format!("--peer-timeout={v}")],
                &["--peer-timeout", v],
            );
        }
    }
}

mod foreign {
    use iceoryx2::prelude::*;

    /// A message of another layout under one of our type names (one field
    /// more): what a peer built from another ipc-types version has.
    macro_rules! foreign {
        ($name:ident, $type_name:literal) => {
            #[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
            #[repr(C)]
            #[type_name($type_name)]
            pub struct $name {
                pub seq: u64,
                pub extra: [f64; 3],
            }
        };
    }
    foreign!(Setpoint, "arm::Setpoint.v1");
    foreign!(TorqueCommand, "arm::TorqueCommand.v1");
    foreign!(LoopTelemetry, "arm::LoopTelemetry.v2");
    foreign!(ControlRequest, "arm::ControlRequest.v3");
    foreign!(ControlReply, "arm::ControlReply.v3");

    /// Same type name as ours, one field more: what a peer built from another
    /// ipc-types version would create.
    #[derive(Debug, Clone, Copy, Default, ZeroCopySend)]
    #[repr(C)]
    #[type_name("arm::JointState.v1")]
    pub struct JointState {
        pub seq: u64,
        pub stamp_ns: u64,
        pub t: f64,
        pub q: [f64; 2],
        pub qd: [f64; 2],
        pub qdd: [f64; 2],
        pub flags: u32,
        pub epoch: u32,
        pub extra: [f64; 2],
    }
}

#[test]
fn plant_refuses_a_joint_state_service_with_an_incompatible_layout() {
    use iceoryx2::prelude::*;
    let ex = exclusive();
    let ns = namespace("layout");
    let name = ns_of(&ns).service(ipc_types::topic::JOINT_STATE);
    let node = ipc_types::create_node("test-foreign-peer").unwrap();
    let svc = node
        .service_builder(&ServiceName::new(&name).unwrap())
        .publish_subscribe::<foreign::JointState>()
        .open_or_create()
        .unwrap();
    assert_ne!(
        core::mem::size_of::<foreign::JointState>(),
        core::mem::size_of::<ipc_types::JointState>()
    );
    let (st, out) = run_to_end("plant-sim", &["--namespace", &ns, "--duration", "1"], T);
    println!("{out}");
    assert!(!st.success(), "plant-sim accepted a foreign layout:\n{out}");
    assert!(
        out.contains("incompatible message layout") && out.contains(&name),
        "{out}"
    );
    drop(svc);
    drop(node);
    ex.assert_nothing_left("after the foreign peer left");
}

/// Runs `bin` (1 s) in namespace `ns`, whose `service` a foreign peer made
/// with another layout: refused at start, naming the layout and the service.
fn assert_layout_refused(bin_name: &str, ns: &str, service: &str) {
    let (st, out) = run_to_end(bin_name, &["--namespace", ns, "--duration", "1"], T);
    assert!(
        !st.success(),
        "{bin_name} accepted a foreign layout of {service}:\n{out}"
    );
    assert!(
        out.contains("incompatible message layout") && out.contains(service),
        "{bin_name}: {out}"
    );
    println!("{bin_name}: refused {service}");
}

/// Every other service a process opens at start, each made by a foreign
/// peer with another layout under our type name: refused by the process
/// that opens it, naming the service (the request-response control service
/// as well as the topics).
#[test]
fn every_service_with_an_incompatible_layout_is_refused_naming_it() {
    use iceoryx2::prelude::*;
    let ex = exclusive();
    let node = ipc_types::create_node("test-foreign-peer").unwrap();
    let name = |ns: &str, topic: &str| ns_of(ns).service(topic);
    let sn = |s: &str| ServiceName::new(s).unwrap();
    // (binary that opens it first, the foreign peer's service)
    let ns = namespace("layout-setpoint");
    let svc = name(&ns, ipc_types::topic::SETPOINT);
    let a = node
        .service_builder(&sn(&svc))
        .publish_subscribe::<foreign::Setpoint>()
        .open_or_create()
        .unwrap();
    assert_layout_refused("trajectory-gen", &ns, &svc);
    let ns = namespace("layout-torque");
    let svc = name(&ns, ipc_types::topic::TORQUE);
    let b = node
        .service_builder(&sn(&svc))
        .publish_subscribe::<foreign::TorqueCommand>()
        .open_or_create()
        .unwrap();
    assert_layout_refused("plant-sim", &ns, &svc);
    let ns = namespace("layout-telemetry");
    let svc = name(&ns, ipc_types::topic::TELEMETRY);
    let c = node
        .service_builder(&sn(&svc))
        .publish_subscribe::<foreign::LoopTelemetry>()
        .open_or_create()
        .unwrap();
    // Telemetry is an output for viewers: the daemon goes on controlling
    // without it (supervisor/stats.rs), and says why, naming the service.
    let (st, out) = run_to_end(
        "controller-daemon",
        &["--namespace", &ns, "--duration", "1"],
        T,
    );
    assert!(
        out.contains("telemetry topic unavailable")
            && out.contains("incompatible message layout")
            && out.contains(&svc),
        "controller-daemon: {out}"
    );
    println!("controller-daemon: ran without {svc} ({st}), naming it");
    let ns = namespace("layout-control");
    let svc = name(&ns, ipc_types::topic::CONTROL);
    let d = node
        .service_builder(&sn(&svc))
        .request_response::<foreign::ControlRequest, foreign::ControlReply>()
        .open_or_create()
        .unwrap();
    assert_layout_refused("controller-daemon", &ns, &svc);
    drop((a, b, c, d));
    drop(node);
    ex.assert_nothing_left("after the foreign peer left");
}

fn in_process_i(law: &str, seconds: f64) -> [f64; 2] {
    in_process(law, seconds).metrics.i()
}

#[test]
fn after_sigkill_of_all_three_a_new_run_in_the_same_namespace_starts_without_manual_steps() {
    let ex = exclusive();
    let test = "stale";
    let mut sys = Run::new(test, "realtime", 5.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(20));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let pids: Vec<u32> = [&sys.traj, &sys.ctrl, &sys.plant]
        .iter()
        .map(|p| p.pid() as u32)
        .collect();
    kill9(&mut sys.plant);
    kill9(&mut sys.ctrl);
    kill9(&mut sys.traj);
    // What the crash left, as a user finds it: the three nodes and the
    // namespace's services (nothing has cleaned: no node of the domain was
    // made or dropped since).
    for p in &pids {
        ex.assert_node_of(*p, "after SIGKILL of all three");
    }
    let left = ipc_types::services_left(&ns_of(&ns));
    println!(
        "after SIGKILL: {}, services of the namespace: {left:?}",
        ex.leftovers()
    );
    assert!(!left.is_empty(), "the crash left no service");
    drop(sys);
    // Same namespace, no manual step: a lockstep run must reproduce the in-process I1/I2.
    let mut sys = Run::new(test, "lockstep", 2.0, "ct-nominal").start();
    assert_eq!(sys.ns, ns);
    sys.finish(T);
    let s = sys.controller_summary();
    let i = in_process_i("ct-nominal", 2.0);
    assert_eq!(f(&s, "i1").to_bits(), i[0].to_bits(), "{s}");
    assert_eq!(f(&s, "i2").to_bits(), i[1].to_bits(), "{s}");
    println!(
        "{}",
        sys.plant
            .log_text()
            .lines()
            .find(|l| l.contains("stale"))
            .unwrap_or("(the controller's or the trajectory's start cleaned first)")
    );
    // The new run's start removed what the crash left, and its end left nothing.
    ex.assert_nothing_left("after the second run");
}

#[test]
fn plant_killed_and_restarted_ten_times_while_controller_and_trajectory_run_works_after_and_leaks_nothing(
) {
    let ex = exclusive();
    let ns = namespace("storm");
    let dir = Scratch::new("storm");
    let start = rt_timing::now_ns() + 500_000_000;
    let c = common_args(&ns, "realtime", 0.0, Some(start));
    let mut traj = Proc::spawn("trajectory-gen", &c, dir.path("traj.log"));
    let mut ctrl = Proc::spawn(
        "controller-daemon",
        &with_args(
            &c,
            &[
                "--status-interval",
                "0",
                "--summary-json",
                dir.path("ctrl.json").to_str().unwrap(),
            ],
        ),
        dir.path("ctrl.log"),
    );
    let mut killed = Vec::new();
    let plant_args = |d: f64, summary: &str| {
        with_args(
            // restarted with the run's time origin, as the launcher would: the
            // plant joins the timeline at the current tick
            &common_args(&ns, "realtime", d, Some(start)),
            &["--summary-json", summary],
        )
    };
    for i in 0..10 {
        let summary = dir.path(&format!("plant{i}.json"));
        let mut p = Proc::spawn(
            "plant-sim",
            &plant_args(0.0, summary.to_str().unwrap()),
            dir.path(&format!("plant{i}.log")),
        );
        // Set up (services open), and the crashed one before it is gone:
        // its start removed it.
        wait_for("the plant set up", T, || {
            p.log_text().contains("plant-sim: namespace ")
        });
        if let Some(prev) = killed.last() {
            ex.assert_no_node_of(&[*prev], &format!("once plant {i} has started"));
        }
        killed.push(p.pid() as u32);
        // let it run a little, then crash it
        std::thread::sleep(Duration::from_millis(150 + 37 * i as u64));
        kill9(&mut p);
        ex.assert_node_of(
            *killed.last().unwrap(),
            &format!("after plant {i}'s SIGKILL"),
        );
    }
    let summary = dir.path("plant-final.json");
    let mut p = Proc::spawn(
        "plant-sim",
        &plant_args(2.0, summary.to_str().unwrap()),
        dir.path("plant-final.log"),
    );
    let final_pid = p.pid() as u32;
    let st = p.wait_ok(T);
    assert!(st.success(), "{}", p.log_text());
    let s = read_json(&summary);
    println!(
        "after 10 SIGKILLs: steps {} e2e count {} accepted {} rejected {} zero-torque {} late {} safe {}",
        s["steps"], s["e2e_ns"]["count"], s["accepted_commands"], s["rejected"], s["zero_torque_steps"], s["late_commands"], s["safe_state"]
    );
    assert_eq!(s["steps"].as_u64().unwrap(), 2000, "{s}");
    // States flow and torques answer them, all through the run: the plant's
    // command watchdog would latch (safe_state) had they stopped for its
    // latch time. How many of the 2000 are answered is the machine's load
    // (a realtime controller skips the periods it cannot meet: 1443 seen
    // beside a build), so the count asks only for most of them.
    assert!(s["safe_state"].is_null(), "{s}");
    assert!(s["e2e_ns"]["count"].as_u64().unwrap() > 1000, "{s}");
    assert!(s["accepted_commands"].as_u64().unwrap() > 1000, "{s}");
    // No resource of the ten crashed plants is left: their nodes were removed
    // (by the next plant's start-up), and the final plant left nothing of
    // its own (the controller and the trajectory still run).
    ex.assert_no_node_of(&killed, "after the final plant's run");
    ex.assert_no_node_of(&[final_pid], "after the final plant's run");
    {
        use iceoryx2::prelude::PortFactory;
        let node = probe_node();
        let svc = ipc_types::state_service(&node, &ns_of(&ns)).unwrap();
        assert_eq!(
            svc.dynamic_config().number_of_publishers(),
            0,
            "state publishers left"
        );
    }
    // The controller saw the end of the final run and stopped by itself.
    let cs = ctrl.wait_ok(T);
    assert!(cs.success(), "{}", ctrl.log_text());
    stop_ok(&mut traj, T);
    ex.assert_nothing_left("after the controller and the trajectory stopped");
}
