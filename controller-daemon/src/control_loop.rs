//! The control loop and its two drivers: realtime (own absolute deadlines) and
//! lockstep (one tick per joint state).

use control_laws::closed_loop::{control_input, Metrics};
use control_laws::Controller;
use crossbeam_channel::Sender;
use ipc_types::*;
use rt_timing::{now_ns, shutdown, wait_until};
use scenario::cli::Mode;
use scenario::{ControllerSummary, ScenarioConfig};
use tracing::info;

use crate::follow::{Follow, Verdict};
use crate::safety::{Guard, LawFault, SafeCause};
use crate::setpoints::SetpointRing;
use crate::supervisor::{LoopCmd, Report, SwapCmd, TickRecord};
use crate::Cli;
use crossbeam_channel::Receiver;
use nalgebra::Vector2;
use rt_timing::watchdog::Gap;

struct Ports {
    state_sub: Sub<JointState>,
    state_ev: Wake,
    sp_sub: Sub<Setpoint>,
    sp_ev: Wake,
    torque_pub: Option<Pub<TorqueCommand>>,
    torque_ev: Wake,
    telemetry_pub: Pub<LoopTelemetry>,
}

struct Daemon {
    ports: Ports,
    law: Box<dyn Controller>,
    law_name: LawName,
    active: bool,
    ring: SetpointRing,
    metrics: Metrics,
    dt: f64,
    period_ns: u64,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
    /// A command taken from the channel, waiting for its tick.
    cmd: Option<LoopCmd>,
    /// A report the channel had no room for; retried next tick (never dropped
    /// here, because it may own a law that must not be freed on this thread).
    unsent: Option<Report>,
    /// The law being blended out, with the blend's (elapsed, total) ticks, and
    /// what goes back to the supervisor with it when the blend ends.
    blend: Option<(Box<dyn Controller>, u32, u32)>,
    pending_return: Option<crate::supervisor::StateBuf>,
    prev_tau: Option<Vector2<f64>>,
    tick: u64,
    /// Newest good joint state, and the seq/epoch of the one last used.
    state: Option<JointState>,
    last_used_seq: Option<u64>,
    last_used_epoch: u32,
    guard: Guard,
    /// Prebuilt law to switch to, within the tick, when the active one fails.
    fallback: Option<Box<dyn Controller>>,
    /// Bumpless re-entry after a reset: setpoints are offset by δ(t), fading
    /// from the measured position to the trajectory over `REENTRY_S`.
    reentry: Option<Reentry>,
    s: ControllerSummary,
    last_wake: u64,
    first_wake: u64,
    end_seen: bool,
    /// The one publisher followed per input (see `crate::follow`).
    state_follow: Follow,
    sp_follow: Follow,
    /// Set by the drain when an input was taken over by another publisher;
    /// the tick ORs it into the telemetry record's flags and clears it.
    pub takeover_flag: u32,
}
const INPUT_STATE: &str = "joint_state";
const INPUT_SETPOINT: &str = "setpoint";

impl Daemon {
    /// Moves everything waiting in the queues into the daemon's own state.
    /// Non-finite or out-of-order messages are dropped and counted.
    #[inline]
    fn drain(&mut self) {
        self.drain_setpoints();
        self.drain_states();
    }

    #[inline]
    fn drain_setpoints(&mut self) {
        // Receive-side clock: how long a stream has been silent is our
        // measurement, never the sender's claim.
        let now = now_ns();
        while let Some((s, origin)) = crate::alloc_count::ipc(|| {
            self.ports
                .sp_sub
                .receive()
                .ok()
                .flatten()
                .map(|x| (*x, x.origin().value()))
        }) {
            let finite = s.t.is_finite()
                && [s.q_d, s.qd_d, s.qdd_d]
                    .iter()
                    .all(|v| v.iter().all(|x| x.is_finite()));
            let verdict = if self.sp_follow.is_followed(origin) || finite {
                self.sp_follow.judge(origin, s.seq, 0, now)
            } else {
                Verdict::Other
            };
            let take = match verdict {
                Verdict::Followed => true,
                Verdict::TakeOver { from } => {
                    self.take_over(INPUT_SETPOINT, from, origin);
                    true
                }
                Verdict::Other => {
                    self.s.rejected_setpoints.other_stream += 1;
                    self.s.rejected_messages += 1;
                    false
                }
            };
            if !take {
                continue;
            }
            if self.ring.insert(s) {
                self.sp_follow.accepted(origin, now);
            } else {
                self.s.rejected_setpoints.non_finite += 1;
                self.s.rejected_messages += 1;
            }
        }
    }

