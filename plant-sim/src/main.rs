//! plant-sim: the physical world. Integrates the true arm with classical RK4 at
//! `timing.substeps` substeps per period, holds the latest torque (zero-order
//! hold) and publishes joint states.
//!
//! - realtime: runs on its own absolute deadlines; after publishing state k it
//!   waits (blocking on the torque event, never spinning) until the next
//!   deadline for the torque answering k, and measures that end-to-end latency.
//!   A torque that has not arrived is counted late and the last one is held
//!   (a bridged gap, counted); with no fresh torque for
//!   `plant_sim.command_latch_ms` it enters its safe state (zero torque,
//!   or the brake −brake_damping·q̇) until a fresh command stream arrives.
//! - lockstep: waits for the torque answering state k before stepping.
//!
//! Both modes: a torque command that is non-finite, not newer than the last one
//! of its stream (seq), answers a state that does not exist yet or is older than
//! the timeout (state_seq), or is stamped in the future never reaches the
//! integrator; it is dropped and counted. Leaving the joint limits
//! (`plant_sim.q_min/q_max/qd_max`) latches the safe state for the rest of the
//! run. State changes are logged once each and listed in the summary; nothing
//! is logged or allocated per tick.
//!
//! Every change of the true arm is checked against the ranges the plant can
//! simulate and hold (`scenario::WorldBounds`). A step that fails anyway
//! (non-finite, or creating energy no torque put in) stops the plant in
//! order: it keeps its last finite state, stops integrating, applies its
//! safe state (`plant_fault`: zero torque, or the brake), publishes that
//! state flagged (`FLAG_PLANT_FAULT`) until the controller has answered it
//! (at most the command latch), logs cause and tick once, and ends the run
//! with an error at a tick boundary; the launcher's policy does the rest.

use std::path::PathBuf;
use std::process::ExitCode;

use arm_model::{ArmModel, Plant};
use clap::Parser;
use iceoryx2::prelude::PortFactory;
use ipc_types::*;
use nalgebra::Vector2;
use rt_timing::watchdog::{Gap, GapWatch};
use rt_timing::{now_ns, shutdown, sleep_until, Histogram};
use scenario::cli::{init_logging, CommonArgs, Mode};
use scenario::handshake::Waiter;
use scenario::{PlantSimCfg, PlantSummary};
use tracing::{error, info, warn};

mod faults;
mod world;
use faults::{Faults, Reject, SafeCause};

#[derive(Debug, Parser)]
#[command(
    name = "plant-sim",
    version,
    about = "Simulated two-link arm: publishes joint states, applies torques"
)]
struct Cli {
    #[command(flatten)]
    common: CommonArgs,
    /// RK4 substeps per control period (overrides timing.substeps).
    #[arg(long)]
    substeps: Option<u32>,
    /// Realtime: how to wait for the torque and the next deadline. sleep: block
    /// on the torque event, then clock_nanosleep; spin: busy-poll both (one core
    /// at 100 %, for latency benchmarks).
    #[arg(long, default_value = "sleep", value_name = "MODE")]
    wait: rt_timing::WaitMode,
    /// Write the plant's run summary here (JSON).
    #[arg(long, value_name = "PATH")]
    summary_json: Option<PathBuf>,
    /// Test only (tests/world_bounds.rs): the step that starts at this tick
    /// integrates a NaN torque, so it fails as a non-finite integration
    /// does, to exercise the ordered stop. Not for use in a run.
    #[arg(long, value_name = "TICK", hide = true)]
    test_nonfinite_at_tick: Option<u64>,
    /// Test only (tests/world.rs): publish the plant's true, noise-free q̈
    /// even when `[sensor]` measures none, as a peer forging it on the bus
    /// would, to show that the controller does not read it. Not for use in a run.
    #[arg(long, hide = true)]
    test_publish_true_qdd: bool,
}

fn main() -> ExitCode {
    shutdown::install();
    init_logging();
    let cli = Cli::parse();
    scenario::cli::finish(run(&cli), cli.summary_json.as_deref())
}

/// The plant's side of the ports.
struct Io {
    state_pub: Outbox<JointState>,
    state_ev: Wake,
    torque_sub: Sub<TorqueCommand>,
    torque_ev: Wake,
    torque_svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        TorqueCommand,
        (),
    >,
}

