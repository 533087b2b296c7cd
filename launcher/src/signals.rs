//! SIGINT/SIGTERM handling for a launcher process, installed before anything
//! is started: the handler only records the signal and writes one byte into a
//! self-pipe, which the supervision loop polls beside the children's pidfds.
//!
//! Process-wide, so only a program (the `arm-launch` binary, a tool) installs
//! it, never the library on its own: tests and benchmarks that use the library
//! keep their own signal handling.

use std::sync::atomic::{AtomicI32, Ordering};

use crate::error::SignalSetupError;

static STOP_SIGNAL: AtomicI32 = AtomicI32::new(0);
static WAKE_FD: AtomicI32 = AtomicI32::new(-1);

extern "C" fn on_stop(sig: libc::c_int) {
    STOP_SIGNAL.store(sig, Ordering::SeqCst);
    let fd = WAKE_FD.load(Ordering::SeqCst);
    if fd >= 0 {
        let b = 1u8;
        // SAFETY: write(2) is async-signal-safe; the pipe is non-blocking, so a
        // full pipe (many signals) drops the byte instead of blocking.
        unsafe { libc::write(fd, (&b as *const u8).cast(), 1) };
    }
}

/// The installed handler. There is one per process; [`install`] returns the
/// same pipe every time.
#[derive(Debug, Clone, Copy)]
pub struct StopSignals {
    read_fd: i32,
}

/// Installs the SIGINT/SIGTERM handler and unblocks both signals (a mask
/// inherited from whoever started us must not hide them). Call it first
/// thing in `main`.
pub fn install() -> Result<StopSignals, SignalSetupError> {
    static READ_FD: AtomicI32 = AtomicI32::new(-1);
    // The handler first: from here on a signal is recorded, even before the
    // pipe that wakes the loop exists (the loop checks the flag before it waits).
    for sig in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: a zeroed sigaction with a handler that is async-signal-safe
        // (an atomic store and write(2)).
        let ok = unsafe {
            let mut sa: libc::sigaction = core::mem::zeroed();
            sa.sa_sigaction = on_stop as *const () as libc::sighandler_t;
            sa.sa_flags = libc::SA_RESTART;
            libc::sigemptyset(&mut sa.sa_mask);
            libc::sigaction(sig, &sa, core::ptr::null_mut()) == 0
        };
        if !ok {
            return Err(SignalSetupError::Handler {
                signal: sig,
                source: std::io::Error::last_os_error(),
            });
        }
    }
    // SAFETY: plain sigset_t manipulation, then unblocking two signals.
    unsafe {
        let mut set: libc::sigset_t = core::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, core::ptr::null_mut());
    }
    let fd = READ_FD.load(Ordering::SeqCst);
    if fd >= 0 {
        return Ok(StopSignals { read_fd: fd });
    }
    let mut fds = [0i32; 2];
    // SAFETY: `fds` has room for the two descriptors pipe2 returns.
    if unsafe { libc::pipe2(fds.as_mut_ptr(), libc::O_NONBLOCK | libc::O_CLOEXEC) } != 0 {
        return Err(SignalSetupError::Pipe(std::io::Error::last_os_error()));
    }
    WAKE_FD.store(fds[1], Ordering::SeqCst);
    READ_FD.store(fds[0], Ordering::SeqCst);
    Ok(StopSignals { read_fd: fds[0] })
}

impl StopSignals {
    /// The signal that asked us to stop, if one came.
    pub fn requested(&self) -> Option<i32> {
        match STOP_SIGNAL.load(Ordering::SeqCst) {
            0 => None,
            s => Some(s),
        }
    }

    /// Readable once a signal has come (for poll).
    pub(crate) fn fd(&self) -> i32 {
        self.read_fd
    }
}

/// A signal's name for messages (`SIGINT`).
pub fn signal_name(sig: i32) -> String {
    match sig {
        libc::SIGINT => "SIGINT".into(),
        libc::SIGTERM => "SIGTERM".into(),
        libc::SIGKILL => "SIGKILL".into(),
        libc::SIGSEGV => "SIGSEGV".into(),
        libc::SIGABRT => "SIGABRT".into(),
        libc::SIGPIPE => "SIGPIPE".into(),
        s => format!("signal {s}"),
    }
}
