//! controller-daemon: a fixed-rate loop that takes the newest joint state and
//! the setpoint for its tick, runs the active control law and publishes the
//! torque and one telemetry record per tick.
//!
//! The daemon owns timing (absolute deadlines on CLOCK_MONOTONIC), I/O and
//! bookkeeping; a law only computes (`control-laws`). Nothing on the tick path
//! allocates, locks, logs or blocks: statistics leave the loop through a
//! bounded channel polled by a reporter thread.

mod alloc_count;
mod control_loop;
mod external;
mod follow;
mod schedule;
mod supervisor;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use rt_timing::shutdown;
use scenario::cli::{init_logging, CommonArgs};
use scenario::ControllerSummary;
use tracing::info;

fn laws_help() -> String {
    let mut s = String::from("Control laws (--controller NAME):\n");
    for l in control_laws::REGISTRY {
        s.push_str(&format!("  {:<20} {}\n", l.name, l.summary));
        let defaults = (l.defaults)();
        for (k, doc) in l.param_docs {
            let d = defaults.get(*k).map(|v| v.to_string()).unwrap_or_default();
            s.push_str(&format!("      {k} = {d}  ({doc})\n"));
        }
    }
    s.push_str(
        "\nLaw parameters go in [laws.<name>] of the scenario file; shared gains in [gains].",
    );
    s
}

#[derive(Debug, Parser)]
#[command(
    name = "controller-daemon",
    version,
    about = "Fixed-rate controller daemon: joint states + setpoints in, torques out, over iceoryx2",
    after_help = laws_help()
)]
pub struct Cli {
    #[command(flatten)]
    pub common: CommonArgs,
    /// Control law to run (default: controller.law of the scenario).
    #[arg(long, value_name = "NAME")]
    pub controller: Option<String>,
    /// Realtime: wake this fraction of a period after the plant's state is due
    /// (overrides controller.phase_offset).
    #[arg(long, value_name = "FRACTION")]
    pub phase_offset: Option<f64>,
    /// What starts a tick: the daemon's own clock (absolute deadlines,
    /// phase-aligned to the plant), or each new joint state.
    #[arg(long, value_enum, default_value = "clock")]
    pub trigger: Trigger,
    /// How the loop waits for its deadline: sleep, spin or hybrid.
    #[arg(long, default_value = "sleep", value_name = "MODE")]
    pub wait: rt_timing::WaitMode,
    /// Hybrid wait: sleep until this many µs before the deadline, then spin.
    #[arg(long, default_value_t = 80, value_name = "US")]
    pub hybrid_margin_us: u64,
    /// Print a status line this often (s); 0 = never.
    #[arg(long, default_value_t = 1.0, value_name = "S")]
    pub status_interval: f64,
    /// Write the run summary here (JSON).
    #[arg(long, value_name = "PATH")]
    pub summary_json: Option<PathBuf>,
    /// Write every tick's t, e1, e2, tau1, tau2 here (CSV, written off the control thread).
    #[arg(long, value_name = "PATH")]
    pub series_csv: Option<PathBuf>,
    /// Scheduled swap at simulated time T (s): "T:LAW" or "T:LAW:key=value,key=value".
    /// Repeatable; applied at exactly that tick, so lockstep runs stay deterministic.
    #[arg(long = "swap-at", value_name = "T:LAW[:OVERRIDES]")]
    pub swap_at: Vec<String>,
    /// Operator commands to re-apply, each at its tick (JSON,
    /// `scenario::commands::CommandsFile`): what `armctl replay` writes from
    /// a recording's swaps, sets and resets.
    #[arg(long, value_name = "PATH")]
    pub commands_file: Option<PathBuf>,
    /// Blend the old and new torque linearly over this many ticks at every swap
    /// (0 = switch at the tick boundary).
    #[arg(long, default_value_t = 0, value_name = "TICKS")]
    pub blend_ticks: u32,
    /// Test hook: capacity of the loop's report channel (default 32768).
    #[arg(long, hide = true, default_value_t = 1 << 15)]
    pub test_report_capacity: usize,
    /// Test hook: the supervisor sleeps this long more per round, so that the
    /// loop's records overflow the channel (dropped records).
    #[arg(long, hide = true, default_value_t = 0)]
    pub test_supervisor_stall_ms: u64,
    /// Test hook: after this many seconds the supervisor thread blocks for
    /// good (as it would on a read that never returns), so that the tests see
    /// the run end, stop and summarise without it.
    #[arg(long, hide = true, value_name = "S")]
    pub test_supervisor_wedge_after_s: Option<f64>,
}