struct Sim {
    plant: Plant,
    io: Io,
    epoch: u32,
    k: u64,
    /// Torque held (ZOH) and the state it answered.
    held: Vector2<f64>,
    held_state_seq: Option<u64>,
    /// Tick at which the held torque arrived, and when (CLOCK_MONOTONIC ns).
    held_since: u64,
    held_arrival_ns: u64,
    /// The command stream followed: the publisher's id and its last seq.
    stream: Option<(u128, u64)>,
    /// Another publisher's stream proving itself while in the timeout:
    /// (id, last seq, consecutive good commands).
    candidate: Option<(u128, u64, u32)>,
    limits: PlantSimCfg,
    f: Faults,
    s: PlantSummary,
    e2e: Histogram,
    lateness: Histogram,
    state_stamp: u64,
    /// The graded watchdog on the torque stream, and its latch in periods
    /// (for the age check of `state_seq`).
    command_watch: GapWatch,
    latch_periods: u64,
    period_ns: u64,
    started_ns: u64,
    /// A command was accepted since the last step.
    got_command: bool,
    lockstep: bool,
    spin: bool,
    /// The last command accepted was the commander's final one.
    commander_done: bool,
    /// The world around the arm: changes of the true arm, sensor, actuator,
    /// and the control service through which an operator changes the arm.
    changes: world::Changes,
    sensor: scenario::Sensor,
    actuator: scenario::Actuator,
    control: world::Control,
    events: world::EventsOut,
    /// The tick whose state carries [`FLAG_PLANT_EVENT`].
    event_tick: Option<u64>,
    /// Lockstep hand-over, and the stamp of the last torque answering our state
    /// (its sender began waiting for the next state after it).
    handshake: Waiter,
    torque_stamp: u64,
    /// `--test-nonfinite-at-tick`.
    test_nonfinite_at: Option<u64>,
    /// `--test-publish-true-qdd`.
    test_true_qdd: bool,
}

/// Why the simulation stopped before the end of the run (the summary's
/// `exit` is "error: " and this text).
#[derive(Debug, thiserror::Error)]
enum SimError {
    /// Lockstep: the answer to the current state was rejected; nothing would resend it.
    #[error("lockstep: the torque answering state {state} was rejected ({cause}); nothing would resend it")]
    AnswerRejected { state: u64, cause: &'static str },
    /// Lockstep: no controller published torques within `--peer-timeout`.
    #[error("no controller appeared on the torque service within --peer-timeout")]
    NoController,
    /// Lockstep: the controller stopped answering.
    #[error("no torque answered state {state} within --peer-timeout")]
    NoAnswer { state: u64 },
    /// The integration failed; the plant stopped in order (see the module doc).
    #[error(
        "plant fault: step {tick}: {cause} under torque {tau:?}; the plant kept its last finite \
         state and stopped{}",
        if *.answered { " once the controller had answered it" } else { " (no controller answered the flagged state within the command latch)" }
    )]
    PlantFault {
        tick: u64,
        cause: faults::FaultCause,
        tau: [f64; 2],
        answered: bool,
    },
}

