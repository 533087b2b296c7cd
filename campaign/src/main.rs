//! `campaign`: laws × scenarios × seeds, each run in lockstep through the
//! three real processes (trajectory-gen, controller-daemon, plant-sim),
//! started and stopped by the launcher crate, `--jobs` systems at a time.
//!
//! Per run it keeps I1, I2 (eqs 45-46), the residuals, max |e|, RMS τ, the
//! alarms (and the first fallback tick), and after a plant event the
//! re-convergence time: the time from the event until |e| (the larger joint
//! error) is for good back within twice its band before the event (its
//! largest value over the `band_window_s` before it). Per scenario it ranks
//! the laws by the median of I1 + I2 over the seeds, with the worst seed
//! beside it. Writes table.md (also printed), results.json, runs.csv,
//! ranking.csv and plots/<scenario>.png.

mod campaign_file;
mod metrics;
mod plot;
mod targets;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{mpsc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Parser;
use launcher::{BinDir, Event, Mode, Outcome, Pinning, Process, RunOptions, StopSignals};

use campaign_file::{Campaign, SeedUse};
use metrics::{Aggregate, RunResult};

#[derive(Debug, Parser)]
#[command(
    name = "campaign",
    version,
    about = "Runs laws x scenarios x seeds in lockstep through the three processes and ranks the laws per scenario",
    after_help = "Normally started by scripts/campaign.sh, which builds the binaries first."
)]
struct Cli {
    /// The campaign file (default: campaign/default.toml of the source tree).
    #[arg(long, value_name = "PATH")]
    file: Option<PathBuf>,
    /// Only these laws (comma-separated; default: the file's).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    laws: Vec<String>,
    /// Only these scenarios (comma-separated names of the file's).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    scenarios: Vec<String>,
    /// At most this many seeds per scenario (the first ones).
    #[arg(long, value_name = "N")]
    max_seeds: Option<usize>,
    /// Simulated seconds per run (default: the file's).
    #[arg(long, value_name = "S")]
    duration: Option<f64>,
    /// Output folder: table.md, results.json, runs.csv, ranking.csv, plots/, runs/ (logs).
    #[arg(long, default_value = "campaign-out", value_name = "DIR")]
    out_dir: PathBuf,
    /// Also write results.json here.
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Systems (three processes each) run at the same time.
    #[arg(long, default_value_t = 2, value_name = "N")]
    jobs: usize,
    /// Folder of trajectory-gen, controller-daemon, plant-sim (default: this executable's).
    #[arg(long, value_name = "DIR")]
    bin_dir: Option<PathBuf>,
    /// Keep every run's series CSV (they are deleted once measured).
    #[arg(long)]
    keep_series: bool,
    /// Skip the PNG plots.
    #[arg(long)]
    no_plots: bool,
}

static SIGNALS: OnceLock<StopSignals> = OnceLock::new();

fn stopped() -> bool {
    SIGNALS.get().is_some_and(|s| s.requested().is_some())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match run(cli) {
        Ok(true) => ExitCode::SUCCESS,
        Ok(false) => ExitCode::from(1),
        Err(e) => {
            eprintln!("campaign: {e:#}");
            ExitCode::from(2)
        }
    }
}

/// One run to make.
#[derive(Debug, Clone)]
struct Job {
    id: usize,
    scenario: usize,
    law: String,
    seed: u64,
}

fn default_file() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("default.toml")
}

