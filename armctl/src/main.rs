//! armctl: the operator's command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use serde_json::{json, Value};

#[derive(Debug, Parser)]
#[command(
    name = "armctl",
    version,
    about = "Operate the robot-arm control system"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// List the control laws with their parameters and defaults.
    List {
        /// Scenario whose [laws.*] values to show (default: canonical).
        #[arg(long)]
        config: Option<PathBuf>,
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
    /// Remove resources left by killed processes; with --namespace, exit non-zero
    /// if any service of that namespace is still present afterwards.
    Cleanup {
        #[arg(long)]
        namespace: Option<String>,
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
            eprintln!("armctl: {e}");
            ExitCode::FAILURE
        }
    }
}

fn read_json(p: &PathBuf) -> Result<Value, String> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

fn run(cli: Cli) -> Result<ExitCode, String> {
    match cli.cmd {
        Cmd::List { config } => {
            let cfg =
                scenario::ScenarioConfig::load(config.as_deref()).map_err(|e| e.to_string())?;
            for l in control_laws::REGISTRY {
                println!("{:<20} {}", l.name, l.summary);
                let mut params = (l.defaults)();
                for (k, v) in cfg.law_params(l.name) {
                    params.insert(k, v);
                }
                for (k, doc) in l.param_docs {
                    let v = params.get(*k).map(|v| v.to_string()).unwrap_or_default();
                    println!("    {k:<18} = {v:<14} {doc}");
                }
            }
            println!(
                "\nshared by every law: gains.kp = {:?}, gains.kv = {:?}",
                cfg.gains.kp, cfg.gains.kv
            );
            Ok(ExitCode::SUCCESS)
        }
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
                .ok_or("controller summary is not a JSON object")?;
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
            print_human(&merged);
            if let Some(o) = out {
                std::fs::write(&o, serde_json::to_string_pretty(&merged).unwrap() + "\n")
                    .map_err(|e| format!("{}: {e}", o.display()))?;
                println!("summary written to {}", o.display());
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Cleanup { namespace } => {
            let (removed, failed) = ipc_types::cleanup_dead_nodes();
            if removed + failed > 0 {
                eprintln!("armctl cleanup: removed {removed} dead node(s), {failed} failed");
            }
            if let Some(ns) = namespace {
                let ns = ipc_types::Namespace::new(&ns).map_err(|e| e.to_string())?;
                let left = ipc_types::services_left(&ns);
                if !left.is_empty() {
                    eprintln!(
                        "armctl cleanup: services still present: {}",
                        left.join(", ")
                    );
                    return Ok(ExitCode::FAILURE);
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn us(v: &Value, key: &str, q: &str) -> String {
    v.get(key)
        .and_then(|d| d.get(q))
        .and_then(Value::as_f64)
        .map(|x| format!("{:.1}", x / 1e3))
        .unwrap_or("-".into())
}

fn print_human(s: &Value) {
    let f = |k: &str| s.get(k).cloned().unwrap_or(json!(null));
    println!("== run summary ==");
    println!(
        "controller {}  mode {}  rate {} Hz  {} ticks ({} s simulated)  exit: {}",
        f("controller"),
        f("mode"),
        f("rate_hz"),
        f("ticks"),
        f("duration_s"),
        f("exit")
    );
    let g = |k: &str| s.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    println!("I1 = {:.3e}   I2 = {:.3e}   (eqs 45-46)", g("i1"), g("i2"));
    println!(
        "max|e1| = {:.3e} rad   max|e2| = {:.3e} rad",
        g("max_abs_e1"),
        g("max_abs_e2")
    );
    println!(
        "deadline misses {}   missing setpoints {}   stale states {}   rejected messages {}",
        f("deadline_misses"),
        f("missing_setpoints"),
        f("stale_states"),
        f("rejected_messages")
    );
    println!(
        "{:<18} {:>9} {:>9} {:>9} {:>9}   (µs)",
        "", "p50", "p99", "p99.9", "max"
    );
    for k in [
        "wake_lateness_ns",
        "period_ns",
        "compute_ns",
        "state_age_ns",
        "e2e_ns",
    ] {
        if s.get(k).is_some_and(|v| !v.is_null()) {
            println!(
                "{:<18} {:>9} {:>9} {:>9} {:>9}",
                k.trim_end_matches("_ns"),
                us(s, k, "p50"),
                us(s, k, "p99"),
                us(s, k, "p999"),
                us(s, k, "max")
            );
        }
    }
    if let Some(p) = s.get("plant") {
        println!(
            "plant: {} steps, {} late commands, {} zero-torque steps",
            p.get("steps").cloned().unwrap_or(json!(null)),
            p.get("late_commands").cloned().unwrap_or(json!(null)),
            p.get("zero_torque_steps").cloned().unwrap_or(json!(null))
        );
    }
}
