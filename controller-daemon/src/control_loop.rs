//! The control loop's pacing and ports: realtime (own absolute deadlines) and
//! lockstep (one tick per joint state). The tick itself is the
//! [`ControlCore`]'s; this file only moves messages in and out of it.
//!
//! The loop publishes the torque and nothing else: the tick's telemetry goes
//! to the supervisor thread in its [`TickRecord`], and is published there, so
//! an observer that attaches to or leaves the telemetry topic (iceoryx2 0.10
//! connects it on the publisher's next send) costs the control thread nothing.

use control_laws::control_core::{
    ControlCore, MonotonicClock, Offer, SetpointOffer, SetpointSample, StateSample, TickOutput,
};
use crossbeam_channel::{Receiver, Sender};
use ipc_types::*;
use rt_timing::{now_ns, shutdown, wait_until};
use scenario::cli::Mode;
use scenario::handshake::Waiter;
use scenario::{ControllerSummary, ScenarioConfig};
use tracing::info;

use crate::follow::{Follow, Verdict};
use crate::supervisor::{LoopCmd, Report, TickRecord};
use crate::Cli;

// The core's ring indexes setpoints by tick: it must hold every setpoint the
// subscriber may have queued.
const _: () = assert!(control_laws::control_core::SETPOINT_SLOTS >= SETPOINT_BUFFER);

struct Ports {
    state_sub: Sub<JointState>,
    state_ev: Wake,
    sp_sub: Sub<Setpoint>,
    sp_ev: Wake,
    torque_pub: Option<Outbox<TorqueCommand>>,
    torque_ev: Wake,
}

struct Daemon {
    ports: Ports,
    core: ControlCore<'static, MonotonicClock>,
    /// The law answering, as named in torque commands (follows swaps and fallbacks).
    law: &'static str,
    law_name: LawName,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
    tick: u64,
    s: ControllerSummary,
    last_wake: u64,
    first_wake: u64,
    end_seen: bool,
    /// The one publisher followed per input (see `crate::follow`).
    state_follow: Follow,
    sp_follow: Follow,
    /// Set by the drain when an input was taken over by another publisher;
    /// the tick ORs it into the telemetry record's flags and clears it.
    takeover_flag: u32,
    /// Lockstep: a tick record that finds the channel full waits for room
    /// (at most this long, ns) instead of being dropped. Nothing is late in
    /// lockstep, and every tick's telemetry must reach the topic.
    record_wait_ns: Option<u64>,
    /// Lockstep hand-over (realtime: always the event, every torque notified).
    handshake: Waiter,
}
/// Busy-wait polls between two refreshes of the torque port (~10 µs).
const REFRESH_POLLS: u32 = 64;
const INPUT_STATE: &str = "joint_state";
const INPUT_SETPOINT: &str = "setpoint";

