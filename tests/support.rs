//! Helpers for tests that start the real processes.
//!
//! Every test gets its own namespace, so tests run in parallel without seeing
//! each other; every test binary its own iceoryx2 domain ([`leftovers`]).
//! Every process a test starts is a [`launcher::Child`] (wrapped in [`Proc`]):
//! it dies with the test process and is stopped (SIGTERM, then SIGKILL
//! after 3 s) on drop, so a failing test leaves nothing running. Every wait
//! is bounded.

use std::path::{Path, PathBuf};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

#[path = "leftovers.rs"]
pub mod leftovers;
pub use leftovers::{enter, exclusive, Exclusive, Leftovers};

/// Directory of the release binaries (the test executable lives in `deps/` below it).
pub fn bin_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    exe.parent()
        .and_then(Path::parent)
        .expect("target/<profile>/deps")
        .to_path_buf()
}

pub fn bin(name: &str) -> PathBuf {
    let p = bin_dir().join(name);
    assert!(
        p.exists(),
        "{} missing: run the tests with scripts/test.sh (it builds the binaries first)",
        p.display()
    );
    p
}

pub fn repo_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A namespace unique to this test and process.
pub fn namespace(test: &str) -> String {
    enter();
    format!("t-{test}-{}", std::process::id())
}

/// A scratch directory for one test, removed on drop.
pub struct Scratch(pub PathBuf);
impl Scratch {
    pub fn new(test: &str) -> Self {
        enter();
        let p = std::env::temp_dir().join(format!("arm-test-{test}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        Self(p)
    }
    pub fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}
impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// A child process of a test: one of the three (started as the launcher
/// starts them), or any other program (`armctl`, `hostile-peer`,
/// `fault-inject`, `arm-launch`, `scripts/launch.sh`), all through
/// [`launcher::Child`]: it dies with the test process, and is stopped
/// (SIGTERM, then SIGKILL after 3 s) on drop.
pub struct Proc {
    pub name: String,
    child: launcher::Child,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `name` (a binary of this build) with `args`, stdout and stderr
    /// into `log`.
    pub fn spawn(name: &str, args: &[String], log: PathBuf) -> Proc {
        enter();
        let spec = match launcher::Process::from_name(name) {
            Some(p) => launcher::ChildSpec::new(p, &bin_dir()),
            None => launcher::ChildSpec::new_tool(bin(name)),
        };
        let child = launcher::Child::spawn(spec.args(args).log(&log))
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Proc::launched(child, log)
    }

    /// Starts any program (e.g. `scripts/launch.sh`) with `args`, stdout and
    /// stderr into `log`.
    pub fn program(program: &Path, args: &[&str], log: PathBuf) -> Proc {
        enter();
        let spec = launcher::ChildSpec::new_tool(program.to_path_buf())
            .args(args)
            .log(&log);
        let child = launcher::Child::spawn(spec)
            .unwrap_or_else(|e| panic!("spawn {}: {e}", program.display()));
        Proc::launched(child, log)
    }

    /// Wraps a child the launcher started.
    pub fn launched(child: launcher::Child, log: PathBuf) -> Proc {
        Proc {
            name: child.name(),
            child,
            log,
        }
    }

    /// The child's pid, or -1 once it has been reaped (`wait_*`, [`kill9`]):
    /// capture it before, for node checks after the exit.
    pub fn pid(&self) -> i32 {
        self.child.running_pid().map_or(-1, |p| p as i32)
    }

    pub fn signal(&self, sig: i32) {
        let _ = self.child.signal(sig);
    }

    /// True while the process runs (it has not exited).
    pub fn alive(&mut self) -> bool {
        self.child.try_reap().is_none()
    }

    /// How it ended, once reaped.
    pub fn exit(&self) -> Option<launcher::Exit> {
        self.child.exit()
    }

    /// Starts it again with the same arguments (for one of the three: the
    /// same time origin), appending to its log. It must have exited (e.g.
    /// [`kill9`]).
    pub fn restart(&mut self) {
        self.child
            .respawn()
            .unwrap_or_else(|e| panic!("restart {}: {e}", self.name));
    }

    /// Waits at most `timeout` for the process to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        self.child.wait_timeout(timeout).map(|e| e.status)
    }

    /// Waits for exit, panicking with the log if it takes longer than `timeout`.
    pub fn wait_ok(&mut self, timeout: Duration) -> ExitStatus {
        match self.wait_timeout(timeout) {
            Some(s) => s,
            None => panic!(
                "{} did not exit within {timeout:?}; log:\n{}",
                self.name,
                self.log_text()
            ),
        }
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}

impl Drop for Proc {
    fn drop(&mut self) {
        let (_, killed) = self.child.stop(Duration::from_secs(3));
        if killed {
            ipc_types::cleanup_dead_nodes();
        }
    }
}

/// The launcher's builder as the tests use it: namespace `ns`, logs (stdout
/// and stderr) and summaries in `dir`, the binaries of this build, no
/// pinning, tick 0 500 ms after the spawn; realtime until stopped unless set.
pub fn system_builder(ns: &str, dir: &Scratch) -> launcher::SystemBuilder {
    enter();
    launcher::SystemBuilder::new(ns)
        .bin_dir(launcher::BinDir::unchecked(bin_dir()))
        .out_dir(&dir.0)
        .stdout(launcher::Stdout::Log)
        .pinning(launcher::Pinning::Off)
        .start_delay(Duration::from_millis(500))
}

/// The three children of a launched system, one [`Proc`] each (trajectory,
/// controller, plant), for tests that stop, kill or restart them one by one.
pub fn procs_of(sys: launcher::System) -> (Proc, Proc, Proc) {
    let logs = launcher::Process::ALL.map(|p| sys.log_path(p));
    let [traj, ctrl, plant] = sys.into_children();
    let [tl, cl, pl] = logs;
    (
        Proc::launched(traj, tl),
        Proc::launched(ctrl, cl),
        Proc::launched(plant, pl),
    )
}

/// The three processes of one system.
pub struct System {
    pub traj: Proc,
    pub ctrl: Proc,
    pub plant: Proc,
    pub ns: String,
    pub dir: Scratch,
}

/// Options for a system run.
pub struct Run<'a> {
    pub test: &'a str,
    pub mode: &'a str,
    pub duration: f64,
    pub controller: &'a str,
    pub common: Vec<String>,
    pub ctrl_extra: Vec<String>,
    pub plant_extra: Vec<String>,
    pub traj_extra: Vec<String>,
    /// Replacements applied to the canonical scenario (written to a file and
    /// passed as --config to all three).
    pub config_edits: Vec<(String, String)>,
}

impl<'a> Run<'a> {
    /// Passes `--config PATH` to all three (e.g. [`strict_rt_config`]). Not
    /// together with `config_edits`, which write their own `--config`.
    pub fn with_config(mut self, path: &Path) -> Self {
        self.common.push("--config".into());
        self.common.push(path.display().to_string());
        self
    }

