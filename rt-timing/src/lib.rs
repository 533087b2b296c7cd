//! Timing building blocks of the real-time loops.
//!
//! - [`now_ns`] / [`sleep_until`]: CLOCK_MONOTONIC, the clock every process
//!   shares on one machine, and `clock_nanosleep(TIMER_ABSTIME)` so that a loop
//!   paced on absolute deadlines does not drift (the iceoryx2 WaitSet interval
//!   rounds to whole milliseconds and is not used as a clock).
//! - [`shutdown`]: SIGINT/SIGTERM set a flag the loops poll; no allocation, no
//!   syscall per check.
//! - [`Histogram`]: an HDR histogram allocated before the loop starts;
//!   recording never allocates.

use serde::{Deserialize, Serialize};
pub mod probe;
pub mod watchdog;

/// CLOCK_MONOTONIC now, ns.
#[inline]
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleeps until the absolute CLOCK_MONOTONIC time `deadline_ns` (returns at once
/// if it has passed). Restarts after a signal interrupts it: the loops check for
/// a stop request once per period, and a controlled stop needs the pacing to
/// keep working after the signal.
#[inline]
pub fn sleep_until(deadline_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (deadline_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (deadline_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` is a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let r = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                core::ptr::null_mut(),
            )
        };
        if r != libc::EINTR {
            return;
        }
    }
}

/// How a loop waits for its next deadline.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum WaitMode {
    /// `clock_nanosleep` to the deadline: cheap, late by the kernel's timer slack.
    Sleep,
    /// Busy-wait on the clock: on time, one core at 100 %.
    Spin,
    /// Sleep until `margin` before the deadline, then spin.
    Hybrid,
}

/// A wait mode that is none of `sleep`, `spin`, `hybrid` (the word as given).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("wait mode {0:?}: want sleep, spin or hybrid")]
pub struct UnknownWaitMode(pub String);

impl core::str::FromStr for WaitMode {
    type Err = UnknownWaitMode;
    fn from_str(s: &str) -> Result<Self, UnknownWaitMode> {
        match s {
            "sleep" => Ok(Self::Sleep),
            "spin" => Ok(Self::Spin),
            "hybrid" => Ok(Self::Hybrid),
            _ => Err(UnknownWaitMode(s.to_string())),
        }
    }
}

/// Waits until `deadline_ns` using `mode`; returns the wake time.
#[inline]
pub fn wait_until(deadline_ns: u64, mode: WaitMode, hybrid_margin_ns: u64) -> u64 {
    match mode {
        WaitMode::Sleep => sleep_until(deadline_ns),
        WaitMode::Spin => spin_until(deadline_ns),
        WaitMode::Hybrid => {
            sleep_until(deadline_ns.saturating_sub(hybrid_margin_ns));
            spin_until(deadline_ns);
        }
    }
    now_ns()
}

#[inline]
fn spin_until(deadline_ns: u64) {
    while now_ns() < deadline_ns {
        core::hint::spin_loop();
    }
}

/// Process-wide stop request from SIGINT or SIGTERM.
pub mod shutdown {
    use core::sync::atomic::{AtomicI32, Ordering};

    static SIGNAL: AtomicI32 = AtomicI32::new(0);

    extern "C" fn on_signal(sig: libc::c_int) {
        SIGNAL.store(sig, Ordering::SeqCst);
    }

    /// Installs the handler for SIGINT and SIGTERM (call once, first thing in main).
    pub fn install() {
        for sig in [libc::SIGINT, libc::SIGTERM] {
            // SAFETY: the handler only stores to an atomic, which is async-signal-safe;
            // sigaction is given a zeroed, then filled, struct.
            unsafe {
                let mut sa: libc::sigaction = core::mem::zeroed();
                sa.sa_sigaction = on_signal as *const () as usize;
                libc::sigemptyset(&mut sa.sa_mask);
                sa.sa_flags = 0; // no SA_RESTART: blocking waits return EINTR and see the flag
                libc::sigaction(sig, &sa, core::ptr::null_mut());
            }
        }
    }

    /// True once a stop signal arrived.
    #[inline]
    pub fn requested() -> bool {
        SIGNAL.load(Ordering::Relaxed) != 0
    }

    /// The signal's name, for the log line at exit.
    pub fn signal_name() -> Option<&'static str> {
        match SIGNAL.load(Ordering::Relaxed) {
            0 => None,
            libc::SIGINT => Some("SIGINT"),
            libc::SIGTERM => Some("SIGTERM"),
            _ => Some("signal"),
        }
    }

    /// Requests a stop from inside the process (end of a bounded run).
    pub fn request() {
        SIGNAL.store(-1, Ordering::SeqCst);
    }
}

/// Percentiles of a distribution, ns (the JSON summary's shape).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Distribution {
    pub count: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

/// A fixed-size HDR histogram of non-negative ns values, 1 ns to 10 s at 3
/// significant digits. Values outside are clamped, never dropped.
pub struct Histogram {
    h: hdrhistogram::Histogram<u64>,
}

impl Default for Histogram {
    fn default() -> Self {
        Self::new()
    }
}

impl Histogram {
    pub const MAX_NS: u64 = 10_000_000_000;

    /// Allocates the buckets once; [`Histogram::record`] never allocates.
    pub fn new() -> Self {
        let h = hdrhistogram::Histogram::new_with_bounds(1, Self::MAX_NS, 3)
            .expect("static histogram bounds are valid");
        Self { h }
    }

    #[inline]
    pub fn record(&mut self, ns: u64) {
        // saturating record: clamps to the highest trackable value
        self.h.saturating_record(ns.max(1));
    }

    pub fn count(&self) -> u64 {
        self.h.len()
    }

    pub fn reset(&mut self) {
        self.h.reset();
    }

    pub fn summary(&self) -> Distribution {
        if self.h.is_empty() {
            return Distribution::default();
        }
        Distribution {
            count: self.h.len(),
            p50: self.h.value_at_quantile(0.5),
            p99: self.h.value_at_quantile(0.99),
            p999: self.h.value_at_quantile(0.999),
            max: self.h.max(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histogram_percentiles_follow_the_data() {
        let mut h = Histogram::new();
        for v in 1..=1000u64 {
            h.record(v * 1000);
        }
        let s = h.summary();
        assert_eq!(s.count, 1000);
        assert!((s.p50 as f64 / 500_000.0 - 1.0).abs() < 0.01, "{s:?}");
        assert!((s.p99 as f64 / 990_000.0 - 1.0).abs() < 0.01, "{s:?}");
        assert!(s.max >= 999_000, "{s:?}");
    }

    #[test]
    fn absolute_sleep_does_not_return_early() {
        let t0 = now_ns();
        let target = t0 + 2_000_000;
        sleep_until(target);
        assert!(now_ns() >= target);
    }

    #[test]
    fn wait_mode_parses_and_names_bad_value() {
        assert_eq!("hybrid".parse::<WaitMode>().unwrap(), WaitMode::Hybrid);
        let e = "fast".parse::<WaitMode>().unwrap_err();
        assert_eq!(e, UnknownWaitMode("fast".into()));
        assert!(e.to_string().contains("\"fast\""), "{e}");
    }

    #[test]
    fn real_time_options_out_of_range_are_refused_by_kind_before_any_syscall() {
        let e = RtOptions {
            rt_priority: Some(0),
            ..Default::default()
        }
        .try_apply()
        .unwrap_err();
        assert!(matches!(e, RtError::PriorityRange(0)), "{e}");
        assert_eq!(
            e.to_string(),
            "--rt-priority 0: SCHED_FIFO priorities are 1 to 99"
        );
        let e = RtOptions {
            cpu: Some(100_000),
            ..Default::default()
        }
        .try_apply()
        .unwrap_err();
        assert!(
            matches!(e, RtError::NoSuchCpu { cpu: 100_000, count } if count >= 1),
            "{e}"
        );
        assert!(
            e.to_string()
                .starts_with("--cpu 100000: this machine has CPUs 0.."),
            "{e}"
        );
    }
}

/// Why a real-time option could not be applied ([`RtOptions::try_apply`]):
/// each names the command-line option, the value and what the system said.
#[derive(Debug, thiserror::Error)]
pub enum RtError {
    /// `--cpu` beyond the CPUs online.
    #[error("--cpu {cpu}: this machine has CPUs 0..{}", .count.saturating_sub(1))]
    NoSuchCpu { cpu: usize, count: usize },
    /// `sched_setaffinity` refused the CPU (not in the allowed set, cgroups).
    #[error("--cpu {cpu}: sched_setaffinity failed: {source}")]
    Affinity {
        cpu: usize,
        #[source]
        source: std::io::Error,
    },
    /// `mlockall` refused.
    #[error(
        "--lock-memory: mlockall failed: {0} (needs CAP_IPC_LOCK or a large enough RLIMIT_MEMLOCK)"
    )]
    LockMemory(#[source] std::io::Error),
    /// `--rt-priority` outside SCHED_FIFO's range.
    #[error("--rt-priority {0}: SCHED_FIFO priorities are 1 to 99")]
    PriorityRange(u32),
    /// `sched_setscheduler` refused SCHED_FIFO at that priority.
    #[error("--rt-priority {priority}: sched_setscheduler(SCHED_FIFO) failed: {source} (needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least {priority})")]
    Scheduler {
        priority: u32,
        #[source]
        source: std::io::Error,
    },
}

/// Real-time scheduling options a process can ask for. Each one fails with a
/// clear message when the system does not permit it; none is silently ignored.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtOptions {
    /// SCHED_FIFO priority 1-99.
    pub rt_priority: Option<u32>,
    /// Pin this thread to one CPU.
    pub cpu: Option<usize>,
    /// mlockall(MCL_CURRENT | MCL_FUTURE): no page faults on the loop.
    pub lock_memory: bool,
}

impl RtOptions {
    /// Applies the options to the calling thread (call it on the loop's thread,
    /// before the loop). Out-of-range values are refused before any syscall.
    pub fn try_apply(&self) -> Result<(), RtError> {
        if let Some(p) = self.rt_priority {
            if !(1..=99).contains(&p) {
                return Err(RtError::PriorityRange(p));
            }
        }
        if let Some(cpu) = self.cpu {
            // SAFETY: plain query.
            let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) }.max(1) as usize;
            if cpu >= n {
                return Err(RtError::NoSuchCpu { cpu, count: n });
            }
            // SAFETY: a zeroed cpu_set_t is a valid empty set; CPU_SET writes inside it.
            let r = unsafe {
                let mut set: libc::cpu_set_t = core::mem::zeroed();
                libc::CPU_SET(cpu, &mut set);
                libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
            };
            if r != 0 {
                return Err(RtError::Affinity {
                    cpu,
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        if self.lock_memory {
            // SAFETY: plain syscall with constant flags.
            if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
                return Err(RtError::LockMemory(std::io::Error::last_os_error()));
            }
        }
        if let Some(p) = self.rt_priority {
            let param = libc::sched_param {
                sched_priority: p as i32,
            };
            // SAFETY: valid sched_param for the calling thread.
            if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } != 0 {
                return Err(RtError::Scheduler {
                    priority: p,
                    source: std::io::Error::last_os_error(),
                });
            }
        }
        Ok(())
    }
}
