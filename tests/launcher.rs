//! The launcher as a user runs it (`scripts/launch.sh`, or `arm-launch`
//! itself): restart policies, the default policy, and Ctrl-C at any moment.
//! Real processes, real iceoryx2, the default configuration.

use std::time::Duration;

use system_tests::*;

#[path = "sigint_phases.rs"]
mod sigint_phases;
use sigint_phases::*;

/// Starts `program args` (the launcher) with stdout and stderr into `log`.
fn start_launcher(program: &std::path::Path, args: &[&str], log: std::path::PathBuf) -> Proc {
    Proc::program(program, args, log)
}

/// The pids the launcher says it started ("started NAME (pid N), ...").
fn started_pids(log: &str) -> Vec<u32> {
    log.lines()
        .filter(|l| l.contains(": started ") || l.contains(" restarted as pid "))
        .flat_map(|l| {
            l.split("pid ")
                .skip(1)
                .filter_map(|r| {
                    r.split(|c: char| !c.is_ascii_digit())
                        .next()
                        .and_then(|n| n.parse().ok())
                })
                .collect::<Vec<u32>>()
        })
        .collect()
}

fn sigkill(pid: i32) {
    // SAFETY: the pid of a plant this test's launcher started, read from
    // /proc just before (a running, not reaped process).
    unsafe { libc::kill(pid, libc::SIGKILL) };
}

