//! The three processes of one system: started on one time origin, supervised
//! under a restart policy per process, stopped in order.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::bins::BinDir;
use crate::error::{CleanupError, KillError, LaunchError, RestartError, SummaryError};
use crate::policy::{backoff, RestartPolicy, STABLE_RUN};
use crate::process::{wait_fds, Child, ChildSpec, Exit, Output, Process};
use crate::signals::StopSignals;

/// How the plant paces the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// The plant on its own absolute deadlines, like hardware.
    #[default]
    Realtime,
    /// The plant waits for each torque: deterministic, as fast as possible.
    Lockstep,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }

    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "realtime" => Some(Self::Realtime),
            "lockstep" => Some(Self::Lockstep),
            _ => None,
        }
    }
}

/// CPU placement of the three.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Pinning {
    /// In lockstep on a machine with two or more CPUs: with the hybrid
    /// hand-over (the default there) the plant takes CPU 0 and the
    /// controller CPU 1, so the two poll each other without sharing a CPU,
    /// and trajectory-gen (a nap every 200 µs) is not pinned; with
    /// `--handshake event`, as launch.sh always did, plant and controller
    /// share CPU 0 and trajectory-gen takes CPU 1 (a wake-up on another,
    /// halted vCPU costs ~35 µs per hop on the project's VM). Realtime runs
    /// are not pinned.
    #[default]
    Auto,
    /// No `--cpu` from the launcher (a caller may still pass its own through
    /// [`SystemBuilder::args`]).
    Off,
}

/// Where the children's stdout goes (stderr always goes to their log).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Stdout {
    /// The launcher's stdout: the controller's status line reaches the user.
    #[default]
    Inherit,
    /// Discarded.
    Null,
    /// Into the process's log, with stderr.
    Log,
}

/// Builds a [`System`]. Every option has the meaning of the same-named
/// option of `scripts/launch.sh` (see `docs/launcher.md`).
#[derive(Debug, Clone)]
pub struct SystemBuilder {
    namespace: String,
    mode: Mode,
    duration: f64,
    rate_hz: Option<String>,
    config: Option<PathBuf>,
    controller: Option<String>,
    swaps: Vec<OsString>,
    traj: Vec<OsString>,
    extra: [Vec<OsString>; 3],
    out_dir: Option<PathBuf>,
    summaries: bool,
    pinning: Pinning,
    start_delay: Duration,
    start_at_ns: Option<u64>,
    bin_dir: Option<BinDir>,
    restart: [RestartPolicy; 3],
    stdout: Stdout,
    die_with_parent: bool,
    record: Option<PathBuf>,
    handshake: Option<String>,
    handshake_spin_us: Option<u64>,
}

impl SystemBuilder {
    /// A system in namespace `namespace` (checked when it is spawned).
    pub fn new(namespace: impl Into<String>) -> Self {
        Self {
            namespace: namespace.into(),
            mode: Mode::Realtime,
            duration: 0.0,
            rate_hz: None,
            config: None,
            controller: None,
            swaps: Vec::new(),
            traj: Vec::new(),
            extra: Default::default(),
            out_dir: None,
            summaries: true,
            pinning: Pinning::Auto,
            start_delay: Duration::from_millis(700),
            start_at_ns: None,
            bin_dir: None,
            restart: [RestartPolicy::Never; 3],
            stdout: Stdout::Inherit,
            die_with_parent: true,
            record: None,
            handshake: None,
            handshake_spin_us: None,
        }
    }

    /// Record every topic into this MCAP file (`--record PATH`): the
    /// `recorder` process starts first, the three only once its subscribers
    /// exist, and it stops last, after the three, finalising the file
    /// ([`System::run`], [`System::stop`] or the drop;
    /// [`System::into_children`] stops it at once, so record through `run`).
    pub fn record(mut self, path: impl Into<PathBuf>) -> Self {
        self.record = Some(path.into());
        self
    }

    pub fn mode(mut self, m: Mode) -> Self {
        self.mode = m;
        self
    }

    /// Simulated seconds; 0 = until stopped (realtime only).
    pub fn duration(mut self, s: f64) -> Self {
        self.duration = s;
        self
    }

    /// Control rate, passed as given to all three (`--rate-hz`).
    pub fn rate_hz(mut self, hz: impl Into<String>) -> Self {
        self.rate_hz = Some(hz.into());
        self
    }