impl Daemon {
    /// Moves everything waiting in the queues into the core.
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
            let sample = SetpointSample {
                tick: s.seq,
                t: s.t,
                sp: trajectory::Setpoint {
                    q: s.q_d.into(),
                    qd: s.qd_d.into(),
                    qdd: s.qdd_d.into(),
                },
            };
            let verdict = if self.sp_follow.is_followed(origin) || sample.is_finite() {
                self.sp_follow.judge(origin, s.seq, 0, now)
            } else {
                Verdict::Other
            };
            match verdict {
                Verdict::Followed => {}
                Verdict::TakeOver { from } => {
                    self.take_over(INPUT_SETPOINT, from, origin);
                    self.core.new_setpoint_stream();
                }
                Verdict::Other => {
                    self.s.rejected_setpoints.other_stream += 1;
                    self.s.rejected_messages += 1;
                    continue;
                }
            }
            match self.core.offer_setpoint(sample) {
                SetpointOffer::Accepted => self.sp_follow.accepted(origin, now),
                SetpointOffer::NonFinite => {
                    self.s.rejected_setpoints.non_finite += 1;
                    self.s.rejected_messages += 1;
                }
                SetpointOffer::NotNewer => {
                    self.s.rejected_setpoints.not_newer += 1;
                    self.s.rejected_messages += 1;
                }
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
            let sample = StateSample {
                seq: st.seq,
                epoch: st.epoch,
                t: st.t,
                stamp_ns: st.stamp_ns,
                state: arm_model::PlantState {
                    q: st.q.into(),
                    qd: st.qd.into(),
                    qdd: st.qdd.into(),
                },
            };
            let followed = self.state_follow.is_followed(origin);
            if !sample.is_finite() {
                // Only the followed stream's NaNs count towards the
                // non-finite watchdog: a rogue must not force hold.
                if followed {
                    self.core.offer_state(sample, false);
                    self.s.rejected_states.non_finite += 1;
                } else {
                    self.s.rejected_states.other_stream += 1;
                }
                self.s.rejected_messages += 1;
                continue;
            }
            let new_stream = match self.state_follow.judge(origin, st.seq, st.epoch, now) {
                Verdict::Followed => false,
                Verdict::TakeOver { from } => {
                    self.take_over(INPUT_STATE, from, origin);
                    true
                }
                Verdict::Other => {
                    self.s.rejected_states.other_stream += 1;
                    self.s.rejected_messages += 1;
                    continue;
                }
            };
            // Epoch changes count only within the followed stream.
            if self.core.offer_state(sample, new_stream) != Offer::Accepted {
                self.s.rejected_states.not_newer += 1;
                self.s.rejected_messages += 1;
                continue;
            }
            self.state_follow.accepted(origin, now);
            // The plant says its integration failed: hold from the next tick.
            self.core.plant_fault(st.flags & FLAG_PLANT_FAULT != 0);
            // The end-of-run flag, too, counts only from the followed stream.
            if st.flags & FLAG_END_OF_RUN != 0 {
                self.end_seen = true;
            }
        }
    }

    /// Another publisher now feeds `input`: marked for this tick's telemetry
    /// and reported to the supervisor (which logs it and lists it in the
    /// summary), off this thread.
    #[inline]
    fn take_over(&mut self, input: &'static str, from: u128, to: u128) {
        self.takeover_flag = TELEMETRY_TAKEOVER;
        // A report that finds the channel full is lost (it carries no law),
        // and counted as such.
        let r = Report::Takeover {
            tick: self.tick,
            input,
            from,
            to,
        };
        if self.tx.try_send(r).is_err() {
            self.s.dropped_records += 1;
        }
    }

    /// Hands the core's events to the supervisor; those the channel has no
    /// room for stay in the core's outbox for the next tick (never dropped
    /// here, because they may own a law that must not be freed on this thread).
    #[inline]
    fn flush_events(&mut self) {
        let tx = &self.tx;
        self.core.drain_events(|e| {
            tx.try_send(Report::Event(e))
                .map_err(|err| match err.into_inner() {
                    Report::Event(e) => e,
                    _ => unreachable!("sent an event"),
                })
        });
    }

    /// One tick: the core on the newest state and the setpoint for `tick`,
    /// the torque out, then the bookkeeping and the record for the
    /// supervisor. `deadline` is the tick's absolute deadline (lockstep: the
    /// wake time itself).
    #[inline]
    fn tick(&mut self, tick: u64, wake: u64, deadline: u64) {
        // Normally empty: events are handed over at the end of each tick;
        // these are the ones a full channel kept back.
        if self.core.events_waiting() > 0 {
            self.flush_events();
        }
        if self.core.accepts_command() {
            if let Ok(cmd) = self.cmd_rx.try_recv() {
                let _ = self.core.submit(cmd);
            }
        }
        // The critical path: state and setpoint are in the core; law and
        // limiter, then the torque out.
        let Some(out) = self.core.tick_torque(tick, wake, deadline) else {
            return;
        };
        if !core::ptr::eq(out.law, self.law) {
            self.law = out.law;
            self.law_name = LawName::new(out.law);
        }
        if let Some(p) = self.ports.torque_pub.as_mut() {
            let cmd = TorqueCommand {
                seq: tick,
                state_seq: out.state.seq,
                stamp_ns: now_ns(),
                tau: out.tau.into(),
                controller: self.law_name,
                flags: 0,
                _pad: 0,
            };
            if !crate::alloc_count::ipc(|| p.send(cmd)) {
                self.s.publish_failures += 1;
            }
            self.notify_torque(out.state.stamp_ns);
            // The next tick's sample, loaned now that the torque is out.
            if let Some(p) = self.ports.torque_pub.as_mut() {
                crate::alloc_count::ipc(|| p.prepare());
            }
        }
        // Everything below only observes the tick.
        self.core.finish_tick();
        self.send_record(&out, wake, deadline);
        self.flush_events();
    }

    /// The tick's record for the supervisor, which also publishes it as the
    /// tick's telemetry.
    #[inline]
    fn send_record(&mut self, out: &TickOutput, wake: u64, deadline: u64) {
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
        let f = out.flags;
        let flags = core::mem::take(&mut self.takeover_flag)
            | if f.swap { TELEMETRY_SWAP } else { 0 }
            | if f.state_bridged {
                TELEMETRY_STATE_BRIDGED
            } else {
                0
            }
            | if f.setpoint_bridged {
                TELEMETRY_SETPOINT_BRIDGED
            } else {
                0
            }
            | if f.over_grace {
                TELEMETRY_OVER_GRACE
            } else {
                0
            };
        let record = Report::Tick(TickRecord {
            tick: out.tick,
            wake_ns: wake,
            state_seq: out.state.seq,
            t: out.t,
            e: out.e.into(),
            tau: out.tau.into(),
            lateness_ns: lateness,
            period_ns: period,
            compute_ns: out.compute_ns,
            state_age_ns: wake.saturating_sub(out.state.stamp_ns),
            work_ns: now_ns().saturating_sub(wake),
            deadline_misses: self.s.deadline_misses,
            missing_setpoints: self.core.counters().missing_setpoints,
            swap: f.swap,
            flags,
            safe_state: out.safe_state.map_or(0, |c| c.code()),
            torque_step: out.torque_step.into(),
            law: out.law,
            dropped_records: self.s.dropped_records,
            rejected_messages: self.s.rejected_messages,
            publish_failures: self.s.publish_failures,
            state_gaps: self.core.state_gaps(),
            setpoint_gaps: self.core.setpoint_gaps(),
        });
        let sent = match self.record_wait_ns {
            None => self.tx.try_send(record).is_ok(),
            Some(ns) => self
                .tx
                .send_timeout(record, std::time::Duration::from_nanos(ns))
                .is_ok(),
        };
        if !sent {
            self.s.dropped_records += 1;
        }
    }

    /// Controlled stop on SIGINT/SIGTERM (realtime): the core holds for
    /// `safety.stop_hold_s`, then one final zero-torque command. Returns true
    /// when the loop should end now.
    fn stop_step(&mut self) -> bool {
        if !shutdown::requested() {
            return false;
        }
        let end = self.core.stop_step(self.tick);
        self.flush_events();
        if end {
            self.final_zero_torque();
        }
        end
    }

    /// The last command of a run: zero torque (IEC 60204-1 category 0 after
    /// the controlled stop), flagged so the plant knows the commander is gone.
    fn final_zero_torque(&mut self) {
        if let Some(p) = self.ports.torque_pub.as_mut() {
            let cmd = TorqueCommand {
                seq: self.tick + 1,
                state_seq: self.core.state().map_or(0, |s| s.seq),
                stamp_ns: now_ns(),
                tau: [0.0; 2],
                controller: self.law_name,
                flags: FLAG_FINAL_COMMAND,
                _pad: 0,
            };
            self.s.final_zero_torque = crate::alloc_count::ipc(|| p.send(cmd));
            let _ = crate::alloc_count::ipc(|| self.ports.torque_ev.notifier.notify());
        }
    }
}

