//! armctl: the operator's command line.

mod client;
mod events;
mod foxglove;
mod gateway_cmd;
mod inspect;
mod layouts;
mod model;
mod record;
mod remote;
mod render;
mod replay;
mod replay_commands;
mod set_args;
mod sim;
mod state_file;

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{anyhow, bail, Context as _};
use clap::{Parser, Subcommand};
use ipc_types::api;
use ipc_types::{ControlRequest, RequestKind, REQUEST_RESUME};
use serde_json::Value;

use client::{plant_request, request, Answer, NoAnswer, StatsSub, Target};

/// Exit codes: 0 accepted, 1 rejected by the daemon (or any other failure),
/// 2 no daemon answered.
const REJECTED: u8 = 1;
const NO_DAEMON: u8 = 2;

fn exit(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(REJECTED)
    }
}

/// The exit code of a command that failed: 2 when no daemon answered, else 1.
fn failure_code(e: &anyhow::Error) -> u8 {
    if e.is::<NoAnswer>() {
        NO_DAEMON
    } else {
        REJECTED
    }
}

/// Prints the daemon's one-line answer (a refusal on stderr) and maps it to
/// the exit code.
fn answer(t: &Target, req: ControlRequest) -> anyhow::Result<ExitCode> {
    let a = request(t, req)?;
    say(&a);
    Ok(exit(a.ok))
}