/// `--restart plant=on-failure`, through `scripts/launch.sh`: a plant killed
/// with SIGKILL comes back (a new pid, joint states flow again), the
/// controller stays in hold (stale_state, README failure case 2) until
/// `armctl reset`, then tracks again; Ctrl-C then leaves nothing behind.
#[test]
fn with_restart_on_failure_a_killed_plant_comes_back_and_the_controller_holds_until_reset() {
    let ex = exclusive();
    let ns = namespace("lrestart");
    let dir = Scratch::new("lrestart");
    let out_dir = dir.path("run");
    let launch = repo_root().join("scripts/launch.sh");
    let mut l = start_launcher(
        &launch,
        &[
            "--no-build",
            "--no-probe",
            "--namespace",
            &ns,
            "--out-dir",
            out_dir.to_str().unwrap(),
            "--restart",
            "plant=on-failure,max=3",
        ],
        dir.path("launch.out"),
    );
    let launcher_pid = l.pid();
    wait_for_daemon(&ns, Duration::from_secs(20));
    wait_for("500 ticks", Duration::from_secs(20), || tick_of(&ns) > 500);
    let s = status(&ns);
    assert!(
        s["safe_state"].is_null(),
        "not tracking before the kill: {s}"
    );
    let old = pid_of("plant-sim", &ns).expect("a running plant");

    sigkill(old);
    let mut new = None;
    wait_for("a restarted plant", Duration::from_secs(10), || {
        new = pid_of("plant-sim", &ns).filter(|p| *p != old);
        new.is_some()
    });
    let new = new.unwrap();
    wait_for("stale_state", Duration::from_secs(5), || {
        status(&ns)["safe_state"] == "stale_state"
    });
    // Joint states flow again, from the new plant (it publishes on the run's
    // timeline: its seq is the tick since the shared origin).
    let watch = StateWatch::start(&ns);
    wait_for(
        "100 fresh joint states from the restarted plant",
        Duration::from_secs(10),
        || watch.fresh() > 100,
    );
    watch.finish();
    assert_eq!(
        pid_of("plant-sim", &ns),
        Some(new),
        "the restarted plant died"
    );
    // ... and the controller uses them but stays latched until the reset.
    let s = status(&ns);
    assert_eq!(
        s["safe_state"], "stale_state",
        "left hold without a reset: {s}"
    );
    let log = l.log_text();
    assert!(
        log.contains(&format!("plant-sim restarted as pid {new}")),
        "{log}"
    );

    let (code, out, err) = armctl(&["reset", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(out.contains("left hold"), "{out}");
    // Re-entry takes 2 s; then the error is that of normal tracking.
    std::thread::sleep(Duration::from_millis(2500));
    let rec = Recorder::start(&ns);
    std::thread::sleep(Duration::from_millis(500));
    let (_, tele) = rec.finish();
    let s = status(&ns);
    assert!(
        s["safe_state"].is_null(),
        "still holding after the reset: {s}"
    );
    assert!(tele.len() > 100, "{} telemetry records", tele.len());
    let max_e = tele
        .iter()
        .map(|r| r.e[0].abs().max(r.e[1].abs()))
        .fold(0.0, f64::max);
    assert!(max_e < 0.15, "tracking error after the reset {max_e}");

    l.signal(libc::SIGINT);
    let st = l.wait_ok(Duration::from_secs(30));
    let log = l.log_text();
    assert!(st.success(), "launcher exited {st}:\n{log}");
    let left = processes_of(&ns, launcher_pid);
    assert!(left.is_empty(), "processes left: {left:?}");
    ex.assert_nothing_left("after the launcher's exit");
    assert_eq!(count_lines(&log, "restarting it in"), 1, "{log}");
}

/// Without `--restart` (the default policy), a plant that dies stops the
/// whole system: the launcher stops the others, exits non-zero, restarts
/// nothing and leaves nothing behind.
#[test]
fn by_default_a_plant_that_dies_stops_the_whole_system() {
    let ex = exclusive();
    let ns = namespace("lnorestart");
    let dir = Scratch::new("lnorestart");
    let out_dir = dir.path("run");
    let mut l = start_launcher(
        &bin("arm-launch"),
        &[
            "--no-probe",
            "--namespace",
            &ns,
            "--out-dir",
            out_dir.to_str().unwrap(),
        ],
        dir.path("launch.out"),
    );
    let launcher_pid = l.pid();
    wait_for_daemon(&ns, Duration::from_secs(20));
    wait_for("200 ticks", Duration::from_secs(20), || tick_of(&ns) > 200);
    let plant = pid_of("plant-sim", &ns).expect("a running plant");
    sigkill(plant);
    // What the crash left is there until someone cleans it (the launcher,
    // at its end, or the other processes dropping their nodes).
    let st = l.wait_ok(Duration::from_secs(30));
    let log = l.log_text();
    assert_eq!(st.code(), Some(1), "launcher exited {st}:\n{log}");
    assert!(log.contains("plant-sim failed"), "{log}");
    assert!(
        !log.contains("restarting it in") && !log.contains("restarted as pid"),
        "{log}"
    );
    let left = processes_of(&ns, launcher_pid);
    assert!(left.is_empty(), "processes left: {left:?}");
    let pids = started_pids(&log);
    assert_eq!(pids.len(), 3, "{log}");
    ex.assert_nothing_left("after the launcher's exit");
    // the controller made its controlled stop (SIGTERM from the launcher)
    let c = read_json(&out_dir.join("controller.json"));
    assert_eq!(c["exit"], "SIGTERM", "{c}");
}

/// Ctrl-C in every phase of a launch, as a user starts it (realtime, the
/// timer probe first) and with `--no-probe`: the signal is sent once the
/// phase is under way (each phase is found, not guessed from a delay), and
/// the test asserts that the signal hit that phase, from what the launcher
/// and the processes then did. Every time: an ordered stop, exit 0, no
/// process and nothing of iceoryx2 left. "First" is the first instant at
/// which the launcher's process catches SIGINT: before that instant, during
/// exec(2) and the dynamic loader, the kernel's default action applies to
/// any program.
#[test]
fn sigint_in_every_phase_of_a_launch_stops_in_order_exits_0_and_leaves_nothing() {
    let ex = exclusive();
    for phase in [
        Phase::First,
        Phase::Probe { ms: 10 },
        Phase::Probe { ms: 50 },
        Phase::Probe { ms: 300 },
    ] {
        sigint_in(&ex, &bin("arm-launch"), &[], true, phase);
    }
    for phase in [
        Phase::First,
        Phase::Starting,
        Phase::BeforeTick0,
        Phase::Running,
    ] {
        sigint_in(&ex, &bin("arm-launch"), &[], false, phase);
    }
}