fn run(cli: &Cli) -> anyhow::Result<PlantSummary> {
    cli.common.check()?;
    let mut cfg = cli.common.scenario()?;
    if let Some(n) = cli.substeps {
        cfg.timing.substeps = n;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("--substeps: {e}"))?;
    }
    let ns = Namespace::new(&cli.common.namespace)?;
    // A crashed predecessor (SIGKILL) leaves its node and port resources behind;
    // iceoryx2 would also remove them on node creation, this makes it visible.
    let (removed, failed) = cleanup_dead_nodes();
    if removed + failed > 0 {
        info!("plant-sim: removed the stale resources of {removed} dead iceoryx2 node(s) ({failed} could not be removed)");
    }
    let node = create_node("plant-sim")?;
    // One plant per namespace: a second one would feed the controller a second
    // joint-state stream (and could end the run with its end-of-run flag).
    let _claim = claim_single_instance(&node, &ns, ROLE_PLANT)?;
    let state_svc = state_service(&node, &ns)?;
    let torque_svc = torque_service(&node, &ns)?;
    let io = Io {
        state_pub: Outbox::new(publisher(&state_svc, &ns.service(topic::JOINT_STATE))?),
        state_ev: topic_event(&node, &ns, topic::JOINT_STATE, false)?,
        // Not latest-value: a second publisher (a broken or rogue peer) must not be
        // able to overwrite the controller's command in our queue; every command
        // of a period is checked and the newest good one is held.
        torque_sub: subscriber(&torque_svc, &ns.service(topic::TORQUE), TORQUE_QUEUE)?,
        // A spinning realtime plant polls the torque queue: no listener, so the
        // controller's notify after each torque finds nobody to wake and makes
        // no syscall on either side.
        torque_ev: topic_event(
            &node,
            &ns,
            topic::TORQUE,
            !(cli.common.mode == Mode::Realtime && cli.wait == rt_timing::WaitMode::Spin),
        )?,
        torque_svc,
    };
    let control = world::Control::open(&node, &ns)?;
    let model = ArmModel::new(cfg.plant);
    let plant = Plant::new(
        model,
        Vector2::from(cfg.initial.q),
        Vector2::from(cfg.initial.qd),
        cfg.dt(),
        cfg.timing.substeps,
    );
    let mut sim = Sim {
        plant,
        io,
        epoch: (now_ns() as u32) | 1,
        k: 0,
        held: Vector2::zeros(),
        held_state_seq: None,
        held_since: 0,
        held_arrival_ns: 0,
        stream: None,
        candidate: None,
        limits: cfg.plant_sim,
        f: Faults::new(&cfg.plant_sim, cfg.period_ns()),
        s: PlantSummary {
            mode: cli.common.mode.as_str().into(),
            ..Default::default()
        },
        e2e: Histogram::new(),
        lateness: Histogram::new(),
        state_stamp: 0,
        command_watch: GapWatch::new(
            cfg.plant_sim.command_grace_ms,
            cfg.plant_sim.command_latch_ms,
        ),
        latch_periods: ((cfg.plant_sim.command_latch_ms * 1e6) / cfg.period_ns() as f64).ceil()
            as u64,
        period_ns: cfg.period_ns(),
        started_ns: now_ns(),
        got_command: false,
        lockstep: cli.common.mode == Mode::Lockstep,
        spin: false,
        commander_done: false,
        changes: world::Changes::new(&cfg),
        sensor: scenario::Sensor::new(cfg.sensor, cfg.dt()),
        actuator: scenario::Actuator::new(cfg.actuator),
        control,
        events: world::EventsOut::open(&node, &ns, cfg.plant),
        event_tick: None,
        handshake: cli.common.waiter(),
        torque_stamp: 0,
        test_nonfinite_at: cli.test_nonfinite_at_tick,
        test_true_qdd: cli.test_publish_true_qdd,
    };
    let ticks = cli.common.ticks(&cfg);
    info!(
        "plant-sim: namespace {ns}, {} mode, {} Hz, {} substeps, {}",
        cli.common.mode.as_str(),
        cfg.timing.rate_hz,
        cfg.timing.substeps,
        ticks
            .map(|t| format!("{t} ticks"))
            .unwrap_or("until stopped".into())
    );
    cli.common.rt_options().try_apply()?;
    sim.spin = cli.wait == rt_timing::WaitMode::Spin;
    let exit = match cli.common.mode {
        Mode::Lockstep => sim.lockstep(ticks.unwrap_or(u64::MAX), cli.common.peer_timeout_ns()),
        Mode::Realtime => sim.realtime(ticks, cli.common.start_ns(), cfg.period_ns()),
    };
    // A run whose integration failed ends in error however it ended (the end
    // of its duration or a signal may come first).
    let exit = exit.and_then(|()| sim.fault_error().map_or(Ok(()), Err));
    sim.s.exit = match exit {
        Ok(()) => scenario::Exit::of_signal(shutdown::signal_name()),
        Err(e) => {
            error!("{e}");
            scenario::Exit::Error(e.to_string())
        }
    };
    sim.s.e2e_ns = sim.e2e.summary();
    sim.s.wake_lateness_ns = sim.lateness.summary();
    sim.s.rejected_messages = sim.f.rejected.total();
    sim.s.command_gaps = sim.command_watch.stats;
    info!(
        "plant-sim: {} steps, {} late commands, command gaps: {} bridged ({} past the grace), {} latched, longest {:.1} ms, \
         {} zero-torque steps, {} rejected messages, safe state {}, e2e p50 {} ns ({})",
        sim.s.steps,
        sim.s.late_commands,
        sim.s.command_gaps.bridged,
        sim.s.command_gaps.over_grace,
        sim.s.command_gaps.latched,
        sim.s.command_gaps.max_ns as f64 * 1e-6,
        sim.s.zero_torque_steps,
        sim.s.rejected_messages,
        sim.f.safe.map(SafeCause::as_str).unwrap_or("none"),
        sim.s.e2e_ns.p50,
        sim.s.exit
    );
    sim.s.faults = sim.f.summary_fields();
    let w = &mut sim.s.faults;
    w.insert("plant_events".into(), sim.changes.summary());
    w.insert(
        "plant_events_unlisted".into(),
        serde_json::json!(sim.changes.unlisted),
    );
    w.insert(
        "plant_requests_refused".into(),
        serde_json::json!(sim.changes.refused),
    );
    w.insert("sensor".into(), serde_json::json!(cfg.sensor));
    w.insert("actuator".into(), serde_json::json!(cfg.actuator));
    Ok(sim.s)
}

