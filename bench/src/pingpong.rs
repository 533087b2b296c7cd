//! The ping-pong protocol shared by every transport.
//!
//! The pinging side sends a `JointState` (the real message, so every transport
//! moves the same bytes) with a fresh `seq`, waits for the echo carrying that
//! `seq`, and records the round trip. Stale echoes (a duplicate of an earlier
//! ping) are ignored. The first round trip is retried every 10 ms until the echo
//! side has connected; after that a round trip that takes longer than
//! [`RT_TIMEOUT_NS`] counts as `missed` and the next ping gets a new `seq`.
//! `FLAG_END_OF_RUN` in a ping tells the echo side to exit.

use ipc_types::{JointState, FLAG_END_OF_RUN};
use rt_timing::{now_ns, Histogram};

use crate::sys::{parent_alive, CpuWindow, EchoChild};

/// A round trip slower than this is given up (counted in `missed`). The VM
/// stalls for up to ~180 ms, so this is far above any stall.
pub const RT_TIMEOUT_NS: u64 = 1_000_000_000;
/// How long the echo side may take to connect.
pub const STARTUP_TIMEOUT_NS: u64 = 5_000_000_000;
/// Retry period of the first ping while the echo side connects.
const STARTUP_RETRY_NS: u64 = 10_000_000;

/// Size of the payload every transport carries.
pub const MSG_LEN: usize = core::mem::size_of::<JointState>();
const _: () = assert!(MSG_LEN == 80, "JointState has no padding: 9×8 + 2×4 bytes");

/// One side of a ping-pong link.
pub trait Link {
    /// Sends one message (non-blocking where the transport allows).
    fn send(&mut self, m: &JointState) -> bool;
    /// Non-blocking receive.
    fn try_recv(&mut self) -> Option<JointState>;
    /// What to do when nothing arrived: spin once, or block up to `timeout_ns`.
    fn idle(&mut self, timeout_ns: u64);
    /// True if `idle` blocks (then time is checked after every idle).
    fn blocking(&self) -> bool {
        false
    }
}

/// `JointState` → bytes for the socket transports (the struct has no padding,
/// see the assertion above).
pub fn encode(m: &JointState) -> [u8; MSG_LEN] {
    // SAFETY: JointState is #[repr(C)], Copy, exactly MSG_LEN bytes, no padding.
    unsafe { core::mem::transmute_copy(m) }
}

/// Bytes → `JointState`; `None` for a datagram of another size.
pub fn decode(b: &[u8]) -> Option<JointState> {
    if b.len() != MSG_LEN {
        return None;
    }
    // SAFETY: length checked; every bit pattern is a valid u64/u32/f64, so any
    // MSG_LEN bytes are a valid JointState; read_unaligned needs no alignment.
    Some(unsafe { core::ptr::read_unaligned(b.as_ptr() as *const JointState) })
}

fn ping(seq: u64, flags: u32) -> JointState {
    let x = seq as f64;
    JointState {
        seq,
        stamp_ns: now_ns(),
        t: x * 1e-3,
        q: [x, -x],
        qd: [0.5, -0.5],
        qdd: [0.0, 1.0],
        flags,
        epoch: 7,
    }
}

pub struct PingConfig {
    pub warmup: u64,
    pub n: u64,
    pub max_seconds: f64,
    /// Round trips start this far apart (busy-waiting in between); 0: back to back.
    pub interval_ns: u64,
}

pub struct PingResult {
    pub hist: Histogram,
    pub missed: u64,
    pub cpu_pct: f64,
    /// The run hit `max_seconds` before `n` round trips.
    pub stopped_early: bool,
}

enum Wait {
    Got,
    TimedOut,
}

/// Waits for the echo of `seq`, up to `timeout_ns` after `t0`.
#[inline]
fn await_echo<L: Link>(link: &mut L, seq: u64, t0: u64, timeout_ns: u64) -> Wait {
    let blocking = link.blocking();
    let mut polls = 0u32;
    loop {
        if let Some(m) = link.try_recv() {
            if m.seq == seq {
                return Wait::Got;
            }
            continue; // stale duplicate
        }
        polls = polls.wrapping_add(1);
        if blocking || polls & 63 == 0 {
            let waited = now_ns().saturating_sub(t0);
            if waited >= timeout_ns {
                return Wait::TimedOut;
            }
            link.idle(timeout_ns - waited);
        } else {
            link.idle(0);
        }
    }
}