    /// Scenario file for all three (`--config`).
    pub fn config(mut self, p: impl Into<PathBuf>) -> Self {
        self.config = Some(p.into());
        self
    }

    /// The control law (`--controller`; default: the scenario's).
    pub fn controller(mut self, law: impl Into<String>) -> Self {
        self.controller = Some(law.into());
        self
    }

    /// A scheduled swap `T:LAW[:key=value,...]` (repeatable).
    pub fn swap_at(mut self, spec: impl Into<OsString>) -> Self {
        self.swaps.push("--swap-at".into());
        self.swaps.push(spec.into());
        self
    }

    /// Blend old and new torque over N ticks at each swap.
    pub fn blend_ticks(mut self, n: impl Into<OsString>) -> Self {
        self.swaps.push("--blend-ticks".into());
        self.swaps.push(n.into());
        self
    }

    /// Trajectory options for trajectory-gen (`--traj-sine A1,W1,A2,W2`, ...).
    pub fn trajectory<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.traj.extend(args.into_iter().map(Into::into));
        self
    }

    /// Extra arguments for one process, after the launcher's own.
    pub fn args<I, S>(mut self, p: Process, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.extra[p.index()].extend(args.into_iter().map(Into::into));
        self
    }

    /// Logs and summaries go here (created if needed; default: a new
    /// `$TMPDIR/arm-run.XXXXXX`).
    pub fn out_dir(mut self, d: impl Into<PathBuf>) -> Self {
        self.out_dir = Some(d.into());
        self
    }

    /// Ask each process for its `--summary-json` in the out dir (default on).
    pub fn summaries(mut self, yes: bool) -> Self {
        self.summaries = yes;
        self
    }

    /// Lockstep hand-over of all three (`--handshake auto|event|hybrid`;
    /// default: the processes' own, `auto`).
    pub fn handshake(mut self, h: impl Into<String>) -> Self {
        self.handshake = Some(h.into());
        self
    }

    /// Bound of the hybrid hand-over's poll, µs (`--handshake-spin-us`).
    pub fn handshake_spin_us(mut self, us: u64) -> Self {
        self.handshake_spin_us = Some(us);
        self
    }

    pub fn pinning(mut self, p: Pinning) -> Self {
        self.pinning = p;
        self
    }

    /// Tick 0 is this long after the spawn (default 700 ms: time enough for
    /// all three to start and connect).
    pub fn start_delay(mut self, d: Duration) -> Self {
        self.start_delay = d;
        self
    }

    /// Tick 0 at this CLOCK_MONOTONIC instant (instead of a delay).
    pub fn start_at_ns(mut self, t: u64) -> Self {
        self.start_at_ns = Some(t);
        self
    }

    pub fn bin_dir(mut self, d: BinDir) -> Self {
        self.bin_dir = Some(d);
        self
    }

    /// What [`System::run`] does when `p` fails (default: stop everything).
    pub fn restart(mut self, p: Process, policy: RestartPolicy) -> Self {
        self.restart[p.index()] = policy;
        self
    }

    pub fn stdout(mut self, s: Stdout) -> Self {
        self.stdout = s;
        self
    }

    /// SIGKILL the children if the launcher dies (default on).
    pub fn die_with_parent(mut self, yes: bool) -> Self {
        self.die_with_parent = yes;
        self
    }

    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub fn get_mode(&self) -> Mode {
        self.mode
    }

    /// Checks the options without starting anything.
    pub fn validate(&self) -> Result<(), LaunchError> {
        ipc_types::Namespace::new(&self.namespace)?;
        if !(self.duration.is_finite() && self.duration >= 0.0) {
            return Err(LaunchError::Duration(self.duration));
        }
        if self.mode == Mode::Lockstep && self.duration == 0.0 {
            return Err(LaunchError::LockstepForever);
        }
        if self.mode == Mode::Lockstep {
            if let Some(p) = Process::ALL
                .into_iter()
                .find(|p| self.restart[p.index()] != RestartPolicy::Never)
            {
                return Err(LaunchError::RestartInLockstep {
                    process: p,
                    policy: self.restart[p.index()].to_string(),
                });
            }
        }
        Ok(())
    }

    /// Creates the out dir (or a temp dir), without starting anything.
    pub fn prepare_out_dir(&mut self) -> Result<PathBuf, LaunchError> {
        let dir = match &self.out_dir {
            Some(d) => {
                std::fs::create_dir_all(d).map_err(|source| LaunchError::OutDir {
                    path: d.clone(),
                    source,
                })?;
                d.clone()
            }
            None => temp_dir().map_err(|(path, source)| LaunchError::OutDir { path, source })?,
        };
        self.out_dir = Some(dir.clone());
        Ok(dir)
    }

    /// The arguments each process gets, in [`Process::ALL`] order.
    fn commands(&self, out: &Path, start_at: u64, bins: &BinDir) -> [ChildSpec; 3] {
        let mut common: Vec<OsString> = vec![
            "--namespace".into(),
            self.namespace.clone().into(),
            "--mode".into(),
            self.mode.as_str().into(),
            "--duration".into(),
            self.duration.to_string().into(),
        ];
        if let Some(r) = &self.rate_hz {
            common.extend(["--rate-hz".into(), r.into()]);
        }
        if let Some(c) = &self.config {
            common.extend(["--config".into(), c.clone().into_os_string()]);
        }
        common.extend(["--start-at-ns".into(), start_at.to_string().into()]);
        let two_cpus = std::thread::available_parallelism().is_ok_and(|n| n.get() >= 2);
        let placed = self.pinning == Pinning::Auto && self.mode == Mode::Lockstep && two_cpus;
        // `auto` is resolved here, for the three together: hybrid only when
        // plant and controller get CPUs of their own (a process alone would
        // take `auto` as the event hand-over).
        let handshake = match self.handshake.as_deref() {
            None | Some("auto") if placed && self.handshake_spin_us != Some(0) => Some("hybrid"),
            h => h,
        };
        if let Some(h) = handshake {
            common.extend(["--handshake".into(), h.into()]);
        }
        if let Some(us) = self.handshake_spin_us {
            common.extend(["--handshake-spin-us".into(), us.to_string().into()]);
        }
        let cpu = |c: &str| -> Vec<OsString> { vec!["--cpu".into(), c.into()] };
        let (plant_cpu, ctl_cpu, traj_cpu): (Vec<OsString>, Vec<OsString>, Vec<OsString>) =
            match (placed, handshake) {
                (true, Some("hybrid")) => (cpu("0"), cpu("1"), vec![]),
                (true, _) => (cpu("0"), cpu("0"), cpu("1")),
                _ => (vec![], vec![], vec![]),
            };
        Process::ALL.map(|p| {
            let mut a = common.clone();
            match p {
                Process::Trajectory => {
                    a.extend(traj_cpu.iter().cloned());
                    a.extend(self.traj.iter().cloned());
                }
                Process::Controller => {
                    a.extend(ctl_cpu.iter().cloned());
                    if let Some(c) = &self.controller {
                        a.extend(["--controller".into(), c.into()]);
                    }
                    a.extend(self.swaps.iter().cloned());
                }
                Process::Plant => a.extend(plant_cpu.iter().cloned()),
            }
            a.extend(self.extra[p.index()].iter().cloned());
            if self.summaries {
                a.push("--summary-json".into());
                a.push(summary_path(out, p).into_os_string());
            }
            let log = log_path(out, p);
            let spec = ChildSpec::new(p, bins.path())
                .args(a)
                .die_with_parent(self.die_with_parent);
            match self.stdout {
                Stdout::Inherit => spec.stdout(Output::Inherit).stderr(Output::File(log)),
                Stdout::Null => spec.stdout(Output::Null).stderr(Output::File(log)),
                Stdout::Log => spec.log(log),
            }
        })
    }

    /// Starts trajectory-gen, controller-daemon and plant-sim (in that order)
    /// on one time origin. If one cannot be started, those already started
    /// are stopped again.
    pub fn spawn(mut self) -> Result<System, LaunchError> {
        self.validate()?;
        let bins = match &self.bin_dir {
            Some(b) => b.clone(),
            None => BinDir::locate(None).unwrap_or_else(|_| {
                BinDir::unchecked(BinDir::candidates("release").swap_remove(0))
            }),
        };
        let out = self.prepare_out_dir()?;
        let recorder = match self.record.clone() {
            Some(path) => Some(self.spawn_recorder(&out, &path, &bins)?),
            None => None,
        };
        let start_at = self
            .start_at_ns
            .unwrap_or_else(|| rt_timing::now_ns() + self.start_delay.as_nanos() as u64);
        let mut children = Vec::with_capacity(3);
        for spec in self.commands(&out, start_at, &bins) {
            let process = spec.process().expect("one of the three");
            children
                .push(Child::spawn(spec).map_err(|source| LaunchError::Spawn { process, source })?);
        }
        Ok(System {
            namespace: self.namespace,
            out_dir: out,
            summaries: self.summaries,
            start_at_ns: start_at,
            duration: self.duration,
            policies: self.restart,
            restarts: [0; 3],
            quick_failures: [0; 3],
            children,
            signals: None,
            recorder,
            recorder_exit: None,
        })
    }

    /// What the recorder needs to describe the run (`recorder::RunMeta`;
    /// the keys are the contract, the launcher does not link the recorder).
    fn run_meta(&self, out: &Path) -> serde_json::Value {
        let os = |v: &[OsString]| -> Vec<String> {
            v.iter().map(|a| a.to_string_lossy().into_owned()).collect()
        };
        let swaps = os(&self.swaps);
        let mut swap_at = Vec::new();
        let mut blend = None;
        for (i, a) in swaps.iter().enumerate() {
            match a.as_str() {
                "--swap-at" => swap_at.extend(swaps.get(i + 1).cloned()),
                "--blend-ticks" => blend = swaps.get(i + 1).cloned(),
                _ => {}
            }
        }
        serde_json::json!({
            "namespace": self.namespace,
            "mode": self.mode.as_str(),
            "controller": self.controller,
            "duration_s": self.duration,
            "rate_hz": self.rate_hz,
            "config_path": self.config.as_ref().map(|p| p.display().to_string()),
            "swaps": swap_at,
            "blend_ticks": blend,
            "trajectory_args": os(&self.traj),
            "extra_args": [os(&self.extra[0]), os(&self.extra[1]), os(&self.extra[2])],
            "controller_summary_path": self
                .summaries
                .then(|| summary_path(out, Process::Controller).display().to_string()),
        })
    }

    /// Starts the recorder and waits (bounded, sleeping) until its
    /// subscribers exist: a subscriber that attaches mid-run makes the
    /// publisher set up the connection on its next send, on the control
    /// thread; attached before tick 0, it costs the loop nothing.
    fn spawn_recorder(&self, out: &Path, path: &Path, bins: &BinDir) -> Result<Child, LaunchError> {
        let fail = |what: String| LaunchError::Recorder {
            path: path.to_path_buf(),
            what,
        };
        let meta = out.join("record-run.json");
        std::fs::write(&meta, self.run_meta(out).to_string())
            .map_err(|e| fail(format!("cannot write {}: {e}", meta.display())))?;
        let ready = out.join("recorder.ready");
        let _ = std::fs::remove_file(&ready);
        let spec = ChildSpec::new_tool(bins.path().join("recorder"))
            .args([
                OsString::from("--namespace"),
                self.namespace.clone().into(),
                "--output".into(),
                path.as_os_str().to_owned(),
                "--run-json".into(),
                meta.into_os_string(),
                "--ready-file".into(),
                ready.clone().into_os_string(),
            ])
            .die_with_parent(self.die_with_parent)
            .log(out.join("recorder.log"));
        let mut child = Child::spawn(spec).map_err(|e| fail(e.to_string()))?;
        let deadline = Instant::now() + RECORDER_READY;
        while !ready.exists() {
            if let Some(e) = child.try_reap() {
                return Err(fail(format!(
                    "the recorder exited ({}) before it was ready; see {}",
                    e.status,
                    out.join("recorder.log").display()
                )));
            }
            if Instant::now() >= deadline {
                child.kill();
                return Err(fail(format!(
                    "the recorder was not ready within {} s",
                    RECORDER_READY.as_secs()
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        Ok(child)
    }
}

/// A process restarted mid-run joins the shared timeline at the current tick
/// and counts `--duration` from there (plant-sim: "--duration counts from
/// where this plant joined"); so it gets what is left of the run, and the
/// run still ends when it would have.
fn remaining_run(c: &mut Child, start_at_ns: u64, duration: f64) {
    if duration > 0.0 {
        let elapsed = rt_timing::now_ns().saturating_sub(start_at_ns) as f64 * 1e-9;
        // At least one tick, so that a process restarted at the very end
        // still finishes the run in order (its end-of-run flag).
        let left = (duration - elapsed).max(1e-3);
        c.set_arg("--duration", &left.to_string());
    }
}

/// At most this long for the recorder to subscribe to every topic.
pub const RECORDER_READY: Duration = Duration::from_secs(10);
/// At most this long for the recorder to write what it holds and finalise
/// the file after the three have stopped (a long lockstep run is encoded
/// after it ends).
pub const RECORDER_STOP_GRACE: Duration = Duration::from_secs(60);

fn temp_dir() -> Result<PathBuf, (PathBuf, std::io::Error)> {
    let base = std::env::var_os("TMPDIR")
        .filter(|t| !t.is_empty())
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from("/tmp"));
    let template = base.join("arm-run.XXXXXX");
    let mut bytes = template.clone().into_os_string().into_encoded_bytes();
    bytes.push(0);
    // SAFETY: `bytes` is a NUL-terminated, writable template ending in XXXXXX.
    let r = unsafe { libc::mkdtemp(bytes.as_mut_ptr().cast()) };
    if r.is_null() {
        return Err((template, std::io::Error::last_os_error()));
    }
    bytes.pop();
    // SAFETY: mkdtemp only replaced the X's with ASCII characters.
    Ok(PathBuf::from(unsafe {
        OsString::from_encoded_bytes_unchecked(bytes)
    }))
}

/// `<out>/<short>.log`.
pub fn log_path(out: &Path, p: Process) -> PathBuf {
    out.join(format!("{}.log", p.short()))
}

/// `<out>/<short>.json`.
pub fn summary_path(out: &Path, p: Process) -> PathBuf {
    out.join(format!("{}.json", p.short()))
}

/// What happened while a system ran, for the caller to report.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A process ended with a failure; the policy restarts it after `delay`.
    Restarting {
        process: Process,
        exit: Exit,
        restart: u32,
        delay: Duration,
    },
    /// It runs again, as `pid`, with the same arguments.
    Restarted {
        process: Process,
        pid: u32,
        restart: u32,
    },
    /// A process ended with a failure its policy does not cover: the system
    /// is being stopped.
    Failed { process: Process, exit: Exit },
    /// A restart could not start the process: the system is being stopped.
    RestartFailed { process: Process, error: String },
    /// A stop signal came: the system is being stopped.
    Signal(i32),
    /// The deadline passed: the system is being stopped.
    TimedOut,
    /// One of the instants asked for with [`RunOptions::wake_at`] (its index).
    Wake(usize),
    /// A process had to be SIGKILLed during the stop.
    Killed { process: Process, pid: u32 },
}

/// How [`System::run`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// All three ended by themselves (not necessarily all with status 0: see
    /// [`System::exit`]).
    Finished,
    /// A process failed beyond its policy; the others were stopped.
    Failed(Process),
    /// A stop signal; all three were stopped in order.
    Interrupted(i32),
    /// The deadline passed; all three were stopped.
    TimedOut,
}

/// Options of [`System::run`].
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Stop everything at this instant.
    pub deadline: Option<Instant>,
    /// CLOCK_MONOTONIC instants (ns) at which to report [`Event::Wake`].
    pub wake_at: Vec<u64>,
}