impl Sim {
    /// The changes of the true arm due at the tick about to be published
    /// (scheduled ones and the operator's), before its state goes out: they
    /// act from the step that starts at this tick.
    fn apply_world(&mut self) {
        let mut p = self.plant.model.p;
        if self.changes.apply_due(self.k, self.plant.dt, &mut p) {
            self.plant.model = ArmModel::new(p);
            self.event_tick = Some(self.k);
        }
    }

    /// Serves the plant control service (at most every few ms, never
    /// blocking). `next_tick`: the tick whose publication applies a change.
    fn poll_control(&mut self, next_tick: u64) {
        let p = self.plant.model.p;
        self.control
            .poll(now_ns(), next_tick, &p, &mut self.changes);
    }

    fn publish_state(&mut self, end: bool) {
        self.apply_world();
        let st = self.sensor.read(self.k, &self.plant.state);
        self.state_stamp = now_ns();
        let mut flags = if end { FLAG_END_OF_RUN } else { 0 };
        if self.event_tick == Some(self.k) {
            flags |= FLAG_PLANT_EVENT;
        }
        if let Some(f) = self.f.plant_fault.as_mut() {
            flags |= FLAG_PLANT_FAULT;
            f.flagged_from.get_or_insert(self.k);
        }
        let msg = JointState {
            seq: self.k,
            stamp_ns: self.state_stamp,
            t: trajectory_time(self.k, self.plant.dt),
            q: st.q.into(),
            qd: st.qd.into(),
            qdd: if self.test_true_qdd {
                self.plant.state.qdd.into()
            } else {
                st.qdd.into()
            },
            flags,
            epoch: self.epoch,
        };
        self.io.state_pub.send(msg);
        // Lockstep hybrid: the controller began waiting once its torque for the
        // previous state was out; while it is certainly still polling, no wake.
        if !(self.lockstep && self.handshake.peer_polling(self.torque_stamp, now_ns())) {
            let _ = self.io.state_ev.notifier.notify();
        }
        // The next state's sample, loaned while the controller computes.
        self.io.state_pub.prepare();
        if self.event_tick == Some(self.k) {
            self.events.publish_new(&self.changes, self.state_stamp);
        }
    }

    /// Drains the torque queue; returns true if a command answering state `k`
    /// is now held. Bad commands are dropped and counted (see [`Reject`]).
    ///
    /// Lockstep: a command of the followed stream (or the first one) that
    /// answers state `k` and is rejected is an error at once, naming the cause:
    /// nothing would ever resend it, and waiting would only end in the peer
    /// timeout.
    fn take_torques(&mut self) -> Result<bool, SimError> {
        while let Ok(Some(sample)) = self.io.torque_sub.receive() {
            let origin = sample.origin().value();
            let c = *sample;
            drop(sample);
            // The clock is read after the sample is in hand: a stall between a
            // read before the drain and the receive would make a command just
            // published look as if it came from the future.
            let now = now_ns();
            match self.check(&c, origin, now) {
                Ok(true) => self.accept(&c, origin, now),
                Ok(false) => {}
                Err(r) => {
                    self.f.rejected.count(r);
                    let ours = self.stream.is_none_or(|(o, _)| o == origin);
                    if self.lockstep && ours && c.state_seq == self.k {
                        return Err(SimError::AnswerRejected {
                            state: self.k,
                            cause: r.as_str(),
                        });
                    }
                }
            }
        }
        Ok(self.held_state_seq == Some(self.k))
    }