    pub fn new(test: &'a str, mode: &'a str, duration: f64, controller: &'a str) -> Self {
        Self {
            test,
            mode,
            duration,
            controller,
            common: vec![],
            ctrl_extra: vec![],
            plant_extra: vec![],
            traj_extra: vec![],
            config_edits: vec![],
        }
    }

    /// The launcher's builder for this run (namespace, mode, duration,
    /// controller, config, extras; logs and summaries in `dir`; no pinning,
    /// tick 0 500 ms after the spawn).
    pub fn builder(self, dir: &Scratch) -> (launcher::SystemBuilder, String) {
        let ns = namespace(self.test);
        let mode = launcher::Mode::parse(self.mode)
            .unwrap_or_else(|| panic!("mode {:?}: want realtime or lockstep", self.mode));
        let mut b = system_builder(&ns, dir)
            .mode(mode)
            .duration(self.duration)
            .controller(self.controller);
        if !self.config_edits.is_empty() {
            let mut text = scenario::CANONICAL_TOML.to_string();
            for (a, b) in &self.config_edits {
                assert!(
                    text.contains(a.as_str()),
                    "config edit: {a:?} not in the canonical scenario"
                );
                text = text.replacen(a.as_str(), b, 1);
            }
            assert!(
                !self.common.iter().any(|a| a == "--config"),
                "config_edits and with_config cannot be combined"
            );
            let path = dir.path("scenario.toml");
            std::fs::write(&path, text).unwrap();
            b = b.config(path);
        }
        let mut ce = vec!["--status-interval".to_string(), "0".into()];
        ce.extend(self.ctrl_extra);
        for (p, extra) in [
            (launcher::Process::Trajectory, &self.traj_extra),
            (launcher::Process::Controller, &ce),
            (launcher::Process::Plant, &self.plant_extra),
        ] {
            b = b.args(p, self.common.iter().chain(extra.iter()));
        }
        (b, ns)
    }

