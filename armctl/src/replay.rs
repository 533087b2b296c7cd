//! `armctl replay run.mcap --controller LAW`: the recorded run again.
//!
//! - Closed loop (default): the recorded scenario (its TOML text, rate,
//!   duration, trajectory options, scheduled swaps and blend) re-run in
//!   lockstep through the real processes (`launcher::SystemBuilder`), with
//!   the recorded or another starting law, and every operator command the
//!   recording holds re-applied at the tick it took effect
//!   ([`crate::replay_commands`]). Replaying a lockstep recording as it was
//!   is bit-identical; otherwise the two runs' I1, I2 and max|e| side by
//!   side, and what differs and why.
//! - `--open-loop`: the recorded joint states and setpoints fed to LAW
//!   in-process (`ControlCore`, the daemon's tick), tick by tick, and its
//!   torques compared with the recorded ones: max and rms difference, and
//!   the first tick that differs. A regression test for a law change.

use std::collections::HashMap;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context};
use control_laws::control_core::{
    state_buf, Command, ControlCore, MonotonicClock, SetpointSample, StateSample, SwapCmd,
};
use nalgebra::Vector2;
use recorder::read::{Recording, Sp, State};
use recorder::record::channel;
use recorder::RunMeta;
use serde_json::{json, Value};

use crate::replay_commands;

#[derive(Debug, clap::Args)]
pub struct Args {
    pub path: PathBuf,
    /// The starting law (`armctl list`); default: the recorded one. The
    /// recorded scheduled swaps (`--swap-at`) still run at their ticks, and
    /// the operator's commands as `--commands` says: with `recorded`, a
    /// swap the operator made later still replaces LAW at its tick.
    #[arg(long, value_name = "LAW")]
    pub controller: Option<String>,
    /// Closed loop: the operator's commands the recording holds (`armctl
    /// swap`, `set`, `reset`, `plant set`): `recorded` re-applies each at
    /// the tick it took effect; `none` skips them all (the replay then runs
    /// the recorded scenario and scheduled swaps only). A `load-state`, or a
    /// `swap --resume`, is never re-applied (the recording does not hold the
    /// state it restored) and is named as skipped.
    #[arg(long, value_enum, default_value = "recorded", value_name = "WHICH")]
    pub commands: Commands,
    /// Parameter of LAW (repeatable), on top of the recorded scenario's.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub set: Vec<String>,
    /// Feed the recorded states and setpoints to LAW in-process and compare
    /// its torques with the recorded ones.
    #[arg(long)]
    pub open_loop: bool,
    /// Write the replay's result here: closed loop, the controller's summary
    /// JSON; open loop, the comparison.
    #[arg(long, value_name = "PATH")]
    pub summary_json: Option<PathBuf>,
    /// Closed loop: record the replay too.
    #[arg(long, value_name = "PATH")]
    pub record: Option<PathBuf>,
    /// Closed loop: the namespace of the replay (default replay-<pid>).
    #[arg(long, value_name = "NS")]
    pub namespace: Option<String>,
    /// Closed loop: where the processes' logs go (default: a temp dir).
    #[arg(long, value_name = "DIR")]
    pub out_dir: Option<PathBuf>,
    /// Closed loop: where the binaries are (default: next to armctl).
    #[arg(long, value_name = "DIR")]
    pub bin_dir: Option<PathBuf>,
}

/// Which of the recorded operator commands a closed-loop replay re-applies.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Commands {
    Recorded,
    None,
}

/// What the recording says about its run.
struct Recorded {
    meta: RunMeta,
    law: String,
    toml: String,
    rate_hz: f64,
    duration_s: f64,
    swaps: Vec<String>,
    blend: u32,
}

fn recorded(rec: &Recording) -> anyhow::Result<Recorded> {
    let run = rec.run()?;
    let g = |k: &str| {
        run.get(k)
            .cloned()
            .ok_or_else(|| anyhow!("the `run` record has no {k}"))
    };
    let meta: RunMeta = serde_json::from_str(&g("run_json")?).context("run_json")?;
    let rate_hz: f64 = g("rate_hz")?.parse().context("rate_hz")?;
    let mut duration_s: f64 = g("duration_s")?.parse().context("duration_s")?;
    if duration_s == 0.0 {
        // Until Ctrl-C: as long as the recorded ticks.
        let tel = rec.telemetry()?;
        let last = tel.last().map_or(0, |t| t.tick + 1);
        duration_s = last as f64 / rate_hz;
    }
    Ok(Recorded {
        law: g("controller")?,
        toml: g("scenario_toml")?,
        rate_hz,
        duration_s,
        swaps: serde_json::from_str(&g("swaps")?).context("swaps")?,
        blend: g("blend_ticks")?.parse().unwrap_or(0),
        meta,
    })
}