/// Bounds of the ordered stop (those of launch.sh).
pub const CONTROLLER_STOP_GRACE: Duration = Duration::from_secs(3);
pub const STOP_GRACE: Duration = Duration::from_secs(5);

/// A running system. Dropping it stops whatever still runs (in order) and,
/// if anything had to be SIGKILLed, removes the dead nodes it left.
#[derive(Debug)]
pub struct System {
    namespace: String,
    out_dir: PathBuf,
    summaries: bool,
    start_at_ns: u64,
    /// Simulated seconds of the run (0: until stopped).
    duration: f64,
    policies: [RestartPolicy; 3],
    restarts: [u32; 3],
    quick_failures: [u32; 3],
    /// In [`Process::ALL`] order; empty after [`System::into_children`].
    children: Vec<Child>,
    signals: Option<StopSignals>,
    /// The recorder (`SystemBuilder::record`): stopped after the three.
    recorder: Option<Child>,
    recorder_exit: Option<Exit>,
}

impl System {
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    pub fn out_dir(&self) -> &Path {
        &self.out_dir
    }

    /// The shared time origin, tick 0 (`--start-at-ns`).
    pub fn start_at_ns(&self) -> u64 {
        self.start_at_ns
    }

    pub fn child(&self, p: Process) -> &Child {
        &self.children[p.index()]
    }