    #[inline]
    fn drain_states(&mut self) {
        let now = now_ns();
        while let Some((st, origin)) = crate::alloc_count::ipc(|| {
            self.ports
                .state_sub
                .receive()
                .ok()
                .flatten()
                .map(|x| (*x, x.origin().value()))
        }) {
            let finite = st.t.is_finite()
                && [st.q, st.qd, st.qdd]
                    .iter()
                    .all(|v| v.iter().all(|x| x.is_finite()));
            let followed = self.state_follow.is_followed(origin);
            if !finite {
                // Only the followed stream's NaNs count towards the
                // non-finite watchdog: a rogue must not force hold.
                if followed {
                    self.guard.nonfinite += 1;
                    self.s.rejected_states.non_finite += 1;
                } else {
                    self.s.rejected_states.other_stream += 1;
                }
                self.s.rejected_messages += 1;
                continue;
            }
            match self.state_follow.judge(origin, st.seq, st.epoch, now) {
                Verdict::Followed => {
                    // Epoch changes count only within the followed stream.
                    let newer = match self.state {
                        Some(old) => st.epoch != old.epoch || st.seq > old.seq,
                        None => true,
                    };
                    if !newer {
                        self.s.rejected_states.not_newer += 1;
                        self.s.rejected_messages += 1;
                        continue;
                    }
                }
                Verdict::TakeOver { from } => self.take_over(INPUT_STATE, from, origin),
                Verdict::Other => {
                    self.s.rejected_states.other_stream += 1;
                    self.s.rejected_messages += 1;
                    continue;
                }
            }
            self.state_follow.accepted(origin, now);
            self.guard.nonfinite = 0;
            // The end-of-run flag, too, counts only from the followed stream.
            if st.flags & FLAG_END_OF_RUN != 0 {
                self.end_seen = true;
            }
            self.state = Some(st);
        }
    }

    /// Another publisher now feeds `input`: marked for this tick's telemetry
    /// and reported to the supervisor (which logs it and lists it in the
    /// summary), off this thread.
    #[inline]
    fn take_over(&mut self, input: &'static str, from: u128, to: u128) {
        self.takeover_flag = TELEMETRY_TAKEOVER;
        self.report(Report::Takeover {
            tick: self.tick,
            input,
            from,
            to,
        });
    }