/// The scenario text with `--set` applied to `[laws.LAW]`.
fn with_overrides(toml_text: &str, law: &str, set: &[String]) -> anyhow::Result<String> {
    if set.is_empty() {
        return Ok(toml_text.to_string());
    }
    let mut doc: toml::Table = toml::from_str(toml_text).context("the recorded scenario")?;
    let laws = doc
        .entry("laws")
        .or_insert_with(|| toml::Value::Table(Default::default()));
    let laws = laws
        .as_table_mut()
        .ok_or_else(|| anyhow!("[laws] is not a table"))?;
    let t = laws
        .entry(law)
        .or_insert_with(|| toml::Value::Table(Default::default()))
        .as_table_mut()
        .ok_or_else(|| anyhow!("[laws.{law}] is not a table"))?;
    t.extend(crate::set_args::table(set)?);
    Ok(toml::to_string(&doc)?)
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let rec = Recording::open(&a.path)?;
    let r = recorded(&rec)?;
    if let Some(law) = &a.controller {
        if control_laws::find(law).is_none() {
            bail!(
                "--controller {law:?}: unknown law; known: {}",
                scenario::law_names().join(", ")
            );
        }
    }
    if a.open_loop {
        open_loop(&a, &rec, &r)
    } else {
        closed_loop(&a, &rec, &r)
    }
}

/// Drops `--opt VALUE` pairs for the given options.
fn without(args: &[String], opts: &[&str]) -> Vec<String> {
    let mut out = Vec::new();
    let mut it = args.iter();
    while let Some(x) = it.next() {
        if opts.contains(&x.as_str()) {
            it.next();
        } else {
            out.push(x.clone());
        }
    }
    out
}

fn figures(v: &Value) -> [f64; 4] {
    ["i1", "i2", "max_abs_e1", "max_abs_e2"].map(|k| v[k].as_f64().unwrap_or(f64::NAN))
}

/// The figures of a controller summary that a bit-identical replay repeats.
const SAME_KEYS: [&str; 8] = [
    "i1",
    "i2",
    "residual_i1",
    "residual_i2",
    "max_abs_e1",
    "max_abs_e2",
    "rms_tau1",
    "rms_tau2",
];

fn same_figures(orig: &Value, replay: &Value) -> bool {
    SAME_KEYS.iter().all(|k| {
        orig.get(*k)
            .is_none_or(|v| v.as_f64().map(f64::to_bits) == replay[*k].as_f64().map(f64::to_bits))
    }) && orig["ticks"] == replay["ticks"]
}

/// What differs between the recording and its replay, and why (one line).
fn verdict(
    same: bool,
    mode: &str,
    start: Option<(&str, &str)>,
    set: &[String],
    skipped: &[&replay_commands::Found],
) -> String {
    let mut why = Vec::new();
    if let Some((law, recorded)) = start {
        why.push(format!(
            "the replay starts with {law} (recorded: {recorded})"
        ));
    }
    if !set.is_empty() {
        why.push(format!("--set {}", set.join(" ")));
    }
    if !skipped.is_empty() {
        let list: Vec<String> = skipped
            .iter()
            .map(|f| {
                format!(
                    "tick {} {} ({})",
                    f.tick,
                    f.what,
                    f.skipped().unwrap_or_default()
                )
            })
            .collect();
        why.push(format!(
            "{} recorded command{} skipped: {}",
            skipped.len(),
            if skipped.len() == 1 { "" } else { "s" },
            list.join("; ")
        ));
    }
    match (same, why.is_empty()) {
        (true, true) => "identical (bit-identical to the recording)".to_string(),
        (true, false) => format!("identical figures, although {}", why.join("; ")),
        (false, false) => format!("different: {}", why.join("; ")),
        (false, true) if mode == "lockstep" => {
            "DIFFERENT from the lockstep recording, with every command re-applied".to_string()
        }
        (false, true) => format!("timing only (the recording is {mode})"),
    }
}

