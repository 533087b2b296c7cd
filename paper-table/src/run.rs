//! One lockstep run of the three real processes (trajectory-gen,
//! controller-daemon, plant-sim) in its own namespace and folder, started,
//! supervised and stopped by the launcher crate.
//!
//! Every wait is bounded. The children run in their own process group, so a
//! Ctrl-C at the terminal reaches only this tool, which then stops them in
//! order (the launcher's stop: controller first, SIGKILL as the last resort)
//! and removes the namespace's iceoryx2 resources.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use launcher::{BinDir, Event, Mode, Outcome, Pinning, Process, RunOptions, StopSignals};
use scenario::ControllerSummary;

static SIGNALS: OnceLock<StopSignals> = OnceLock::new();

/// Installs the SIGINT/SIGTERM handler (the launcher's: it records the
/// signal and wakes every run's supervision).
pub fn install_signal_handlers() -> Result<()> {
    let s = launcher::signals::install().context("install the signal handlers")?;
    let _ = SIGNALS.set(s);
    Ok(())
}

/// True once SIGINT or SIGTERM came: every run stops its children and returns.
pub fn stopped() -> bool {
    SIGNALS.get().is_some_and(|s| s.requested().is_some())
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub law: String,
    pub horizon: f64,
    pub namespace: String,
    /// Logs and the three summaries go here.
    pub dir: PathBuf,
    /// The daemon's per-tick CSV (t,e1,e2,tau1,tau2,law).
    pub series_csv: PathBuf,
    pub bin_dir: PathBuf,
    pub config: Option<PathBuf>,
    pub traj_sine: Option<String>,
    /// Longest the whole run may take before it is stopped.
    pub timeout: Duration,
    /// Record the run into this MCAP file (`--record-dir`).
    pub record: Option<PathBuf>,
    /// Let the launcher place the three (only when runs go one at a time).
    pub pin: bool,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub summary: ControllerSummary,
    pub wall: Duration,
}

/// Checks that the binaries a run needs are in `bin_dir`.
pub fn check_binaries(bin_dir: &Path) -> Result<()> {
    BinDir::new(bin_dir)?;
    Ok(())
}

fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs one law for one horizon; returns the controller's summary.
pub fn run_one(spec: &RunSpec) -> Result<RunOutcome> {
    let started = Instant::now();
    let mut b = launcher::SystemBuilder::new(spec.namespace.clone())
        .mode(Mode::Lockstep)
        .duration(spec.horizon)
        .controller(spec.law.clone())
        .bin_dir(BinDir::unchecked(&spec.bin_dir))
        .out_dir(&spec.dir)
        .stdout(launcher::Stdout::Log)
        // One run at a time: the launcher's placement (plant and controller
        // on CPUs of their own for the hybrid hand-over). Several side by
        // side (--jobs): it would put them all on the same two CPUs.
        .pinning(if spec.pin {
            Pinning::Auto
        } else {
            Pinning::Off
        })
        .args(
            Process::Controller,
            [
                "--status-interval".into(),
                "0".into(),
                "--series-csv".into(),
                spec.series_csv.clone().into_os_string(),
            ],
        );
    if let Some(c) = &spec.config {
        b = b.config(c);
    }
    if let Some(s) = &spec.traj_sine {
        b = b.trajectory(["--traj-sine", s.as_str()]);
    }
    if let Some(r) = &spec.record {
        if let Some(d) = r.parent() {
            std::fs::create_dir_all(d).with_context(|| format!("--record-dir {}", d.display()))?;
        }
        b = b.record(r);
    }
    let mut sys = b
        .spawn()
        .with_context(|| format!("start the run of {} (T = {})", spec.law, spec.horizon))?;
    if let Some(s) = SIGNALS.get() {
        sys.watch_signals(*s);
    }
    let opts = RunOptions {
        deadline: Some(started + spec.timeout),
        ..RunOptions::default()
    };
    let outcome = sys.run(&opts, &mut |_: &Event, _| {});
    // Whatever happened, leave nothing of this namespace behind.
    let cleanup = sys.cleanup();
    let failed = match outcome {
        Outcome::Interrupted(_) => bail!("interrupted"),
        Outcome::TimedOut => bail!(
            "timed out after {:?} (raise --timeout); logs in {}",
            spec.timeout,
            spec.dir.display()
        ),
        Outcome::Failed(p) => Some(format!(
            "{p} exited with status {}",
            sys.exit(p).map_or("?".into(), |e| e.code().to_string())
        )),
        Outcome::Finished => Process::ALL.into_iter().find_map(|p| {
            let e = sys.exit(p)?;
            (!e.success()).then(|| format!("{p} exited with status {}", e.code()))
        }),
    };
    cleanup.with_context(|| format!("cleanup of namespace {}", spec.namespace))?;
    let path = sys.summary_path(Process::Controller);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(_) => {
            // A law that fails still writes its summary (exit = "error: ...");
            // no summary at all means the system itself did not run.
            let log = sys.log_path(Process::Controller);
            bail!(
                "{}; no controller summary; last lines of {}:\n{}",
                failed.unwrap_or_else(|| "no process failed".into()),
                log.display(),
                tail(&log, 5)
            );
        }
    };
    let summary: ControllerSummary =
        serde_json::from_str(&text).with_context(|| format!("parse {}", path.display()))?;
    Ok(RunOutcome {
        summary,
        wall: started.elapsed(),
    })
}