    pub fn child_mut(&mut self, p: Process) -> &mut Child {
        &mut self.children[p.index()]
    }

    /// The pid while `p` runs (or has exited but is not reaped yet).
    pub fn pid(&self, p: Process) -> Option<u32> {
        self.children.get(p.index()).and_then(Child::running_pid)
    }

    /// How `p`'s last run ended, once reaped.
    pub fn exit(&self, p: Process) -> Option<Exit> {
        self.children.get(p.index()).and_then(Child::exit)
    }

    /// Restarts of `p` so far (by the policy or by [`System::restart`]).
    pub fn restarts(&self, p: Process) -> u32 {
        self.restarts[p.index()]
    }

    pub fn log_path(&self, p: Process) -> PathBuf {
        log_path(&self.out_dir, p)
    }

    pub fn summary_path(&self, p: Process) -> PathBuf {
        summary_path(&self.out_dir, p)
    }

    /// Reads `p`'s summary JSON (written when it exits).
    pub fn summary(&self, p: Process) -> Result<serde_json::Value, SummaryError> {
        if !self.summaries {
            return Err(SummaryError::NotRequested);
        }
        let path = self.summary_path(p);
        let text = std::fs::read_to_string(&path).map_err(|source| SummaryError::Missing {
            process: p,
            path: path.clone(),
            source,
        })?;
        serde_json::from_str(&text).map_err(|source| SummaryError::Parse {
            process: p,
            path,
            source,
        })
    }