fn closed_loop(a: &Args, rec: &Recording, r: &Recorded) -> anyhow::Result<ExitCode> {
    let ns = a
        .namespace
        .clone()
        .unwrap_or_else(|| format!("replay-{}", std::process::id()));
    let law = a.controller.clone().unwrap_or_else(|| r.law.clone());
    let mut found = replay_commands::find(rec, r.blend)?;
    if a.commands == Commands::None {
        for f in &mut found {
            if f.skipped().is_none() {
                f.action = replay_commands::Action::Skipped("--commands none".into());
            }
        }
    }
    let mut b = launcher::SystemBuilder::new(ns.clone())
        .mode(launcher::Mode::Lockstep)
        .duration(r.duration_s)
        .controller(&law)
        .rate_hz(r.rate_hz.to_string())
        .stdout(launcher::Stdout::Log)
        .trajectory(r.meta.trajectory_args.iter().cloned());
    for s in &r.meta.swaps {
        b = b.swap_at(s);
    }
    if let Some(n) = &r.meta.blend_ticks {
        b = b.blend_ticks(n);
    }
    // The recorded extras, but the scenario, the law, the rate and the
    // commands are ours.
    let own = ["--config", "--controller", "--rate-hz", "--commands-file"];
    for (p, extra) in launcher::Process::ALL.iter().zip(&r.meta.extra_args) {
        b = b.args(*p, without(extra, &own));
    }
    let bins = launcher::BinDir::locate(a.bin_dir.as_deref())?;
    b = b.bin_dir(bins);
    if let Some(d) = &a.out_dir {
        b = b.out_dir(d);
    }
    if let Some(p) = &a.record {
        b = b.record(p);
    }
    let out = b.prepare_out_dir()?;
    let mut text = with_overrides(&r.toml, &law, &a.set)?;
    let mut doc: toml::Table = toml::from_str(&text).context("the recorded scenario")?;
    if replay_commands::with_plant_changes(&mut doc, &found, r.rate_hz)? {
        text = toml::to_string(&doc)?;
    }
    let scen = out.join("replay-scenario.toml");
    std::fs::write(&scen, text).with_context(|| scen.display().to_string())?;
    b = b.config(&scen);
    let commands = replay_commands::daemon_commands(&found);
    if !commands.is_empty() {
        let p = out.join("replay-commands.json");
        let file = scenario::commands::CommandsFile { commands };
        std::fs::write(&p, serde_json::to_string_pretty(&file)?)
            .with_context(|| p.display().to_string())?;
        b = b.args(
            launcher::Process::Controller,
            [std::ffi::OsString::from("--commands-file"), p.into()],
        );
    }
    eprintln!(
        "armctl replay: {} s of {} in lockstep, law {law} (recorded: {}), namespace {ns}, logs {}",
        r.duration_s,
        a.path.display(),
        r.law,
        out.display()
    );
    for f in &found {
        match f.skipped() {
            None => eprintln!("  tick {}: {}: re-applied", f.tick, f.what),
            Some(why) => eprintln!("  tick {}: {}: skipped ({why})", f.tick, f.what),
        }
    }
    let mut sys = b.spawn()?;
    let signals = launcher::signals::install().ok();
    if let Some(s) = signals {
        sys.watch_signals(s);
    }
    let opts = launcher::RunOptions {
        // Bounded: a lockstep run goes faster than real time here.
        deadline: Some(Instant::now() + Duration::from_secs_f64(120.0 + 10.0 * r.duration_s)),
        ..Default::default()
    };
    let outcome = sys.run(&opts, &mut |_, _| {});
    let cleanup = sys.cleanup();
    let summary = sys.summary(launcher::Process::Controller).map_err(|e| {
        anyhow!(
            "the replay's controller summary: {e} (logs in {})",
            out.display()
        )
    })?;
    if !matches!(outcome, launcher::Outcome::Finished) {
        bail!(
            "the replay did not finish ({outcome:?}); logs in {}",
            out.display()
        );
    }
    cleanup?;
    if let Some(p) = &a.summary_json {
        std::fs::write(p, serde_json::to_string_pretty(&summary)?)
            .with_context(|| p.display().to_string())?;
    }
    // The recorded run's figures: its summary when the file has it, else
    // recomputed from the recorded errors.
    let i = recorder::inspect(rec)?;
    let (orig, from) = match &i.controller_summary {
        Some(s) => (s.clone(), "the run's summary"),
        None => (
            json!({"i1": i.i1, "i2": i.i2, "max_abs_e1": i.max_abs_e1,
                   "max_abs_e2": i.max_abs_e2, "ticks": i.ticks}),
            "recomputed from the recording",
        ),
    };
    let (o, n) = (figures(&orig), figures(&summary));
    println!(
        "                 {:>24}  {:>24}",
        format!("recorded ({})", r.law),
        format!("replay ({law})")
    );
    for (k, (x, y)) in ["I1", "I2", "max|e1|", "max|e2|"]
        .iter()
        .zip(o.iter().zip(n.iter()))
    {
        println!("  {k:<14} {x:>24e}  {y:>24e}");
    }
    println!(
        "  {:<14} {:>24}  {:>24}",
        "ticks",
        orig["ticks"].to_string(),
        summary["ticks"].to_string()
    );
    println!("(recorded figures: {from})");
    let applied = found.iter().filter(|f| f.skipped().is_none()).count();
    let skipped: Vec<_> = found.iter().filter(|f| f.skipped().is_some()).collect();
    println!(
        "operator commands: {} recorded, {applied} re-applied, {} skipped",
        found.len(),
        skipped.len()
    );
    let start = (law != r.law).then_some((law.as_str(), r.law.as_str()));
    println!(
        "replay vs recording: {}",
        verdict(
            same_figures(&orig, &summary),
            &r.meta.mode,
            start,
            &a.set,
            &skipped
        )
    );
    Ok(ExitCode::SUCCESS)
}

