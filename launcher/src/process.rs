//! One child process: how it was started (so that it
//! can be started again alike), and a handle that reaps it with `wait4` (for
//! its exit status and CPU time) and waits on a pidfd, never by spinning.

use std::ffi::OsString;
use std::fs::{File, OpenOptions};
use std::os::fd::{AsRawFd, FromRawFd, OwnedFd};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use crate::error::{KillError, SpawnError};
pub use crate::role::Process;
use crate::signals::StopSignals;

/// Where a child's stdout or stderr goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Output {
    /// `/dev/null`.
    Null,
    /// The launcher's own stream.
    Inherit,
    /// A file, truncated at the first start and appended to by a restart (so
    /// that the log of a crashed run is kept).
    File(PathBuf),
    /// The same file as stdout (stdout must be a [`Output::File`]).
    SameAsStdout,
}

/// Everything needed to start a process, and to start it again alike.
#[derive(Debug, Clone)]
pub struct ChildSpec {
    pub(crate) process: Option<Process>,
    pub(crate) program: PathBuf,
    pub(crate) args: Vec<OsString>,
    pub(crate) stdout: Output,
    pub(crate) stderr: Output,
    pub(crate) own_group: bool,
    pub(crate) die_with_parent: bool,
}

impl ChildSpec {
    /// One of the three processes, from `bin_dir`.
    pub fn new(process: Process, bin_dir: &Path) -> Self {
        Self {
            process: Some(process),
            program: bin_dir.join(process.bin_name()),
            args: Vec::new(),
            stdout: Output::Null,
            stderr: Output::Inherit,
            own_group: true,
            die_with_parent: true,
        }
    }

    /// Any other program the launcher runs on the side (`armctl probe`,
    /// `armctl summary`).
    pub fn new_tool(program: PathBuf) -> Self {
        Self {
            process: None,
            program,
            args: Vec::new(),
            stdout: Output::Inherit,
            stderr: Output::Inherit,
            own_group: true,
            die_with_parent: true,
        }
    }

    pub fn arg(mut self, a: impl Into<OsString>) -> Self {
        self.args.push(a.into());
        self
    }

    pub fn args<I, S>(mut self, args: I) -> Self
    where
        I: IntoIterator<Item = S>,
        S: Into<OsString>,
    {
        self.args.extend(args.into_iter().map(Into::into));
        self
    }

    pub fn stdout(mut self, o: Output) -> Self {
        self.stdout = o;
        self
    }

    pub fn stderr(mut self, o: Output) -> Self {
        self.stderr = o;
        self
    }

    /// Both streams into one file.
    pub fn log(self, path: impl Into<PathBuf>) -> Self {
        self.stdout(Output::File(path.into()))
            .stderr(Output::SameAsStdout)
    }

    /// Own process group (default true): a Ctrl-C at the terminal reaches only
    /// the launcher, which then stops the processes in order.
    pub fn own_process_group(mut self, yes: bool) -> Self {
        self.own_group = yes;
        self
    }

    /// SIGKILL the child when the launcher dies (default true,
    /// `PR_SET_PDEATHSIG`): a launcher that is itself killed leaves no process.
    pub fn die_with_parent(mut self, yes: bool) -> Self {
        self.die_with_parent = yes;
        self
    }

    pub fn process(&self) -> Option<Process> {
        self.process
    }

    pub fn program_path(&self) -> &Path {
        &self.program
    }

    pub fn arguments(&self) -> &[OsString] {
        &self.args
    }

    fn name(&self) -> String {
        match self.process {
            Some(p) => p.bin_name().to_string(),
            None => self
                .program
                .file_name()
                .map(|f| f.to_string_lossy().into_owned())
                .unwrap_or_default(),
        }
    }

    fn open(path: &Path, first: bool) -> Result<File, SpawnError> {
        let mut o = OpenOptions::new();
        o.create(true);
        if first {
            o.write(true).truncate(true);
        } else {
            o.append(true);
        }
        o.open(path).map_err(|source| SpawnError::Log {
            path: path.to_path_buf(),
            source,
        })
    }

