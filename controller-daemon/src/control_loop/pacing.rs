//! The three pacings of the loop, each around the one shared
//! [`Daemon::step`]:
//!
//! - **lockstep**: one tick per joint state, the torque answering it, no
//!   clock (a lost answer would stop the run, so every wait is bounded by
//!   `--peer-timeout`);
//! - **realtime**: the daemon's own absolute deadlines, phase-aligned to the
//!   plant; periods it can no longer meet are skipped, not burst through;
//! - **realtime on state** (`--trigger state`): one tick per new state, as with
//!   hardware that pushes its state every cycle; a silent plant still gets a
//!   tick every period, so the watchdogs and the controlled stop keep running.

use scenario::ScenarioConfig;
use tracing::info;

use super::ports::{Host, Ports};
use super::Daemon;

/// Busy-wait polls between two refreshes of the torque port (~10 µs).
const REFRESH_POLLS: u32 = 64;
/// Longest single block on an input's event while waiting for it, ns.
const BLOCK_NS: u64 = 100_000_000;
/// Lockstep start-up: one wait for setpoint 0, ns.
const FIRST_SETPOINT_WAIT_NS: u64 = 10_000_000;
/// Realtime start-up: the longest sleep towards tick 0 between two looks for
/// a stop request, ns.
const START_SLICE_NS: u64 = 5_000_000;

/// Why a loop ended early.
#[derive(Debug, thiserror::Error)]
pub enum LoopError {
    #[error("no setpoint for tick 0 arrived within --peer-timeout (is trajectory-gen running?)")]
    NoFirstSetpoint,
    #[error("the plant published no new state within --peer-timeout")]
    PlantSilent,
    #[error("no setpoint for tick {0} within --peer-timeout")]
    NoSetpoint(u64),
    #[error(transparent)]
    Port(#[from] ipc_types::IpcError),
}

/// The schedule of a run, from the scenario and the command line.
#[derive(Debug, Clone, Copy)]
pub struct Pacing {
    pub period_ns: u64,
    /// Tick 0's instant (the three processes share it).
    pub start_ns: u64,
    /// Realtime: the wake's offset into the period (`controller.phase_offset`).
    pub offset_ns: u64,
    /// A bounded run's ticks (None: until stopped).
    pub ticks: Option<u64>,
    /// One second of grace after the last tick for the plant's end-of-run state.
    pub last_tick: Option<u64>,
    pub peer_timeout_ns: u64,
}

impl Pacing {
    pub fn new(
        cfg: &ScenarioConfig,
        ticks: Option<u64>,
        start_ns: u64,
        peer_timeout_ns: u64,
    ) -> Self {
        let period_ns = cfg.period_ns();
        Self {
            period_ns,
            start_ns,
            offset_ns: (cfg.controller.phase_offset * period_ns as f64) as u64,
            ticks,
            last_tick: ticks.map(|n| n + cfg.timing.rate_hz as u64),
            peer_timeout_ns,
        }
    }

    /// Tick `k` still runs (a bounded run's ticks past the end only wait).
    fn runs(&self, k: u64) -> bool {
        self.ticks.is_none_or(|n| k < n)
    }

    /// Past the grace after the last tick: the run is over.
    fn over(&self, k: u64) -> bool {
        self.last_tick.is_some_and(|n| k >= n)
    }
}

impl<P: Ports, H: Host> Daemon<P, H> {
    /// Lockstep: waits for a state newer than the last one used, polling
    /// while the hand-over allows (`since`: when this wait began), then
    /// blocking on the state event for at most one slice of `block_ns`.
    #[inline]
    fn await_state(&mut self, since: u64, block_ns: u64, polls: u32) {
        if self.handshake.spinning(since, self.host.now_ns()) {
            self.host.spin();
            if polls.is_multiple_of(REFRESH_POLLS) {
                self.ports.refresh_torque();
            }
            return;
        }
        // One more look after the spin ran out: a plant that skipped its
        // notify did so well before this instant, so its state is visible now.
        self.drain_states();
        if !self.core.has_fresh_state() {
            let until = self.host.now_ns() + self.handshake.block_slice(block_ns);
            self.ports.wait_state(until);
        }
    }

    /// Lockstep start-up: readiness (the torque publisher) is announced only
    /// once setpoint 0 is here. `Ok(false)`: a stop came first.
    fn lockstep_ready(&mut self, p: &Pacing) -> Result<bool, LoopError> {
        let t0 = self.host.now_ns();
        loop {
            self.drain();
            if self.core.has_setpoint(0) {
                break;
            }
            if self.host.stop_requested() {
                return Ok(false);
            }
            if self.host.now_ns() - t0 > p.peer_timeout_ns {
                return Err(LoopError::NoFirstSetpoint);
            }
            self.ports
                .wait_setpoint(self.host.now_ns() + FIRST_SETPOINT_WAIT_NS);
        }
        self.ports.open_torque()?;
        self.ports.notify_torque();
        info!(
            "controller-daemon: lockstep hand-over {}",
            self.handshake.name()
        );
        Ok(true)
    }

