//! The control loop's pacing and ports: realtime (own absolute deadlines) and
//! lockstep (one tick per joint state). The tick itself is the
//! [`ControlCore`]'s; this module only moves messages in and out of it.
//!
//! The loop publishes the torque and nothing else: the tick's telemetry goes
//! to the supervisor thread in its [`TickRecord`], and is published there, so
//! an observer that attaches to or leaves the telemetry topic (iceoryx2 0.10
//! connects it on the publisher's next send) costs the control thread nothing.
//!
//! One concern a module, as ros2_control splits its manager from the
//! hardware: [`ports`] (the [`Ports`] and [`Host`] traits: the iceoryx2 ports
//! and the clock here, fakes in the tests), [`intake`] (which publisher is
//! followed, what is refused), [`pacing`] (the three loops, around one
//! [`Daemon::step`]), [`record`] (the tick's record and the summary's figures).

mod intake;
mod pacing;
mod ports;
mod record;
#[cfg(test)]
mod tests;

use control_laws::control_core::{ControlCore, TickOutput};
use crossbeam_channel::{Receiver, Sender};
use ipc_types::*;
use scenario::cli::Mode;
use scenario::handshake::Waiter;
use scenario::{ControllerSummary, Exit, ScenarioConfig};
use tracing::info;

use crate::supervisor::{LoopCmd, Report, TickRecord};
use crate::Cli;
use intake::{Intake, Takeover};
pub use pacing::{LoopError, Pacing};
use ports::{Host, IoxPorts, Ports, RealHost};
use record::Wakes;

// The core's ring indexes setpoints by tick: it must hold every setpoint the
// subscriber may have queued.
const _: () = assert!(control_laws::control_core::SETPOINT_SLOTS >= SETPOINT_BUFFER);

struct Daemon<P: Ports, H: Host> {
    ports: P,
    host: H,
    core: ControlCore<'static, H>,
    /// The law answering, as named in torque commands (follows swaps and fallbacks).
    law: &'static str,
    law_name: LawName,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
    tick: u64,
    s: ControllerSummary,
    wakes: Wakes,
    end_seen: bool,
    /// The followed publishers and the refusals (see [`intake`]).
    intake: Intake,
    /// Set by the drain when an input was taken over by another publisher;
    /// the tick ORs it into the telemetry record's flags and clears it.
    takeover_seen: bool,
    /// Lockstep: a tick record that finds the channel full waits for room
    /// (at most this long, ns) instead of being dropped. Nothing is late in
    /// lockstep, and every tick's telemetry must reach the topic.
    record_wait_ns: Option<u64>,
    /// Lockstep hand-over (realtime: always the event, every torque notified).
    handshake: Waiter,
}

/// What a loop is built from, besides its ports and clock.
struct Setup {
    law: Box<dyn control_laws::Controller>,
    fallback: Option<Box<dyn control_laws::Controller>>,
    tx: Sender<Report>,
    cmd_rx: Receiver<LoopCmd>,
    mode: Mode,
    /// Lockstep: how long a tick record may wait for room in the channel.
    record_wait_ns: Option<u64>,
    handshake: Waiter,
}