/// Runs the pinging side: connect, `warmup` discarded round trips, then up to
/// `n` measured ones (bounded by `max_seconds`), then tells the echo to stop.
pub fn run_pinger<L: Link>(
    link: &mut L,
    cfg: &PingConfig,
    mut child: Option<&mut EchoChild>,
) -> anyhow::Result<PingResult> {
    let mut hist = Histogram::new();
    let start = now_ns();
    let deadline = start + (cfg.max_seconds * 1e9) as u64;

    // connect: the echo side may not be listening yet
    let mut seq = 1u64;
    loop {
        let t0 = now_ns();
        link.send(&ping(seq, 0));
        if let Wait::Got = await_echo(link, seq, t0, STARTUP_RETRY_NS) {
            break;
        }
        if let Some(c) = child.as_deref_mut() {
            if !c.alive() {
                return Err(anyhow::anyhow!("echo process exited before answering"));
            }
        }
        if now_ns() - start > STARTUP_TIMEOUT_NS {
            return Err(anyhow::anyhow!("echo side never answered (5 s)"));
        }
    }

    let mut missed = 0u64;
    let mut stopped_early = false;
    let child_pid = child.as_deref().map(|c| c.pid());
    let mut window = None;
    let total = cfg.warmup + cfg.n;
    for i in 0..total {
        if i == cfg.warmup {
            window = Some(CpuWindow::start(child_pid));
        }
        seq += 1;
        if cfg.interval_ns > 0 {
            let next = start + (i + 1) * cfg.interval_ns;
            while now_ns() < next {
                core::hint::spin_loop();
            }
        }
        let t0 = now_ns();
        if t0 > deadline {
            stopped_early = true;
            break;
        }
        link.send(&ping(seq, 0));
        match await_echo(link, seq, t0, RT_TIMEOUT_NS) {
            Wait::Got => {
                let t1 = now_ns();
                if i >= cfg.warmup {
                    hist.record(t1 - t0);
                }
            }
            Wait::TimedOut => {
                if i >= cfg.warmup {
                    missed += 1;
                }
                if let Some(c) = child.as_deref_mut() {
                    if !c.alive() {
                        return Err(anyhow::anyhow!("echo process died after {i} round trips"));
                    }
                }
            }
        }
    }
    let cpu_pct = window.map(|w| w.cpu_pct()).unwrap_or(0.0);
    // stop the echo side; repeated because a latest-value link keeps only one
    for _ in 0..3 {
        link.send(&ping(seq + 1, FLAG_END_OF_RUN));
    }
    Ok(PingResult {
        hist,
        missed,
        cpu_pct,
        stopped_early,
    })
}

/// Runs the echo side until the end-of-run ping, `max_seconds`, or the parent's death.
pub fn run_echo<L: Link>(link: &mut L, parent_pid: Option<u32>, max_seconds: f64) {
    let end = now_ns() + (max_seconds * 1e9) as u64;
    let blocking = link.blocking();
    let mut idles = 0u32;
    loop {
        match link.try_recv() {
            Some(m) if m.flags & FLAG_END_OF_RUN != 0 => return,
            Some(m) => {
                link.send(&m);
            }
            None => {
                idles = idles.wrapping_add(1);
                if blocking || idles & 1023 == 0 {
                    if now_ns() > end {
                        eprintln!("bench-floor echo: time limit reached, exiting");
                        return;
                    }
                    if let Some(p) = parent_pid {
                        if !parent_alive(p) {
                            return;
                        }
                    }
                    link.idle(100_000_000);
                } else {
                    link.idle(0);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn payload_round_trips_through_bytes() {
        let m = ping(42, FLAG_END_OF_RUN);
        let b = encode(&m);
        assert_eq!(decode(&b), Some(m));
        assert_eq!(decode(&b[..79]), None);
    }
}