fn run(cli: Cli) -> Result<bool> {
    let s = launcher::signals::install().context("install the signal handlers")?;
    let _ = SIGNALS.set(s);
    let file = cli.file.clone().unwrap_or_else(default_file);
    let mut c = Campaign::load(&file)?;
    c.restrict(&cli.laws, &cli.scenarios, cli.max_seeds)?;
    if let Some(d) = cli.duration {
        c.duration = d;
    }
    c.check()?;
    let bin_dir = match &cli.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("executable folder")?
            .to_path_buf(),
    };
    BinDir::new(&bin_dir)?;
    std::fs::create_dir_all(cli.out_dir.join("runs"))
        .with_context(|| format!("create {}", cli.out_dir.display()))?;
    let mut jobs = VecDeque::new();
    for (si, sc) in c.scenarios.iter().enumerate() {
        for law in &c.laws {
            for &seed in &sc.seeds {
                jobs.push_back(Job {
                    id: jobs.len(),
                    scenario: si,
                    law: law.clone(),
                    seed,
                });
            }
        }
    }
    let total = jobs.len();
    eprintln!(
        "campaign: {} laws x {} scenarios, {total} runs of {} s, {} at a time; out: {}",
        c.laws.len(),
        c.scenarios.len(),
        c.duration,
        cli.jobs.max(1),
        cli.out_dir.display()
    );
    let started = Instant::now();
    let queue = Mutex::new(jobs);
    let (tx, rx) = mpsc::channel::<RunResult>();
    let mut results: Vec<RunResult> = Vec::with_capacity(total);
    std::thread::scope(|scope| {
        for _ in 0..cli.jobs.max(1) {
            let tx = tx.clone();
            let (queue, c, cli, bin_dir) = (&queue, &c, &cli, &bin_dir);
            scope.spawn(move || loop {
                if stopped() {
                    return;
                }
                let Some(job) = queue.lock().unwrap().pop_front() else {
                    return;
                };
                let r = run_job(&job, c, cli, bin_dir);
                if tx.send(r).is_err() {
                    return;
                }
            });
        }
        drop(tx);
        for r in rx {
            eprintln!(
                "[{:>3}/{total}] {:<14} {:<18} seed {:>3}: {}",
                results.len() + 1,
                r.scenario,
                r.law,
                r.seed,
                r.line()
            );
            results.push(r);
        }
    });
    let wall = started.elapsed();
    if stopped() {
        bail!(
            "interrupted after {} of {total} runs; partial runs in {}",
            results.len(),
            cli.out_dir.display()
        );
    }
    results.sort_by_key(|r| r.id);
    let aggs = metrics::aggregate(&c, &results);
    let mut table = metrics::table_md(&c, &aggs, &results, wall, cli.jobs.max(1));
    for sc in c.scenarios.iter().filter(|s| s.targets) {
        let runs: Vec<&metrics::RunResult> =
            results.iter().filter(|r| r.scenario == sc.name).collect();
        table.push_str(&targets::section(&sc.name, &targets::check(&runs)));
    }
    print!("{table}");
    std::fs::write(cli.out_dir.join("table.md"), &table)?;
    std::fs::write(cli.out_dir.join("runs.csv"), metrics::runs_csv(&results))?;
    std::fs::write(cli.out_dir.join("ranking.csv"), metrics::ranking_csv(&aggs))?;
    let json = serde_json::json!({
        "campaign": file.display().to_string(),
        "duration_s": c.duration,
        "jobs": cli.jobs.max(1),
        "wall_s": wall.as_secs_f64(),
        "scenarios": c.scenarios,
        "laws": c.laws,
        "ranking": aggs,
        "runs": results,
    });
    let text = serde_json::to_string_pretty(&json)? + "\n";
    std::fs::write(cli.out_dir.join("results.json"), &text)?;
    if let Some(p) = &cli.json {
        std::fs::write(p, &text).with_context(|| format!("write {}", p.display()))?;
    }
    if !cli.no_plots {
        let dir = cli.out_dir.join("plots");
        std::fs::create_dir_all(&dir)?;
        for sc in &c.scenarios {
            let rows: Vec<&Aggregate> = aggs.iter().filter(|a| a.scenario == sc.name).collect();
            let path = dir.join(format!("{}.png", plot::file_name(&sc.name)));
            if let Err(e) = plot::ranking_png(&path, &sc.name, &sc.about, &rows) {
                eprintln!("campaign: plot {}: {e:#}", path.display());
            }
        }
    }
    let failed = results.iter().filter(|r| r.error.is_some()).count();
    eprintln!(
        "campaign: {total} runs in {:.1} s wall ({failed} failed); {}",
        wall.as_secs_f64(),
        cli.out_dir.display()
    );
    Ok(failed == 0)
}