/// `armctl save-state`: the daemon's state, written here.
fn save_state(path: &Path, force: bool, t: &Target) -> anyhow::Result<ExitCode> {
    let (a, state) = client::state_request(t, &ipc_types::StateRequest::save())?;
    let Some(state) = state.filter(|_| a.ok) else {
        say(&a);
        return Ok(exit(false));
    };
    let saved = api::SavedState::from_message(&state)
        .map_err(|e| anyhow!("the daemon's state does not decode: {e}"))?;
    state_file::write(path, &saved, force)?;
    println!(
        "saved {} numbers of {}'s learned state at tick {} to {}",
        saved.state.len(),
        saved.law,
        saved.tick,
        path.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// `armctl load-state`: the file read here, the state sent to the daemon.
fn load_state(path: &Path, blend_ticks: u32, t: &Target) -> anyhow::Result<ExitCode> {
    let saved = state_file::read(path)?;
    let mut req = Box::new(ipc_types::StateRequest::load(
        ipc_types::LearnedState::empty(),
        blend_ticks,
    ));
    saved
        .to_message(&mut req.state)
        .map_err(|e| anyhow!("{}: {e}", path.display()))?;
    let (a, _) = client::state_request(t, &req)?;
    say(&a);
    Ok(exit(a.ok))
}

fn say(a: &Answer) {
    if a.ok {
        println!("{}", a.text);
    } else {
        eprintln!("{}", a.text);
    }
}

/// A typed JSON reply (`status`, `list`); when it does not parse (a daemon of
/// another version), the text as it came, and why, rather than nothing.
fn parse_reply<T: serde::de::DeserializeOwned>(a: &Answer, what: &str) -> Option<T> {
    match serde_json::from_str(&a.text) {
        Ok(v) => Some(v),
        Err(e) => {
            eprintln!("armctl: the daemon's {what} reply does not parse ({e}); as it came:");
            println!("{}", a.text);
            None
        }
    }
}

/// The list as the daemon would give it, from a scenario file (the daemon
/// builds it the same way, `api::List::new`).
fn local_list(cfg: &scenario::ScenarioConfig) -> api::List {
    api::List::new(
        cfg.describe_laws(),
        api::Gains {
            kp: cfg.gains.kp,
            kv: cfg.gains.kv,
        },
    )
}

#[derive(Debug, Parser)]
#[command(
    name = "armctl",
    version,
    about = "Operate the robot-arm control system"
)]
struct Cli {
    /// Go through the zenoh gateway at this endpoint (status, list, swap,
    /// set, reset, stats, monitor, telemetry, events, plant); docs/remote.md.
    #[arg(long, global = true, value_name = "ENDPOINT")]
    remote: Option<String>,
    /// Credentials for --remote (TOML: user, password, [tls]).
    #[arg(long, global = true, value_name = "FILE", requires = "remote")]
    remote_auth: Option<PathBuf>,
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// List the control laws with their parameters and defaults (from the
    /// running daemon with --namespace, else from the scenario).
    List {
        /// Scenario whose [laws.*] values to show (default: canonical).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Ask the daemon of this namespace instead.
        #[arg(long, value_name = "NS")]
        namespace: Option<String>,
        /// Machine-readable JSON (the daemon's `list` reply).
        #[arg(long)]
        json: bool,
    },
    /// Swap the running law at the next tick boundary.
    Swap {
        /// The law to swap to (`armctl list`).
        law: String,
        /// Parameter override for the new law (repeatable).
        #[arg(long = "set", value_name = "KEY=VALUE")]
        set: Vec<String>,
        /// Restore the learned state this law had when it was last swapped out.
        #[arg(long)]
        resume: bool,
        /// Blend old and new torque over this many ticks (default: the daemon's).
        #[arg(long, default_value_t = 0)]
        blend_ticks: u32,
        #[command(flatten)]
        target: Target,
    },
    /// Change parameters of the running law, keeping its learned state.
    Set {
        #[arg(value_name = "KEY=VALUE", required = true)]
        set: Vec<String>,
        #[command(flatten)]
        target: Target,
    },
    /// Show the daemon's status: law, tick, safe state, swaps, loop timing.
    Status {
        /// Machine-readable JSON.
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        target: Target,
    },
    /// Save the running law's learned state (θ̂, Γ, network weights) and its
    /// parameters to a JSON file. The daemon sends the state; this command
    /// writes the file (the daemon opens no file).
    SaveState {
        path: PathBuf,
        /// Replace the file if it exists (atomically).
        #[arg(long)]
        force: bool,
        #[command(flatten)]
        target: Target,
    },
    /// Swap to the law and learned state saved in a file (read here, at most
    /// 1 MiB, a regular file; sent to the daemon in the request).
    LoadState {
        path: PathBuf,
        /// Blend the torque over this many ticks (0: the daemon's default).
        #[arg(long, default_value_t = 0, value_name = "TICKS")]
        blend_ticks: u32,
        #[command(flatten)]
        target: Target,
    },
    /// Leave a latched safe state.
    Reset {
        #[command(flatten)]
        target: Target,
    },
    /// Print the daemon's rolling timing summary (published once per second).
    Stats {
        #[arg(long)]
        json: bool,
        #[command(flatten)]
        target: Target,
    },
    /// Live view: current law, tracking errors, timing distributions, updating in place.
    Monitor {
        /// Stop after this many updates (default: until Ctrl-C).
        #[arg(long)]
        count: Option<u64>,
        #[command(flatten)]
        target: Target,
    },
    /// Measure this machine's scheduler stalls with a short sleeping 1 kHz loop
    /// and compare them with the scenario's watchdog grace (the launcher runs it
    /// before it starts the processes).
    Probe {
        /// How long to probe, s.
        #[arg(long, default_value_t = 0.5, value_name = "S")]
        seconds: f64,
        /// The scenario whose watchdog thresholds to compare with (default: canonical).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print the measurement as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Print CLOCK_MONOTONIC now (+ an offset) in ns: the launcher's shared start instant.
    Clock {
        #[arg(long, default_value_t = 0)]
        after_ms: u64,
    },
    /// Merge the three processes' summaries into one JSON and print a human summary.
    Summary {
        #[arg(long)]
        controller: PathBuf,
        #[arg(long)]
        plant: Option<PathBuf>,
        #[arg(long)]
        trajectory: Option<PathBuf>,
        /// Write the merged JSON here.
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// Change the simulated world: the true arm's payload or friction, from
    /// the plant's next tick (logged, flagged in the joint state, listed in
    /// the plant's summary). Exit codes: 0 accepted, 1 refused, 2 no plant.
    Plant {
        #[command(subcommand)]
        cmd: PlantCmd,
    },
    /// Remove resources left by killed processes (dead iceoryx2 nodes). Exit
    /// status: 0 nothing to remove, 3 removed N (the count on stderr and in
    /// --json), 1 a removal failed or, with --namespace, a service of that
    /// namespace is still present afterwards.
    Cleanup {
        #[arg(long)]
        namespace: Option<String>,
        /// One JSON object on stdout: removed, failed, services_left, exit.
        #[arg(long)]
        json: bool,
    },
    /// Record every topic of a running system into an MCAP file, until
    /// Ctrl-C or until its processes are gone (docs/recording.md).
    Record(record::Args),
    /// Channels, counts, gaps, events, and I1, I2 recomputed from a recording.
    Inspect(inspect::Args),
    /// Re-run a recording in lockstep with the same or another law, or
    /// (--open-loop) compare a law's torques with the recorded ones.
    Replay(replay::Args),
    /// Serve the live topics over the Foxglove WebSocket protocol until
    /// Ctrl-C (docs/recording.md, "Live in Foxglove").
    Foxglove(foxglove::Args),
    /// Expose this host's system over zenoh to other machines (docs/remote.md).
    Gateway(gateway_cmd::Args),
    /// A gateway's telemetry stream, one JSON object per line (needs --remote).
    Telemetry(remote::TelemetryArgs),
    /// Control events as they happen (swaps, parameter changes, safe states,
    /// faults, resets, plant changes), one JSON object per line, as in a
    /// recording's /events; locally or through a gateway (--remote).
    Events(events::EventsArgs),
    /// A URDF arm's dynamics at one state: M, C q̇, g, τ (RNEA), q̈ (ABA), Y, π
    /// (docs/dynamics.md).
    Model(model::Args),
    /// Any arm in-process: the plant, the default trajectory and a law for n
    /// joints (pd, ct-exact, ct-nominal) in lockstep, scored per joint
    /// (docs/dynamics.md, "Running any arm").
    Sim(sim::Args),
    /// Every bus message's memory layout (iceoryx2 type name, size,
    /// alignment, each field's offset, size and type): for writing clients
    /// in other languages (docs/python.md) and checking them against this build.
    Layouts(layouts::Args),
}

#[derive(Debug, Subcommand)]
enum PlantCmd {
    /// Set true-arm parameters: mp (payload, kg), m20 (link-2 mass, kg),
    /// v1, v2 (viscous friction, N·m·s/rad), c1, c2 (Coulomb friction, N·m).
    Set {
        #[arg(value_name = "KEY=VALUE", required = true)]
        set: Vec<String>,
        #[command(flatten)]
        target: Target,
    },
    /// Show the true arm's current parameters and the changes applied (JSON).
    Get {
        #[command(flatten)]
        target: Target,
    },
}

fn main() -> ExitCode {
    // Behave like a Unix tool when piped into `head`: die quietly on SIGPIPE.
    // SAFETY: restoring the default disposition of a signal before any thread starts.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
    let cli = Cli::parse();
    match run(cli) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("armctl: {e:#}");
            ExitCode::from(failure_code(&e))
        }
    }
}