    /// Lets [`System::run`] wake on SIGINT/SIGTERM (see [`crate::signals`]).
    pub fn watch_signals(&mut self, s: StopSignals) {
        self.signals = Some(s);
    }

    /// Sends `sig` to `p` (e.g. SIGKILL, to provoke a crash).
    pub fn kill(&self, p: Process, sig: i32) -> Result<(), KillError> {
        self.children[p.index()].signal(sig)
    }

    /// Waits at most `timeout` for `p` to exit, reaping it.
    pub fn wait_exit(&mut self, p: Process, timeout: Duration) -> Option<Exit> {
        self.children[p.index()].wait_timeout(timeout)
    }

    /// Starts `p` again with the same arguments (the same time origin). A
    /// running `p` is SIGKILLed first, as a crash would end it. Returns the
    /// new pid.
    pub fn restart(&mut self, p: Process) -> Result<u32, RestartError> {
        let c = &mut self.children[p.index()];
        if c.try_reap().is_none() && c.kill().is_none() {
            return Err(RestartError::DidNotExit(p));
        }
        remaining_run(c, self.start_at_ns, self.duration);
        let pid = c
            .respawn()
            .map_err(|source| RestartError::Spawn { process: p, source })?;
        self.restarts[p.index()] += 1;
        Ok(pid)
    }

