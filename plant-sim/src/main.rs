//! plant-sim: the physical world. Integrates the true arm with classical RK4 at
//! `timing.substeps` substeps per period, holds the latest torque (zero-order
//! hold) and publishes joint states.
//!
//! - realtime: runs on its own absolute deadlines; after publishing state k it
//!   waits (blocking on the torque event, never spinning) until the next
//!   deadline for the torque answering k, and measures that end-to-end latency.
//!   A torque that has not arrived is counted late; with no fresh torque for
//!   `plant_sim.command_timeout_periods` it applies zero torque.
//! - lockstep: waits for the torque answering state k before stepping.

use std::path::PathBuf;
use std::process::ExitCode;

use arm_model::{ArmModel, Plant};
use clap::Parser;
use iceoryx2::prelude::PortFactory;
use ipc_types::*;
use nalgebra::Vector2;
use rt_timing::{now_ns, shutdown, sleep_until, Histogram};
use scenario::cli::{init_logging, CommonArgs, Mode};
use scenario::{write_json, PlantSummary};
use tracing::{error, info};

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
}

fn main() -> ExitCode {
    shutdown::install();
    init_logging();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(summary) => {
            if let Some(p) = &cli.summary_json {
                if let Err(e) = write_json(p, &summary) {
                    error!("cannot write {}: {e}", p.display());
                    return ExitCode::FAILURE;
                }
            }
            if summary.exit.starts_with("error") {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        // A stop request during start-up interrupts iceoryx2's service creation:
        // that is a clean stop, not a failure.
        Err(_) if shutdown::requested() => {
            info!(
                "stopped during start-up ({})",
                shutdown::signal_name().unwrap_or("signal")
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            error!("{e}");
            ExitCode::FAILURE
        }
    }
}

/// The plant's side of the ports.
struct Io {
    state_pub: Pub<JointState>,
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
    /// Tick at which the held torque arrived.
    held_since: u64,
    last_cmd_seq: Option<u64>,
    s: PlantSummary,
    e2e: Histogram,
    lateness: Histogram,
    state_stamp: u64,
    timeout_periods: u64,
    spin: bool,
}

fn run(cli: &Cli) -> Result<PlantSummary, String> {
    cli.common.validate()?;
    let mut cfg = cli.common.scenario().map_err(|e| e.to_string())?;
    if let Some(n) = cli.substeps {
        cfg.timing.substeps = n;
        cfg.validate().map_err(|e| format!("--substeps: {e}"))?;
    }
    let ns = Namespace::new(&cli.common.namespace).map_err(|e| e.to_string())?;
    let node = create_node("plant-sim").map_err(|e| e.to_string())?;
    let state_svc = state_service(&node, &ns).map_err(|e| e.to_string())?;
    let torque_svc = torque_service(&node, &ns).map_err(|e| e.to_string())?;
    let io = Io {
        state_pub: publisher(&state_svc, &ns.service(topic::JOINT_STATE))
            .map_err(|e| e.to_string())?,
        state_ev: topic_event(&node, &ns, topic::JOINT_STATE, false).map_err(|e| e.to_string())?,
        torque_sub: subscriber(&torque_svc, &ns.service(topic::TORQUE), 1)
            .map_err(|e| e.to_string())?,
        torque_ev: topic_event(&node, &ns, topic::TORQUE, true).map_err(|e| e.to_string())?,
        torque_svc,
    };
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
        last_cmd_seq: None,
        s: PlantSummary {
            mode: cli.common.mode.as_str().into(),
            ..Default::default()
        },
        e2e: Histogram::new(),
        lateness: Histogram::new(),
        state_stamp: 0,
        timeout_periods: cfg.plant_sim.command_timeout_periods as u64,
        spin: false,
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
    cli.common.rt_options().apply()?;
    sim.spin = cli.wait == rt_timing::WaitMode::Spin;
    let exit = match cli.common.mode {
        Mode::Lockstep => sim.lockstep(ticks.unwrap_or(u64::MAX), cli.common.peer_timeout_ns()),
        Mode::Realtime => sim.realtime(ticks, cli.common.start_ns(), cfg.period_ns()),
    };
    sim.s.exit = match exit {
        Ok(()) => shutdown::signal_name().unwrap_or("completed").to_string(),
        Err(e) => {
            error!("{e}");
            format!("error: {e}")
        }
    };
    sim.s.e2e_ns = sim.e2e.summary();
    sim.s.wake_lateness_ns = sim.lateness.summary();
    info!(
        "plant-sim: {} steps, {} late commands, {} zero-torque steps, e2e p50 {} ns ({})",
        sim.s.steps, sim.s.late_commands, sim.s.zero_torque_steps, sim.s.e2e_ns.p50, sim.s.exit
    );
    Ok(sim.s)
}

impl Sim {
    fn publish_state(&mut self, end: bool) {
        let st = self.plant.state;
        self.state_stamp = now_ns();
        let msg = JointState {
            seq: self.k,
            stamp_ns: self.state_stamp,
            t: trajectory_time(self.k, self.plant.dt),
            q: st.q.into(),
            qd: st.qd.into(),
            qdd: st.qdd.into(),
            flags: if end { FLAG_END_OF_RUN } else { 0 },
            epoch: self.epoch,
        };
        send(&self.io.state_pub, msg);
        let _ = self.io.state_ev.notifier.notify();
    }

    /// Drains the torque queue; returns true if a command answering state `k`
    /// is now held. Non-finite or out-of-order commands are dropped and counted.
    fn take_torques(&mut self) -> bool {
        while let Ok(Some(sample)) = self.io.torque_sub.receive() {
            let c = *sample;
            let finite = c.tau.iter().all(|x| x.is_finite());
            let in_order = self.last_cmd_seq.is_none_or(|s| c.seq > s) && c.state_seq <= self.k;
            if !(finite && in_order) {
                self.s.rejected_messages += 1;
                continue;
            }
            self.last_cmd_seq = Some(c.seq);
            self.held = Vector2::from(c.tau);
            self.held_state_seq = Some(c.state_seq);
            self.held_since = self.k;
            if c.state_seq == self.k {
                self.e2e.record(now_ns().saturating_sub(self.state_stamp));
            }
        }
        self.held_state_seq == Some(self.k)
    }

    /// The torque to hold over the next step: the newest command, or zero once
    /// no fresh one has arrived for the timeout.
    fn torque_for_step(&mut self) -> Vector2<f64> {
        match self.held_state_seq {
            Some(_) if self.k - self.held_since < self.timeout_periods => self.held,
            _ => {
                self.s.zero_torque_steps += 1;
                Vector2::zeros()
            }
        }
    }

    fn step(&mut self, tau: Vector2<f64>) -> Result<(), String> {
        self.plant
            .step(&tau)
            .map_err(|e| format!("step {}: {e} under torque {tau:?}", self.k))?;
        self.k += 1;
        self.s.steps += 1;
        Ok(())
    }

    fn wait_torque_event(&self, timeout_ns: u64) {
        self.io.torque_ev.wait_until(now_ns() + timeout_ns);
    }

    fn lockstep(&mut self, ticks: u64, peer_timeout_ns: u64) -> Result<(), String> {
        // The controller creates its torque publisher only once it holds the first
        // setpoint, so its presence means the whole chain is ready.
        let t0 = now_ns();
        while self.io.torque_svc.dynamic_config().number_of_publishers() == 0 {
            if shutdown::requested() {
                return Ok(());
            }
            if now_ns() - t0 > peer_timeout_ns {
                return Err(
                    "no controller appeared on the torque service within --peer-timeout".into(),
                );
            }
            self.wait_torque_event(10_000_000);
        }
        while self.k < ticks {
            self.publish_state(false);
            let since = now_ns();
            while !self.take_torques() {
                if shutdown::requested() {
                    return Ok(());
                }
                if now_ns() - since > peer_timeout_ns {
                    return Err(format!(
                        "no torque answered state {} within --peer-timeout",
                        self.k
                    ));
                }
                self.wait_torque_event(100_000_000);
            }
            let tau = self.held;
            self.step(tau)?;
        }
        self.publish_state(true);
        Ok(())
    }

    fn realtime(
        &mut self,
        ticks: Option<u64>,
        start_ns: u64,
        period_ns: u64,
    ) -> Result<(), String> {
        // A plant (re)started after the shared time origin joins the timeline at
        // the next tick instead of bursting through the ticks it missed: tick
        // numbers stay "time since the origin" for every process.
        let now = now_ns();
        if now > start_ns {
            self.k = (now - start_ns) / period_ns + 1;
        }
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
            let mut answered = self.take_torques();
            while !answered && now_ns() < wait_end && !shutdown::requested() {
                if self.spin {
                    core::hint::spin_loop();
                } else {
                    self.io.torque_ev.wait_until(wait_end);
                }
                answered = self.take_torques();
            }
            if !answered && self.held_state_seq.is_some() {
                self.s.late_commands += 1;
            }
            if self.spin {
                rt_timing::wait_until(deadline, rt_timing::WaitMode::Spin, 0);
            } else {
                sleep_until(deadline);
            }
            self.lateness.record(now_ns().saturating_sub(deadline));
            let tau = self.torque_for_step();
            self.step(tau)?;
            let end = ticks.is_some_and(|n| self.k >= n);
            self.publish_state(end);
            if end {
                return Ok(());
            }
        }
    }
}

/// Margin before a deadline at which a blocking wait for the torque gives up
/// (covers the ~50 µs timer slack of SCHED_OTHER; at most a tenth of a period).
const WAIT_MARGIN_NS: u64 = 80_000;
/// Busy-polling has no slack to cover: only the step itself.
const SPIN_MARGIN_NS: u64 = 2_000;

fn trajectory_time(k: u64, dt: f64) -> f64 {
    k as f64 * dt
}