    /// Whether command `c` from publisher `origin` may reach the integrator:
    /// Ok(true) take it, Ok(false) hold it back (a new stream still proving
    /// itself), Err(why) drop it.
    fn check(&mut self, c: &TorqueCommand, origin: u128, now: u64) -> Result<bool, Reject> {
        if !c.tau.iter().all(|x| x.is_finite()) {
            return Err(Reject::NonFinite);
        }
        if c.stamp_ns > now + FUTURE_STAMP_SLACK_NS {
            return Err(Reject::FutureStamp);
        }
        if c.state_seq > self.k {
            return Err(Reject::FutureStateSeq);
        }
        if c.state_seq + self.latch_periods < self.k {
            return Err(Reject::StaleStateSeq);
        }
        match self.stream {
            None => Ok(true),
            Some((o, last)) if o == origin => {
                if c.seq > last {
                    Ok(true)
                } else {
                    Err(Reject::SeqNotIncreasing)
                }
            }
            // Another publisher while the followed stream is live: not ours.
            Some(_) if self.f.safe != Some(SafeCause::CommandTimeout) => Err(Reject::OtherStream),
            // The followed stream timed out: a new one takes over once it has
            // sent RESUME_COMMANDS increasing commands in a row.
            Some(_) => {
                let n = match self.candidate {
                    Some((o, last, n)) if o == origin && c.seq > last => n + 1,
                    Some((o, _, _)) if o == origin => return Err(Reject::SeqNotIncreasing),
                    _ => 1,
                };
                self.candidate = Some((origin, c.seq, n));
                Ok(n >= RESUME_COMMANDS)
            }
        }
    }

    fn accept(&mut self, c: &TorqueCommand, origin: u128, now: u64) {
        self.got_command = true;
        self.stream = Some((origin, c.seq));
        self.candidate = None;
        self.f.accepted_commands += 1;
        self.held = Vector2::from(c.tau);
        self.held_state_seq = Some(c.state_seq);
        self.held_since = self.k;
        self.held_arrival_ns = now;
        self.torque_stamp = c.stamp_ns;
        // After the commander's final (zero-torque) command, silence is expected:
        // the missing answers are not late commands.
        self.commander_done = c.flags & FLAG_FINAL_COMMAND != 0;
        if c.state_seq == self.k {
            self.e2e.record(now_ns().saturating_sub(self.state_stamp));
        }
    }

    /// The safe-state torque: zero, or the brake −brake_damping·q̇.
    fn brake(&mut self) -> Vector2<f64> {
        self.s.zero_torque_steps += 1;
        -self.limits.brake_damping * self.plant.state.qd
    }

    /// The torque to hold over the next step: the newest command, also over a
    /// gap in the stream (bridged and counted), or the safe state's once the
    /// gap reaches the latch (until a fresh command arrives), or for good
    /// after a joint limit. `on_time`: this step's wake was not late by a
    /// period or more (a stall of the plant itself is not the commander's).
    fn torque_for_step(&mut self, now: u64, on_time: bool) -> Vector2<f64> {
        let gap = if core::mem::take(&mut self.got_command) {
            self.command_watch.fresh(now)
        } else {
            self.command_watch.stale(now, on_time)
        };
        let fresh = gap != Gap::Latch;
        // Before the first command ever there is no gap to measure: start-up
        // lasts the latch time, then the plant says it has no commander.
        let never = self.held_state_seq.is_none()
            && self.s.steps as f64 * self.period_ns as f64 >= self.command_watch.latch_ns() as f64;
        match self.f.safe {
            Some(SafeCause::JointLimit | SafeCause::PlantFault) => self.brake(),
            Some(SafeCause::CommandTimeout) if fresh && self.held_state_seq.is_some() => {
                self.f.leave(self.k, SafeCause::CommandTimeout);
                info!(
                    "plant-sim: tick {}: a fresh command stream arrived, torque resumed ({} zero-torque steps so far)",
                    self.k, self.s.zero_torque_steps
                );
                self.held
            }
            Some(SafeCause::CommandTimeout) => self.brake(),
            None if fresh && !never => self.held,
            None => {
                let since = if self.held_state_seq.is_some() {
                    self.held_arrival_ns
                } else {
                    self.started_ns
                };
                let periods = self
                    .k
                    .saturating_sub(self.held_since.max(self.k - self.s.steps.min(self.k)));
                self.f.enter(self.k, now, SafeCause::CommandTimeout);
                if self.held_state_seq.is_some() {
                    self.f
                        .detected(self.k, periods, now.saturating_sub(since), now);
                }
                warn!(
                    "plant-sim: tick {}: no fresh torque for {:.1} ms ({periods} periods; latch {} ms): \
                     safe state (torque = -{}·qd) until a fresh command stream arrives",
                    self.k,
                    now.saturating_sub(since) as f64 * 1e-6,
                    self.command_watch.latch_ns() as f64 * 1e-6,
                    self.limits.brake_damping
                );
                self.brake()
            }
        }
    }