    /// One tick: law update on the newest state and the setpoint for `tick`,
    /// publish torque and telemetry. `deadline` is the tick's absolute deadline
    /// (lockstep: the wake time itself).
    #[inline]
    fn tick(&mut self, tick: u64, wake: u64, deadline: u64) {
        let Some(st) = self.state else { return };
        // The graded watchdogs (README, "Watchdogs"): a tick that woke more
        // than a period late was stalled itself, and does not count towards
        // the latch.
        let on_time = wake < deadline + self.period_ns;
        let mut flags = core::mem::take(&mut self.takeover_flag);
        self.guard.state_gap =
            if self.last_used_seq == Some(st.seq) && self.last_used_epoch == st.epoch {
                self.s.stale_states += 1;
                flags |= TELEMETRY_STATE_BRIDGED;
                self.guard.state.stale(wake, on_time)
            } else {
                self.guard.state.fresh(wake)
            };
        self.last_used_seq = Some(st.seq);
        self.last_used_epoch = st.epoch;
        let (sp, found) = self.ring.take(tick);
        self.guard.setpoint_gap = if found {
            self.guard.setpoint.fresh(wake)
        } else {
            self.s.missing_setpoints += 1;
            flags |= TELEMETRY_SETPOINT_BRIDGED;
            self.guard.setpoint.stale(wake, on_time)
        };
        if self.guard.state_gap == Gap::OverGrace || self.guard.setpoint_gap == Gap::OverGrace {
            flags |= TELEMETRY_OVER_GRACE;
        }
        let Some(sp) = sp else { return };
        let plant_state = arm_model::PlantState {
            q: st.q.into(),
            qd: st.qd.into(),
            qdd: st.qdd.into(),
        };
        let mut input = control_input(tick, self.dt, &plant_state, &sp);
        self.apply_reentry(tick, &mut input);
        if !self.active {
            self.law.activate(&input);
            self.active = true;
        }
        if let Some(cause) = self.guard.check(&input) {
            self.enter_safe_state(cause, tick, &input);
        }
        self.retry_unsent();
        if self.cmd.is_none() {
            self.cmd = self.cmd_rx.try_recv().ok();
        }
        let t0 = now_ns();
        let swapped = self.run_command(tick, &mut input);
        let raw = if self.guard.latched.is_some() {
            self.guard.hold.update(&input).unwrap_or_default()
        } else {
            self.run_law(tick, &input, t0)
        };
        let t1 = now_ns();
        // Every command passes the limiter, always (a non-finite entry becomes 0).
        let (tau, _limited) = self.guard.limiter.apply(raw);
        let e = input.e();
        let step = self.prev_tau.map(|p| (tau - p).abs()).unwrap_or_default();
        self.prev_tau = Some(tau);
        if let Some((id, from)) = swapped {
            self.report(Report::SwapDone {
                id,
                tick,
                from,
                to: self.law.name(),
                torque_step: step.into(),
            });
        }
        self.metrics.record(tick, &e, &tau);
        if let Some(p) = &self.ports.torque_pub {
            let cmd = TorqueCommand {
                seq: tick,
                state_seq: st.seq,
                stamp_ns: now_ns(),
                tau: tau.into(),
                controller: self.law_name,
                flags: 0,
                _pad: 0,
            };
            if !crate::alloc_count::ipc(|| send(p, cmd)) {
                self.s.publish_failures += 1;
            }
            let _ = crate::alloc_count::ipc(|| self.ports.torque_ev.notifier.notify());
        }
        let lateness = wake as i64 - deadline as i64;
        let period = if self.last_wake == 0 {
            0
        } else {
            wake as i64 - self.last_wake as i64
        };
        self.last_wake = wake;
        if self.first_wake == 0 {
            self.first_wake = wake;
        }
        let age = wake.saturating_sub(st.stamp_ns);
        let record = LoopTelemetry {
            tick,
            wake_ns: wake,
            state_seq: st.seq,
            t: input.t,
            wake_lateness_ns: lateness,
            period_ns: period,
            compute_ns: t1 - t0,
            state_age_ns: age,
            e: e.into(),
            tau: tau.into(),
            controller: self.law_name,
            safe_state: self.guard.latched.map_or(0, |c| c as u32),
            flags: flags | if swapped.is_some() { TELEMETRY_SWAP } else { 0 },
            deadline_misses: self.s.deadline_misses,
            missing_setpoints: self.s.missing_setpoints,
            work_ns: now_ns().saturating_sub(wake),
            torque_step: if swapped.is_some() {
                step.into()
            } else {
                [0.0; 2]
            },
        };
        if !crate::alloc_count::ipc(|| send(&self.ports.telemetry_pub, record)) {
            self.s.publish_failures += 1;
        }
        if self
            .tx
            .try_send(Report::Tick(TickRecord {
                tick,
                work_ns: now_ns().saturating_sub(wake),
                swap: swapped.is_some(),
                t: input.t,
                e: e.into(),
                tau: tau.into(),
                lateness_ns: lateness,
                period_ns: period,
                compute_ns: t1 - t0,
                state_age_ns: age,
                deadline_misses: self.s.deadline_misses,
                law: self.law.name(),
                dropped_records: self.s.dropped_records,
                rejected_messages: self.s.rejected_messages,
                publish_failures: self.s.publish_failures,
                state_gaps: self.guard.state.stats,
                setpoint_gaps: self.guard.setpoint.stats,
            }))
            .is_err()
        {
            self.s.dropped_records += 1;
        }
    }

