//! [`ControlCore`]: one control tick, with no IPC and no clock of its own
//! beyond the compute budget's. The daemon drives it from its ports and its
//! deadlines; the in-process runner (`closed_loop`) drives it from the
//! integrator. Both therefore run the same operations in the same order, so a
//! lockstep run across the processes is bit-identical to the in-process one.
//!
//! The manager/controller split follows ros2_control: the core owns the law,
//! the fallback, the hold, the guard and the limiter, and switching between
//! them; a law only computes. A tick:
//!
//! 1. the graded watchdogs see whether the state and the setpoint are fresh
//!    (a gap is bridged with the last one, and latches past its limit);
//! 2. the input is built (offset during a bumpless re-entry), and the guard
//!    checks it: a tripped check latches the hold;
//! 3. the pending command (swap, reset, save, new fallback) runs if its tick
//!    has come;
//! 4. the law runs under `catch_unwind` with its compute budget; if it fails,
//!    the fallback takes over within the tick, and if there is none (or it
//!    fails too) the hold;
//! 5. the limiter bounds the torque, always;
//! 6. after the caller has sent the torque (`finish_tick`), the metrics record the tick.
//!
//! Events (swaps, faults, safe states, laws to free) wait in a fixed outbox
//! for the manager. Nothing here allocates, locks, logs or blocks.

mod clock;
mod command;
mod guard;
mod metrics;
mod qdd;
mod reentry;
mod setpoints;
#[cfg(test)]
mod tests;

pub use clock::{Clock, MonotonicClock};
pub use command::{state_buf, Command, Event, LawBox, Outbox, StateBuf, SwapCmd, OUTBOX};
pub use guard::{Guard, LawFault, SafeCause, SafetyCfg, DEFAULT_GRACE_MS, DEFAULT_LATCH_MS};
pub use metrics::{control_input, Metrics};
pub use qdd::{QddEstimator, QddSource, DEFAULT_QDD_CUTOFF_HZ};
pub use reentry::{Reentry, REENTRY_S};
pub use setpoints::{SetpointOffer, SetpointRing, SetpointSample, SETPOINT_SLOTS};

use arm_model::PlantState;
use nalgebra::Vector2;
use rt_timing::watchdog::{Gap, GapStats};

use crate::{ControlInput, Controller, LawContext, LawError};

/// Everything the core is configured with.
#[derive(Debug, Clone)]
pub struct CoreConfig {
    pub safety: SafetyCfg,
    /// The hold's model and gains, and the period (s).
    pub ctx: LawContext,
    /// The period in ns, for the watchdogs' on-time test and the stop.
    pub period_ns: u64,
    /// First tick of the residual window of the metrics.
    pub residual_from: u64,
    /// Where the laws' q̈ comes from: the state's (an ideal sensor or an
    /// accelerometer) or the core's estimate (every other sensor).
    pub qdd: QddSource,
}

/// One joint state, as measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StateSample {
    pub seq: u64,
    /// Changes when the plant restarts (a new run of sequence numbers).
    pub epoch: u32,
    /// The sender's time, s (checked for finiteness with the rest).
    pub t: f64,
    /// The sender's stamp, ns (for the state's age).
    pub stamp_ns: u64,
    pub state: PlantState,
}

impl StateSample {
    pub fn is_finite(&self) -> bool {
        self.t.is_finite()
            && [self.state.q, self.state.qd, self.state.qdd]
                .iter()
                .all(|v| v.iter().all(|x| x.is_finite()))
    }
}

/// What the core made of an offered state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Offer {
    Accepted,
    /// A number is not finite: counted towards `safety.nonfinite_limit`.
    NonFinite,
    /// Not newer than the newest state (same epoch, seq not above).
    NotNewer,
}

/// The tick's observations, beside the torque.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct TickFlags {
    /// The law ran on a state already used (a gap in the state stream).
    pub state_bridged: bool,
    /// The setpoint of this tick had not arrived: the last one was held.
    pub setpoint_bridged: bool,
    /// One of the gaps is longer than its grace.
    pub over_grace: bool,
    /// A swap took effect on this tick.
    pub swap: bool,
    /// The active law gave no answer in time ([`LawError::NoAnswer`]): the
    /// fallback's torque was sent instead, for this tick only.
    pub stand_in: bool,
}

