//! `paper-table`: every law, in lockstep across the three real processes, on the
//! canonical scenario (or another sine trajectory), for each horizon T; prints
//! I1, I2 (eqs 45-46) next to the paper's Table 1, the residuals over the last
//! `controller.residual_window_s`, max |e|, RMS torque and the final θ̂; writes
//! the rows as JSON, the per-tick series as CSV and PNG plots.
//!
//! Runs go one at a time by default (`--jobs`): each one is three processes
//! whose plant and controller poll each other on CPUs of their own (the hybrid
//! lockstep hand-over), so a second run at the same time on a 2-CPU machine
//! only makes both wait (measured: 20 runs in 6.8 s with one job, 18.2 s with
//! two, under load).

mod plot;
mod run;
mod table;

use std::collections::VecDeque;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::{mpsc, Mutex};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::Parser;
use indicatif::{ProgressBar, ProgressStyle};
use nalgebra::Vector2;
use serde::Serialize;

use table::Row;

#[derive(Debug, Parser)]
#[command(
    name = "paper-table",
    version,
    about = "Runs every law in lockstep across the three processes and prints the paper's Table 1 (I1, I2) with residuals, max |e|, RMS torque and θ̂",
    after_help = "Normally started by scripts/paper-table.sh, which builds the binaries first."
)]
struct Cli {
    /// Laws to run, comma-separated (default: every law, `armctl list`).
    #[arg(long, value_delimiter = ',', value_name = "NAMES")]
    controllers: Vec<String>,
    /// Horizons T in simulated seconds, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "5,20",
        value_name = "S,..."
    )]
    horizons: Vec<f64>,
    /// Trajectory q1d = A1 sin(W1 t), q2d = A2 sin(W2 t) instead of the scenario's.
    #[arg(long, value_name = "A1,W1,A2,W2")]
    traj_sine: Option<String>,
    /// Scenario TOML (default: the compiled-in canonical scenario).
    #[arg(long, value_name = "PATH")]
    config: Option<PathBuf>,
    /// Output folder: table.txt, table.json, series/*.csv, plots/*.png, runs/*/ (logs).
    #[arg(long, default_value = "paper-table-out", value_name = "DIR")]
    out_dir: PathBuf,
    /// Also write the rows as JSON here ({"rows": [...]}).
    #[arg(long, value_name = "PATH")]
    json: Option<PathBuf>,
    /// Systems (three processes each) run at the same time (one: the
    /// launcher then places plant and controller on CPUs of their own).
    #[arg(long, default_value_t = 1, value_name = "N")]
    jobs: usize,
    /// Folder of trajectory-gen, controller-daemon, plant-sim and armctl
    /// (default: this executable's folder).
    #[arg(long, value_name = "DIR")]
    bin_dir: Option<PathBuf>,
    /// Longest wall time of one run, s (default: 30 + 5 T).
    #[arg(long, value_name = "S")]
    timeout: Option<f64>,
    /// Skip the PNG plots.
    #[arg(long)]
    no_plots: bool,
    /// Record every run into DIR/<law>-T<horizon>.mcap (docs/recording.md).
    #[arg(long, value_name = "DIR")]
    record_dir: Option<PathBuf>,
    /// Exit non-zero (2) when any row is not a clean completion (a fallback,
    /// an alarm, a safe state, dropped records, lost output).
    #[arg(long)]
    strict: bool,
}

#[derive(Serialize)]
struct JsonOut<'a> {
    rows: &'a [Row],
    trajectory: &'a str,
    theta_true: [f64; 5],
    closed_form_ct_exact: Vec<ClosedForm>,
}

#[derive(Serialize)]
struct ClosedForm {
    #[serde(rename = "T")]
    t: f64,
    i1: f64,
    i2: f64,
}

enum Event {
    Started(usize),
    Finished(usize, Box<Result<run::RunOutcome>>),
}

