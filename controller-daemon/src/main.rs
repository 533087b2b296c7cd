//! controller-daemon: a fixed-rate loop that takes the newest joint state and
//! the setpoint for its tick, runs the active control law and publishes the
//! torque and one telemetry record per tick.
//!
//! The daemon owns timing (absolute deadlines on CLOCK_MONOTONIC), I/O and
//! bookkeeping; a law only computes (`control-laws`). Nothing on the tick path
//! allocates, locks, logs or blocks: statistics leave the loop through a
//! bounded channel polled by a reporter thread.

mod control_loop;
mod reporter;
mod setpoints;

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

use clap::Parser;
use rt_timing::shutdown;
use scenario::cli::{init_logging, CommonArgs};
use scenario::{write_json, ControllerSummary};
use tracing::{error, info};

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
}

fn main() -> ExitCode {
    shutdown::install();
    init_logging();
    let cli = Cli::parse();
    match run(&cli) {
        Ok(s) => {
            if let Some(p) = &cli.summary_json {
                if let Err(e) = write_json(p, &s) {
                    error!("cannot write {}: {e}", p.display());
                    return ExitCode::FAILURE;
                }
            }
            if s.exit.starts_with("error") {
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

fn run(cli: &Cli) -> Result<ControllerSummary, String> {
    cli.common.validate()?;
    if !(cli.status_interval.is_finite() && cli.status_interval >= 0.0) {
        return Err(format!(
            "--status-interval {}: must be >= 0",
            cli.status_interval
        ));
    }
    let mut cfg = cli.common.scenario().map_err(|e| e.to_string())?;
    if let Some(p) = cli.phase_offset {
        cfg.controller.phase_offset = p;
        cfg.validate().map_err(|e| format!("--phase-offset: {e}"))?;
    }
    let law_name = cli
        .controller
        .clone()
        .unwrap_or_else(|| cfg.controller.law.clone());
    // Built before anything touches IPC: a bad law or parameter stops us here.
    let law = cfg
        .build_law(&law_name)
        .map_err(|e| format!("--controller {law_name}: {e}"))?;

    let (tx, rx) = crossbeam_channel::bounded(1 << 15);
    let interval =
        (cli.status_interval > 0.0).then(|| Duration::from_secs_f64(cli.status_interval));
    let series = match &cli.series_csv {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).map_err(|e| format!("--series-csv {}: {e}", p.display()))?,
        )),
        None => None,
    };
    let reporter = std::thread::Builder::new()
        .name("reporter".into())
        .spawn(move || reporter::run(rx, interval, series))
        .map_err(|e| format!("cannot start reporter thread: {e}"))?;

    let result = control_loop::run(cli, &cfg, law, tx.clone());
    let _ = tx.try_send(reporter::Report::Done);
    drop(tx);
    let hist = reporter
        .join()
        .map_err(|_| "reporter thread panicked".to_string())?;
    let mut s = result?;
    s.wake_lateness_ns = hist.wake_lateness.summary();
    s.period_ns = hist.period.summary();
    s.compute_ns = hist.compute.summary();
    s.state_age_ns = hist.state_age.summary();
    info!(
        "controller-daemon: {} ticks of {}, I1 {:.3e} I2 {:.3e}, {} deadline misses ({})",
        s.ticks, s.controller, s.i1, s.i2, s.deadline_misses, s.exit
    );
    Ok(s)
}