    /// Integrates one period under `tau`. After a plant fault nothing is
    /// integrated any more: the state stays the last finite one.
    fn step(&mut self, tau: Vector2<f64>) {
        if self.f.safe != Some(SafeCause::PlantFault) {
            let before = self.plant.state;
            // the test hook makes this step's integration non-finite for real
            let held = if self.test_nonfinite_at == Some(self.k) {
                Vector2::repeat(f64::NAN)
            } else {
                tau
            };
            let failed = match self.plant.step(&held) {
                Err(_) => Some(faults::FaultCause::NonFinite),
                Ok(()) => self
                    .changes
                    .bounds
                    .runaway(&self.plant.model, &before, &self.plant.state, &tau)
                    .map(faults::FaultCause::Runaway),
            };
            match failed {
                None => {}
                Some(cause) => {
                    self.plant.state = before;
                    self.plant_fault(cause, tau);
                }
            }
        }
        self.k += 1;
        self.s.steps += 1;
        if self.f.safe != Some(SafeCause::PlantFault) {
            self.check_limits();
        }
    }

    /// The step of tick `self.k` failed: keep the state, latch the safe
    /// state, log once. The state goes out flagged from the next publication.
    fn plant_fault(&mut self, cause: faults::FaultCause, tau: Vector2<f64>) {
        if let Some(c) = self.f.safe {
            self.f.leave(self.k, c);
        }
        self.f.enter(self.k, now_ns(), SafeCause::PlantFault);
        let st = self.plant.state;
        self.f.plant_fault = Some(faults::PlantFault {
            tick: self.k,
            cause,
            tau: tau.into(),
            q: st.q.into(),
            qd: st.qd.into(),
            forced: self.test_nonfinite_at == Some(self.k),
            flagged_from: None,
            answered: false,
        });
        error!(
            "plant-sim: step {}: {cause} under torque {:?}{}: the plant keeps its last finite state \
             (q = {:?}, qd = {:?}), stops integrating and applies its safe state (plant_fault: torque = -{}·qd); \
             the state is published flagged until the controller has answered it, then the run stops",
            self.k,
            <[f64; 2]>::from(tau),
            if self.test_nonfinite_at == Some(self.k) {
                " (forced by --test-nonfinite-at-tick)"
            } else {
                ""
            },
            <[f64; 2]>::from(st.q),
            <[f64; 2]>::from(st.qd),
            self.limits.brake_damping
        );
    }

    /// After a plant fault: true once a command answering a flagged state
    /// has arrived (the controller has seen it), or the command latch has
    /// passed since the first flagged state without one.
    fn fault_done(&mut self) -> bool {
        let latch = self.latch_periods;
        let (k, held) = (self.k, self.held_state_seq);
        let Some(f) = self.f.plant_fault.as_mut() else {
            return false;
        };
        let Some(from) = f.flagged_from else {
            return false;
        };
        f.answered = held.is_some_and(|s| s >= from);
        f.answered || k >= from + latch
    }