    fn stdio(&self, first: bool) -> Result<(Stdio, Stdio), SpawnError> {
        let mut out_file = None;
        let out = match &self.stdout {
            Output::Null => Stdio::null(),
            Output::Inherit => Stdio::inherit(),
            Output::File(p) => {
                let f = Self::open(p, first)?;
                out_file = Some((p.clone(), f.try_clone()));
                Stdio::from(f)
            }
            Output::SameAsStdout => return Err(SpawnError::SameAsStdoutOnStdout),
        };
        let err = match &self.stderr {
            Output::Null => Stdio::null(),
            Output::Inherit => Stdio::inherit(),
            Output::File(p) => Stdio::from(Self::open(p, first)?),
            Output::SameAsStdout => match out_file {
                Some((_, Ok(f))) => Stdio::from(f),
                Some((path, Err(source))) => return Err(SpawnError::Log { path, source }),
                None => return Err(SpawnError::SameAsStdoutWithoutFile),
            },
        };
        Ok((out, err))
    }
}

/// How long a stop request waits for a just-started process to install its
/// signal handler (it does so first thing in `main`, within milliseconds).
pub const HANDLER_WAIT: Duration = Duration::from_secs(1);

/// How a child ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Exit {
    pub status: ExitStatus,
    /// User + system CPU time of the child over its life (from `wait4`), ns.
    pub cpu_ns: u64,
    /// CLOCK_MONOTONIC instant at which the launcher reaped it, ns.
    pub at_ns: u64,
}

impl Exit {
    /// The status as a shell reports it: the exit code, or 128 + the signal.
    pub fn code(&self) -> i32 {
        self.status
            .code()
            .unwrap_or_else(|| 128 + self.status.signal().unwrap_or(0))
    }

    pub fn success(&self) -> bool {
        self.status.success()
    }
}

/// A started child. Dropping it while it runs stops it (SIGTERM, then SIGKILL
/// after 3 s) and reaps it.
#[derive(Debug)]
pub struct Child {
    spec: ChildSpec,
    pid: libc::pid_t,
    /// pollable while the child runs, readable once it has exited; None where
    /// the kernel has no pidfd (we then nap 10 ms between checks).
    pidfd: Option<OwnedFd>,
    exit: Option<Exit>,
    started_at: Instant,
    starts: u32,
}

impl Child {
    /// Starts the process described by `spec`.
    pub fn spawn(spec: ChildSpec) -> Result<Child, SpawnError> {
        let (pid, pidfd) = start(&spec, true)?;
        Ok(Child {
            spec,
            pid,
            pidfd,
            exit: None,
            started_at: Instant::now(),
            starts: 1,
        })
    }

    /// Starts the process again with the same program, arguments and outputs
    /// (logs are appended to). The previous run must have been reaped.
    pub fn respawn(&mut self) -> Result<u32, SpawnError> {
        if self.exit.is_none() {
            return Err(SpawnError::StillRunning {
                name: self.spec.name(),
                pid: self.pid as u32,
            });
        }
        let (pid, pidfd) = start(&self.spec, false)?;
        self.pid = pid;
        self.pidfd = pidfd;
        self.exit = None;
        self.started_at = Instant::now();
        self.starts += 1;
        Ok(pid as u32)
    }

    pub fn spec(&self) -> &ChildSpec {
        &self.spec
    }

    /// Sets the value that follows `flag` in the arguments of the next
    /// (re)start, if `flag` is there.
    pub fn set_arg(&mut self, flag: &str, value: &str) {
        let args = &mut self.spec.args;
        if let Some(i) = args.iter().position(|a| a == flag) {
            if let Some(v) = args.get_mut(i + 1) {
                *v = value.into();
            }
        }
    }

    pub fn process(&self) -> Option<Process> {
        self.spec.process
    }

    pub fn name(&self) -> String {
        self.spec.name()
    }

    /// The pid of the current (or last) run.
    pub fn pid(&self) -> u32 {
        self.pid as u32
    }

    /// The pid while the process has not been reaped.
    pub fn running_pid(&self) -> Option<u32> {
        self.exit.is_none().then_some(self.pid as u32)
    }