/// `armctl probe`: one line, a warning when the machine stalls past the grace.
fn probe(seconds: f64, config: Option<&std::path::Path>, json: bool) -> anyhow::Result<ExitCode> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        bail!("--seconds {seconds}: must be in (0, 3600]");
    }
    let cfg = scenario::ScenarioConfig::load(config).map_err(|e| anyhow!("{e}"))?;
    let r = rt_timing::probe::stalls(seconds, cfg.timing.rate_hz as u32);
    if json {
        println!("{}", serde_json::to_string(&r)?);
        return Ok(ExitCode::SUCCESS);
    }
    let (s, p) = (&cfg.safety, &cfg.plant_sim);
    let grace = s
        .state_grace_ms
        .min(s.setpoint_grace_ms)
        .min(p.command_grace_ms);
    let latch = s
        .state_latch_ms
        .min(s.setpoint_latch_ms)
        .min(p.command_latch_ms);
    let file = config.map_or("the canonical scenario".into(), |c| c.display().to_string());
    let what = format!(
        "machine probe: {seconds} s of a sleeping {} Hz loop: longest stall {:.1} ms (p99 {:.2} ms)",
        r.rate_hz,
        r.max_ms(),
        r.p99_ns as f64 * 1e-6
    );
    if r.max_ms() > latch {
        println!(
            "WARNING {what}, beyond the watchdog latch of {file} ({latch} ms): expect spurious \
             safe states. Use config/canonical.toml (graded watchdogs for ordinary machines) \
             or raise the *_latch_ms keys."
        );
    } else if r.max_ms() > grace {
        println!(
            "note: {what}, beyond the watchdog grace of {file} ({grace} ms, latch {latch} ms): \
             such gaps are bridged and counted; {}",
            if latch < 50.0 {
                "this strict profile is meant for a PREEMPT_RT machine (README, \"Watchdogs\")"
            } else {
                "the status line shows them"
            }
        );
    } else {
        println!("{what}: within the watchdog grace of {file} ({grace} ms)");
    }
    Ok(ExitCode::SUCCESS)
}