impl<P: Ports, H: Host> Daemon<P, H> {
    fn new(cfg: &ScenarioConfig, ticks: Option<u64>, ports: P, host: H, s: Setup) -> Self {
        let law_name = s.law.name();
        Daemon {
            ports,
            core: ControlCore::new(&cfg.core_config(ticks), s.law, s.fallback, host.clone()),
            host,
            law: law_name,
            law_name: LawName::new(law_name),
            tx: s.tx,
            cmd_rx: s.cmd_rx,
            tick: 0,
            s: ControllerSummary {
                controller: law_name.to_string(),
                mode: s.mode.as_str().into(),
                rate_hz: cfg.timing.rate_hz,
                ..Default::default()
            },
            wakes: Wakes::default(),
            end_seen: false,
            intake: Intake::new(
                crate::follow::state_latch_ns(cfg),
                crate::follow::setpoint_latch_ns(cfg),
            ),
            takeover_seen: false,
            record_wait_ns: s.record_wait_ns,
            handshake: s.handshake,
        }
    }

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
        let now = self.host.now_ns();
        while let Some((s, origin)) = self.ports.receive_setpoint() {
            if let Some(t) = self.intake.setpoint(&mut self.core, &s, origin, now) {
                self.take_over(t);
            }
        }
    }

    #[inline]
    fn drain_states(&mut self) {
        let now = self.host.now_ns();
        while let Some((st, origin)) = self.ports.receive_state() {
            let taken = self.intake.state(&mut self.core, &st, origin, now);
            if let Some(t) = taken.takeover {
                self.take_over(t);
            }
            self.end_seen |= taken.end_of_run;
        }
    }

    /// Another publisher now feeds an input: marked for this tick's telemetry
    /// and reported to the supervisor (which logs it and lists it in the
    /// summary), off this thread.
    #[inline]
    fn take_over(&mut self, t: Takeover) {
        self.takeover_seen = true;
        // A report that finds the channel full is lost (it carries no law),
        // and counted as such.
        let r = Report::Takeover {
            tick: self.tick,
            input: t.input.name(),
            from: t.from,
            to: t.to,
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

    /// The step every pacing shares, once the state of tick `k` is in the
    /// core: this tick's setpoint only if it is missing (the setpoints were
    /// published ticks ahead), the tick if `run` (a bounded run past its last
    /// tick only waits for the plant's end; `k` is then the loop's tick), then
    /// the setpoints of the coming ticks, read after the torque is out.
    #[inline]
    fn step(&mut self, k: u64, wake: u64, deadline: u64, run: bool) {
        if !self.core.has_setpoint(k) {
            self.drain_setpoints();
        }
        if run {
            self.tick = k;
            self.tick(k, wake, deadline);
        }
        self.drain_setpoints();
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
        if self.ports.torque_open() {
            let cmd = TorqueCommand {
                seq: tick,
                state_seq: out.state.seq,
                stamp_ns: self.host.now_ns(),
                tau: out.tau.into(),
                controller: self.law_name,
                flags: 0,
                _pad: 0,
            };
            if !self.ports.send_torque(cmd) {
                self.s.publish_failures += 1;
            }
            self.notify_torque(out.state.stamp_ns);
            // The next tick's sample, loaned now that the torque is out.
            self.ports.prepare_torque();
        }
        // Everything below only observes the tick.
        self.core.finish_tick();
        self.send_record(&out, wake, deadline);
        self.flush_events();
    }

    /// The torque's notify, skipped when the plant (which began waiting for
    /// it once its state, stamped `state_stamp`, was out) is certainly still
    /// polling: then the hand-over costs no syscall.
    #[inline]
    fn notify_torque(&self, state_stamp: u64) {
        if !self.handshake.peer_polling(state_stamp, self.host.now_ns()) {
            self.ports.notify_torque();
        }
    }

    /// The tick's record for the supervisor, which also publishes it as the
    /// tick's telemetry.
    #[inline]
    fn send_record(&mut self, out: &TickOutput, wake: u64, deadline: u64) {
        let period = self.wakes.period(wake);
        let flags = record::telemetry_flags(&out.flags, core::mem::take(&mut self.takeover_seen));
        let record = Report::Tick(TickRecord {
            tick: out.tick,
            wake_ns: wake,
            state_seq: out.state.seq,
            t: out.t,
            e: out.e.into(),
            tau: out.tau.into(),
            lateness_ns: wake as i64 - deadline as i64,
            period_ns: period,
            compute_ns: out.compute_ns,
            state_age_ns: wake.saturating_sub(out.state.stamp_ns),
            work_ns: self.host.now_ns().saturating_sub(wake),
            deadline_misses: self.s.deadline_misses,
            missing_setpoints: self.core.counters().missing_setpoints,
            swap: out.flags.swap,
            flags,
            safe_state: out.safe_state.map_or(0, |c| c.code()),
            torque_step: out.torque_step.into(),
            law: out.law,
            dropped_records: self.s.dropped_records,
            rejected_messages: self.intake.rejected.total,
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
        if !self.host.stop_requested() {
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
        if !self.ports.torque_open() {
            return;
        }
        let cmd = TorqueCommand {
            seq: self.tick + 1,
            state_seq: self.core.state().map_or(0, |s| s.seq),
            stamp_ns: self.host.now_ns(),
            tau: [0.0; 2],
            controller: self.law_name,
            flags: FLAG_FINAL_COMMAND,
            _pad: 0,
        };
        self.s.final_zero_torque = self.ports.send_torque(cmd);
        self.ports.notify_torque();
    }

    /// The end of a run: a bounded realtime run ends like a stopped one (the
    /// last command the plant gets is zero torque, flagged, not the last
    /// tick's torque held).
    fn end_of_run(&mut self, res: &Result<(), LoopError>, mode: Mode) {
        if res.is_ok() && !self.s.final_zero_torque && mode == Mode::Realtime {
            self.final_zero_torque();
        }
    }

    /// What the loop knows, into the summary (the supervisor's figures, when
    /// it answers, are added by `main`).
    fn summary(mut self, res: Result<(), LoopError>, dt: f64) -> ControllerSummary {
        let mut s = core::mem::take(&mut self.s);
        record::core_figures(&mut s, &self.core, dt);
        s.loop_allocations = crate::alloc_count::loop_allocations();
        s.loop_wall_s = self.wakes.wall_s();
        s.ipc_publish_allocations = crate::alloc_count::ipc_allocations();
        let r = self.intake.rejected;
        (s.rejected_states, s.rejected_setpoints, s.rejected_messages) =
            (r.states, r.setpoints, r.total);
        s.rejected = r.states.plus(&r.setpoints);
        s.exit = match res {
            Err(e) => Exit::Error(e.to_string()),
            Ok(()) if self.end_seen => Exit::Completed,
            Ok(()) => Exit::of_signal(self.host.stop_signal()),
        };
        s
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
    let mode = cli.common.mode;
    let mut ports = IoxPorts {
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
        torque_svc: torque_service(&node, &ns)?,
        torque_name: ns.service(topic::TORQUE),
    };
    let ticks = cli.common.ticks(cfg);
    let host = RealHost {
        wait: cli.wait,
        hybrid_margin_ns: cli.hybrid_margin_us * 1000,
    };
    let setup = Setup {
        law,
        fallback,
        tx,
        cmd_rx,
        mode,
        record_wait_ns: (mode == Mode::Lockstep).then(|| cli.common.peer_timeout_ns()),
        handshake: if mode == Mode::Lockstep {
            cli.common.waiter()
        } else {
            Waiter::event()
        },
    };
    info!(
        "controller-daemon: namespace {ns}, law {}, {} mode, {} Hz, {}",
        setup.law.name(),
        mode.as_str(),
        cfg.timing.rate_hz,
        ticks
            .map(|t| format!("{t} ticks"))
            .unwrap_or("until stopped".into())
    );
    let pacing = Pacing::new(
        cfg,
        ticks,
        cli.common.start_ns(),
        cli.common.peer_timeout_ns(),
    );
    cli.common.rt_options().try_apply()?;
    if mode == Mode::Realtime {
        ports.open_torque()?;
    }
    // Everything of ours exists now: the supervisor may answer requests. The
    // channel is empty here; a supervisor gone is seen at the first report.
    let _ = setup
        .tx
        .send_timeout(Report::LoopUp, std::time::Duration::from_secs(1));
    let mut d = Daemon::new(cfg, ticks, ports, host, setup);
    let res = match (mode, cli.trigger) {
        (Mode::Lockstep, _) => d.lockstep(&pacing),
        (Mode::Realtime, crate::Trigger::Clock) => d.realtime(&pacing),
        (Mode::Realtime, crate::Trigger::State) => {
            d.realtime_on_state(&pacing, cli.wait == rt_timing::WaitMode::Spin)
        }
    };
    crate::alloc_count::leave_loop();
    d.end_of_run(&res, mode);
    Ok(d.summary(res, cfg.dt()))
}