    /// The active law's torque. If it fails (error, non-finite, panic, or
    /// `overrun_limit` overruns in a row) the fallback takes over within this
    /// tick; if there is none, or it fails too, the daemon holds.
    #[inline]
    fn run_law(&mut self, tick: u64, input: &control_laws::ControlInput, t0: u64) -> Vector2<f64> {
        let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| self.law.update(input)));
        let overran = now_ns().saturating_sub(t0) > self.guard.budget_ns;
        self.guard.overruns = if overran { self.guard.overruns + 1 } else { 0 };
        if overran {
            self.s.overruns += 1;
        }
        let fault = match out {
            Ok(Ok(t)) if self.guard.overruns >= self.guard.cfg.overrun_limit => {
                let _ = t;
                LawFault::Overran
            }
            Ok(Ok(t)) if !(t[0].is_finite() && t[1].is_finite()) => {
                LawFault::Failed(control_laws::LawError::NonFinite)
            }
            Ok(Ok(t)) => return self.blended(t, input),
            Ok(Err(e)) => LawFault::Failed(e),
            Err(_) => LawFault::Panicked,
        };
        self.guard.overruns = 0;
        match self.fallback.take() {
            Some(mut fb) => {
                fb.activate(input);
                let failed = core::mem::replace(&mut self.law, fb);
                self.law_name = LawName::new(self.law.name());
                self.report(Report::Faulted {
                    tick,
                    law: failed,
                    fault,
                    fallback: self.law.name(),
                });
                match std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    self.law.update(input)
                })) {
                    Ok(Ok(t)) => t,
                    _ => {
                        self.enter_safe_state(SafeCause::LawFault, tick, input);
                        self.guard.hold.update(input).unwrap_or_default()
                    }
                }
            }
            None => {
                self.report(Report::FaultNoFallback {
                    tick,
                    law: self.law.name(),
                    fault,
                });
                self.enter_safe_state(SafeCause::LawFault, tick, input);
                self.guard.hold.update(input).unwrap_or_default()
            }
        }
    }

    #[inline]
    fn enter_safe_state(
        &mut self,
        cause: SafeCause,
        tick: u64,
        input: &control_laws::ControlInput,
    ) {
        if self.guard.latch(cause, input.q) {
            self.report(Report::SafeState { tick, cause });
        }
    }

    /// True if the newest state has not been used by a tick yet.
    #[inline]
    fn has_fresh_state(&self) -> bool {
        match (self.state, self.last_used_seq) {
            (Some(s), Some(u)) => s.seq != u || s.epoch != self.last_used_epoch,
            (Some(_), None) => true,
            _ => false,
        }
    }

    /// Controlled stop on SIGINT/SIGTERM (realtime): latch hold for
    /// `safety.stop_hold_s`, then one final zero-torque command. Returns true when
    /// the loop should end now.
    fn stop_step(&mut self, period_ns: u64) -> bool {
        if !shutdown::requested() {
            return false;
        }
        let left = match self.guard.stopping {
            Some(l) => l,
            None => {
                if let Some(st) = self.state {
                    if self.guard.latch(SafeCause::Shutdown, st.q.into()) {
                        self.report(Report::SafeState {
                            tick: self.tick,
                            cause: SafeCause::Shutdown,
                        });
                    }
                }
                (self.guard.cfg.stop_hold_s * 1e9 / period_ns as f64) as u64
            }
        };
        if left == 0 {
            self.final_zero_torque();
            return true;
        }
        self.guard.stopping = Some(left - 1);
        false
    }

    /// The last command of a run: zero torque (IEC 60204-1 category 0 after
    /// the controlled stop), flagged so the plant knows the commander is gone.
    fn final_zero_torque(&mut self) {
        if let Some(p) = &self.ports.torque_pub {
            let cmd = TorqueCommand {
                seq: self.tick + 1,
                state_seq: self.state.map_or(0, |s| s.seq),
                stamp_ns: now_ns(),
                tau: [0.0; 2],
                controller: self.law_name,
                flags: FLAG_FINAL_COMMAND,
                _pad: 0,
            };
            crate::alloc_count::ipc(|| send(p, cmd));
            let _ = crate::alloc_count::ipc(|| self.ports.torque_ev.notifier.notify());
        }
    }

    /// Offsets this tick's setpoint during a bumpless re-entry (after a reset):
    /// δ(t) = p(t) (1 − s(τ)) with p(t) = δ0 + v0 t + a0 t²/2 and s the
    /// minimum-jerk blend over `REENTRY_S`. Since s, ṡ and s̈ are 0 at τ = 0,
    /// the offset setpoint starts at the hold's reference (held position, zero
    /// velocity and acceleration): no step in any term of the law at the reset.
    #[inline]
    fn apply_reentry(&mut self, tick: u64, input: &mut control_laws::ControlInput) {
        let Some(r) = self.reentry else { return };
        let dur = REENTRY_S;
        let t = (tick.saturating_sub(r.tick)) as f64 * self.dt;
        let tau = t / dur;
        if tau >= 1.0 {
            self.reentry = None;
            return;
        }
        let s = tau * tau * tau * (10.0 - 15.0 * tau + 6.0 * tau * tau);
        let sd = 30.0 * tau * tau * (1.0 - tau) * (1.0 - tau) / dur;
        let sdd = 60.0 * tau * (1.0 - tau) * (1.0 - 2.0 * tau) / (dur * dur);
        let p = r.d0 + r.v0 * t + r.a0 * (t * t / 2.0);
        let pd = r.v0 + r.a0 * t;
        input.q_d += p * (1.0 - s);
        input.qd_d += pd * (1.0 - s) - p * sd;
        input.qdd_d += r.a0 * (1.0 - s) - pd * (2.0 * sd) - p * sdd;
    }

    /// Executes the pending command if its tick has come. On a swap the new law
    /// is activated from this tick's measurement (bumpless: it seeds its state
    /// from it) and runs this tick; the old one goes back to the supervisor, or
    /// is blended out first. Returns (request id, old law's name) on a swap.
    #[inline]
    fn run_command(
        &mut self,
        tick: u64,
        input: &mut control_laws::ControlInput,
    ) -> Option<(u64, &'static str)> {
        match self.cmd.take()? {
            LoopCmd::Fallback(fb) => {
                if let Some(old) = self.fallback.replace(fb) {
                    self.report(Report::Dropped { law: old });
                }
                None
            }
            LoopCmd::Reset { id } => {
                let result = self.guard.reset(input);
                if let Ok(Some(_)) = result {
                    // Re-enter from what the hold was commanding: the setpoint
                    // starts at the held position at rest (so a computed-torque
                    // law asks for exactly the hold's torque on this tick, sag
                    // and all), then the offset to the trajectory fades out.
                    self.reentry = Some(Reentry {
                        tick,
                        d0: self.guard.hold.target - input.q_d,
                        v0: -input.qd_d,
                        a0: -input.qdd_d,
                    });
                    self.apply_reentry(tick, input);
                    self.law.activate(input);
                }
                self.report(Report::ResetDone { id, tick, result });
                None
            }
            LoopCmd::SaveState { id, mut buf } => {
                let n = self.law.write_state(&mut buf[..]);
                self.report(Report::StateSaved {
                    id,
                    tick,
                    law: self.law.name(),
                    n,
                    buf,
                });
                None
            }
            LoopCmd::Swap(cmd) => {
                if cmd.at_tick.is_some_and(|t| tick < t)
                    || self.unsent.is_some()
                    || self.blend.is_some()
                {
                    self.cmd = Some(LoopCmd::Swap(cmd));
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
                        self.report(Report::SwapFailed {
                            id,
                            tick,
                            error,
                            new: law,
                        });
                        return None;
                    }
                }
                law.activate(input);
                let old = core::mem::replace(&mut self.law, law);
                let from = old.name();
                self.law_name = LawName::new(self.law.name());
                if blend_ticks > 0 {
                    self.blend = Some((old, 0, blend_ticks));
                    self.pending_return = Some(buf);
                } else {
                    self.report(Report::Returned { old, buf });
                }
                Some((id, from))
            }
        }
    }

    /// During a blend: τ = (1 − a) τ_old + a τ_new, a rising linearly to 1.
    #[inline]
    fn blended(&mut self, new: Vector2<f64>, input: &control_laws::ControlInput) -> Vector2<f64> {
        let Some((old, k, n)) = self.blend.as_mut() else {
            return new;
        };
        *k += 1;
        let a = *k as f64 / *n as f64;
        let tau = match old.update(input) {
            Ok(o) if a < 1.0 => o * (1.0 - a) + new * a,
            _ => new,
        };
        if a >= 1.0 {
            if let (Some((old, _, _)), Some(buf)) = (self.blend.take(), self.pending_return.take())
            {
                self.report(Report::Returned { old, buf });
            }
        }
        tau
    }

    /// Sends a report; if the channel is full it waits in `unsent` (at most one,
    /// commands are held back while it is there).
    #[inline]
    fn report(&mut self, r: Report) {
        if let Err(crossbeam_channel::TrySendError::Full(r)) = self.tx.try_send(r) {
            self.unsent = Some(r);
        }
    }

    #[inline]
    fn retry_unsent(&mut self) {
        if let Some(r) = self.unsent.take() {
            self.report(r);
        }
    }
}