    /// Hands the three children out, in [`Process::ALL`] order (for callers
    /// that manage them one by one; each still stops on drop).
    pub fn into_children(mut self) -> [Child; 3] {
        let v = std::mem::take(&mut self.children);
        v.try_into().expect("three children")
    }

    fn running(&self) -> usize {
        self.children
            .iter()
            .filter(|c| c.running_pid().is_some())
            .count()
    }

    /// Supervises until all three have ended, applying the restart policies;
    /// on a failure beyond its policy, a stop signal or the deadline, stops
    /// all three in order. Never spins: it blocks on the children's pidfds
    /// and the signal pipe. `on_event` hears everything worth reporting.
    pub fn run(&mut self, opts: &RunOptions, on_event: &mut dyn FnMut(&Event, &System)) -> Outcome {
        let outcome = self.run_three(opts, on_event);
        self.stop_recorder();
        outcome
    }

    /// Stops the recorder once the three have stopped (SIGTERM: it drains,
    /// writes the summary section and exits; at most
    /// [`RECORDER_STOP_GRACE`]). Returns its exit (None without a recorder).
    pub fn stop_recorder(&mut self) -> Option<Exit> {
        let mut r = self.recorder.take()?;
        let exit = match r.try_reap() {
            Some(e) => Some(e),
            None => {
                let _ = r.request_stop(libc::SIGTERM);
                r.wait_timeout(RECORDER_STOP_GRACE).or_else(|| r.kill())
            }
        };
        self.recorder_exit = exit;
        exit
    }

