//! The launcher as a user runs it (`scripts/launch.sh`, or `arm-launch`
//! itself): restart policies, the default policy, and Ctrl-C at any moment.
//! Real processes, real iceoryx2, the default configuration.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use system_tests::*;

/// Starts `program args` (the launcher) with stdout and stderr into `log`.
fn start_launcher(program: &std::path::Path, args: &[&str], log: std::path::PathBuf) -> Proc {
    let f = std::fs::File::create(&log).unwrap();
    let child = Command::new(program)
        .args(args)
        .current_dir(repo_root())
        .stdin(Stdio::null())
        .stdout(f.try_clone().unwrap())
        .stderr(f)
        .spawn()
        .unwrap_or_else(|e| panic!("spawn {}: {e}", program.display()));
    Proc::from_child("launcher", child, log)
}

/// The pid of the running `bin` of namespace `ns` (from /proc).
fn pid_of(bin: &str, ns: &str) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let args: Vec<String> = String::from_utf8_lossy(&cmd)
            .split('\0')
            .map(str::to_string)
            .collect();
        let is_bin = args
            .first()
            .is_some_and(|a| a.rsplit('/').next() == Some(bin));
        let in_ns = args.windows(2).any(|w| w[0] == "--namespace" && w[1] == ns);
        // not a zombie (a reaped-soon process of the namespace is not running)
        let state = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        let zombie = state
            .rsplit(')')
            .next()
            .is_some_and(|r| r.trim_start().starts_with('Z'));
        if is_bin && in_ns && !zombie {
            return Some(pid);
        }
    }
    None
}

/// Every process whose command line names namespace `ns`, but the launcher.
fn processes_of(ns: &str, launcher_pid: i32) -> Vec<String> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        if e.file_name().to_string_lossy() == launcher_pid.to_string() {
            continue;
        }
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let args: Vec<String> = String::from_utf8_lossy(&cmd)
                .split('\0')
                .map(str::to_string)
                .collect();
            if args.windows(2).any(|w| w[0] == "--namespace" && w[1] == ns) {
                found.push(args.join(" "));
            }
        }
    }
    found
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
    std::thread::sleep(Duration::from_millis(800));
    let polls = watch.finish();
    let fresh = polls.iter().filter(|p| p.2).count();
    assert!(
        fresh > 100,
        "{fresh} fresh joint states in 800 ms from the restarted plant"
    );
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
    let mut pids = started_pids(&log);
    pids.push(old as u32);
    assert_nothing_left(&ns, &pids);
    assert_eq!(count_lines(&log, "restarting it in"), 1, "{log}");
}

/// Without `--restart` (the default policy), a plant that dies stops the
/// whole system: the launcher stops the others, exits non-zero, restarts
/// nothing and leaves nothing behind.
#[test]
fn by_default_a_plant_that_dies_stops_the_whole_system() {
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
    assert_nothing_left(&ns, &pids);
    // the controller made its controlled stop (SIGTERM from the launcher)
    let c = read_json(&out_dir.join("controller.json"));
    assert_eq!(c["exit"], "SIGTERM", "{c}");
}

/// /proc/PID/status says SIGINT is caught (SigCgt bit 2).
fn catches_sigint(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("SigCgt:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|m| m & (1 << (libc::SIGINT - 1)) != 0)
}

/// Ctrl-C 0, 10, 50 and 400 ms after the launcher starts, as a user starts
/// it (realtime: the timer probe runs first, 0.5 s in which nothing of the
/// system runs yet) and with `--no-probe` (the three start at once: the
/// signal comes while they start, connect, wait for tick 0). Every time: an
/// ordered stop, exit 0, no process and no iceoryx2 service or node of the
/// run left. "0 ms" is the first instant at which the launcher's process
/// catches SIGINT (SigCgt in /proc): before that instant, during exec(2) and
/// the dynamic loader, the kernel's default action applies to any program.
#[test]
fn sigint_at_0_10_50_and_400_ms_after_the_start_stops_in_order_exits_0_and_leaves_nothing() {
    for probe in [true, false] {
        for delay_ms in [0u64, 10, 50, 400] {
            sigint_after(probe, delay_ms);
        }
    }
}

fn sigint_after(probe: bool, delay_ms: u64) {
    let test = format!("lsigint{delay_ms}{}", if probe { "p" } else { "" });
    let ns = namespace(&test);
    let dir = Scratch::new(&test);
    let out_dir = dir.path("run");
    let mut args = vec!["--namespace", &ns, "--out-dir", out_dir.to_str().unwrap()];
    if !probe {
        args.push("--no-probe");
    }
    let mut l = start_launcher(&bin("arm-launch"), &args, dir.path("launch.out"));
    let spawned = Instant::now();
    let launcher_pid = l.pid();
    if delay_ms == 0 {
        let deadline = spawned + Duration::from_secs(5);
        while !catches_sigint(launcher_pid) {
            assert!(
                Instant::now() < deadline,
                "the launcher never caught SIGINT"
            );
            std::thread::sleep(Duration::from_micros(200));
        }
    } else {
        std::thread::sleep(Duration::from_millis(delay_ms).saturating_sub(spawned.elapsed()));
    }
    l.signal(libc::SIGINT);
    let st = l.wait_ok(Duration::from_secs(30));
    let log = l.log_text();
    let what = format!("SIGINT at {delay_ms} ms (probe {probe})");
    assert!(st.success(), "{what}: exited {st}:\n{log}");
    let left = processes_of(&ns, launcher_pid);
    assert!(left.is_empty(), "{what}: processes left: {left:?}\n{log}");
    // pids only if it had started the three
    let pids = started_pids(&log);
    if pids.is_empty() {
        assert!(log.contains("stopped before the run started"), "{log}");
        let services = ipc_types::services_left(&ipc_types::Namespace::new(&ns).unwrap());
        assert!(services.is_empty(), "{what}: {services:?}");
    } else {
        assert_nothing_left(&ns, &pids);
    }
    eprintln!(
        "{what}: {}",
        if pids.is_empty() {
            "before anything of the system was started"
        } else {
            "after the three were started"
        }
    );
}