/// A bumpless re-entry in progress: from `tick`, the setpoint is offset from
/// the trajectory to the hold's reference (held position, at rest), faded out.
#[derive(Debug, Clone, Copy)]
struct Reentry {
    tick: u64,
    d0: Vector2<f64>,
    v0: Vector2<f64>,
    a0: Vector2<f64>,
}

/// Length of the bumpless re-entry onto the trajectory after a reset, s.
const REENTRY_S: f64 = 2.0;

pub fn run(
    cli: &Cli,
    cfg: &ScenarioConfig,
    law: Box<dyn Controller>,
    fallback: Option<Box<dyn Controller>>,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
) -> Result<ControllerSummary, String> {
    let ns = Namespace::new(&cli.common.namespace).map_err(|e| e.to_string())?;
    let node = create_node("controller-daemon").map_err(|e| e.to_string())?;
    let st_svc = state_service(&node, &ns).map_err(|e| e.to_string())?;
    let sp_svc = setpoint_service(&node, &ns).map_err(|e| e.to_string())?;
    let tq_svc = torque_service(&node, &ns).map_err(|e| e.to_string())?;
    let tm_svc = telemetry_service(&node, &ns).map_err(|e| e.to_string())?;
    let mode = cli.common.mode;
    let ports = Ports {
        state_sub: subscriber(&st_svc, &ns.service(topic::JOINT_STATE), 1)
            .map_err(|e| e.to_string())?,
        state_ev: topic_event(
            &node,
            &ns,
            topic::JOINT_STATE,
            // Listen only when the loop blocks on new states: a busy-polling
            // loop with a listener would cost the plant a syscall per state.
            mode == Mode::Lockstep
                || (cli.trigger == crate::Trigger::State && cli.wait != rt_timing::WaitMode::Spin),
        )
        .map_err(|e| e.to_string())?,
        sp_sub: subscriber(&sp_svc, &ns.service(topic::SETPOINT), SETPOINT_BUFFER)
            .map_err(|e| e.to_string())?,
        sp_ev: topic_event(&node, &ns, topic::SETPOINT, true).map_err(|e| e.to_string())?,
        torque_pub: None,
        torque_ev: topic_event(&node, &ns, topic::TORQUE, false).map_err(|e| e.to_string())?,
        telemetry_pub: publisher(&tm_svc, &ns.service(topic::TELEMETRY))
            .map_err(|e| e.to_string())?,
    };
    let ticks = cli.common.ticks(cfg);
    let law_name = law.name();
    let mut d = Daemon {
        ports,
        law_name: LawName::new(law_name),
        law,
        active: false,
        ring: SetpointRing::new(),
        metrics: Metrics::new(cfg.residual_from(ticks.unwrap_or(u64::MAX))),
        dt: cfg.dt(),
        period_ns: cfg.period_ns(),
        tx,
        cmd_rx,
        cmd: None,
        unsent: None,
        blend: None,
        pending_return: None,
        prev_tau: None,
        tick: 0,
        state: None,
        last_used_seq: None,
        last_used_epoch: 0,
        guard: Guard::new(cfg),
        fallback,
        reentry: None,
        s: ControllerSummary {
            controller: law_name.to_string(),
            mode: mode.as_str().into(),
            rate_hz: cfg.timing.rate_hz,
            ..Default::default()
        },
        last_wake: 0,
        first_wake: 0,
        end_seen: false,
        state_follow: Follow::new(crate::follow::state_latch_ns(cfg)),
        sp_follow: Follow::new(crate::follow::setpoint_latch_ns(cfg)),
        takeover_flag: 0,
    };
    info!(
        "controller-daemon: namespace {ns}, law {law_name}, {} mode, {} Hz, {}",
        mode.as_str(),
        cfg.timing.rate_hz,
        ticks
            .map(|t| format!("{t} ticks"))
            .unwrap_or("until stopped".into())
    );
    let peer_timeout = cli.common.peer_timeout_ns();
    cli.common.rt_options().apply()?;
    let res = match mode {
        Mode::Lockstep => lockstep(&mut d, &tq_svc, &ns, peer_timeout),
        Mode::Realtime => {
            d.ports.torque_pub =
                Some(publisher(&tq_svc, &ns.service(topic::TORQUE)).map_err(|e| e.to_string())?);
            match cli.trigger {
                crate::Trigger::Clock => realtime(&mut d, cli, cfg, ticks),
                crate::Trigger::State => realtime_on_state(&mut d, cli, cfg, ticks),
            }
        }
    };
    crate::alloc_count::leave_loop();
    d.s.loop_allocations = crate::alloc_count::loop_allocations();
    d.s.loop_wall_s = d.last_wake.saturating_sub(d.first_wake) as f64 * 1e-9;
    d.s.ipc_publish_allocations = crate::alloc_count::ipc_allocations();
    d.s.state_gaps = d.guard.state.stats;
    d.s.setpoint_gaps = d.guard.setpoint.stats;
    d.s.rejected = d.s.rejected_states.plus(&d.s.rejected_setpoints);
    if let Err(e) = res {
        d.s.exit = format!("error: {e}");
    } else if d.s.exit.is_empty() {
        d.s.exit = if d.end_seen {
            "completed".into()
        } else {
            shutdown::signal_name().unwrap_or("completed").into()
        };
    }
    let m = &d.metrics;
    let (i, r, mx, rms) = (m.i(), m.residual(), m.max_abs_e(), m.rms_tau());
    d.s.ticks = m.ticks();
    d.s.duration_s = m.ticks() as f64 * d.dt;
    (d.s.i1, d.s.i2, d.s.residual_i1, d.s.residual_i2) = (i[0], i[1], r[0], r[1]);
    (d.s.max_abs_e1, d.s.max_abs_e2, d.s.rms_tau1, d.s.rms_tau2) = (mx[0], mx[1], rms[0], rms[1]);
    d.s.theta_hat = d.law.theta_hat().map(|t| t.iter().copied().collect());
    Ok(d.s)
}