    pub fn start(self) -> System {
        let dir = Scratch::new(self.test);
        let (b, ns) = self.builder(&dir);
        let sys = b
            .spawn()
            .unwrap_or_else(|e| panic!("start the system: {e}"));
        let (traj, ctrl, plant) = procs_of(sys);
        System {
            traj,
            ctrl,
            plant,
            ns,
            dir,
        }
    }
}

impl System {
    /// Waits for all three to exit successfully; panics with their logs otherwise.
    pub fn finish(&mut self, timeout: Duration) {
        let mut failed = Vec::new();
        for p in [&mut self.plant, &mut self.ctrl, &mut self.traj] {
            let s = p.wait_ok(timeout);
            if !s.success() {
                failed.push(format!("{} exited with {s}", p.name));
            }
        }
        // One process's failure is often another's cause: show all three logs.
        assert!(
            failed.is_empty(),
            "{}; logs:\n{}",
            failed.join(", "),
            [&self.plant, &self.ctrl, &self.traj]
                .iter()
                .map(|p| format!("--- {} ---\n{}", p.name, p.log_text()))
                .collect::<String>()
        );
    }

    pub fn json(&self, f: &str) -> serde_json::Value {
        let p = self.dir.path(f);
        let t = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        serde_json::from_str(&t).unwrap()
    }

