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
/// start: non-zero exit, the output names every `needle`, and nothing of the
/// namespace exists afterwards (no service, no node of its pid).
fn assert_refused(bin_name: &str, test: &str, args: &[&str], needles: &[&str]) {
    let ns = namespace(test);
    let mut a: Vec<String> = vec!["--namespace".into(), ns.clone()];
    a.extend(args.iter().map(|s| s.to_string()));
    let dir = Scratch::new(test);
    let mut p = Proc::spawn(bin_name, &a, dir.path("out.log"));
    let pid = p.pid() as u32;
    let st = p.wait_ok(T);
    let out = p.log_text();
    assert!(!st.success(), "{bin_name} {args:?} started anyway:\n{out}");
    for n in needles {
        assert!(
            out.contains(n),
            "{bin_name} {args:?}: output does not name {n:?}:\n{out}"
        );
    }
    let left = ipc_types::services_left(&ns_of(&ns));
    assert!(
        left.is_empty(),
        "{bin_name} {args:?}: left services {left:?}"
    );
    let (alive, dead) = nodes_of(&[pid]);
    assert!(
        alive.is_empty() && dead.is_empty(),
        "{bin_name}: nodes {alive:?} {dead:?}"
    );
}

#[test]
fn bad_configs_are_refused_by_every_binary_naming_file_key_and_value_before_anything_starts() {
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
            assert_refused(b, &format!("cfg-{class}"), &["--config", fname], &n);
        }
        println!("{class}: refused by all three");
    }
    // A missing file.
    let missing = dir.path("does-not-exist.toml");
    for b in BINARIES {
        assert_refused(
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
    let left = ipc_types::services_left(&ns_of(&ns));
    assert!(left.is_empty(), "{left:?}");
}

fn in_process_i(law: &str, seconds: f64) -> [f64; 2] {
    in_process(law, seconds).metrics.i()
}

#[test]
fn after_sigkill_of_all_three_a_new_run_in_the_same_namespace_starts_without_manual_steps() {
    let test = "stale";
    let mut sys = Run::new(test, "realtime", 5.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    std::thread::sleep(Duration::from_millis(1500));
    let pids: Vec<u32> = [&sys.traj, &sys.ctrl, &sys.plant]
        .iter()
        .map(|p| p.pid() as u32)
        .collect();
    kill9(&mut sys.plant);
    kill9(&mut sys.ctrl);
    kill9(&mut sys.traj);
    // What the crash left (other tests' processes may already be cleaning it up).
    let (_, dead) = nodes_of(&pids);
    println!(
        "after SIGKILL: {} dead nodes of ours, services of the namespace: {:?}",
        dead.len(),
        ipc_types::services_left(&ns_of(&ns))
    );
    drop(sys);
    // Same namespace, no manual step: a lockstep run must reproduce the in-process I1/I2.
    let mut sys = Run::new(test, "lockstep", 2.0, "ct-nominal").start();
    assert_eq!(sys.ns, ns);
    sys.finish(T);
    let s = sys.controller_summary();
    let i = in_process_i("ct-nominal", 2.0);
    assert_eq!(f(&s, "i1").to_bits(), i[0].to_bits(), "{s}");
    assert_eq!(f(&s, "i2").to_bits(), i[1].to_bits(), "{s}");
    let plant_log = sys.plant.log_text();
    println!(
        "{}",
        plant_log
            .lines()
            .find(|l| l.contains("stale"))
            .unwrap_or("(another process cleaned first)")
    );
    let (alive, dead) = nodes_of(&pids);
    assert!(
        alive.is_empty() && dead.is_empty(),
        "crashed nodes left: {alive:?} {dead:?}"
    );
    let left = ipc_types::services_left(&ns_of(&ns));
    assert!(left.is_empty(), "{left:?}");
}

#[test]
fn plant_killed_and_restarted_ten_times_while_controller_and_trajectory_run_works_after_and_leaks_nothing(
) {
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
        killed.push(p.pid() as u32);
        // tick 0 is 300 ms after its start; let it run a little.
        std::thread::sleep(Duration::from_millis(450 + 37 * i as u64));
        kill9(&mut p);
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
    // States flow and torques answer them.
    assert!(s["e2e_ns"]["count"].as_u64().unwrap() > 1500, "{s}");
    assert!(s["accepted_commands"].as_u64().unwrap() > 1500, "{s}");
    // No resource of the ten crashed plants is left: their nodes were removed
    // (by the next plant's start-up), and none is alive.
    let (alive, dead) = nodes_of(&killed);
    assert!(
        alive.is_empty() && dead.is_empty(),
        "crashed plants left nodes: alive {alive:?}, dead {dead:?}"
    );
    let (alive, dead) = nodes_of(&[final_pid]);
    assert!(alive.is_empty() && dead.is_empty(), "{alive:?} {dead:?}");
    {
        use iceoryx2::prelude::PortFactory;
        let node = ipc_types::create_node("test-probe").unwrap();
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
    let left = ipc_types::services_left(&ns_of(&ns));
    assert!(left.is_empty(), "{left:?}");
}