/// Runs one job; a failure is a result with its error, never a panic.
fn run_job(job: &Job, c: &Campaign, cli: &Cli, bin_dir: &Path) -> RunResult {
    let sc = &c.scenarios[job.scenario];
    let mut r = RunResult::new(job.id, &sc.name, &job.law, job.seed);
    let t0 = Instant::now();
    if let Err(e) = run_job_inner(job, c, cli, bin_dir, &mut r) {
        r.error = Some(format!("{e:#}"));
    }
    r.wall_s = t0.elapsed().as_secs_f64();
    r
}

fn run_job_inner(
    job: &Job,
    c: &Campaign,
    cli: &Cli,
    bin_dir: &Path,
    r: &mut RunResult,
) -> Result<()> {
    let sc = &c.scenarios[job.scenario];
    let dir = cli.out_dir.join("runs").join(format!(
        "{}-{}-{}",
        plot::file_name(&sc.name),
        job.law,
        job.seed
    ));
    std::fs::create_dir_all(&dir)?;
    // the scenario of this run: the file's, with the seed where it goes
    let config = match sc.seed {
        SeedUse::Sensor => {
            let p = dir.join("scenario.toml");
            std::fs::write(&p, sc.with_sensor_seed(job.seed)?)?;
            Some(p)
        }
        _ => sc.config.clone(),
    };
    let cfg =
        scenario::ScenarioConfig::load(config.as_deref()).map_err(|e| anyhow::anyhow!("{e}"))?;
    let series = (!cfg.events.is_empty()).then(|| dir.join("series.csv"));
    let ns = format!("camp{}-{}", std::process::id(), job.id);
    let mut ctrl_args: Vec<std::ffi::OsString> = vec!["--status-interval".into(), "0".into()];
    if let Some(s) = &series {
        ctrl_args.push("--series-csv".into());
        ctrl_args.push(s.clone().into_os_string());
    }
    let mut b = launcher::SystemBuilder::new(ns.clone())
        .mode(Mode::Lockstep)
        .duration(c.duration)
        .controller(job.law.clone())
        .bin_dir(BinDir::unchecked(bin_dir))
        .out_dir(&dir)
        .stdout(launcher::Stdout::Log)
        // several systems side by side: the launcher's pinning would put
        // them all on the same two CPUs
        .pinning(Pinning::Off)
        .args(Process::Controller, ctrl_args);
    if let Some(p) = &config {
        b = b.config(p);
    }
    if sc.seed == SeedUse::Trajectory {
        b = b.trajectory(["--traj-random".to_string(), job.seed.to_string()]);
    }
    let started = Instant::now();
    let mut sys = b.spawn().context("start the run")?;
    if let Some(s) = SIGNALS.get() {
        sys.watch_signals(*s);
    }
    let opts = RunOptions {
        deadline: Some(started + Duration::from_secs_f64(30.0 + 5.0 * c.duration)),
        ..RunOptions::default()
    };
    let outcome = sys.run(&opts, &mut |_: &Event, _| {});
    let cleanup = sys.cleanup();
    match outcome {
        Outcome::Interrupted(_) => bail!("interrupted"),
        Outcome::TimedOut => bail!("timed out; logs in {}", dir.display()),
        Outcome::Failed(p) => bail!("{p} failed; logs in {}", dir.display()),
        Outcome::Finished => {
            if let Some(p) = Process::ALL
                .into_iter()
                .find(|p| sys.exit(*p).is_some_and(|e| !e.success()))
            {
                bail!("{p} exited with an error; logs in {}", dir.display());
            }
        }
    }
    cleanup.with_context(|| format!("cleanup of namespace {ns}"))?;
    let ctrl = sys
        .summary(Process::Controller)
        .context("controller summary")?;
    let plant = sys.summary(Process::Plant).context("plant summary")?;
    r.take_summaries(&ctrl, &plant);
    if let (Some(s), Some(tick)) = (&series, r.event_tick) {
        let rows = metrics::read_series(s)?;
        let (band, reconv) =
            metrics::reconvergence(&rows, tick as usize, cfg.dt(), metrics::BAND_WINDOW_S);
        r.band_before = Some(band);
        r.reconv_s = reconv;
        r.reconverged = Some(reconv.is_some());
        if !cli.keep_series {
            let _ = std::fs::remove_file(s);
        }
    }
    Ok(())
}
