//! Helpers for tests that start the real processes.
//!
//! Every test gets its own namespace, so tests run in parallel without seeing
//! each other. Every process a test starts is wrapped in [`Proc`], which
//! terminates (then kills) it on drop, so a failing test leaves nothing behind.
//! Every wait is bounded.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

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
    format!("t-{test}-{}", std::process::id())
}

/// A scratch directory for one test, removed on drop.
pub struct Scratch(pub PathBuf);
impl Scratch {
    pub fn new(test: &str) -> Self {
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

/// What a [`Proc`] runs: one of the three, started by the launcher, or any
/// other program of the tests (`armctl`, `hostile-peer`, `fault-inject`, a
/// shell running `scripts/launch.sh`).
enum Inner {
    Launched(launcher::Child),
    Plain(Child),
}

/// A child process that is stopped (SIGTERM, then SIGKILL after 3 s) on drop.
pub struct Proc {
    pub name: String,
    inner: Option<Inner>,
    pub log: PathBuf,
}

impl Proc {
    /// Starts `name` with `args`, stdout and stderr into `log`. The three
    /// processes of a system are started by the launcher (the one place that
    /// knows how); other programs directly.
    pub fn spawn(name: &str, args: &[String], log: PathBuf) -> Proc {
        if let Some(p) = launcher::Process::from_name(name) {
            let spec = launcher::ChildSpec::new(p, &bin_dir()).args(args).log(&log);
            let child =
                launcher::Child::spawn(spec).unwrap_or_else(|e| panic!("spawn {name}: {e}"));
            return Proc::launched(child, log);
        }
        // Not one of the three (armctl, hostile-peer, fault-inject).
        let f = std::fs::File::create(&log).unwrap();
        let child = Command::new(bin(name))
            .args(args)
            .stdin(Stdio::null())
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap_or_else(|e| panic!("spawn {name}: {e}"));
        Proc::from_child(name, child, log)
    }

    /// Wraps a process the launcher started.
    pub fn launched(child: launcher::Child, log: PathBuf) -> Proc {
        Proc {
            name: child.name(),
            inner: Some(Inner::Launched(child)),
            log,
        }
    }

    /// Wraps any other child (e.g. a shell running `scripts/launch.sh`).
    pub fn from_child(name: &str, child: Child, log: PathBuf) -> Proc {
        Proc {
            name: name.to_string(),
            inner: Some(Inner::Plain(child)),
            log,
        }
    }

    /// The child's pid, or -1 once it has been reaped (`wait_*`, [`kill9`]):
    /// capture it before, for node checks after the exit.
    pub fn pid(&self) -> i32 {
        match &self.inner {
            Some(Inner::Launched(c)) => c.running_pid().map_or(-1, |p| p as i32),
            Some(Inner::Plain(c)) => c.id() as i32,
            None => -1,
        }
    }

    pub fn signal(&self, sig: i32) {
        match &self.inner {
            Some(Inner::Launched(c)) => {
                let _ = c.signal(sig);
            }
            // SAFETY: sending a signal to our own, not yet reaped, child's pid.
            Some(Inner::Plain(c)) => unsafe {
                libc::kill(c.id() as i32, sig);
            },
            None => {}
        }
    }

    /// True while the process runs (it has not exited).
    pub fn alive(&mut self) -> bool {
        match self.inner.as_mut() {
            Some(Inner::Launched(c)) => c.try_reap().is_none(),
            Some(Inner::Plain(c)) => matches!(c.try_wait(), Ok(None)),
            None => false,
        }
    }

    /// Starts one of the three again with the same arguments (the same time
    /// origin), appending to its log, through the launcher. It must have
    /// exited (e.g. [`kill9`]).
    pub fn restart(&mut self) {
        match self.inner.as_mut() {
            Some(Inner::Launched(c)) => {
                c.respawn()
                    .unwrap_or_else(|e| panic!("restart {}: {e}", self.name));
            }
            _ => panic!("{} was not started by the launcher", self.name),
        }
    }

    /// Waits at most `timeout` for the process to exit.
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<ExitStatus> {
        let deadline = Instant::now() + timeout;
        let s = match self.inner.as_mut()? {
            Inner::Launched(c) => c.wait_timeout(timeout).map(|e| e.status),
            Inner::Plain(c) => loop {
                if let Ok(Some(s)) = c.try_wait() {
                    break Some(s);
                }
                if Instant::now() >= deadline {
                    break None;
                }
                std::thread::sleep(Duration::from_millis(20));
            },
        };
        if s.is_some() {
            if let Some(Inner::Plain(_)) = self.inner {
                self.inner = None;
            }
        }
        s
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
        match self.inner.take() {
            Some(Inner::Launched(mut c)) => {
                let (_, killed) = c.stop(Duration::from_secs(3));
                if killed {
                    ipc_types::cleanup_dead_nodes();
                }
            }
            Some(Inner::Plain(mut c)) => {
                // SAFETY: signalling our own child.
                unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
                let deadline = Instant::now() + Duration::from_secs(3);
                while Instant::now() < deadline {
                    if let Ok(Some(_)) = c.try_wait() {
                        return;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
                let _ = c.kill();
                let _ = c.wait();
                ipc_types::cleanup_dead_nodes();
            }
            None => {}
        }
    }
}

/// The launcher's builder as the tests use it: namespace `ns`, logs (stdout
/// and stderr) and summaries in `dir`, the binaries of this build, no
/// pinning, tick 0 500 ms after the spawn; realtime until stopped unless set.
pub fn system_builder(ns: &str, dir: &Scratch) -> launcher::SystemBuilder {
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

/// Runs `armctl ARGS` (bounded), returning (exit code, stdout, stderr).
pub fn armctl(args: &[&str]) -> (i32, String, String) {
    let mut child = Command::new(bin("armctl"))
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn armctl");
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        if let Ok(Some(_)) = child.try_wait() {
            break;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("armctl {args:?} did not finish within 20 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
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
    handle: Option<
        std::thread::JoinHandle<(Vec<ipc_types::TorqueCommand>, Vec<ipc_types::LoopTelemetry>)>,
    >,
}

impl Recorder {
    pub fn start(ns: &str) -> Self {
        let ns = ipc_types::Namespace::new(ns).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
        let latest_e = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(f64::NAN.to_bits()));
        let latest2 = latest_e.clone();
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
            handle: Some(handle),
        }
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
    handle: Option<std::thread::JoinHandle<Vec<(u64, u64, bool)>>>,
}

impl StateWatch {
    /// Creates its node at once: start it before any kill whose "nothing
    /// left" check must not be cleaned by a node creation.
    pub fn start(ns: &str) -> Self {
        let ns = ipc_types::Namespace::new(ns).unwrap();
        let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let s2 = stop.clone();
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
                polls.push((rt_timing::now_ns(), seq, new));
                std::thread::sleep(Duration::from_millis(1));
            }
            polls
        });
        ready_rx
            .recv_timeout(Duration::from_secs(10))
            .expect("state watch started");
        StateWatch {
            stop,
            handle: Some(handle),
        }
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