fn main() -> ExitCode {
    if let Err(e) = run::install_signal_handlers() {
        eprintln!("paper-table: {e:#}");
        return ExitCode::FAILURE;
    }
    match real_main() {
        Ok(code) => code,
        Err(e) => {
            eprintln!("paper-table: {e:#}");
            ExitCode::from(1)
        }
    }
}

fn real_main() -> Result<ExitCode> {
    let cli = Cli::parse();
    let cfg = scenario::ScenarioConfig::load(cli.config.as_deref())
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let known = scenario::law_names();
    let laws: Vec<String> = if cli.controllers.is_empty() {
        // every law of the paper and Slotine-Li; not the fault-injection test law
        known
            .iter()
            .filter(|s| {
                ![
                    control_laws::fault_injector::NAME,
                    control_laws::external::NAME,
                ]
                .contains(*s)
            })
            .map(|s| s.to_string())
            .collect()
    } else {
        for c in &cli.controllers {
            if !known.contains(&c.as_str()) {
                bail!(
                    "--controllers: unknown law {c:?}; known: {}",
                    known.join(", ")
                );
            }
        }
        cli.controllers.clone()
    };
    for &t in &cli.horizons {
        if !(t.is_finite() && t > 0.0) {
            bail!("--horizons: {t} is not a positive number of seconds");
        }
    }
    let traj_spec = match &cli.traj_sine {
        Some(s) => {
            trajectory::TrajectorySpec::parse_sine_arg(s).map_err(|e| anyhow::anyhow!("{}", e.0))?
        }
        None => cfg.trajectory.clone(),
    };
    let traj_desc = match (&cli.traj_sine, &cli.config) {
        (Some(s), _) => {
            let v: Vec<&str> = s.split(',').map(str::trim).collect();
            format!(
                "--traj-sine {s}: q1d = {} sin({} t), q2d = {} sin({} t)",
                v[0], v[1], v[2], v[3]
            )
        }
        (None, None) => {
            "paper (canonical): q1d = 0.4 sin(0.4π t), q2d = -0.5 sin(0.5π t)".to_string()
        }
        (None, Some(p)) => format!("the trajectory of {}", p.display()),
    };
    let traj = traj_spec.build().map_err(|e| anyhow::anyhow!("{}", e.0))?;
    let sp0 = traj.sample(0.0);
    let q0 = Vector2::from(cfg.initial.q);
    let ed0 = sp0.qd - Vector2::from(cfg.initial.qd);
    // The closed form is for e(0) = 0 (the canonical start); otherwise it is left out.
    let closed_form: Vec<(f64, [f64; 2])> = if (sp0.q - q0).norm() < 1e-12 {
        let (kp, kv) = (Vector2::from(cfg.gains.kp), Vector2::from(cfg.gains.kv));
        cli.horizons
            .iter()
            .map(|&t| (t, control_laws::closed_loop::closed_form_i(kp, kv, ed0, t)))
            .collect()
    } else {
        vec![]
    };
    let p = &cfg.plant;
    let theta_true = [p.mp, p.v1, p.v2, p.c1, p.c2];

    let bin_dir = match &cli.bin_dir {
        Some(d) => d.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("executable has no folder")?
            .to_path_buf(),
    };
    run::check_binaries(&bin_dir)?;
    let out = cli.out_dir.clone();
    for d in ["runs", "series", "plots"] {
        std::fs::create_dir_all(out.join(d))
            .with_context(|| format!("create {}", out.join(d).display()))?;
    }
    let out = out.canonicalize()?;
    let config = match &cli.config {
        Some(c) => Some(
            c.canonicalize()
                .with_context(|| format!("--config {}", c.display()))?,
        ),
        None => None,
    };

    // Jobs: longest first, so the two slots finish close together.
    let mut specs = vec![];
    let mut hs = cli.horizons.clone();
    hs.sort_by(|a, b| b.partial_cmp(a).unwrap());
    for &t in &hs {
        for law in &laws {
            let tag = format!("{law}-{}", plot::t_tag(t));
            specs.push(run::RunSpec {
                law: law.clone(),
                horizon: t,
                namespace: format!("pt-{}-{}", std::process::id(), specs.len()),
                dir: out.join("runs").join(&tag),
                series_csv: out.join("series").join(format!("{tag}.csv")),
                bin_dir: bin_dir.clone(),
                config: config.clone(),
                traj_sine: cli.traj_sine.clone(),
                timeout: Duration::from_secs_f64(cli.timeout.unwrap_or(30.0 + 5.0 * t)),
                record: cli
                    .record_dir
                    .as_ref()
                    .map(|d| d.join(format!("{tag}.mcap"))),
                pin: cli.jobs <= 1,
            });
        }
    }

    let pb = ProgressBar::new(specs.len() as u64);
    pb.set_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:30.cyan/blue}] {pos}/{len} runs  {msg}",
        )
        .unwrap()
        .progress_chars("=> "),
    );
    pb.enable_steady_tick(Duration::from_millis(200));
    let queue = Mutex::new((0..specs.len()).collect::<VecDeque<usize>>());
    let (tx, rx) = mpsc::channel::<Event>();
    let mut results: Vec<Option<Result<run::RunOutcome>>> =
        (0..specs.len()).map(|_| None).collect();
    std::thread::scope(|s| {
        for _ in 0..cli.jobs.max(1) {
            let tx = tx.clone();
            let (queue, specs) = (&queue, &specs);
            s.spawn(move || loop {
                if run::stopped() {
                    break;
                }
                let Some(i) = queue.lock().unwrap().pop_front() else {
                    break;
                };
                let _ = tx.send(Event::Started(i));
                let r = run::run_one(&specs[i]);
                let _ = tx.send(Event::Finished(i, Box::new(r)));
            });
        }
        drop(tx);
        let mut running: Vec<usize> = vec![];
        for ev in rx {
            match ev {
                Event::Started(i) => running.push(i),
                Event::Finished(i, r) => {
                    running.retain(|&j| j != i);
                    let sp = &specs[i];
                    // indicatif hides the bar (and its println) when stderr is
                    // not a terminal; the per-run lines then go to stderr plainly.
                    let say = |line: String| {
                        if pb.is_hidden() {
                            eprintln!("{line}");
                        } else {
                            pb.println(line);
                        }
                    };
                    match r.as_ref() {
                        Ok(o) => say(format!(
                            "  {:<18} T={:<4} I1={:.2e} I2={:.2e}  {} ({:.1} s)",
                            sp.law,
                            sp.horizon,
                            o.summary.i1,
                            o.summary.i2,
                            o.summary.exit,
                            o.wall.as_secs_f64()
                        )),
                        Err(e) => say(format!(
                            "  {:<18} T={:<4} FAILED: {e:#}",
                            sp.law, sp.horizon
                        )),
                    }
                    results[i] = Some(*r);
                    pb.inc(1);
                }
            }
            let names: Vec<String> = running
                .iter()
                .map(|&j| format!("{} T={}", specs[j].law, specs[j].horizon))
                .collect();
            pb.set_message(if names.is_empty() {
                String::new()
            } else {
                format!("running: {}", names.join(", "))
            });
        }
    });
    pb.finish_and_clear();
    if run::stopped() {
        eprintln!("paper-table: interrupted; children stopped, namespaces cleaned up");
        return Ok(ExitCode::from(130));
    }

    // Rows in registry order within each horizon.
    let mut rows = vec![];
    let mut failures = 0;
    for &t in &cli.horizons {
        for law in &laws {
            let Some(i) = specs.iter().position(|s| &s.law == law && s.horizon == t) else {
                continue;
            };
            match &results[i] {
                Some(Ok(o)) => {
                    let s = &o.summary;
                    if s.exit.is_error() {
                        failures += 1;
                    }
                    rows.push(Row::from_summary(s, t));
                }
                _ => failures += 1,
            }
        }
    }

    let cx = table::Context {
        trajectory: &traj_desc,
        theta_true,
        closed_form: &closed_form,
        residual_window_s: cfg.controller.residual_window_s,
    };
    let text = table::render(&rows, &cli.horizons, &cx);
    print!("{text}");
    std::fs::write(out.join("table.txt"), &text)?;
    let json = JsonOut {
        rows: &rows,
        trajectory: &traj_desc,
        theta_true,
        closed_form_ct_exact: closed_form
            .iter()
            .map(|(t, c)| ClosedForm {
                t: *t,
                i1: c[0],
                i2: c[1],
            })
            .collect(),
    };
    let json_text = serde_json::to_string_pretty(&json)? + "\n";
    std::fs::write(out.join("table.json"), &json_text)?;
    if let Some(p) = &cli.json {
        std::fs::write(p, &json_text).with_context(|| format!("write {}", p.display()))?;
    }

    if !cli.no_plots {
        draw_plots(&out, &rows, &cli.horizons, &traj_desc)?;
    }
    println!("\noutput: {}", out.display());
    println!("  table.txt, table.json, series/<law>-T<T>.csv (t,e1,e2,tau1,tau2,law per tick), plots/*.png, runs/<law>-T<T>/ (logs, summaries)");
    if failures > 0 {
        eprintln!("paper-table: {failures} run(s) failed or ended in a law error (see above)");
        return Ok(ExitCode::from(1));
    }
    let unclean: Vec<&Row> = rows.iter().filter(|r| !r.clean).collect();
    for r in &unclean {
        eprintln!(
            "paper-table: {} T={}: not a clean completion: {}",
            r.controller, r.t, r.exit
        );
    }
    if cli.strict && !unclean.is_empty() {
        eprintln!(
            "paper-table: --strict: {} row(s) are not clean completions",
            unclean.len()
        );
        return Ok(ExitCode::from(2));
    }
    Ok(ExitCode::SUCCESS)
}