    /// How many times it was started (1 + restarts).
    pub fn starts(&self) -> u32 {
        self.starts
    }

    /// Time since the current run was started.
    pub fn uptime(&self) -> Duration {
        self.started_at.elapsed()
    }

    /// How the last run ended, once reaped.
    pub fn exit(&self) -> Option<Exit> {
        self.exit
    }

    /// The pidfd to poll for the exit (None once reaped or without pidfds).
    pub(crate) fn pidfd(&self) -> Option<i32> {
        self.exit
            .is_none()
            .then(|| self.pidfd.as_ref().map(|f| f.as_raw_fd()))
            .flatten()
    }

    /// Sends `sig` to the running process. An already reaped process is not
    /// signalled (its pid may belong to someone else by now).
    pub fn signal(&self, sig: i32) -> Result<(), KillError> {
        if self.exit.is_some() {
            return Err(KillError::NotRunning {
                name: self.spec.name(),
            });
        }
        // SAFETY: kill(2) on the pid of our own child, which has not been
        // reaped yet, so the pid cannot have been reused.
        if unsafe { libc::kill(self.pid, sig) } != 0 {
            return Err(KillError::Kill {
                name: self.spec.name(),
                pid: self.pid as u32,
                signal: sig,
                source: std::io::Error::last_os_error(),
            });
        }
        Ok(())
    }

    /// Whether the process has installed a handler for `sig` (SigCgt in
    /// /proc/PID/status). A process just started has not yet: until its
    /// `main` runs, a SIGTERM kills it with the default action, leaving its
    /// exit status 143 and whatever it had created behind.
    pub fn catches(&self, sig: i32) -> bool {
        std::fs::read_to_string(format!("/proc/{}/status", self.pid))
            .ok()
            .and_then(|s| {
                s.lines()
                    .find_map(|l| l.strip_prefix("SigCgt:"))
                    .and_then(|h| u64::from_str_radix(h.trim(), 16).ok())
            })
            .is_some_and(|mask| mask & (1u64 << (sig - 1)) != 0)
    }

    /// Sends a stop request (`sig`, SIGTERM) the process can act on: if it
    /// has only just been started, first waits (sleeping 1 ms at a time, at
    /// most [`HANDLER_WAIT`]) until it catches `sig` or exits.
    pub fn request_stop(&mut self, sig: i32) -> Result<(), KillError> {
        let deadline = Instant::now() + HANDLER_WAIT;
        while self.try_reap().is_none() && !self.catches(sig) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        self.signal(sig)
    }

    /// Reaps the child if it has exited (non-blocking).
    pub fn try_reap(&mut self) -> Option<Exit> {
        if self.exit.is_some() {
            return self.exit;
        }
        let mut st: libc::c_int = 0;
        // SAFETY: plain-data out-parameters; pid is our own unreaped child.
        let mut ru: libc::rusage = unsafe { core::mem::zeroed() };
        let r = unsafe { libc::wait4(self.pid, &mut st, libc::WNOHANG, &mut ru) };
        let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
        if r == self.pid {
            self.exit = Some(Exit {
                status: ExitStatus::from_raw(st),
                cpu_ns: tv(ru.ru_utime) + tv(ru.ru_stime),
                at_ns: rt_timing::now_ns(),
            });
        } else if r < 0 {
            // ECHILD: someone else reaped it; it is gone, with an unknown status.
            self.exit = Some(Exit {
                status: ExitStatus::from_raw(255 << 8),
                cpu_ns: 0,
                at_ns: rt_timing::now_ns(),
            });
        }
        if self.exit.is_some() {
            self.pidfd = None;
        }
        self.exit
    }