/// The result of one tick.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TickOutput {
    pub tick: u64,
    /// The tick's time, s.
    pub t: f64,
    /// The command, after the limiter.
    pub tau: Vector2<f64>,
    /// The tracking error e = q_d − q the law saw.
    pub e: Vector2<f64>,
    /// The state used (its seq and stamp go into the command and telemetry).
    pub state: StateSample,
    pub flags: TickFlags,
    pub safe_state: Option<SafeCause>,
    /// Time spent in the command and the law, ns (core clock).
    pub compute_ns: u64,
    /// |τ(k) − τ(k−1)| on a swap tick, else zero.
    pub torque_step: Vector2<f64>,
    /// The law that answered (after a fallback, the fallback).
    pub law: &'static str,
}

/// Counts kept by the core over a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct CoreCounters {
    /// Ticks run on a state already used.
    pub stale_states: u64,
    /// Ticks whose setpoint had not arrived.
    pub missing_setpoints: u64,
    /// Law updates over the compute budget (a missing answer included).
    pub overruns: u64,
    /// Ticks whose torque the fallback computed because the active law gave
    /// no answer in time.
    pub stand_ins: u64,
}

/// The law a swap replaced, kept until the new law has taken over: for a
/// blend of `n` ticks, mixed out over them; with `n` = 0, until the new law's
/// first answer (a law that gives no answer in time, `external`, may miss
/// the swap's tick: the old law, which ran the tick before, stands in, and
/// the swap takes effect at the first answer). The state buffer goes back
/// with it.
struct Blend<'l> {
    old: LawBox<'l>,
    k: u32,
    n: u32,
    buf: StateBuf,
}

pub struct ControlCore<'l, C: Clock = MonotonicClock> {
    law: LawBox<'l>,
    active: bool,
    /// Prebuilt law to switch to, within the tick, when the active one fails.
    fallback: Option<LawBox<'l>>,
    /// The fallback answered the last tick in place of the active law (it
    /// was activated then, and keeps its state while it stands in).
    standing_in: bool,
    /// Who answered this tick in place of the active law (the old law of a
    /// swap not yet taken over, or the fallback).
    stood_in_by: &'static str,
    blend: Option<Blend<'l>>,
    /// A swap waiting for its law's first answer: (request id, old law's
    /// name, tick it was made). Its `SwapDone` (and its torque step) comes
    /// with that answer.
    swap_waiting: Option<(u64, &'static str, u64)>,
    guard: Guard,
    setpoints: SetpointRing,
    /// Newest good joint state, and the (seq, epoch) of the one last used.
    state: Option<StateSample>,
    last_used: Option<(u64, u32)>,
    reentry: Option<Reentry>,
    /// `Some` when no sensor measures q̈: the laws get this estimate instead.
    qdd_est: Option<QddEstimator>,
    prev_tau: Option<Vector2<f64>>,
    metrics: Metrics,
    /// The last tick's (k, e, τ), until `finish_tick` records it.
    unrecorded: Option<(u64, Vector2<f64>, Vector2<f64>)>,
    counters: CoreCounters,
    /// θ̂ of the last law that failed and was replaced, at its failure: a
    /// run summary's θ̂ must not vanish because the fallback has none.
    faulted_theta: Option<arm_model::Theta>,
    /// A command waiting for its tick.
    pending: Option<Command<'l>>,
    outbox: Outbox<'l>,
    dt: f64,
    period_ns: u64,
    stop_hold_ticks: u64,
    clock: C,
}