    /// The run's error if the integration failed.
    fn fault_error(&self) -> Option<SimError> {
        self.f.plant_fault.map(|f| SimError::PlantFault {
            tick: f.tick,
            cause: f.cause,
            tau: f.tau,
            answered: f.answered,
        })
    }

    /// Joint position and speed limits, after every step: leaving them latches
    /// the safe state for the rest of the run.
    fn check_limits(&mut self) {
        let st = self.plant.state;
        let l = &self.limits;
        let mut hit = None;
        for j in 0..2 {
            if st.q[j] < l.q_min[j] {
                hit = Some((j, "q", st.q[j], l.q_min[j]));
            } else if st.q[j] > l.q_max[j] {
                hit = Some((j, "q", st.q[j], l.q_max[j]));
            } else if st.qd[j].abs() > l.qd_max[j] {
                hit = Some((j, "qd", st.qd[j], l.qd_max[j]));
            }
        }
        let Some((joint, what, value, limit)) = hit else {
            return;
        };
        self.f.limit_violations += 1;
        if self.f.safe == Some(SafeCause::JointLimit) {
            return;
        }
        if let Some(c) = self.f.safe {
            self.f.leave(self.k, c);
        }
        self.f.enter(self.k, now_ns(), SafeCause::JointLimit);
        self.f.joint_limit = Some(faults::LimitHit {
            tick: self.k,
            joint,
            quantity: what,
            value,
            limit,
        });
        warn!(
            "plant-sim: tick {}: joint {} {what} = {value} beyond its limit {limit}: safe state latched (torque = -{}·qd) for the rest of the run",
            self.k,
            joint + 1,
            self.limits.brake_damping
        );
    }

    fn wait_torque_event(&self, timeout_ns: u64) {
        self.io.torque_ev.wait_until(now_ns() + timeout_ns);
    }

    fn lockstep(&mut self, ticks: u64, peer_timeout_ns: u64) -> Result<(), SimError> {
        // The controller creates its torque publisher only once it holds the first
        // setpoint, so its presence means the whole chain is ready.
        let t0 = now_ns();
        while self.io.torque_svc.dynamic_config().number_of_publishers() == 0 {
            if shutdown::requested() {
                return Ok(());
            }
            if now_ns() - t0 > peer_timeout_ns {
                return Err(SimError::NoController);
            }
            self.wait_torque_event(10_000_000);
        }
        while self.k < ticks {
            self.poll_control(self.k);
            self.publish_state(false);
            // The wait began when the state went out (its stamp).
            let since = self.state_stamp;
            let mut polls = 0u32;
            while !self.take_torques()? {
                let now = now_ns();
                if self.handshake.spinning(since, now) {
                    core::hint::spin_loop();
                    polls = polls.wrapping_add(1);
                    if polls.is_multiple_of(REFRESH_POLLS) {
                        self.io.state_pub.refresh();
                    }
                    continue;
                }
                if shutdown::requested() {
                    return Ok(());
                }
                if now - since > peer_timeout_ns {
                    return Err(SimError::NoAnswer { state: self.k });
                }
                // One more look after the spin ran out (a controller that
                // skipped its notify did so well before now), then block.
                if self.take_torques()? {
                    break;
                }
                self.wait_torque_event(self.handshake.block_slice(100_000_000));
            }
            // A plant fault ends the run here, at a tick boundary, once the
            // controller has answered the flagged state.
            if self.fault_done() {
                return self.fault_error().map_or(Ok(()), Err);
            }
            let tau = if matches!(
                self.f.safe,
                Some(SafeCause::JointLimit | SafeCause::PlantFault)
            ) {
                self.actuator.through(Vector2::zeros());
                self.brake()
            } else {
                self.actuator.through(self.held)
            };
            self.step(tau);
        }
        self.publish_state(true);
        // A sample leaves with its publisher: stay until the commander has
        // taken the end-of-run state and left, or it would wait out its peer
        // timeout for a state that no longer exists (bounded).
        let since = now_ns();
        while self.io.torque_svc.dynamic_config().number_of_publishers() > 0 {
            if shutdown::requested() {
                break;
            }
            if now_ns() - since > END_LINGER_NS {
                warn!(
                    "plant-sim: the controller did not leave within {} s of the end of the run",
                    END_LINGER_NS / 1_000_000_000
                );
                break;
            }
            self.wait_torque_event(5_000_000);
        }
        Ok(())
    }

