#![allow(dead_code)] // each test binary that includes it uses a part
//! Ctrl-C in each phase of a launch, found rather than guessed from a delay
//! (tests/launcher.rs through `arm-launch`, tests/three_processes.rs through
//! `scripts/launch.sh`).

use std::path::Path;
use std::time::{Duration, Instant};

use system_tests::*;

/// The pid of the running `bin` of namespace `ns` (from /proc).
pub fn pid_of(bin: &str, ns: &str) -> Option<i32> {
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
pub fn processes_of(ns: &str, launcher_pid: i32) -> Vec<String> {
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

/// /proc/PID/status says SIGINT is caught (SigCgt bit 2).
pub fn catches_sigint(pid: i32) -> bool {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("SigCgt:"))
                .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
        })
        .is_some_and(|m| m & (1 << (libc::SIGINT - 1)) != 0)
}

/// A running (not zombie) child of `ppid` whose command line contains every
/// word of `words`.
pub fn child_of(ppid: i32, words: &[&str]) -> Option<i32> {
    for e in std::fs::read_dir("/proc").ok()?.flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let stat = std::fs::read_to_string(e.path().join("stat")).unwrap_or_default();
        // pid (comm) STATE PPID ...
        let mut rest = stat.rsplit(')').next().unwrap_or("").split_whitespace();
        let (state, parent) = (rest.next(), rest.next().and_then(|p| p.parse::<i32>().ok()));
        if parent != Some(ppid) || state == Some("Z") {
            continue;
        }
        let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if words.iter().all(|w| cmd.contains(w)) {
            return Some(pid);
        }
    }
    None
}

/// Where in a launch a SIGINT lands, and how the test finds that moment.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    /// The first instant the launcher catches SIGINT (SigCgt in /proc):
    /// before anything of the system is started.
    First,
    /// `ms` into the 0.5 s timer probe (an `armctl probe` child running).
    Probe { ms: u64 },
    /// The moment the launcher says it started the three: they start up,
    /// make their nodes and services.
    Starting,
    /// The daemon answers, tick 0 (700 ms after the spawn) has not come.
    BeforeTick0,
    /// Past tick 0: the loop runs.
    Running,
}

/// The controller's `--start-at-ns` (tick 0), from its command line.
pub fn tick0_of(ctrl_pid: i32) -> u64 {
    args_of(ctrl_pid)
        .windows(2)
        .find(|w| w[0] == "--start-at-ns")
        .and_then(|w| w[1].parse().ok())
        .unwrap_or_else(|| panic!("no --start-at-ns in {:?}", args_of(ctrl_pid)))
}