impl<'l, C: Clock> ControlCore<'l, C> {
    pub fn new(cfg: &CoreConfig, law: LawBox<'l>, fallback: Option<LawBox<'l>>, clock: C) -> Self {
        Self {
            law,
            active: false,
            fallback,
            standing_in: false,
            stood_in_by: "",
            blend: None,
            swap_waiting: None,
            guard: Guard::new(&cfg.safety, &cfg.ctx),
            setpoints: SetpointRing::new(),
            state: None,
            last_used: None,
            reentry: None,
            qdd_est: match cfg.qdd {
                QddSource::Measured => None,
                QddSource::Estimated { cutoff_hz } => {
                    Some(QddEstimator::new(cutoff_hz, cfg.ctx.dt))
                }
            },
            prev_tau: None,
            metrics: Metrics::new(cfg.residual_from),
            unrecorded: None,
            counters: CoreCounters::default(),
            faulted_theta: None,
            pending: None,
            outbox: Outbox::new(),
            dt: cfg.ctx.dt,
            period_ns: cfg.period_ns,
            stop_hold_ticks: (cfg.safety.stop_hold_s * 1e9 / cfg.period_ns.max(1) as f64) as u64,
            clock,
        }
    }

    // ---- inputs -------------------------------------------------------------

    /// Offers a joint state of the followed stream. `new_stream`: it comes
    /// from a publisher that has just taken the stream over, whose sequence
    /// numbers start afresh.
    #[inline]
    pub fn offer_state(&mut self, s: StateSample, new_stream: bool) -> Offer {
        if !s.is_finite() {
            self.guard.nonfinite = self.guard.nonfinite.saturating_add(1);
            return Offer::NonFinite;
        }
        if !new_stream {
            if let Some(old) = self.state {
                if s.epoch == old.epoch && s.seq <= old.seq {
                    return Offer::NotNewer;
                }
            }
        }
        self.guard.nonfinite = 0;
        self.state = Some(s);
        Offer::Accepted
    }

    /// What the newest accepted state says of the plant: `true` while its
    /// states carry the plant-fault flag (its integration failed). The next
    /// tick holds (`plant_fault`); a reset is refused while it lasts.
    #[inline]
    pub fn plant_fault(&mut self, faulted: bool) {
        self.guard.plant_fault = faulted;
    }

    /// Stores the setpoint of a tick, or drops it: a number not finite, or a
    /// tick not above the stream's newest ([`SetpointOffer`]).
    #[inline]
    pub fn offer_setpoint(&mut self, s: SetpointSample) -> SetpointOffer {
        self.setpoints.insert(s)
    }

    /// Another publisher took over the setpoints (the daemon's follow rule).
    #[inline]
    pub fn new_setpoint_stream(&mut self) {
        self.setpoints.new_stream();
    }

    pub fn has_setpoint(&self, tick: u64) -> bool {
        self.setpoints.has(tick)
    }

    /// `tick`'s setpoint is here or will never come ([`SetpointRing::settled`]).
    pub fn setpoint_settled(&self, tick: u64) -> bool {
        self.setpoints.settled(tick)
    }

    /// True if the newest state has not been used by a tick yet.
    #[inline]
    pub fn has_fresh_state(&self) -> bool {
        match (self.state, self.last_used) {
            (Some(s), Some(u)) => (s.seq, s.epoch) != u,
            (Some(_), None) => true,
            _ => false,
        }
    }

    pub fn state(&self) -> Option<StateSample> {
        self.state
    }

    /// True when a command may be submitted (none is waiting).
    pub fn accepts_command(&self) -> bool {
        self.pending.is_none()
    }