    pub(super) fn lockstep(&mut self, p: &Pacing) -> Result<(), LoopError> {
        if !self.lockstep_ready(p)? {
            return Ok(());
        }
        let mut last_progress = self.host.now_ns();
        let mut polls = 0u32;
        crate::alloc_count::enter_loop();
        loop {
            if self.host.stop_requested() {
                return Ok(());
            }
            // Only the state queue while waiting for the plant: the setpoints
            // are read after the torque (and here only if this tick's is missing).
            self.drain_states();
            if self.end_seen {
                return Ok(());
            }
            if !self.core.has_fresh_state() {
                if self.host.now_ns() - last_progress > p.peer_timeout_ns {
                    return Err(LoopError::PlantSilent);
                }
                polls = polls.wrapping_add(1);
                self.await_state(last_progress, BLOCK_NS, polls);
                continue;
            }
            let seq = self.core.state().map_or(0, |s| s.seq);
            if !self.core.has_setpoint(seq) {
                self.drain_setpoints();
            }
            // The setpoint for this state's tick must be here before we
            // answer, unless it never will be (refused as non-finite, or
            // passed by a later one): then the tick holds the last one.
            while !self.core.setpoint_settled(seq) {
                if self.host.stop_requested() {
                    return Ok(());
                }
                if self.host.now_ns() - last_progress > p.peer_timeout_ns {
                    return Err(LoopError::NoSetpoint(seq));
                }
                self.ports.wait_setpoint(self.host.now_ns() + BLOCK_NS);
                self.drain();
            }
            let wake = self.host.now_ns();
            self.step(seq, wake, wake, true);
            self.tick = seq + 1;
            last_progress = self.host.now_ns();
        }
    }

    /// Realtime start-up: sleeps until tick 0's instant in slices, looking for
    /// a stop request between them. A stop before tick 0 ends the run with no
    /// tick: nothing was commanded yet, so there is nothing to hold (the
    /// controlled stop's hold is for an arm in motion). False: a stop came.
    fn await_start(&mut self, p: &Pacing) -> bool {
        loop {
            if self.host.stop_requested() {
                return false;
            }
            let now = self.host.now_ns();
            if now >= p.start_ns {
                return true;
            }
            self.host.wait_until(p.start_ns.min(now + START_SLICE_NS));
        }
    }

    pub(super) fn realtime(&mut self, p: &Pacing) -> Result<(), LoopError> {
        if !self.await_start(p) {
            return Ok(());
        }
        let mut k: u64 = 0;
        crate::alloc_count::enter_loop();
        loop {
            let deadline = p.start_ns + k * p.period_ns + p.offset_ns;
            let wake = self.host.wait_until(deadline);
            if self.stop_step() {
                return Ok(());
            }
            // Only the state before the torque: the setpoints were published
            // ticks ahead and are read after it, unless this tick's is missing.
            self.drain_states();
            if self.end_seen || p.over(k) {
                return Ok(());
            }
            self.step(k, wake, deadline, p.runs(k));
            // Skip periods we can no longer meet rather than bursting to catch up.
            let next = k + 1;
            let now = self.host.now_ns();
            let due = p.start_ns + next * p.period_ns + p.offset_ns;
            if now > due {
                let missed = (now - due) / p.period_ns + 1;
                self.s.deadline_misses += missed;
                k = next + missed;
            } else {
                k = next;
            }
        }
    }

    /// Realtime on state: waits for a state newer than the one last used, at
    /// most one period and a half. With `spin` it busy-polls the state queue
    /// (the lowest latency, one core at 100 %); otherwise it blocks on the
    /// state event. True if a fresh state came.
    fn wait_fresh_state(&mut self, p: &Pacing, spin: bool) -> bool {
        let give_up = self.host.now_ns() + p.period_ns + p.period_ns / 2;
        let mut polls = 0u32;
        while self.host.now_ns() < give_up {
            // Poll only the state queue while waiting: the setpoints are read
            // once the state is here (they were published ticks ahead).
            self.drain_states();
            // A stop request does not end the wait: the controlled stop holds
            // for stop_hold_s one tick per state, as the run did.
            let fresh = self.core.has_fresh_state();
            if fresh || self.end_seen {
                return fresh;
            }
            if spin {
                self.host.spin();
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(REFRESH_POLLS) {
                    self.ports.refresh_torque();
                }
            } else {
                self.ports.wait_state(give_up);
            }
        }
        false
    }

    pub(super) fn realtime_on_state(&mut self, p: &Pacing, spin: bool) -> Result<(), LoopError> {
        if !self.await_start(p) {
            return Ok(());
        }
        crate::alloc_count::enter_loop();
        loop {
            // A silent plant still gets ticks, so the stale-state watchdog
            // and the controlled stop keep running.
            let fresh = self.wait_fresh_state(p, spin);
            let wake = self.host.now_ns();
            if self.stop_step() || self.end_seen {
                return Ok(());
            }
            let Some(state) = self.core.state() else {
                continue;
            };
            let k = if fresh { state.seq } else { self.tick + 1 };
            self.tick = k;
            if p.over(k) {
                return Ok(());
            }
            // The state of tick k is due at start + k·period: lateness counts
            // from there. A tick of a silent plant has no state to be late
            // for: it came on its own timer, on time, so the watchdogs see
            // an on-time check and can latch (their on-time test is against
            // the deadline).
            let due = p.start_ns + k * p.period_ns;
            let deadline = if fresh { due } else { wake };
            self.step(k, wake, deadline, p.runs(k));
            if self.host.now_ns() > due + p.period_ns {
                self.s.deadline_misses += 1;
            }
        }
    }
}