/// How long the end of a run waits for the supervisor thread (its last
/// round, the replies to waiting requests, the series CSV) before the
/// summary is written without its figures.
const SUPERVISOR_STOP_GRACE: Duration = Duration::from_secs(2);

/// Waits at most `grace` for the thread to end; `None` if it did not.
fn join_within<T>(
    h: std::thread::JoinHandle<T>,
    grace: Duration,
) -> Option<std::thread::Result<T>> {
    let until = std::time::Instant::now() + grace;
    while !h.is_finished() {
        if std::time::Instant::now() >= until {
            return None;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    Some(h.join())
}

#[global_allocator]
static ALLOCATOR: alloc_count::Counting = alloc_count::Counting;

/// What starts a tick in realtime mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Trigger {
    Clock,
    State,
}

fn main() -> ExitCode {
    shutdown::install();
    init_logging();
    let cli = Cli::parse();
    scenario::cli::finish(run(&cli), cli.summary_json.as_deref())
}

fn run(cli: &Cli) -> anyhow::Result<ControllerSummary> {
    cli.common.check()?;
    if !(cli.status_interval.is_finite() && cli.status_interval >= 0.0) {
        anyhow::bail!("--status-interval {}: must be >= 0", cli.status_interval);
    }
    let mut cfg = cli.common.scenario()?;
    if let Some(p) = cli.phase_offset {
        cfg.controller.phase_offset = p;
        cfg.validate()
            .map_err(|e| anyhow::anyhow!("--phase-offset: {e}"))?;
    }
    let law_name = cli
        .controller
        .clone()
        .unwrap_or_else(|| cfg.controller.law.clone());
    let namespace = ipc_types::Namespace::new(&cli.common.namespace)?;
    // Built before the loop and the control service: a bad law or parameter
    // stops us here (`external` also needs its law process to be serving).
    let law = external::build_law(&cfg, &namespace, &law_name, &cfg.law_params(&law_name))
        .map_err(|e| anyhow::anyhow!("--controller {law_name}: {e}"))?;

    // Scheduled swaps (and a replay's commands) are built now, before the
    // loop starts, and queued in the order the loop takes them.
    let commands = match &cli.commands_file {
        Some(p) => scenario::commands::CommandsFile::load(p)?.commands,
        None => Vec::new(),
    };
    let (scheduled, scheduled_params) = schedule::build(
        &cfg,
        &namespace,
        &law_name,
        cli.blend_ticks,
        &cli.swap_at,
        &commands,
    )?;
    // Room for every scheduled command and for the requests behind them.
    let (cmd_tx, cmd_rx) = crossbeam_channel::bounded(64 + commands.len());
    let next_id = scheduled.len() as u64;
    for cmd in scheduled {
        cmd_tx
            .try_send(cmd)
            .map_err(|_| anyhow::anyhow!("too many --swap-at (at most 64)"))?;
    }

    let (tx, rx) = crossbeam_channel::bounded(cli.test_report_capacity.max(4));
    let interval =
        (cli.status_interval > 0.0).then(|| Duration::from_secs_f64(cli.status_interval));
    let series = match &cli.series_csv {
        Some(p) => Some(
            scenario::output::CheckedWriter::create(p)
                .map_err(|e| anyhow::anyhow!("--series-csv {e}"))?,
        ),
        None => None,
    };
    let (ready_tx, ready_rx) = std::sync::mpsc::channel();
    let sup = supervisor::Supervisor {
        cfg: cfg.clone(),
        rx,
        cmd_tx,
        namespace: namespace.clone(),
        status_interval: interval,
        series,
        default_blend_ticks: cli.blend_ticks,
        test_stall: Duration::from_millis(cli.test_supervisor_stall_ms),
        test_wedge_after: cli
            .test_supervisor_wedge_after_s
            .map(Duration::from_secs_f64),
        next_id,
        scheduled_params,
        law: law_name.clone(),
        ready: ready_tx,
    };
    let supervisor = std::thread::Builder::new()
        .name("supervisor".into())
        .spawn(move || sup.run())
        .map_err(|e| anyhow::anyhow!("cannot start supervisor thread: {e}"))?;
    // Nothing starts half-way: the control service must be ours before the loop runs.
    match ready_rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(())) => {}
        Ok(Err(e)) => {
            let _ = supervisor.join();
            anyhow::bail!(e);
        }
        Err(_) => anyhow::bail!("the supervisor thread did not start within 10 s"),
    }

    let fallback = match cfg.safety.fallback.as_str() {
        "hold" => None,
        name => Some(
            cfg.build_law(name)
                .map_err(|e| anyhow::anyhow!("safety.fallback = {name}: {e}"))?,
        ),
    };
    let result = control_loop::run(cli, &cfg, law, fallback, tx.clone(), cmd_rx);
    // The control thread has made its stop; a supervisor that does not take
    // the news (wedged, or slow past the grace) costs the summary its
    // figures, never the stop or the summary itself.
    let _ = tx.send_timeout(supervisor::Report::Done, SUPERVISOR_STOP_GRACE);
    drop(tx);
    let mut s = result?;
    let stats = match join_within(supervisor, SUPERVISOR_STOP_GRACE) {
        Some(Ok(stats)) => stats,
        Some(Err(_)) => {
            s.unresponsive_threads.push("supervisor".into());
            s.exit = scenario::Exit::Error("the supervisor thread panicked".into());
            return Ok(s);
        }
        None => {
            tracing::error!(
                "the supervisor thread did not answer within {} s after the run; \
                 the summary has no timing figures, swaps or requests from it",
                SUPERVISOR_STOP_GRACE.as_secs_f64()
            );
            s.unresponsive_threads.push("supervisor".into());
            s.exit = scenario::Exit::Error(format!(
                "the supervisor thread did not answer within {} s after the run",
                SUPERVISOR_STOP_GRACE.as_secs_f64()
            ));
            return Ok(s);
        }
    };
    s.wake_lateness_ns = stats.wake_lateness.summary();
    s.period_ns = stats.period.summary();
    s.compute_ns = stats.compute.summary();
    s.state_age_ns = stats.state_age.summary();
    s.tick_work_ns = stats.work.summary();
    s.swap_tick_work_ns = stats.swap_work.summary();
    s.swaps = stats
        .swaps
        .iter()
        .map(|w| scenario::SwapEntry {
            tick: w.tick,
            from: w.from.clone(),
            to: w.to.clone(),
            torque_step: w.torque_step,
        })
        .collect();
    s.rejected_requests = stats.rejected_requests;
    s.control_wakeups = stats.control_wakeups;
    // The loop's failures (torque) and the supervisor's (telemetry).
    s.publish_failures += stats.publish_failures;
    s.outputs_failed = stats.outputs_failed.clone();
    s.rejected_requests_by_cause = stats
        .rejected_requests_by_cause
        .iter()
        .map(|(k, v)| (k.to_string(), *v))
        .collect();
    s.takeovers = stats.takeovers.clone();
    if stats.final_safe_state.is_some() {
        s.safe_state = stats.final_safe_state.map(str::to_string);
    }
    s.safe_states = stats
        .safe_states
        .iter()
        .map(|(t, c)| scenario::SafeStateEntry {
            tick: *t,
            cause: c.to_string(),
        })
        .collect();
    s.alarms = stats
        .alarms
        .iter()
        .map(|a| scenario::AlarmEntry {
            tick: a.tick,
            law: a.law.clone(),
            fault: a.fault.clone(),
            fallback: a.fallback.clone(),
        })
        .collect();
    info!(
        "controller-daemon: {} ticks of {}, I1 {:.3e} I2 {:.3e}, {} deadline misses ({})",
        s.ticks, s.controller, s.i1, s.i2, s.deadline_misses, s.exit
    );
    Ok(s)
}