    pub fn controller_summary(&self) -> serde_json::Value {
        self.json("controller.json")
    }
}

pub fn f(v: &serde_json::Value, k: &str) -> f64 {
    v.get(k)
        .and_then(|x| x.as_f64())
        .unwrap_or_else(|| panic!("no number {k} in {v}"))
}

/// Runs a binary to completion with a bound, returning (status, stdout+stderr).
pub fn run_to_end(name: &str, args: &[&str], timeout: Duration) -> (ExitStatus, String) {
    let dir = std::env::temp_dir();
    let log = dir.join(format!(
        "arm-run-{}-{}-{}.log",
        name,
        std::process::id(),
        rt_timing::now_ns()
    ));
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    let mut p = Proc::spawn(name, &args, log.clone());
    let s = p.wait_ok(timeout);
    let text = p.log_text();
    let _ = std::fs::remove_file(log);
    (s, text)
}

/// An `armctl` started by [`armctl_start`], its stdout and stderr in files.
pub struct ArmctlRun {
    child: launcher::Child,
    args: Vec<String>,
    out: PathBuf,
    err: PathBuf,
}

impl ArmctlRun {
    /// Waits (at most `timeout`, then stops it and panics) and returns (exit
    /// code, stdout, stderr).
    pub fn finish(mut self, timeout: Duration) -> (i32, String, String) {
        let e = self.child.wait_timeout(timeout);
        let read = |p: &Path| std::fs::read_to_string(p).unwrap_or_default();
        let (out, err) = (read(&self.out), read(&self.err));
        let _ = std::fs::remove_file(&self.out);
        let _ = std::fs::remove_file(&self.err);
        match e {
            Some(e) => (e.code(), out, err),
            None => {
                self.child.stop(Duration::from_secs(1));
                panic!(
                    "armctl {:?} did not finish within {timeout:?}: {out} {err}",
                    self.args
                )
            }
        }
    }
}

/// Starts `armctl ARGS` (it dies with the test process, and is stopped if
/// the [`ArmctlRun`] is dropped unfinished).
pub fn armctl_start(args: &[&str]) -> ArmctlRun {
    use std::sync::atomic::{AtomicU64, Ordering};
    static N: AtomicU64 = AtomicU64::new(0);
    enter();
    let base = std::env::temp_dir().join(format!(
        "arm-armctl-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::Relaxed)
    ));
    let (out, err) = (base.with_extension("out"), base.with_extension("err"));
    let spec = launcher::ChildSpec::new_tool(bin("armctl"))
        .args(args)
        .stdout(launcher::Output::File(out.clone()))
        .stderr(launcher::Output::File(err.clone()));
    let child = launcher::Child::spawn(spec).expect("spawn armctl");
    ArmctlRun {
        child,
        args: args.iter().map(|s| s.to_string()).collect(),
        out,
        err,
    }
}

/// Runs `armctl ARGS` (bounded), returning (exit code, stdout, stderr).
pub fn armctl(args: &[&str]) -> (i32, String, String) {
    armctl_start(args).finish(Duration::from_secs(20))
}

/// The arguments a running process was started with (to restart it alike).
pub fn args_of(pid: i32) -> Vec<String> {
    std::fs::read_to_string(format!("/proc/{pid}/cmdline"))
        .unwrap_or_else(|e| panic!("/proc/{pid}/cmdline: {e}"))
        .split('\0')
        .skip(1)
        .filter(|s| !s.is_empty())
        .map(str::to_string)
        .collect()
}

/// The daemon's current tick (0 if it does not say).
pub fn tick_of(ns: &str) -> u64 {
    status(ns)["tick"].as_u64().unwrap_or(0)
}

/// `armctl status --json` of a namespace.
pub fn status(ns: &str) -> serde_json::Value {
    let (code, out, err) = armctl(&["status", "--json", "--namespace", ns, "--timeout", "5"]);
    assert_eq!(code, 0, "status failed: {out} {err}");
    serde_json::from_str(&out).unwrap_or_else(|e| panic!("status JSON {out}: {e}"))
}

/// Waits until the daemon of `ns` answers, at most `timeout`.
pub fn wait_for_daemon(ns: &str, timeout: Duration) {
    let deadline = Instant::now() + timeout;
    loop {
        let (code, _, _) = armctl(&["status", "--json", "--namespace", ns, "--timeout", "1"]);
        if code == 0 {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "daemon of {ns} did not answer within {timeout:?}"
        );
    }
}

/// Records every torque command and telemetry record of a namespace in a thread.
pub struct Recorder {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    /// max(|e1|, |e2|) of the newest telemetry record, as f64 bits (NaN before any).
    latest_e: std::sync::Arc<std::sync::atomic::AtomicU64>,
    /// Telemetry records whose state_seq is above the previous record's.
    state_steps: std::sync::Arc<std::sync::atomic::AtomicU64>,
    handle: Option<
        std::thread::JoinHandle<(Vec<ipc_types::TorqueCommand>, Vec<ipc_types::LoopTelemetry>)>,
    >,
}

impl Recorder {
    pub fn start(ns: &str) -> Self {
        enter();
        let ns = ipc_types::Namespace::new(ns).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let latest_e = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(f64::NAN.to_bits()));
        let latest2 = latest_e.clone();
        let state_steps = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let steps2 = state_steps.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let node = ipc_types::create_node("test-recorder").unwrap();
            let tq = ipc_types::torque_service(&node, &ns).unwrap();
            let tq_sub =
                ipc_types::subscriber(&tq, "torque", ipc_types::TORQUE_RECORD_BUFFER).unwrap();
            let tm = ipc_types::telemetry_service(&node, &ns).unwrap();
            let tm_sub =
                ipc_types::subscriber(&tm, "telemetry", ipc_types::TELEMETRY_BUFFER).unwrap();
            ready_tx.send(()).unwrap();
            let (mut torques, mut tele) = (Vec::new(), Vec::new());
            let drain = |torques: &mut Vec<ipc_types::TorqueCommand>,
                         tele: &mut Vec<ipc_types::LoopTelemetry>| {
                while let Ok(Some(s)) = tq_sub.receive() {
                    torques.push(*s);
                }
                while let Ok(Some(s)) = tm_sub.receive() {
                    let e = s.e[0].abs().max(s.e[1].abs());
                    latest2.store(e.to_bits(), std::sync::atomic::Ordering::Relaxed);
                    if tele
                        .last()
                        .is_some_and(|p: &ipc_types::LoopTelemetry| s.state_seq > p.state_seq)
                    {
                        steps2.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    }
                    tele.push(*s);
                }
            };
            while !s2.load(std::sync::atomic::Ordering::Relaxed) {
                drain(&mut torques, &mut tele);
                std::thread::sleep(Duration::from_millis(20));
            }
            drain(&mut torques, &mut tele);
            (torques, tele)
        });
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("recorder started");
        Recorder {
            stop,
            latest_e,
            state_steps,
            handle: Some(handle),
        }
    }
    /// Telemetry records so far whose state_seq is above the previous
    /// record's: ticks that used a new state.
    pub fn state_steps(&self) -> u64 {
        self.state_steps.load(std::sync::atomic::Ordering::Relaxed)
    }
    /// max(|e1|, |e2|) of the newest telemetry record so far (NaN before any);
    /// at most one drain period (20 ms) old.
    pub fn latest_error(&self) -> f64 {
        f64::from_bits(self.latest_e.load(std::sync::atomic::Ordering::Relaxed))
    }
    pub fn finish(mut self) -> (Vec<ipc_types::TorqueCommand>, Vec<ipc_types::LoopTelemetry>) {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }
}

