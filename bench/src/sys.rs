//! Placement, CPU accounting and the echo child process.

use std::time::Duration;

use rt_timing::now_ns;

/// Pins the calling thread (and what it spawns afterwards) to one CPU. Placement
/// decides the result on this VM, so a failure is reported, not hidden.
pub fn pin_to_cpu(cpu: usize) -> bool {
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET only write inside it, and
    // sched_setaffinity(0) applies to the calling thread.
    let ok = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) == 0
    };
    if !ok {
        eprintln!(
            "bench-floor: sched_setaffinity(cpu {cpu}) failed: {}",
            std::io::Error::last_os_error()
        );
    }
    ok
}

/// CPU time of this whole process, all threads, ns: from the same per-thread
/// schedstat source as the child's (so the two add up consistently), falling
/// back to getrusage(RUSAGE_SELF).
pub fn self_cpu_ns() -> u64 {
    schedstat_ns(std::process::id()).unwrap_or_else(|| rusage_ns(libc::RUSAGE_SELF))
}

fn rusage_ns(who: libc::c_int) -> u64 {
    // SAFETY: `ru` is a valid, writable rusage.
    let ru = unsafe {
        let mut ru: libc::rusage = core::mem::zeroed();
        libc::getrusage(who, &mut ru);
        ru
    };
    let tv = |t: libc::timeval| t.tv_sec as u64 * 1_000_000_000 + t.tv_usec as u64 * 1000;
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// CPU time of another (still running) process, ns: the sum over its threads of
/// `/proc/<pid>/task/<tid>/schedstat` (ns resolution), or else utime + stime of
/// `/proc/<pid>/stat` (clock ticks, 10 ms at USER_HZ 100: too coarse for short runs).
pub fn proc_cpu_ns(pid: u32) -> Option<u64> {
    if let Some(ns) = schedstat_ns(pid) {
        return Some(ns);
    }
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let ticks = crate::row::parse_proc_stat_ticks(&stat)?;
    // SAFETY: sysconf has no preconditions.
    let hz = unsafe { libc::sysconf(libc::_SC_CLK_TCK) }.max(1) as u64;
    Some(ticks * 1_000_000_000 / hz)
}

fn schedstat_ns(pid: u32) -> Option<u64> {
    let mut total = 0u64;
    let mut any = false;
    for t in std::fs::read_dir(format!("/proc/{pid}/task")).ok()? {
        let p = t.ok()?.path().join("schedstat");
        let s = std::fs::read_to_string(p).ok()?;
        total += s.split_whitespace().next()?.parse::<u64>().ok()?;
        any = true;
    }
    any.then_some(total)
}

/// CPU and wall time at the start of a measured window, for this process and
/// optionally its echo child.
pub struct CpuWindow {
    wall0: u64,
    self0: u64,
    child: Option<(u32, u64)>,
}

impl CpuWindow {
    pub fn start(child_pid: Option<u32>) -> Self {
        let child = child_pid.map(|p| (p, proc_cpu_ns(p).unwrap_or(0)));
        Self {
            wall0: now_ns(),
            self0: self_cpu_ns(),
            child,
        }
    }

    /// (self + child) CPU / wall × 100 since `start`. Call before the child exits.
    pub fn cpu_pct(&self) -> f64 {
        let wall = now_ns().saturating_sub(self.wall0);
        let mut cpu = self_cpu_ns().saturating_sub(self.self0);
        if let Some((pid, c0)) = self.child {
            cpu += proc_cpu_ns(pid).unwrap_or(c0).saturating_sub(c0);
        }
        crate::row::cpu_pct(cpu, wall)
    }
}

/// The echo side, re-executed from this binary, as a `launcher::Child`: it
/// dies with SIGKILL if we do (PR_SET_PDEATHSIG, armed before it runs), and
/// is stopped (SIGTERM, then SIGKILL) when this guard is dropped (error
/// paths, panics), so no spinning echo is left behind.
pub struct EchoChild {
    child: Option<launcher::Child>,
}

impl EchoChild {
    pub fn spawn(args: &[String]) -> std::io::Result<Self> {
        let exe = std::env::current_exe()?;
        let spec = launcher::ChildSpec::new_tool(exe)
            .args(args)
            .arg("--parent-pid")
            .arg(std::process::id().to_string())
            .stdout(launcher::Output::Null) // our stdout carries only the JSON row
            .stderr(launcher::Output::Inherit);
        let child = launcher::Child::spawn(spec).map_err(std::io::Error::other)?;
        Ok(Self { child: Some(child) })
    }

    pub fn pid(&self) -> u32 {
        self.child.as_ref().map_or(0, |c| c.pid())
    }

    /// True while the child runs.
    pub fn alive(&mut self) -> bool {
        self.child.as_mut().is_some_and(|c| c.try_reap().is_none())
    }

    /// Waits up to `grace` for a clean exit (after the end-of-run message), then kills.
    pub fn finish(mut self, grace: Duration) -> Option<std::process::ExitStatus> {
        let mut c = self.child.take()?;
        match c.wait_timeout(grace) {
            Some(e) => Some(e.status),
            None => c.kill().map(|e| e.status),
        }
    }
}

impl Drop for EchoChild {
    fn drop(&mut self) {
        if let Some(mut c) = self.child.take() {
            c.kill();
        }
    }
}

/// Run by the echo child first thing: die with the parent, and notice a parent
/// that already exited before the death signal was armed.
pub fn child_die_with_parent(parent_pid: u32) {
    // SAFETY: prctl(PR_SET_PDEATHSIG) takes a signal number; no memory is passed.
    unsafe {
        libc::prctl(
            libc::PR_SET_PDEATHSIG,
            libc::SIGKILL as libc::c_ulong,
            0,
            0,
            0,
        );
    }
    if !parent_alive(parent_pid) {
        std::process::exit(3);
    }
}

/// True while our parent is still the process that started us.
pub fn parent_alive(parent_pid: u32) -> bool {
    // SAFETY: getppid has no preconditions.
    (unsafe { libc::getppid() }) as u32 == parent_pid
}

/// A name no other run (or parallel engineer) uses: pid plus clock.
pub fn unique_tag() -> String {
    format!(
        "bench-{}-{}",
        std::process::id(),
        now_ns() % 1_000_000_000_000
    )
}