/// Starts `program pre_args --namespace NS --out-dir DIR [--no-probe]` (the
/// launcher, or `scripts/launch.sh --no-build`), finds `phase`, sends SIGINT
/// and asserts that it hit that phase, that the launch stopped in order with
/// exit 0, and that nothing is left (processes, iceoryx2).
pub fn sigint_in(ex: &Exclusive, program: &Path, pre_args: &[&str], probe: bool, phase: Phase) {
    let test = format!(
        "lsigint-{}{}",
        format!("{phase:?}")
            .to_lowercase()
            .replace(|c: char| !c.is_ascii_alphanumeric(), ""),
        if probe { "p" } else { "" }
    );
    let ns = namespace(&test);
    let dir = Scratch::new(&test);
    let out_dir = dir.path("run");
    let mut args = pre_args.to_vec();
    args.extend(["--namespace", &ns, "--out-dir", out_dir.to_str().unwrap()]);
    if !probe {
        args.push("--no-probe");
    }
    let log_path = dir.path("launch.out");
    let mut l = Proc::program(program, &args, log_path.clone());
    let launcher_pid = l.pid();
    let what = format!("SIGINT in phase {phase:?} (probe {probe})");
    let deadline = Instant::now() + Duration::from_secs(20);
    let until = |cond: &mut dyn FnMut() -> bool| {
        while !cond() {
            assert!(Instant::now() < deadline, "{what}: the phase never came");
            std::thread::sleep(Duration::from_micros(200));
        }
    };
    let log = |p: &std::path::Path| std::fs::read_to_string(p).unwrap_or_default();
    // Find the phase, signal, and keep what shows that it was that phase.
    let mut probe_pid = None;
    let mut tick0 = None;
    match phase {
        Phase::First => until(&mut || catches_sigint(launcher_pid)),
        Phase::Probe { ms } => {
            until(&mut || {
                probe_pid = child_of(launcher_pid, &["armctl", "probe"]);
                probe_pid.is_some()
            });
            std::thread::sleep(Duration::from_millis(ms));
        }
        Phase::Starting => until(&mut || log(&log_path).contains(": started ")),
        Phase::BeforeTick0 => {
            until(&mut || log(&log_path).contains(": started "));
            let pid = pid_of("controller-daemon", &ns).expect("a controller");
            tick0 = Some(tick0_of(pid));
            // The daemon's control service is there (files, polled: no
            // armctl round trip between it and tick 0).
            let control = ipc_types::Namespace::new(&ns)
                .unwrap()
                .service(ipc_types::topic::CONTROL);
            let nsv = ipc_types::Namespace::new(&ns).unwrap();
            until(&mut || ipc_types::services_left(&nsv).contains(&control));
        }
        Phase::Running => {
            until(&mut || log(&log_path).contains(": started "));
            wait_for_daemon(&ns, Duration::from_secs(20));
            wait_for("100 ticks", Duration::from_secs(20), || tick_of(&ns) > 100);
        }
    }
    let sent_ns = rt_timing::now_ns();
    let probe_alive =
        probe_pid.is_some_and(|p| std::path::Path::new(&format!("/proc/{p}")).exists());
    l.signal(libc::SIGINT);
    let st = l.wait_ok(Duration::from_secs(30));
    let log = l.log_text();
    assert!(st.success(), "{what}: exited {st}:\n{log}");
    let left = processes_of(&ns, launcher_pid);
    assert!(left.is_empty(), "{what}: processes left: {left:?}\n{log}");
    ex.assert_nothing_left(&what);
    // Which phase the signal hit, from what happened after it.
    let started = log.contains(": started ");
    let summary = || read_json(&out_dir.join("controller.json"));
    match phase {
        // Without the probe the launcher spawns the three as soon as its
        // handler is in place: the first instant may fall before or after
        // the spawn. Either way the run did not start: no tick ran.
        Phase::First if !probe => {
            if started {
                assert!(log.contains("stopping (signal)"), "{what}:\n{log}");
                let s = summary();
                assert_eq!(s["ticks"], 0, "{what}: {s}");
                assert_eq!(s["exit"], "SIGTERM", "{what}: {s}");
            }
            assert!(
                log.contains("stopped before the run started"),
                "{what}:\n{log}"
            );
        }
        Phase::First | Phase::Probe { .. } => {
            assert!(
                !started && log.contains("stopped before the run started"),
                "{what}: the system was started:\n{log}"
            );
            assert!(
                !log.contains("machine probe:"),
                "{what}: the probe had finished before the signal:\n{log}"
            );
            if let Phase::Probe { .. } = phase {
                assert!(probe_alive, "{what}: the probe had ended before the signal");
            }
        }
        Phase::Starting => {
            assert!(
                started && log.contains("stopping (signal)"),
                "{what}:\n{log}"
            );
            // Before tick 0: no tick ran (a summary, if the daemon got as
            // far as writing one, has none), and the launcher says so.
            if out_dir.join("controller.json").is_file() {
                assert_eq!(summary()["ticks"], 0, "{what}: {}", summary());
            }
            assert!(
                log.contains("stopped before the run started"),
                "{what}:\n{log}"
            );
        }
        Phase::BeforeTick0 => {
            let tick0 = tick0.unwrap();
            assert!(
                sent_ns < tick0,
                "{what}: the signal came {:.1} ms after tick 0",
                (sent_ns - tick0) as f64 * 1e-6
            );
            let s = summary();
            assert_eq!(s["ticks"], 0, "{what}: {s}");
            assert_eq!(s["exit"], "SIGTERM", "{what}: {s}");
        }
        Phase::Running => {
            let s = summary();
            assert!(s["ticks"].as_u64().unwrap() > 100, "{what}: {s}");
            assert_eq!(s["exit"], "SIGTERM", "{what}: {s}");
        }
    }
    eprintln!(
        "{what}: hit; {}",
        log.lines()
            .rev()
            .find(|l| !l.starts_with("logs:"))
            .unwrap_or("")
    );
}