/// Blocks on `wake`'s listener for at most `timeout_ns` (no spinning).
fn wait_event(w: &Wake, timeout_ns: u64) {
    crate::alloc_count::ipc(|| w.wait_until(now_ns() + timeout_ns));
}

fn lockstep(
    d: &mut Daemon,
    tq_svc: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        TorqueCommand,
        (),
    >,
    ns: &Namespace,
    peer_timeout: u64,
) -> Result<(), String> {
    // Announce readiness (the torque publisher) only once setpoint 0 is here.
    let t0 = now_ns();
    loop {
        d.drain();
        if d.ring.has(0) {
            break;
        }
        if shutdown::requested() {
            return Ok(());
        }
        if now_ns() - t0 > peer_timeout {
            return Err(
                "no setpoint for tick 0 arrived within --peer-timeout (is trajectory-gen running?)"
                    .into(),
            );
        }
        wait_event(&d.ports.sp_ev, 10_000_000);
    }
    d.ports.torque_pub =
        Some(publisher(tq_svc, &ns.service(topic::TORQUE)).map_err(|e| e.to_string())?);
    let _ = d.ports.torque_ev.notifier.notify();
    let mut last_progress = now_ns();
    crate::alloc_count::enter_loop();
    loop {
        if shutdown::requested() {
            return Ok(());
        }
        d.drain();
        let fresh = d.has_fresh_state();
        if d.end_seen {
            return Ok(());
        }
        if !fresh {
            if now_ns() - last_progress > peer_timeout {
                return Err("the plant published no new state within --peer-timeout".into());
            }
            wait_event(&d.ports.state_ev, 100_000_000);
            continue;
        }
        let seq = d.state.map(|s| s.seq).unwrap_or(0);
        // The setpoint for this state's tick must be here before we answer.
        while !d.ring.has(seq) {
            if shutdown::requested() {
                return Ok(());
            }
            if now_ns() - last_progress > peer_timeout {
                return Err(format!("no setpoint for tick {seq} within --peer-timeout"));
            }
            wait_event(&d.ports.sp_ev, 100_000_000);
            d.drain();
        }
        let wake = now_ns();
        d.tick(seq, wake, wake);
        d.tick = seq + 1;
        last_progress = now_ns();
    }
}