    fn realtime(
        &mut self,
        ticks: Option<u64>,
        start_ns: u64,
        period_ns: u64,
    ) -> Result<(), SimError> {
        // A plant (re)started after the shared time origin joins the timeline at
        // the next tick instead of bursting through the ticks it missed: tick
        // numbers stay "time since the origin" for every process.
        let now = now_ns();
        if now > start_ns {
            self.k = (now - start_ns) / period_ns + 1;
        }
        // --duration counts from where this plant joined.
        let end_tick = ticks.map(|n| self.k + n);
        sleep_until(start_ns + self.k * period_ns);
        self.publish_state(false);
        loop {
            if shutdown::requested() {
                return Ok(());
            }
            let deadline = start_ns + (self.k + 1) * period_ns;
            // Wait for the answer to state k, blocking on the event until the deadline.
            // Stop waiting a little before the deadline: the wake-up itself is
            // late by the timer slack, and the deadline must hold.
            let margin = if self.spin {
                SPIN_MARGIN_NS
            } else {
                WAIT_MARGIN_NS.min(period_ns / 10)
            };
            let wait_end = deadline.saturating_sub(margin);
            let mut answered = self.take_torques()?;
            let mut polls = 0u32;
            while !answered && now_ns() < wait_end && !shutdown::requested() {
                if self.spin {
                    core::hint::spin_loop();
                    polls = polls.wrapping_add(1);
                    if polls.is_multiple_of(REFRESH_POLLS) {
                        self.io.state_pub.refresh();
                    }
                } else {
                    self.io.torque_ev.wait_until(wait_end);
                }
                answered = self.take_torques()?;
            }
            if !answered && self.held_state_seq.is_some() && !self.commander_done {
                self.s.late_commands += 1;
            }
            // A plant fault ends the run here, at a tick boundary, once the
            // controller has answered the flagged state (or the latch passed).
            if self.fault_done() {
                return self.fault_error().map_or(Ok(()), Err);
            }
            if self.spin {
                // Busy-wait to the deadline, keeping the state port warm.
                while now_ns() < deadline {
                    core::hint::spin_loop();
                    polls = polls.wrapping_add(1);
                    if polls.is_multiple_of(REFRESH_POLLS) {
                        self.io.state_pub.refresh();
                    }
                }
            } else {
                sleep_until(deadline);
            }
            let now = now_ns();
            let late = now.saturating_sub(deadline);
            self.lateness.record(late);
            let tau = self.torque_for_step(now, late < period_ns);
            // the command goes through the drives; the plant's own safe-state
            // torque does not (the delay line still advances)
            let tau = if self.f.safe.is_none() {
                self.actuator.through(tau)
            } else {
                self.actuator.through(Vector2::zeros());
                tau
            };
            self.step(tau);
            let end = end_tick.is_some_and(|n| self.k >= n);
            self.publish_state(end);
            if end {
                return Ok(());
            }
            // off the step: the next tick's publication applies a change
            self.poll_control(self.k + 1);
        }
    }
}

/// Busy-wait polls between two refreshes of the state port (~10 µs; see
/// `Outbox::refresh`).
const REFRESH_POLLS: u32 = 64;

/// Lockstep: how long the plant stays after its end-of-run state for the
/// controller to take it and leave.
const END_LINGER_NS: u64 = 5_000_000_000;

/// The plant's torque queue, commands (drained every period).
const TORQUE_QUEUE: usize = 16;

/// A command stamped later than this after the plant's "now" is from the
/// future (all processes share CLOCK_MONOTONIC): a forged or corrupted stamp.
const FUTURE_STAMP_SLACK_NS: u64 = 100_000;

/// Consecutive increasing commands a new publisher must send, after the
/// followed stream timed out, before the plant follows it.
const RESUME_COMMANDS: u32 = 2;

/// Margin before a deadline at which a blocking wait for the torque gives up
/// (covers the ~50 µs timer slack of SCHED_OTHER; at most a tenth of a period).
const WAIT_MARGIN_NS: u64 = 80_000;
/// Busy-polling has no slack to cover: only the step itself.
const SPIN_MARGIN_NS: u64 = 2_000;

fn trajectory_time(k: u64, dt: f64) -> f64 {
    k as f64 * dt
}