pub fn run(
    cli: &Cli,
    cfg: &ScenarioConfig,
    law: Box<dyn control_laws::Controller>,
    fallback: Option<Box<dyn control_laws::Controller>>,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
) -> anyhow::Result<ControllerSummary> {
    let ns = Namespace::new(&cli.common.namespace)?;
    let node = create_node("controller-daemon")?;
    let st_svc = state_service(&node, &ns)?;
    let sp_svc = setpoint_service(&node, &ns)?;
    let tq_svc = torque_service(&node, &ns)?;
    let mode = cli.common.mode;
    let ports = Ports {
        state_sub: subscriber(&st_svc, &ns.service(topic::JOINT_STATE), 1)?,
        state_ev: topic_event(
            &node,
            &ns,
            topic::JOINT_STATE,
            // Listen only when the loop blocks on new states: a busy-polling
            // loop with a listener would cost the plant a syscall per state.
            mode == Mode::Lockstep
                || (cli.trigger == crate::Trigger::State && cli.wait != rt_timing::WaitMode::Spin),
        )?,
        sp_sub: subscriber(&sp_svc, &ns.service(topic::SETPOINT), SETPOINT_BUFFER)?,
        sp_ev: topic_event(&node, &ns, topic::SETPOINT, true)?,
        torque_pub: None,
        torque_ev: topic_event(&node, &ns, topic::TORQUE, false)?,
    };
    let ticks = cli.common.ticks(cfg);
    let law_name = law.name();
    let mut d = Daemon {
        ports,
        core: ControlCore::new(&cfg.core_config(ticks), law, fallback, MonotonicClock),
        law: law_name,
        law_name: LawName::new(law_name),
        tx,
        cmd_rx,
        tick: 0,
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
        record_wait_ns: (mode == Mode::Lockstep).then(|| cli.common.peer_timeout_ns()),
        handshake: if mode == Mode::Lockstep {
            cli.common.waiter()
        } else {
            Waiter::event()
        },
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
    cli.common.rt_options().try_apply()?;
    let res = match mode {
        Mode::Lockstep => lockstep(&mut d, &tq_svc, &ns, peer_timeout),
        Mode::Realtime => {
            d.ports.torque_pub = Some(Outbox::new(publisher(&tq_svc, &ns.service(topic::TORQUE))?));
            match cli.trigger {
                crate::Trigger::Clock => realtime(&mut d, cli, cfg, ticks),
                crate::Trigger::State => realtime_on_state(&mut d, cli, cfg, ticks),
            }
        }
    };
    crate::alloc_count::leave_loop();
    // A bounded realtime run ends like a stopped one: the last command the
    // plant gets is zero torque, flagged, not the last tick's torque held.
    if res.is_ok() && !d.s.final_zero_torque && mode == Mode::Realtime {
        d.final_zero_torque();
    }
    // What the loop itself knows (the supervisor's record, when it answers,
    // is the same and replaces it).
    d.s.safe_state = d.core.latched().map(|c| c.as_str().to_string());
    d.s.loop_allocations = crate::alloc_count::loop_allocations();
    d.s.loop_wall_s = d.last_wake.saturating_sub(d.first_wake) as f64 * 1e-9;
    d.s.ipc_publish_allocations = crate::alloc_count::ipc_allocations();
    d.s.state_gaps = d.core.state_gaps();
    d.s.setpoint_gaps = d.core.setpoint_gaps();
    let c = d.core.counters();
    (d.s.stale_states, d.s.missing_setpoints, d.s.overruns) =
        (c.stale_states, c.missing_setpoints, c.overruns);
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
    let m = d.core.metrics();
    let (i, r, mx, rms) = (m.i(), m.residual(), m.max_abs_e(), m.rms_tau());
    d.s.ticks = m.ticks();
    d.s.duration_s = m.ticks() as f64 * cfg.dt();
    (d.s.i1, d.s.i2, d.s.residual_i1, d.s.residual_i2) = (i[0], i[1], r[0], r[1]);
    (d.s.max_abs_e1, d.s.max_abs_e2, d.s.rms_tau1, d.s.rms_tau2) = (mx[0], mx[1], rms[0], rms[1]);
    d.s.theta_hat = d
        .core
        .law()
        .theta_hat()
        .map(|t| t.iter().copied().collect());
    Ok(d.s)
}

/// Blocks on `wake`'s listener for at most `timeout_ns` (no spinning).
fn wait_event(w: &Wake, timeout_ns: u64) {
    crate::alloc_count::ipc(|| w.wait_until(now_ns() + timeout_ns));
}

impl Daemon {
    /// While busy-waiting for a state: keeps the torque publisher's
    /// bookkeeping warm and connects new subscribers now rather than inside
    /// the next tick's send (measured: docs/benchmarks.md, "Cold at 1 kHz").
    #[inline]
    fn refresh_torque_port(&self) {
        if let Some(p) = &self.ports.torque_pub {
            crate::alloc_count::ipc(|| p.refresh());
        }
    }

    /// The torque's notify, skipped when the plant (which began waiting for
    /// it once its state, stamped `state_stamp`, was out) is certainly still
    /// polling: then the hand-over costs no syscall.
    #[inline]
    fn notify_torque(&self, state_stamp: u64) {
        if !self.handshake.peer_polling(state_stamp, now_ns()) {
            let _ = crate::alloc_count::ipc(|| self.ports.torque_ev.notifier.notify());
        }
    }

    /// Lockstep: waits for a state newer than the last one used, polling
    /// while the hand-over allows (`since`: when this wait began), then
    /// blocking on the state event for at most one slice of `block_ns`.
    #[inline]
    fn await_state(&mut self, since: u64, block_ns: u64, polls: u32) {
        if self.handshake.spinning(since, now_ns()) {
            core::hint::spin_loop();
            if polls.is_multiple_of(REFRESH_POLLS) {
                self.refresh_torque_port();
            }
            return;
        }
        // One more look after the spin ran out: a plant that skipped its
        // notify did so well before this instant, so its state is visible now.
        self.drain_states();
        if !self.core.has_fresh_state() {
            wait_event(&self.ports.state_ev, self.handshake.block_slice(block_ns));
        }
    }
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
) -> anyhow::Result<()> {
    // Announce readiness (the torque publisher) only once setpoint 0 is here.
    let t0 = now_ns();
    loop {
        d.drain();
        if d.core.has_setpoint(0) {
            break;
        }
        if shutdown::requested() {
            return Ok(());
        }
        if now_ns() - t0 > peer_timeout {
            anyhow::bail!(
                "no setpoint for tick 0 arrived within --peer-timeout (is trajectory-gen running?)"
            );
        }
        wait_event(&d.ports.sp_ev, 10_000_000);
    }
    d.ports.torque_pub = Some(Outbox::new(publisher(tq_svc, &ns.service(topic::TORQUE))?));
    let _ = d.ports.torque_ev.notifier.notify();
    info!(
        "controller-daemon: lockstep hand-over {}",
        d.handshake.name()
    );
    let mut last_progress = now_ns();
    let mut polls = 0u32;
    crate::alloc_count::enter_loop();
    loop {
        if shutdown::requested() {
            return Ok(());
        }
        // Only the state queue while waiting for the plant: the setpoints
        // are read after the torque (and here only if this tick's is missing).
        d.drain_states();
        let fresh = d.core.has_fresh_state();
        if d.end_seen {
            return Ok(());
        }
        if !fresh {
            if now_ns() - last_progress > peer_timeout {
                anyhow::bail!("the plant published no new state within --peer-timeout");
            }
            polls = polls.wrapping_add(1);
            d.await_state(last_progress, 100_000_000, polls);
            continue;
        }
        let seq = d.core.state().map_or(0, |s| s.seq);
        if !d.core.has_setpoint(seq) {
            d.drain_setpoints();
        }
        // The setpoint for this state's tick must be here before we answer.
        while !d.core.has_setpoint(seq) {
            if shutdown::requested() {
                return Ok(());
            }
            if now_ns() - last_progress > peer_timeout {
                anyhow::bail!("no setpoint for tick {seq} within --peer-timeout");
            }
            wait_event(&d.ports.sp_ev, 100_000_000);
            d.drain();
        }
        let wake = now_ns();
        d.tick(seq, wake, wake);
        d.tick = seq + 1;
        // the setpoints of the coming ticks, while the plant steps
        d.drain_setpoints();
        last_progress = now_ns();
    }
}

fn realtime(
    d: &mut Daemon,
    cli: &Cli,
    cfg: &ScenarioConfig,
    ticks: Option<u64>,
) -> anyhow::Result<()> {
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
        if d.stop_step() {
            return Ok(());
        }
        // Only the state before the torque: the setpoints were published
        // ticks ahead and are read after it, unless this tick's is missing.
        d.drain_states();
        if d.end_seen || last_tick.is_some_and(|n| k >= n) {
            return Ok(());
        }
        if !d.core.has_setpoint(k) {
            d.drain_setpoints();
        }
        if ticks.is_none_or(|n| k < n) {
            d.tick = k;
            d.tick(k, wake, deadline);
        }
        d.drain_setpoints();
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
) -> anyhow::Result<()> {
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
        let mut polls = 0u32;
        while now_ns() < give_up {
            // Poll only the state queue while waiting: the setpoints are read
            // once the state is here (they were published ticks ahead).
            d.drain_states();
            fresh = d.core.has_fresh_state();
            if fresh || d.end_seen || shutdown::requested() {
                break;
            }
            if spin {
                core::hint::spin_loop();
                polls = polls.wrapping_add(1);
                if polls.is_multiple_of(REFRESH_POLLS) {
                    d.refresh_torque_port();
                }
            } else {
                crate::alloc_count::ipc(|| d.ports.state_ev.wait_until(give_up));
            }
        }
        let wake = now_ns();
        if d.stop_step() {
            return Ok(());
        }
        if d.end_seen {
            return Ok(());
        }
        if d.core.state().is_none() {
            continue;
        }
        let k = if fresh {
            d.core.state().map_or(0, |s| s.seq)
        } else {
            d.tick + 1
        };
        d.tick = k;
        if last_tick.is_some_and(|n| k >= n) {
            return Ok(());
        }
        // The state of tick k is due at start + k·period: lateness counts from there.
        let due = start + k * period;
        if !d.core.has_setpoint(k) {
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