fn realtime(
    d: &mut Daemon,
    cli: &Cli,
    cfg: &ScenarioConfig,
    ticks: Option<u64>,
) -> Result<(), String> {
    let period = cfg.period_ns();
    let start = cli.common.start_ns();
    let offset = (cfg.controller.phase_offset * period as f64) as u64;
    let margin = cli.hybrid_margin_us * 1000;
    // One second of grace after the last tick for the plant's end-of-run state.
    let last_tick = ticks.map(|n| n + cfg.timing.rate_hz as u64);
    let mut k: u64 = 0;
    crate::alloc_count::enter_loop();
    loop {
        let deadline = start + k * period + offset;
        let wake = wait_until(deadline, cli.wait, margin);
        if d.stop_step(period) {
            return Ok(());
        }
        d.drain();
        if d.end_seen || last_tick.is_some_and(|n| k >= n) {
            return Ok(());
        }
        if ticks.is_none_or(|n| k < n) {
            d.tick = k;
            d.tick(k, wake, deadline);
        }
        // Skip periods we can no longer meet rather than bursting to catch up.
        let next = k + 1;
        let now = now_ns();
        let due = start + next * period + offset;
        if now > due {
            let missed = (now - due) / period + 1;
            d.s.deadline_misses += missed;
            k = next + missed;
        } else {
            k = next;
        }
    }
}