    /// The recorder's pid while it runs.
    pub fn recorder_pid(&self) -> Option<u32> {
        self.recorder.as_ref().and_then(Child::running_pid)
    }

    /// How the recorder ended (after [`System::run`] or [`System::stop`]).
    pub fn recorder_exit(&self) -> Option<Exit> {
        self.recorder_exit
    }

    fn run_three(
        &mut self,
        opts: &RunOptions,
        on_event: &mut dyn FnMut(&Event, &System),
    ) -> Outcome {
        let mut pending: [Option<Instant>; 3] = [None; 3];
        let mut woken = vec![false; opts.wake_at.len()];
        loop {
            if let Some(sig) = self.signals.and_then(|s| s.requested()) {
                on_event(&Event::Signal(sig), self);
                self.stop_with(on_event);
                return Outcome::Interrupted(sig);
            }
            let now_ns = rt_timing::now_ns();
            for (i, &at) in opts.wake_at.iter().enumerate() {
                if !woken[i] && now_ns >= at {
                    woken[i] = true;
                    on_event(&Event::Wake(i), self);
                }
            }
            for p in Process::ALL {
                let i = p.index();
                let was_running = self.children[i].running_pid().is_some();
                let Some(exit) = self.children[i].try_reap() else {
                    continue;
                };
                if !was_running || exit.success() || pending[i].is_some() {
                    continue;
                }
                let n = self.restarts[i] + 1;
                if self.policies[i].allows(n) {
                    if self.children[i].uptime() >= STABLE_RUN {
                        self.quick_failures[i] = 0;
                    }
                    let delay = backoff(self.quick_failures[i]);
                    self.quick_failures[i] += 1;
                    pending[i] = Some(Instant::now() + delay);
                    on_event(
                        &Event::Restarting {
                            process: p,
                            exit,
                            restart: n,
                            delay,
                        },
                        self,
                    );
                } else {
                    on_event(&Event::Failed { process: p, exit }, self);
                    self.stop_with(on_event);
                    return Outcome::Failed(p);
                }
            }
            for p in Process::ALL {
                let i = p.index();
                if pending[i].is_some_and(|t| Instant::now() >= t) {
                    pending[i] = None;
                    remaining_run(&mut self.children[i], self.start_at_ns, self.duration);
                    match self.children[i].respawn() {
                        Ok(pid) => {
                            self.restarts[i] += 1;
                            let restart = self.restarts[i];
                            on_event(
                                &Event::Restarted {
                                    process: p,
                                    pid,
                                    restart,
                                },
                                self,
                            );
                        }
                        Err(e) => {
                            on_event(
                                &Event::RestartFailed {
                                    process: p,
                                    error: e.to_string(),
                                },
                                self,
                            );
                            self.stop_with(on_event);
                            return Outcome::Failed(p);
                        }
                    }
                }
            }
            if self.running() == 0 && pending.iter().all(Option::is_none) {
                return Outcome::Finished;
            }
            if opts.deadline.is_some_and(|d| Instant::now() >= d) {
                on_event(&Event::TimedOut, self);
                self.stop_with(on_event);
                return Outcome::TimedOut;
            }
            // Sleep until something happens: an exit, a signal, a restart
            // due, a wake instant, the deadline (at most 1 s, to re-check).
            let mut until = Instant::now() + Duration::from_secs(1);
            for t in pending.iter().flatten() {
                until = until.min(*t);
            }
            if let Some(d) = opts.deadline {
                until = until.min(d);
            }
            let now_ns = rt_timing::now_ns();
            for (i, &at) in opts.wake_at.iter().enumerate() {
                if !woken[i] {
                    until = until.min(Instant::now() + Duration::from_nanos(at - now_ns.min(at)));
                }
            }
            let mut fds: Vec<Option<i32>> = self
                .children
                .iter()
                .filter(|c| c.running_pid().is_some())
                .map(Child::pidfd)
                .collect();
            if let Some(s) = self.signals {
                fds.push(Some(s.fd()));
            }
            let left = until.saturating_duration_since(Instant::now());
            if !left.is_zero() {
                wait_fds(&fds, left);
            }
        }
    }