    /// Queues `cmd` for its tick; gives it back if one is already waiting.
    pub fn submit(&mut self, cmd: Command<'l>) -> Result<(), Command<'l>> {
        if self.pending.is_some() {
            return Err(cmd);
        }
        self.pending = Some(cmd);
        Ok(())
    }

    // ---- outputs ------------------------------------------------------------

    /// Hands the waiting events to `take` (see [`Outbox::drain`]).
    #[inline]
    pub fn drain_events(&mut self, take: impl FnMut(Event<'l>) -> Result<(), Event<'l>>) {
        self.outbox.drain(take)
    }

    pub fn events_waiting(&self) -> usize {
        self.outbox.len()
    }
    pub fn events_lost(&self) -> u64 {
        self.outbox.lost
    }
    pub fn law(&self) -> &dyn Controller {
        &*self.law
    }
    /// θ̂ for the run summary: the active law's, or, if it has none because
    /// it is a fallback that replaced an estimating law, the failed law's θ̂
    /// at its failure.
    pub fn theta_hat(&self) -> Option<arm_model::Theta> {
        self.law.theta_hat().or(self.faulted_theta)
    }
    pub fn into_law(self) -> LawBox<'l> {
        self.law
    }
    /// The metrics of the ticks finished so far (see [`finish_tick`](Self::finish_tick)).
    pub fn metrics(&self) -> &Metrics {
        &self.metrics
    }
    pub fn counters(&self) -> CoreCounters {
        self.counters
    }
    pub fn latched(&self) -> Option<SafeCause> {
        self.guard.latched
    }
    pub fn state_gaps(&self) -> GapStats {
        self.guard.state.stats
    }
    pub fn setpoint_gaps(&self) -> GapStats {
        self.guard.setpoint.stats
    }
    pub fn guard(&self) -> &Guard {
        &self.guard
    }

    // ---- the tick -----------------------------------------------------------

    /// Tick `tick`, woken at `wake_ns` for a deadline at `deadline_ns`
    /// (lockstep: the wake time itself). `None` before the first state and
    /// the first setpoint: there is nothing to command yet.
    ///
    /// [`tick_torque`](Self::tick_torque) then [`finish_tick`](Self::finish_tick):
    /// for a caller that has nothing to send in between (the in-process runner).
    #[inline]
    pub fn tick(&mut self, tick: u64, wake_ns: u64, deadline_ns: u64) -> Option<TickOutput> {
        let out = self.tick_torque(tick, wake_ns, deadline_ns);
        self.finish_tick();
        out
    }

    /// The part of the tick the torque depends on: the watchdogs (they decide
    /// between law and hold), the command, the law and the limiter. What only
    /// observes the tick (the metrics) waits for [`finish_tick`](Self::finish_tick),
    /// so a caller can publish the torque first. A `tick_torque` not followed
    /// by its `finish_tick` before the next one is finished by that one.
    #[inline]
    pub fn tick_torque(&mut self, tick: u64, wake_ns: u64, deadline_ns: u64) -> Option<TickOutput> {
        self.finish_tick();
        let st = self.state?;
        // The graded watchdogs (README, "Watchdogs"): a tick that woke more
        // than a period late was stalled itself, and does not count towards
        // the latch.
        let on_time = wake_ns < deadline_ns + self.period_ns;
        let mut flags = TickFlags::default();
        self.guard.state_gap = if self.last_used == Some((st.seq, st.epoch)) {
            self.counters.stale_states += 1;
            flags.state_bridged = true;
            self.guard.state.stale(wake_ns, on_time)
        } else {
            self.guard.state.fresh(wake_ns)
        };
        self.last_used = Some((st.seq, st.epoch));
        let (sp, found) = self.setpoints.take(tick);
        self.guard.setpoint_gap = if found {
            self.guard.setpoint.fresh(wake_ns)
        } else {
            self.counters.missing_setpoints += 1;
            flags.setpoint_bridged = true;
            self.guard.setpoint.stale(wake_ns, on_time)
        };
        flags.over_grace =
            self.guard.state_gap == Gap::OverGrace || self.guard.setpoint_gap == Gap::OverGrace;
        let sp = sp?;
        let mut input = control_input(tick, self.dt, &st.state, &sp);
        input.seq = st.seq;
        if let Some(est) = &mut self.qdd_est {
            // the state's own q̈ is not read: no robot sensor measures it
            input.qdd = est.update(st.seq, st.epoch, &input.qd);
        }
        if let Some(r) = self.reentry {
            if !r.apply(tick, self.dt, &mut input) {
                self.reentry = None;
            }
        }
        if !self.active {
            self.law.activate(&input);
            self.active = true;
        }
        if let Some(cause) = self.guard.check(&input) {
            self.enter_safe_state(cause, tick, &input);
        }
        let t0 = self.clock.now_ns();
        if let Some((id, from)) = self.run_command(tick, &mut input) {
            self.swap_waiting = Some((id, from, tick));
        }
        let raw = if self.guard.latched.is_some() {
            // a later stand-in starts afresh from its own tick's measurement
            self.standing_in = false;
            self.end_handover();
            self.guard.hold.update(&input).unwrap_or_default()
        } else {
            self.run_law(tick, &input, t0, &mut flags)
        };
        let t1 = self.clock.now_ns();
        // Every command passes the limiter, always (a non-finite entry becomes 0).
        let (tau, _limited) = self.guard.limiter.apply(raw);
        if self.guard.latched.is_none() {
            // the law that answered learns what was sent, not what it asked
            self.law.applied(&tau);
        }
        let e = input.e();
        let step = self.prev_tau.map(|p| (tau - p).abs()).unwrap_or_default();
        self.prev_tau = Some(tau);
        // The swap takes effect on the tick its law first commands (the
        // swap's own tick, unless the old law stood in for it).
        if self.handover_open().is_none() && self.swap_done(tick, step.into()) {
            flags.swap = true;
        }
        self.unrecorded = Some((tick, e, tau));
        Some(TickOutput {
            tick,
            t: input.t,
            tau,
            e,
            state: st,
            flags,
            safe_state: self.guard.latched,
            compute_ns: t1.saturating_sub(t0),
            torque_step: if flags.swap { step } else { Vector2::zeros() },
            law: if flags.stand_in {
                self.stood_in_by
            } else {
                self.law.name()
            },
        })
    }

    /// The active law's torque. If it fails (error, non-finite, panic, or
    /// `overrun_limit` overruns in a row) the fallback takes over within this
    /// tick; if there is none, or it fails too, the core holds. A law that
    /// gives no answer in time ([`LawError::NoAnswer`]: `external`) overran
    /// this tick: the fallback stands in for it, and takes over at the
    /// `overrun_limit`-th such tick in a row as for any overrun.
    #[inline]
    fn run_law(
        &mut self,
        tick: u64,
        input: &ControlInput,
        t0: u64,
        flags: &mut TickFlags,
    ) -> Vector2<f64> {
        let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.law.update(input)));
        let no_answer = matches!(out, Ok(Err(LawError::NoAnswer)));
        let overran = no_answer || self.clock.now_ns().saturating_sub(t0) > self.guard.budget_ns;
        self.guard.overruns = if overran { self.guard.overruns + 1 } else { 0 };
        if overran {
            self.counters.overruns += 1;
        }
        if !no_answer || self.guard.overruns >= self.guard.cfg.overrun_limit {
            // the new law answered, or failed: the old one has no more to do
            self.end_handover();
        }
        let fault = match out {
            Ok(Ok(_)) | Ok(Err(LawError::NoAnswer))
                if self.guard.overruns >= self.guard.cfg.overrun_limit =>
            {
                LawFault::Overran
            }
            Ok(Err(LawError::NoAnswer)) => match self.stand_in(input) {
                Some(t) => {
                    flags.stand_in = true;
                    return t;
                }
                None => LawFault::Failed(LawError::NoAnswer),
            },
            Ok(Ok(t)) if !t.iter().all(|x| x.is_finite()) => LawFault::Failed(LawError::NonFinite),
            Ok(Ok(t)) => {
                self.standing_in = false;
                return self.blended(t, input);
            }
            Ok(Err(e)) => LawFault::Failed(e),
            Err(_) => LawFault::Panicked,
        };
        self.guard.overruns = 0;
        if let Some(th) = self.law.theta_hat() {
            self.faulted_theta = Some(th);
        }
        if self.swap_waiting.is_some_and(|(_, _, made)| made < tick) {
            // The new law fails before its first answer (the old one stood in
            // until now): its swap is reported first, with no step of its own
            // (it never commanded), then the fault. A law that fails on the
            // swap's own tick is reported as before: the fault, then the swap
            // with the fallback's step.
            self.swap_done(tick, [0.0; 2]);
        }
        match self.fallback.take() {
            Some(mut fb) => {
                if !core::mem::take(&mut self.standing_in) {
                    fb.activate(input);
                }
                let failed = core::mem::replace(&mut self.law, fb);
                let fallback = self.law.name();
                self.outbox.push(Event::Faulted {
                    tick,
                    law: failed,
                    fault,
                    fallback,
                });
                match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    self.law.update(input)
                })) {
                    Ok(Ok(t)) if t.iter().all(|x| x.is_finite()) => t,
                    _ => {
                        self.enter_safe_state(SafeCause::LawFault, tick, input);
                        self.guard.hold.update(input).unwrap_or_default()
                    }
                }
            }
            None => {
                self.outbox.push(Event::FaultNoFallback {
                    tick,
                    law: self.law.name(),
                    fault,
                });
                self.enter_safe_state(SafeCause::LawFault, tick, input);
                self.guard.hold.update(input).unwrap_or_default()
            }
        }
    }

    /// The fallback's torque for one tick in place of a law that gave no
    /// answer, the law staying active. The fallback is activated from this
    /// tick's measurement on the first tick it stands in (bumpless, as at a
    /// swap) and keeps its state over a run of such ticks. `None`: there is
    /// no fallback, or it failed too.
    ///
    /// While the law a swap replaced is still at hand (the swap waits for its
    /// law's first answer, or blends), it stands in instead: it ran the tick
    /// before, so nothing needs seeding.
    #[inline]
    fn stand_in(&mut self, input: &ControlInput) -> Option<Vector2<f64>> {
        if let Some(old) = self.blend.as_mut().map(|b| &mut b.old) {
            let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| old.update(input)));
            if let Ok(Ok(t)) = out {
                if t.iter().all(|x| x.is_finite()) {
                    self.stood_in_by = old.name();
                    self.counters.stand_ins += 1;
                    return Some(t);
                }
            }
            // it fails too: it leaves, and the fallback stands in
            if let Some(b) = self.blend.take() {
                self.outbox.push(Event::Returned {
                    old: b.old,
                    buf: b.buf,
                });
            }
        }
        let fb = self.fallback.as_mut()?;
        self.stood_in_by = fb.name();
        if !self.standing_in {
            fb.activate(input);
            self.standing_in = true;
        }
        match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| fb.update(input))) {
            Ok(Ok(t)) if t.iter().all(|x| x.is_finite()) => {
                self.counters.stand_ins += 1;
                Some(t)
            }
            _ => None,
        }
    }

    /// Reports the waiting swap as done on `tick`, to the active law, with
    /// `step`; false if none waits.
    #[inline]
    fn swap_done(&mut self, tick: u64, step: [f64; 2]) -> bool {
        let Some((id, from, _)) = self.swap_waiting.take() else {
            return false;
        };
        self.outbox.push(Event::SwapDone {
            id,
            tick,
            from,
            to: self.law.name(),
            torque_step: step,
        });
        true
    }

    /// The old law of a swap whose law has not answered yet.
    #[inline]
    fn handover_open(&mut self) -> Option<&mut LawBox<'l>> {
        self.blend.as_mut().filter(|b| b.n == 0).map(|b| &mut b.old)
    }

    /// The new law answered (or failed, or the hold took over): the old law
    /// of an immediate swap goes back to the manager.
    #[inline]
    fn end_handover(&mut self) {
        if self.handover_open().is_some() {
            if let Some(b) = self.blend.take() {
                self.outbox.push(Event::Returned {
                    old: b.old,
                    buf: b.buf,
                });
            }
        }
    }

    #[inline]
    fn enter_safe_state(&mut self, cause: SafeCause, tick: u64, input: &ControlInput) {
        if self.guard.latch(cause, input.q) {
            self.outbox.push(Event::SafeState { tick, cause });
        }
    }

    /// Executes the pending command if its tick has come. On a swap the new law
    /// is activated from this tick's measurement (bumpless: it seeds its state
    /// from it) and runs this tick; the old one goes back to the manager, or
    /// is blended out first. Returns (request id, old law's name) on a swap.
    #[inline]
    fn run_command(&mut self, tick: u64, input: &mut ControlInput) -> Option<(u64, &'static str)> {
        match self.pending.take()? {
            Command::Fallback(fb) => {
                if let Some(old) = self.fallback.replace(fb) {
                    self.outbox.push(Event::Dropped { law: old });
                }
                None
            }
            Command::Reset { id, at_tick } => {
                // A scheduled reset waits for its tick, as a scheduled swap does.
                if at_tick.is_some_and(|t| tick < t) {
                    self.pending = Some(Command::Reset { id, at_tick });
                    return None;
                }
                let result = self.guard.reset(input);
                if let Ok(Some(_)) = result {
                    // Re-enter from what the hold was commanding: the setpoint
                    // starts at the held position at rest (so a computed-torque
                    // law asks for exactly the hold's torque on this tick, sag
                    // and all), then the offset to the trajectory fades out.
                    let r = Reentry::from_hold(tick, self.guard.hold.target, input);
                    r.apply(tick, self.dt, input);
                    self.reentry = Some(r);
                    self.law.activate(input);
                }
                self.outbox.push(Event::ResetDone { id, tick, result });
                None
            }
            Command::SaveState { id, mut buf } => {
                let n = self.law.write_state(&mut buf[..]);
                self.outbox.push(Event::StateSaved {
                    id,
                    tick,
                    law: self.law.name(),
                    n,
                    buf,
                });
                None
            }
            Command::Swap(cmd) => {
                // Not before its tick, not while events wait (the old law
                // must be able to leave), not during a blend.
                if cmd.at_tick.is_some_and(|t| tick < t)
                    || !self.outbox.is_empty()
                    || self.blend.is_some()
                {
                    self.pending = Some(Command::Swap(cmd));
                    return None;
                }
                let SwapCmd {
                    id,
                    mut law,
                    transfer,
                    blend_ticks,
                    mut buf,
                    ..
                } = *cmd;
                if transfer {
                    let n = self.law.write_state(&mut buf[..]);
                    if let Err(error) = law.read_state(&buf[..n]) {
                        self.outbox.push(Event::SwapFailed {
                            id,
                            tick,
                            error,
                            new: law,
                        });
                        return None;
                    }
                }
                law.activate(input);
                self.standing_in = false;
                let old = core::mem::replace(&mut self.law, law);
                let from = old.name();
                // Kept until the new law takes over ([`Blend`]); with no
                // blend, that is this tick for every law that answers.
                self.blend = Some(Blend {
                    old,
                    k: 0,
                    n: blend_ticks,
                    buf,
                });
                Some((id, from))
            }
        }
    }

    /// During a blend: τ = (1 − a) τ_old + a τ_new, a rising linearly to 1.
    #[inline]
    fn blended(&mut self, new: Vector2<f64>, input: &ControlInput) -> Vector2<f64> {
        let Some(b) = self.blend.as_mut() else {
            return new;
        };
        b.k += 1;
        let a = b.k as f64 / b.n as f64;
        let tau = match b.old.update(input) {
            Ok(o) if a < 1.0 => o * (1.0 - a) + new * a,
            _ => new,
        };
        if a >= 1.0 {
            if let Some(b) = self.blend.take() {
                self.outbox.push(Event::Returned {
                    old: b.old,
                    buf: b.buf,
                });
            }
        }
        tau
    }

    /// The bookkeeping of the last [`tick_torque`](Self::tick_torque) (the
    /// metrics); does nothing if there is none left to do.
    #[inline]
    pub fn finish_tick(&mut self) {
        if let Some((k, e, tau)) = self.unrecorded.take() {
            self.metrics.record(k, &e, &tau);
        }
    }

    // ---- the controlled stop ------------------------------------------------

    /// One step of the controlled stop (SIGINT/SIGTERM in realtime): the first
    /// call latches the hold (`shutdown`) at the newest state; after
    /// `safety.stop_hold_s` of calls, returns true: the manager sends one
    /// final zero torque and ends.
    pub fn stop_step(&mut self, tick: u64) -> bool {
        let left = match self.guard.stopping {
            Some(l) => l,
            None => {
                if let Some(st) = self.state {
                    if self.guard.latch(SafeCause::Shutdown, st.state.q) {
                        self.outbox.push(Event::SafeState {
                            tick,
                            cause: SafeCause::Shutdown,
                        });
                    }
                }
                self.stop_hold_ticks
            }
        };
        if left == 0 {
            return true;
        }
        self.guard.stopping = Some(left - 1);
        false
    }
}