/// Realtime, `--trigger state`: one tick per new joint state, as with hardware
/// that pushes its state every cycle; the plant's schedule sets the rate. With
/// `--wait spin` the loop busy-polls the state queue (the lowest latency, one
/// core at 100 %); otherwise it blocks on the state event.
fn realtime_on_state(
    d: &mut Daemon,
    cli: &Cli,
    cfg: &ScenarioConfig,
    ticks: Option<u64>,
) -> Result<(), String> {
    let period = cfg.period_ns();
    let start = cli.common.start_ns();
    let spin = cli.wait == rt_timing::WaitMode::Spin;
    let last_tick = ticks.map(|n| n + cfg.timing.rate_hz as u64);
    crate::alloc_count::enter_loop();
    loop {
        // Wait for a state newer than the one last used, at most one period
        // (plus a margin): a silent plant still gets ticks, so the stale-state
        // watchdog and the controlled stop keep running.
        let give_up = now_ns() + period + period / 2;
        let mut fresh = false;
        while now_ns() < give_up {
            // Poll only the state queue while waiting: the setpoints are read
            // once the state is here (they were published ticks ahead).
            d.drain_states();
            fresh = d.has_fresh_state();
            if fresh || d.end_seen || shutdown::requested() {
                break;
            }
            if spin {
                core::hint::spin_loop();
            } else {
                crate::alloc_count::ipc(|| d.ports.state_ev.wait_until(give_up));
            }
        }
        let wake = now_ns();
        if d.stop_step(period) {
            return Ok(());
        }
        if d.end_seen {
            return Ok(());
        }
        if d.state.is_none() {
            continue;
        }
        let k = if fresh {
            d.state.map(|s| s.seq).unwrap_or(0)
        } else {
            d.tick + 1
        };
        d.tick = k;
        if last_tick.is_some_and(|n| k >= n) {
            return Ok(());
        }
        // The state of tick k is due at start + k·period: lateness counts from there.
        let due = start + k * period;
        if !d.ring.has(k) {
            // normally the setpoints are here ticks ahead; read them now only if not
            d.drain_setpoints();
        }
        if ticks.is_none_or(|n| k < n) {
            d.tick(k, wake, due);
        }
        // the setpoints of the coming ticks, read after the torque is out
        d.drain_setpoints();
        if now_ns() > due + period {
            d.s.deadline_misses += 1;
        }
    }
}