fn draw_plots(out: &Path, rows: &[Row], horizons: &[f64], traj: &str) -> Result<()> {
    plot::init_font();
    let dir = out.join("plots");
    for &t in horizons {
        let block: Vec<&Row> = rows.iter().filter(|r| r.t == t).collect();
        if block.is_empty() {
            continue;
        }
        let tag = plot::t_tag(t);
        let mut all = vec![];
        for r in &block {
            let csv = out
                .join("series")
                .join(format!("{}-{tag}.csv", r.controller));
            // ~2000 points per curve is plenty for a 1100 px wide plot
            let n = (t * 1000.0) as usize;
            let s = plot::read_series(&csv, (n / 2000).max(1))?;
            let mark = r.plot_mark();
            let name = if mark.is_empty() {
                r.controller.clone()
            } else {
                format!("{} [{mark}]", r.controller)
            };
            plot::errors_png(
                &plot::png(&dir, &format!("errors-{}-{tag}", r.controller)),
                &format!("{name}: tracking errors, T = {t} s ({traj})"),
                &[(name.clone(), s.clone())],
            )?;
            all.push((name, s));
        }
        if all.len() > 1 {
            plot::errors_png(
                &plot::png(&dir, &format!("errors-all-{tag}")),
                &format!("tracking errors of every law, T = {t} s"),
                &all,
            )?;
        }
        let unclean: Vec<String> = block
            .iter()
            .filter(|r| !r.clean)
            .map(|r| format!("{}*", r.controller))
            .collect();
        let note = if unclean.is_empty() {
            String::new()
        } else {
            format!("; * not clean (fallback/alarm): {}", unclean.join(", "))
        };
        plot::bars_png(
            &plot::png(&dir, &format!("criterion-{tag}")),
            &format!("I1, I2 (eqs 45-46) and residuals (last 5 s), T = {t} s{note}"),
            &block,
        )?;
    }
    Ok(())
}