/// The comparison of an open-loop replay.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OpenLoop {
    pub law: String,
    pub recorded_law: String,
    pub ticks: u64,
    /// Ticks whose torque differs in any bit.
    pub differing_ticks: u64,
    pub first_differing_tick: Option<u64>,
    pub max_abs_diff: f64,
    pub rms_diff: f64,
    /// Recorded ticks the core gave no torque for (no state or setpoint).
    pub no_output: u64,
}

fn open_loop(a: &Args, rec: &Recording, r: &Recorded) -> anyhow::Result<ExitCode> {
    let law_name = a.controller.clone().unwrap_or_else(|| r.law.clone());
    let text = with_overrides(&r.toml, &law_name, &a.set)?;
    let mut cfg = scenario::ScenarioConfig::parse("recorded scenario", &text)
        .map_err(|e| anyhow!("{}", e.message()))?;
    cfg.timing.rate_hz = r.rate_hz;
    let tel = rec.telemetry()?;
    if tel.is_empty() {
        bail!("{}: no telemetry recorded", a.path.display());
    }
    let states: HashMap<u64, State> = rec
        .json::<State>(channel::JOINT_STATE)?
        .into_iter()
        .map(|s| (s.seq, s))
        .collect();
    let sps: HashMap<u64, Sp> = rec
        .json::<Sp>(channel::SETPOINT)?
        .into_iter()
        .map(|s| (s.seq, s))
        .collect();
    let ticks = cfg.ticks_for(r.duration_s);
    let law = cfg
        .build_law(&law_name)
        .map_err(|e| anyhow!("--controller {law_name}: {e}"))?;
    let fallback = cfg.build_fallback().map_err(|e| anyhow!("fallback: {e}"))?;
    let mut swaps = Vec::new();
    for (id, item) in r.swaps.iter().enumerate() {
        swaps.push(Command::Swap(Box::new(swap(
            &cfg, item, id as u64, r.blend,
        )?)));
    }
    let mut swaps = swaps.into_iter();
    let mut next = swaps.next();
    let mut core = ControlCore::new(&cfg.core_config(Some(ticks)), law, fallback, MonotonicClock);
    let mut res = OpenLoop {
        law: law_name.clone(),
        recorded_law: r.law.clone(),
        ticks: 0,
        differing_ticks: 0,
        first_differing_tick: None,
        max_abs_diff: 0.0,
        rms_diff: 0.0,
        no_output: 0,
    };
    let mut sum2 = 0.0;
    let mut offered: Option<u64> = None;
    for t in &tel {
        if t.flags & ipc_types::TELEMETRY_SETPOINT_BRIDGED == 0 {
            if let Some(sp) = sps.get(&t.tick) {
                core.offer_setpoint(SetpointSample {
                    tick: sp.seq,
                    t: sp.t,
                    sp: trajectory::Setpoint {
                        q: Vector2::from(sp.q_d),
                        qd: Vector2::from(sp.qd_d),
                        qdd: Vector2::from(sp.qdd_d),
                    },
                });
            }
        }
        if offered != Some(t.state_seq) {
            if let Some(s) = states.get(&t.state_seq) {
                core.offer_state(
                    StateSample {
                        seq: s.seq,
                        epoch: s.epoch,
                        t: s.t,
                        stamp_ns: s.stamp_ns,
                        state: arm_model::PlantState {
                            q: Vector2::from(s.q),
                            qd: Vector2::from(s.qd),
                            qdd: Vector2::from(s.qdd),
                        },
                    },
                    t.flags & ipc_types::TELEMETRY_TAKEOVER != 0,
                );
                offered = Some(t.state_seq);
            }
        }
        if core.accepts_command() {
            if let Some(c) = next.take() {
                match core.submit(c) {
                    Ok(()) => next = swaps.next(),
                    Err(c) => next = Some(c),
                }
            }
        }
        let deadline = (t.wake_ns as i64 - t.wake_lateness_ns).max(0) as u64;
        let out = core.tick(t.tick, t.wake_ns, deadline);
        core.drain_events(|_| Ok(()));
        res.ticks += 1;
        let Some(out) = out else {
            res.no_output += 1;
            res.differing_ticks += 1;
            res.first_differing_tick.get_or_insert(t.tick);
            continue;
        };
        let mut differs = false;
        for j in 0..2 {
            let d = out.tau[j] - t.tau[j];
            differs |= out.tau[j].to_bits() != t.tau[j].to_bits();
            res.max_abs_diff = res.max_abs_diff.max(d.abs());
            sum2 += d * d;
        }
        if differs {
            res.differing_ticks += 1;
            res.first_differing_tick.get_or_insert(t.tick);
        }
    }
    res.rms_diff = (sum2 / (2.0 * res.ticks.max(1) as f64)).sqrt();
    if let Some(p) = &a.summary_json {
        std::fs::write(p, serde_json::to_string_pretty(&res)?)
            .with_context(|| p.display().to_string())?;
    }
    println!(
        "open loop: {} on the recorded states and setpoints of {} ({}), {} ticks",
        res.law,
        a.path.display(),
        res.recorded_law,
        res.ticks
    );
    println!(
        "torque vs recorded: max |diff| {:e} N m, rms {:e} N m, {} ticks differ, first at {}",
        res.max_abs_diff,
        res.rms_diff,
        res.differing_ticks,
        res.first_differing_tick
            .map_or("none".into(), |t| format!("tick {t}"))
    );
    Ok(ExitCode::SUCCESS)
}