    /// Waits at most `timeout` for the exit (blocking on the pidfd).
    pub fn wait_timeout(&mut self, timeout: Duration) -> Option<Exit> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(e) = self.try_reap() {
                return Some(e);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return None;
            }
            wait_fds(&[self.pidfd()], left);
        }
    }

    /// Waits at most `timeout` for the exit or for a stop signal (then
    /// returns None at once; see [`StopSignals::requested`]).
    pub fn wait_or_signal(&mut self, signals: &StopSignals, timeout: Duration) -> Option<Exit> {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(e) = self.try_reap() {
                return Some(e);
            }
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() || signals.requested().is_some() {
                return None;
            }
            wait_fds(&[self.pidfd(), Some(signals.fd())], left);
        }
    }

    /// SIGTERM, at most `grace` for the exit, then SIGKILL; reaped. Returns
    /// the exit and whether SIGKILL was needed.
    pub fn stop(&mut self, grace: Duration) -> (Option<Exit>, bool) {
        if let Some(e) = self.try_reap() {
            return (Some(e), false);
        }
        // One of the three installs a handler first thing; wait for it. A tool
        // (`armctl probe`) may have none: the default action is its stop.
        let _ = if self.spec.process.is_some() {
            self.request_stop(libc::SIGTERM)
        } else {
            self.signal(libc::SIGTERM)
        };
        if let Some(e) = self.wait_timeout(grace) {
            return (Some(e), false);
        }
        (self.kill(), true)
    }

    /// SIGKILL and reap (bounded: 10 s).
    pub fn kill(&mut self) -> Option<Exit> {
        let _ = self.signal(libc::SIGKILL);
        self.wait_timeout(Duration::from_secs(10))
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        if self.exit.is_none() {
            self.stop(Duration::from_secs(3));
        }
    }
}

fn start(spec: &ChildSpec, first: bool) -> Result<(libc::pid_t, Option<OwnedFd>), SpawnError> {
    if !spec.program.is_file() {
        return Err(SpawnError::Missing {
            path: spec.program.clone(),
        });
    }
    let (out, err) = spec.stdio(first)?;
    let mut cmd = Command::new(&spec.program);
    cmd.args(&spec.args)
        .stdin(Stdio::null())
        .stdout(out)
        .stderr(err);
    if spec.own_group {
        cmd.process_group(0);
    }
    if spec.die_with_parent {
        let parent = std::process::id() as libc::pid_t;
        // SAFETY: prctl and getppid are async-signal-safe and touch no memory
        // of the parent; nothing here allocates.
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(
                    libc::PR_SET_PDEATHSIG,
                    libc::SIGKILL as libc::c_ulong,
                    0,
                    0,
                    0,
                );
                // The parent died before the death signal was armed.
                if libc::getppid() != parent {
                    libc::_exit(3);
                }
                Ok(())
            });
        }
    }
    let child = cmd.spawn().map_err(|source| SpawnError::Spawn {
        path: spec.program.clone(),
        source,
    })?;
    let pid = child.id() as libc::pid_t;
    // Reaped with wait4 (for the CPU time), not through std's handle, whose
    // drop neither waits nor kills.
    drop(child);
    Ok((pid, pidfd_open(pid)))
}

fn pidfd_open(pid: libc::pid_t) -> Option<OwnedFd> {
    // SAFETY: pidfd_open(2) takes a pid and flags and returns a new fd or -1.
    let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid, 0) } as i32;
    // SAFETY: a new fd that nothing else owns.
    (fd >= 0).then(|| unsafe { OwnedFd::from_raw_fd(fd) })
}

/// Blocks until one of `fds` is readable or `timeout` passes. A `None` among
/// them (a child without pidfd) caps the wait at 10 ms, so its exit is still
/// noticed promptly without spinning.
pub(crate) fn wait_fds(fds: &[Option<i32>], timeout: Duration) {
    let mut pfds: Vec<libc::pollfd> = fds
        .iter()
        .flatten()
        .map(|&fd| libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        })
        .collect();
    let mut timeout = timeout;
    if fds.iter().any(Option::is_none) {
        timeout = timeout.min(Duration::from_millis(10));
    }
    // Round up: poll's timeout is in whole ms, and a 0 would spin.
    let ms = timeout.as_micros().div_ceil(1000).min(i32::MAX as u128) as i32;
    // SAFETY: `pfds` is a valid array of pollfd of the given length.
    unsafe { libc::poll(pfds.as_mut_ptr(), pfds.len() as libc::nfds_t, ms) };
}