// ---- Helpers for the fault-handling tests (plant side). ----

/// Arguments every process of a hand-assembled system takes.
pub fn common_args(ns: &str, mode: &str, duration: f64, start_ns: Option<u64>) -> Vec<String> {
    let mut v: Vec<String> = vec![
        "--namespace".into(),
        ns.into(),
        "--mode".into(),
        mode.into(),
        "--duration".into(),
        duration.to_string(),
    ];
    if let Some(s) = start_ns {
        v.push("--start-at-ns".into());
        v.push(s.to_string());
    }
    v
}

/// `base` followed by `extra`.
pub fn with_args(base: &[String], extra: &[&str]) -> Vec<String> {
    let mut v = base.to_vec();
    v.extend(extra.iter().map(|s| s.to_string()));
    v
}

/// Polls `cond` every 20 ms (sleeping) until it holds; panics with `what` after `timeout`.
pub fn wait_for(what: &str, timeout: Duration, mut cond: impl FnMut() -> bool) {
    let deadline = Instant::now() + timeout;
    while !cond() {
        assert!(Instant::now() < deadline, "{what}: not within {timeout:?}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Reads a JSON file (a summary), panicking with the path.
pub fn read_json(p: &Path) -> serde_json::Value {
    let t = std::fs::read_to_string(p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    serde_json::from_str(&t).unwrap_or_else(|e| panic!("{}: {e}\n{t}", p.display()))
}

/// The canonical scenario, as every process loads it without `--config`:
/// tests read the watchdog thresholds from here instead of hard-coding them.
pub fn canonical() -> scenario::ScenarioConfig {
    scenario::ScenarioConfig::load(None).expect("canonical scenario")
}

/// `config/strict-rt.toml`: the 3-period watchdogs meant for a PREEMPT_RT
/// machine (only tests about that profile use it).
pub fn strict_rt_config() -> PathBuf {
    let p = repo_root().join("config/strict-rt.toml");
    assert!(p.exists(), "{} missing", p.display());
    p
}

/// Asserts that nothing of a run is left: no service of namespace `ns`, no
/// node (alive or dead) of any of `pids`. Read-only: it lists, and cleans
/// nothing, so a leftover is seen. Call it before anything that creates or
/// drops an iceoryx2 node (a [`Recorder`], [`armctl`], a probe node): in
/// iceoryx2 0.10's default config those clean every dead node of the domain.
/// Capture `pids` before the processes are reaped ([`Proc::pid`] is -1 after).
pub fn assert_nothing_left(ns: &str, pids: &[u32]) {
    assert!(
        pids.iter().all(|p| *p as i32 > 0),
        "pids {pids:?}: captured after the process was reaped"
    );
    let left = ipc_types::services_left(&ipc_types::Namespace::new(ns).unwrap());
    let (alive, dead) = nodes_of(pids);
    assert!(left.is_empty(), "services left in {ns}: {left:?}");
    assert!(
        alive.is_empty() && dead.is_empty(),
        "nodes left of pids {pids:?}: alive {alive:?}, dead {dead:?}"
    );
}

/// A node of this binary's domain whose creation, drop and service opens
/// clean nothing (iceoryx2's defaults would remove every dead node of the
/// domain): to look at a service's ports without changing what is left.
pub fn probe_node() -> ipc_types::IpcNode {
    use iceoryx2::prelude::*;
    enter();
    ipc_types::ensure_root().unwrap();
    let mut cfg = ipc_types::iox_config();
    cfg.global.node.cleanup_dead_nodes_on_creation = false;
    cfg.global.node.cleanup_dead_nodes_on_destruction = false;
    cfg.global.service.cleanup_dead_nodes_on_open = false;
    NodeBuilder::new()
        .name(&NodeName::new("test-probe").unwrap())
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("probe node")
}

/// A node as (name, pid).
pub type NodeOf = (String, u32);

/// iceoryx2 nodes of our domain owned by one of `pids`: (alive, dead).
/// Read-only (`Node::list`): it cleans nothing and creates no node.
pub fn nodes_of(pids: &[u32]) -> (Vec<NodeOf>, Vec<NodeOf>) {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let (mut alive, mut dead) = (Vec::new(), Vec::new());
    let cfg = ipc_types::iox_config();
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        let (list, details) = match &state {
            NodeState::Alive(v) => (&mut alive, v.details()),
            NodeState::Dead(v) => (&mut dead, v.details()),
            _ => return CallbackProgression::Continue,
        };
        if let Some(d) = details {
            let pid = d.process_id().value() as u32;
            if pids.contains(&pid) {
                list.push((d.name().to_string(), pid));
            }
        }
        CallbackProgression::Continue
    });
    (alive, dead)
}

/// Sends SIGKILL and reaps the process (bounded): it leaves its iceoryx2
/// resources behind, as a crash does.
pub fn kill9(p: &mut Proc) {
    kill9_at(p);
}

/// As [`kill9`]; returns the CLOCK_MONOTONIC instant (as `rt_timing::now_ns`,
/// comparable with telemetry `wake_ns` and the plant's `at_ns`) read right
/// before kill(2).
pub fn kill9_at(p: &mut Proc) -> u64 {
    let pid = p.pid();
    assert!(pid > 0, "{} is not running", p.name);
    let t = rt_timing::now_ns();
    // SAFETY: signalling our own, not yet reaped, child.
    unsafe { libc::kill(pid, libc::SIGKILL) };
    p.wait_ok(Duration::from_secs(10));
    t
}

/// SIGTERM, then waits (bounded) and asserts exit 0.
pub fn stop_ok(p: &mut Proc, timeout: Duration) {
    p.signal(libc::SIGTERM);
    let s = p.wait_ok(timeout);
    assert!(
        s.success(),
        "{} exited with {s} on SIGTERM; log:\n{}",
        p.name,
        p.log_text()
    );
}

/// How many lines of `text` contain `needle`.
pub fn count_lines(text: &str, needle: &str) -> usize {
    text.lines().filter(|l| l.contains(needle)).count()
}

/// Watches a namespace's joint-state stream from a thread: polls the newest
/// state every millisecond (sleeping) and keeps, per poll, (poll instant,
/// newest seq seen, whether it was new). The evidence of a stall of the plant
/// itself: see [`StateWatch::plant_silences`].
pub struct StateWatch {
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
    fresh: std::sync::Arc<std::sync::atomic::AtomicU64>,
    last_fresh_ns: std::sync::Arc<std::sync::atomic::AtomicU64>,
    handle: Option<std::thread::JoinHandle<Vec<(u64, u64, bool)>>>,
}

impl StateWatch {
    /// Creates its node at once: start it before any kill whose "nothing
    /// left" check must not be cleaned by a node creation.
    pub fn start(ns: &str) -> Self {
        enter();
        let ns = ipc_types::Namespace::new(ns).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let fresh = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let f2 = fresh.clone();
        let last_fresh_ns = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let l2 = last_fresh_ns.clone();
        let (ready_tx, ready_rx) = std::sync::mpsc::channel();
        let handle = std::thread::spawn(move || {
            let node = ipc_types::create_node("test-state-watch").unwrap();
            let svc = ipc_types::state_service(&node, &ns).unwrap();
            let sub = ipc_types::subscriber(&svc, "joint_state", 1).unwrap();
            ready_tx.send(()).unwrap();
            let mut polls = Vec::with_capacity(64 * 1024);
            let mut seq = 0;
            while !s2.load(std::sync::atomic::Ordering::Relaxed) {
                let mut new = false;
                while let Ok(Some(s)) = sub.receive() {
                    seq = s.seq;
                    new = true;
                }
                let now = rt_timing::now_ns();
                polls.push((now, seq, new));
                if new {
                    f2.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    l2.store(now, std::sync::atomic::Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            polls
        });
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("state watch started");
        StateWatch {
            stop,
            fresh,
            last_fresh_ns,
            handle: Some(handle),
        }
    }

    /// The instant (`rt_timing::now_ns`) of the last poll that saw a new
    /// state (0 before any).
    pub fn last_fresh_ns(&self) -> u64 {
        self.last_fresh_ns
            .load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Polls so far that saw a new state.
    pub fn fresh(&self) -> u64 {
        self.fresh.load(std::sync::atomic::Ordering::Relaxed)
    }

    pub fn finish(mut self) -> Vec<(u64, u64, bool)> {
        self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap()
    }

    /// Silences of the plant longer than `min_ns` that overlap [from, to], as
    /// (from, to) instants: between a poll that saw a new state and a later
    /// poll that still saw none, the plant published nothing (whatever the
    /// watching thread's own delays). Sound, not complete: a silence shorter
    /// than the watcher's poll interval is not seen.
    pub fn plant_silences(
        polls: &[(u64, u64, bool)],
        min_ns: u64,
        from: u64,
        to: u64,
    ) -> Vec<(u64, u64)> {
        let mut out = Vec::new();
        let mut last_new: Option<u64> = None;
        let mut last_empty: Option<u64> = None;
        let close = |a: Option<u64>, b: Option<u64>, out: &mut Vec<(u64, u64)>| {
            if let (Some(a), Some(b)) = (a, b) {
                if b - a > min_ns && b >= from && a <= to {
                    out.push((a, b));
                }
            }
        };
        for &(t, _, new) in polls {
            if new {
                close(last_new, last_empty, &mut out);
                last_new = Some(t);
                last_empty = None;
            } else {
                last_empty = Some(t);
            }
        }
        close(last_new, last_empty, &mut out);
        out
    }
}

/// The canonical scenario's in-process run of `law` for `seconds`: the
/// control core driven by the integrator, as a lockstep run drives it.
pub fn in_process(law: &str, seconds: f64) -> control_laws::closed_loop::RunResult {
    let cfg = canonical();
    let ticks = cfg.ticks_for(seconds);
    let l = cfg.build_law(law).unwrap();
    cfg.run_in_process(l, ticks, false).unwrap()
}