/// A recorded `--swap-at T:LAW[:key=value,...]`, built as the daemon builds it.
fn swap(
    cfg: &scenario::ScenarioConfig,
    item: &str,
    id: u64,
    blend: u32,
) -> anyhow::Result<SwapCmd<'static>> {
    let (t, rest) = item
        .split_once(':')
        .ok_or_else(|| anyhow!("swap {item:?}: want T:LAW"))?;
    let t: f64 = t.parse().map_err(|_| anyhow!("swap {item:?}: bad time"))?;
    let (name, overrides) = rest.split_once(':').unwrap_or((rest, ""));
    let mut params = cfg.law_params(name);
    for kv in overrides
        .split(',')
        .map(str::trim)
        .filter(|x| !x.is_empty())
    {
        let (k, v) = kv
            .split_once('=')
            .ok_or_else(|| anyhow!("swap {item:?}: override {kv:?} wants key=value"))?;
        let val: toml::Table = toml::from_str(&format!("v = {}", v.trim()))
            .map_err(|_| anyhow!("swap {item:?}: {v:?} is not a value"))?;
        params.insert(k.trim().to_string(), val["v"].clone());
    }
    let law = control_laws::build(name, &params, &cfg.law_context())
        .map_err(|e| anyhow!("swap {item:?}: {e}"))?;
    Ok(SwapCmd {
        id,
        law,
        at_tick: Some(cfg.ticks_for(t)),
        transfer: false,
        blend_ticks: blend,
        buf: state_buf(),
    })
}