    /// Stops all three in the order of launch.sh: SIGTERM to the controller
    /// first, which makes its controlled stop (hold, then a final zero
    /// torque) while the plant still runs; at most 3 s for it; then SIGTERM
    /// to the plant and the trajectory; at most 5 s for all; SIGKILL as the
    /// last resort. Returns the processes that had to be killed.
    pub fn stop(&mut self) -> Vec<Process> {
        let mut killed = Vec::new();
        self.stop_with(&mut |e, _| {
            if let Event::Killed { process, .. } = e {
                killed.push(*process);
            }
        });
        self.stop_recorder();
        killed
    }

    fn stop_with(&mut self, on_event: &mut dyn FnMut(&Event, &System)) {
        if self.children.is_empty() {
            return;
        }
        let c = Process::Controller.index();
        if self.children[c].try_reap().is_none() {
            let _ = self.children[c].request_stop(libc::SIGTERM);
            self.children[c].wait_timeout(CONTROLLER_STOP_GRACE);
        }
        for ch in self.children.iter_mut() {
            if ch.try_reap().is_none() {
                let _ = ch.request_stop(libc::SIGTERM);
            }
        }
        let deadline = Instant::now() + STOP_GRACE;
        loop {
            for ch in self.children.iter_mut() {
                ch.try_reap();
            }
            if self.running() == 0 {
                return;
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                break;
            }
            let fds: Vec<Option<i32>> = self
                .children
                .iter()
                .filter(|c| c.running_pid().is_some())
                .map(Child::pidfd)
                .collect();
            wait_fds(&fds, left);
        }
        for p in Process::ALL {
            if let Some(pid) = self.children[p.index()].running_pid() {
                on_event(&Event::Killed { process: p, pid }, self);
                self.children[p.index()].kill();
            }
        }
    }

    /// Removes what killed processes left of this namespace and checks that
    /// no service of it remains (see [`cleanup`]).
    pub fn cleanup(&self) -> Result<CleanupReport, CleanupError> {
        cleanup(&self.namespace)
    }
}

impl Drop for System {
    fn drop(&mut self) {
        if self.running() > 0 && !self.stop().is_empty() {
            ipc_types::cleanup_dead_nodes();
        }
        self.stop_recorder();
    }
}

/// What [`cleanup`] removed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CleanupReport {
    pub removed_dead_nodes: usize,
    pub failed_dead_nodes: usize,
}

/// How long [`cleanup`] gives live users of the namespace's services (an
/// `armctl stats` started just before the stop) to leave, as `armctl cleanup`.
pub const CLEANUP_GRACE: Duration = Duration::from_secs(5);

/// What `armctl cleanup --namespace NS` does: removes the resources of every
/// dead node (a process that was killed before it could clean up), then
/// waits (bounded, sleeping) until no service of `namespace` is left. It
/// creates no iceoryx2 node.
pub fn cleanup(namespace: &str) -> Result<CleanupReport, CleanupError> {
    let ns = ipc_types::Namespace::new(namespace)?;
    let (removed, failed) = ipc_types::cleanup_dead_nodes();
    let mut report = CleanupReport {
        removed_dead_nodes: removed,
        failed_dead_nodes: failed,
    };
    let deadline = Instant::now() + CLEANUP_GRACE;
    let mut left = ipc_types::services_left(&ns);
    while !left.is_empty() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
        let (r, f) = ipc_types::cleanup_dead_nodes();
        report.removed_dead_nodes += r;
        report.failed_dead_nodes += f;
        left = ipc_types::services_left(&ns);
    }
    if !left.is_empty() {
        return Err(CleanupError::ServicesLeft {
            namespace: namespace.to_string(),
            services: left,
            grace_s: CLEANUP_GRACE.as_secs(),
        });
    }
    Ok(report)
}