fn read_json(p: &Path) -> anyhow::Result<Value> {
    let text = std::fs::read_to_string(p).with_context(|| p.display().to_string())?;
    serde_json::from_str(&text).with_context(|| p.display().to_string())
}

/// `armctl plant set|get`: checked here first (a bad key or value is named
/// without asking anyone), then the plant decides against its current arm.
fn plant(cmd: PlantCmd) -> anyhow::Result<ExitCode> {
    use ipc_types::{PlantRequest, PlantRequestKind};
    let (target, req) = match cmd {
        PlantCmd::Set { set, target } => {
            let text = set.join(" ");
            if let Err(e) = scenario::PlantChange::parse(&text) {
                eprintln!("armctl plant set: {e}");
                return Ok(ExitCode::from(REJECTED));
            }
            (target, PlantRequest::new(PlantRequestKind::Set, &text))
        }
        PlantCmd::Get { target } => (target, PlantRequest::new(PlantRequestKind::Get, "")),
    };
    let a = plant_request(&target, req)?;
    say(&a);
    Ok(exit(a.ok))
}

fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    if let Some(endpoint) = &cli.remote {
        return remote::run(endpoint, cli.remote_auth.as_deref(), cli.cmd);
    }
    match cli.cmd {
        Cmd::Gateway(a) => gateway_cmd::run(a),
        Cmd::Telemetry(a) => remote::local_telemetry(a),
        Cmd::Events(a) => events::local(a),
        Cmd::Plant { cmd } => plant(cmd),
        Cmd::Record(a) => record::run(a),
        Cmd::Inspect(a) => inspect::run(a),
        Cmd::Replay(a) => replay::run(a),
        Cmd::Foxglove(a) => foxglove::run(a),
        Cmd::Model(a) => model::run(a),
        Cmd::Sim(a) => sim::run(a),
        Cmd::Layouts(a) => layouts::run(a),
        Cmd::List {
            namespace: Some(ns),
            json,
            ..
        } => {
            let target = Target {
                namespace: ns,
                timeout: 2.0,
            };
            let a = request(&target, ControlRequest::new(RequestKind::List, "", ""))?;
            if !a.ok {
                say(&a);
            } else if json {
                println!("{}", a.text);
            } else if let Some(l) = parse_reply::<api::List>(&a, "list") {
                print!("{}", render::list(&l));
            }
            Ok(exit(a.ok))
        }
        Cmd::List {
            config,
            namespace: None,
            json,
        } => {
            let cfg =
                scenario::ScenarioConfig::load(config.as_deref()).map_err(|e| anyhow!("{e}"))?;
            let l = local_list(&cfg);
            if json {
                println!("{}", serde_json::to_string(&l)?);
            } else {
                print!("{}", render::list(&l));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Swap {
            law,
            set,
            resume,
            blend_ticks,
            target,
        } => {
            let mut r = ControlRequest::new(RequestKind::Swap, &law, &set.join("\n"));
            if resume {
                r.flags |= REQUEST_RESUME;
            }
            r.blend_ticks = blend_ticks;
            answer(&target, r)
        }
        Cmd::Set { set, target } => answer(
            &target,
            ControlRequest::new(RequestKind::Set, "", &set.join("\n")),
        ),
        Cmd::Status { json, target } => {
            let a = request(&target, ControlRequest::new(RequestKind::Status, "", ""))?;
            if !a.ok {
                say(&a);
            } else if json {
                println!("{}", a.text);
            } else if let Some(s) = parse_reply::<api::Status>(&a, "status") {
                print!("{}", render::status(&s));
            }
            Ok(exit(a.ok))
        }
        Cmd::SaveState {
            path,
            force,
            target,
        } => save_state(&path, force, &target),
        Cmd::LoadState {
            path,
            blend_ticks,
            target,
        } => load_state(&path, blend_ticks, &target),
        Cmd::Reset { target } => answer(&target, ControlRequest::new(RequestKind::Reset, "", "")),
        Cmd::Stats { json, target } => {
            let mut sub = StatsSub::new(&target)?;
            let Some(st) = sub.next(&target) else {
                return Err(NoAnswer(format!(
                    "no stats from namespace {:?} within {} s (is the daemon running?)",
                    target.namespace, target.timeout
                ))
                .into());
            };
            let snap = api::StatsSnapshot::from(&st);
            if json {
                println!("{}", serde_json::to_string(&snap)?);
            } else {
                print!("{}", render::stats(&snap));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Monitor { count, target } => {
            rt_timing::shutdown::install();
            let mut sub = StatsSub::new(&target)?;
            let mut n = 0;
            while count.is_none_or(|c| n < c) && !rt_timing::shutdown::requested() {
                let Some(st) = sub.next(&target) else {
                    if rt_timing::shutdown::requested() {
                        break;
                    }
                    return Err(NoAnswer(format!(
                        "no stats from namespace {:?} within {} s",
                        target.namespace, target.timeout
                    ))
                    .into());
                };
                // clear the screen and redraw in place
                print!(
                    "\x1b[H\x1b[2J{}",
                    render::stats(&api::StatsSnapshot::from(&st))
                );
                println!(
                    "(armctl monitor, namespace {}; Ctrl-C to quit)",
                    target.namespace
                );
                n += 1;
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Probe {
            seconds,
            config,
            json,
        } => probe(seconds, config.as_deref(), json),
        Cmd::Clock { after_ms } => {
            println!("{}", rt_timing::now_ns() + after_ms * 1_000_000);
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Summary {
            controller,
            plant,
            trajectory,
            out,
        } => {
            let mut merged = read_json(&controller)?;
            let obj = merged
                .as_object_mut()
                .ok_or_else(|| anyhow!("{}: not a JSON object", controller.display()))?;
            if let Some(p) = &plant {
                let p = read_json(p)?;
                obj.insert(
                    "e2e_ns".into(),
                    p.get("e2e_ns").cloned().unwrap_or(Value::Null),
                );
                obj.insert("plant".into(), p);
            }
            if let Some(t) = &trajectory {
                obj.insert("trajectory".into(), read_json(t)?);
            }
            print!("{}", render::summary(&merged));
            if let Some(o) = out {
                scenario::write_json(&o, &merged).with_context(|| o.display().to_string())?;
                println!("summary written to {}", o.display());
            }
            // A run that lost output is not a success, whatever else it did.
            let lost = merged
                .get("outputs_failed")
                .and_then(Value::as_array)
                .is_some_and(|a| !a.is_empty());
            Ok(if lost {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            })
        }
        Cmd::Cleanup { namespace, json } => cleanup(namespace.as_deref(), json),
    }
}

/// `armctl cleanup` removed dead nodes (and nothing failed or is left): a
/// script tells this apart from "nothing to remove" (0) and from a failure (1).
const CLEANED: u8 = 3;

/// `armctl cleanup [--namespace NS] [--json]`.
fn cleanup(namespace: Option<&str>, json: bool) -> anyhow::Result<ExitCode> {
    let (mut removed, mut failed) = ipc_types::cleanup_dead_nodes();
    let mut left = Vec::new();
    if let Some(ns) = namespace {
        let ns = ipc_types::Namespace::new(ns)?;
        // An observer still attached (an `armctl stats` or `monitor`
        // started just before the system stopped) keeps a service alive
        // until it notices and exits, within its --timeout (2 s by
        // default): give such live users a bounded moment, cleaning any
        // that die meanwhile, before calling what is left a leak.
        let deadline = std::time::Instant::now() + CLEANUP_GRACE;
        left = ipc_types::services_left(&ns);
        while !left.is_empty() && std::time::Instant::now() < deadline {
            std::thread::sleep(std::time::Duration::from_millis(50));
            let (r, f) = ipc_types::cleanup_dead_nodes();
            removed += r;
            failed += f;
            left = ipc_types::services_left(&ns);
        }
    }
    if removed + failed > 0 {
        eprintln!("armctl cleanup: removed {removed} dead node(s), {failed} failed");
    } else {
        eprintln!("armctl cleanup: no dead node to remove");
    }
    if !left.is_empty() {
        eprintln!(
            "armctl cleanup: services still present {} s after the stop: {} \
             (held by a process that is still running, or leaked)",
            CLEANUP_GRACE.as_secs(),
            left.join(", ")
        );
    }
    let code = if failed > 0 || !left.is_empty() {
        REJECTED
    } else if removed > 0 {
        CLEANED
    } else {
        0
    };
    if json {
        println!(
            "{}",
            serde_json::json!({
                "removed": removed,
                "failed": failed,
                "namespace": namespace,
                "services_left": left,
                "exit": code,
            })
        );
    }
    Ok(ExitCode::from(code))
}

/// How long `armctl cleanup --namespace` waits for live users of the
/// namespace's services (observers finishing) to leave.
const CLEANUP_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn no_daemon_is_exit_2_and_every_other_failure_exit_1() {
        let e: anyhow::Error = NoAnswer("no controller daemon".into()).into();
        assert_eq!(failure_code(&e), NO_DAEMON);
        // Context on top does not hide it.
        assert_eq!(failure_code(&e.context("status")), NO_DAEMON);
        assert_eq!(failure_code(&anyhow!("bad --seconds")), REJECTED);
        let t = Target {
            namespace: "x".into(),
            timeout: -1.0,
        };
        // An invalid timeout never waits; it is reported like a daemon that
        // did not answer, as before.
        let e: anyhow::Error = request(&t, ControlRequest::new(RequestKind::Status, "", ""))
            .unwrap_err()
            .into();
        assert_eq!(failure_code(&e), NO_DAEMON);
    }

    #[test]
    fn a_reply_that_does_not_parse_is_none_not_a_panic() {
        let a = Answer {
            ok: true,
            text: "{\"controller\": 3}".into(),
            tick: 0,
        };
        assert!(parse_reply::<api::Status>(&a, "status").is_none());
    }
}
