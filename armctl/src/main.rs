//! armctl: the operator's command line.

use std::path::PathBuf;
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use ipc_types::{ControlRequest, RequestKind, REQUEST_RESUME};
use serde_json::{json, Value};

/// Exit codes: 0 accepted, 1 rejected by the daemon, 2 no daemon answered.
const REJECTED: u8 = 1;
const NO_DAEMON: u8 = 2;

fn exit(ok: bool) -> ExitCode {
    if ok {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(REJECTED)
    }
}

/// Why a request got no answer (exit code 2).
struct NoAnswer(String);

/// Sends one request and waits (bounded) for the reply: (accepted, text, tick).
fn request(t: &Target, req: ControlRequest) -> Result<(bool, String, u64), String> {
    match request_inner(t, req) {
        Ok(r) => Ok(r),
        Err(NoAnswer(m)) => {
            eprintln!("armctl: {m}");
            std::process::exit(NO_DAEMON as i32);
        }
    }
}

/// True if no live server is left on the control service: dead nodes (a
/// SIGKILLed daemon) are cleaned first, so a dead server does not count.
fn server_gone(svc: &ipc_types::ControlService) -> bool {
    use iceoryx2::prelude::PortFactory;
    let mut dead = false;
    let _ = svc.nodes(|state| {
        if matches!(state, iceoryx2::prelude::NodeState::Dead(_)) {
            dead = true;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if dead {
        ipc_types::cleanup_dead_nodes();
    }
    svc.dynamic_config().number_of_servers() == 0
}

fn request_inner(t: &Target, req: ControlRequest) -> Result<(bool, String, u64), NoAnswer> {
    let fail = |m: String| NoAnswer(m);
    if !(t.timeout.is_finite() && t.timeout > 0.0) {
        return Err(fail(format!("--timeout {}: must be > 0", t.timeout)));
    }
    let ns = ipc_types::Namespace::new(&t.namespace).map_err(|e| fail(e.to_string()))?;
    let node = ipc_types::create_node("armctl").map_err(|e| fail(e.to_string()))?;
    let svc = ipc_types::control_service(&node, &ns).map_err(|e| fail(e.to_string()))?;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs_f64(t.timeout);
    // Every client slot taken (other operators' requests in flight): wait for
    // one within the timeout, then say the service is busy. That is a refusal
    // (exit 1), not "no daemon answered" (exit 2).
    let client = loop {
        use iceoryx2::service::port_factory::client::ClientCreateError;
        match svc.client_builder().create() {
            Ok(c) => break c,
            Err(ClientCreateError::ExceedsMaxSupportedClients)
                if std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(std::time::Duration::from_millis(10));
            }
            Err(ClientCreateError::ExceedsMaxSupportedClients) => {
                return Ok((
                    false,
                    format!(
                        "the control service of namespace {:?} is busy: every client slot stayed \
                         taken for --timeout {} s; try again",
                        t.namespace, t.timeout
                    ),
                    0,
                ));
            }
            Err(e) => return Err(fail(format!("cannot create client: {e:?}"))),
        }
    };
    // A request sent while no server is connected is never delivered: wait for one.
    loop {
        let pending = client
            .send_copy(req)
            .map_err(|e| fail(format!("cannot send: {e:?}")))?;
        if pending.number_of_server_connections() > 0 {
            let mut last_check = std::time::Instant::now();
            loop {
                match pending.receive() {
                    Ok(Some(reply)) => {
                        return Ok((
                            reply.ok == 1,
                            reply
                                .text()
                                .map(str::to_string)
                                .unwrap_or_else(|e| format!("(unreadable reply text: {e})")),
                            reply.tick,
                        ))
                    }
                    Ok(None) => {}
                    Err(e) => return Err(fail(format!("receiving the reply failed: {e:?}"))),
                }
                // A daemon killed while it holds our request never answers, and
                // while we wait our client keeps the control service alive (so
                // `armctl cleanup` reports it left). Notice the death, remove its
                // resources, and go.
                if last_check.elapsed() >= std::time::Duration::from_millis(100) {
                    last_check = std::time::Instant::now();
                    if server_gone(&svc) {
                        return Err(fail(format!(
                            "the controller daemon of namespace {:?} went away before answering (killed?); its resources were removed",
                            t.namespace
                        )));
                    }
                }
                if std::time::Instant::now() >= deadline {
                    return Err(fail(format!(
                        "no reply from the controller daemon of namespace {:?} within {} s",
                        t.namespace, t.timeout
                    )));
                }
                std::thread::sleep(std::time::Duration::from_millis(2));
            }
        }
        if std::time::Instant::now() >= deadline {
            return Err(fail(format!(
                "no controller daemon is running in namespace {:?} (waited {} s)",
                t.namespace, t.timeout
            )));
        }
        std::thread::sleep(std::time::Duration::from_millis(20));
    }
}

/// Prints the daemon's one-line answer and maps it to the exit code.
fn answer(t: &Target, req: ControlRequest) -> Result<ExitCode, String> {
    let (ok, text, _) = request(t, req)?;
    if ok {
        println!("{text}");
    } else {
        eprintln!("{text}");
    }
    Ok(exit(ok))
}

fn print_status(text: &str) {
    let Ok(v) = serde_json::from_str::<Value>(text) else {
        println!("{text}");
        return;
    };
    let g = |k: &str| v.get(k).cloned().unwrap_or(Value::Null);
    println!("controller   {}", g("controller"));
    println!("tick         {}  (t = {} s)", g("tick"), g("t"));
    println!("safe_state   {}", g("safe_state"));
    println!("since swap   {} s", g("since_last_swap_s"));
    println!(
        "swaps        {}",
        v.get("swaps")
            .and_then(Value::as_array)
            .map(|a| a.len())
            .unwrap_or(0)
    );
    println!("misses       {}", g("deadline_misses"));
    println!("state gaps   {}", gap_text("state", v.get("state_gaps")));
    println!(
        "sp. gaps     {}",
        gap_text("setpoint", v.get("setpoint_gaps"))
    );
    if let Some(l) = v.get("loop") {
        for k in [
            "wake_lateness_ns",
            "compute_ns",
            "state_age_ns",
            "tick_work_ns",
            "swap_tick_work_ns",
        ] {
            println!(
                "{:<18} p50 {:>8} p99 {:>8} max {:>8} ns",
                k, l[k]["p50"], l[k]["p99"], l[k]["max"]
            );
        }
    }
}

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

#[derive(Debug, clap::Args)]
struct Target {
    /// Namespace of the system to talk to.
    #[arg(long, default_value = "default", value_name = "NS")]
    namespace: String,
    /// Give up when the daemon has not answered within this many seconds.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    timeout: f64,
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
    /// Save the running law's learned state (θ̂, Γ, network weights) to a file.
    SaveState {
        path: PathBuf,
        #[command(flatten)]
        target: Target,
    },
    /// Swap to the law and learned state saved in a file.
    LoadState {
        path: PathBuf,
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

/// `armctl probe`: one line, a warning when the machine stalls past the grace.
fn probe(seconds: f64, config: Option<&std::path::Path>, json: bool) -> Result<ExitCode, String> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
        return Err(format!("--seconds {seconds}: must be in (0, 3600]"));
    }
    let cfg = scenario::ScenarioConfig::load(config).map_err(|e| e.to_string())?;
    let r = rt_timing::probe::stalls(seconds, cfg.timing.rate_hz as u32);
    if json {
        println!("{}", serde_json::to_string(&r).map_err(|e| e.to_string())?);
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

fn read_json(p: &PathBuf) -> Result<Value, String> {
    let text = std::fs::read_to_string(p).map_err(|e| format!("{}: {e}", p.display()))?;
    serde_json::from_str(&text).map_err(|e| format!("{}: {e}", p.display()))
}

fn run(cli: Cli) -> Result<ExitCode, String> {
    match cli.cmd {
        Cmd::List {
            namespace: Some(ns),
            ..
        } => {
            let target = Target {
                namespace: ns,
                timeout: 2.0,
            };
            let (ok, text, _) = request(&target, ControlRequest::new(RequestKind::List, "", ""))?;
            println!("{text}");
            Ok(exit(ok))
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
            let (ok, text, _) = request(&target, ControlRequest::new(RequestKind::Status, "", ""))?;
            if json || !ok {
                println!("{text}");
            } else {
                print_status(&text);
            }
            Ok(exit(ok))
        }
        Cmd::SaveState { path, target } => {
            let abs = std::path::absolute(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            answer(
                &target,
                ControlRequest::new(RequestKind::SaveState, "", &abs.display().to_string()),
            )
        }
        Cmd::LoadState { path, target } => {
            let abs = std::path::absolute(&path).map_err(|e| format!("{}: {e}", path.display()))?;
            answer(
                &target,
                ControlRequest::new(RequestKind::LoadState, "", &abs.display().to_string()),
            )
        }
        Cmd::Reset { target } => answer(&target, ControlRequest::new(RequestKind::Reset, "", "")),
        Cmd::Stats { json, target } => {
            let mut sub = StatsSub::new(&target)?;
            let Some(st) = sub.next(&target)? else {
                eprintln!(
                    "armctl: no stats from namespace {:?} within {} s (is the daemon running?)",
                    target.namespace, target.timeout
                );
                return Ok(ExitCode::from(NO_DAEMON));
            };
            if json {
                println!("{}", stats_json(&st));
            } else {
                print!("{}", stats_text(&st));
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::Monitor { count, target } => {
            rt_timing::shutdown::install();
            let mut sub = StatsSub::new(&target)?;
            let mut n = 0;
            while count.is_none_or(|c| n < c) && !rt_timing::shutdown::requested() {
                match sub.next(&target)? {
                    Some(st) => {
                        // clear the screen and redraw in place
                        print!("\x1b[H\x1b[2J{}", stats_text(&st));
                        println!(
                            "(armctl monitor, namespace {}; Ctrl-C to quit)",
                            target.namespace
                        );
                        n += 1;
                    }
                    None => {
                        eprintln!(
                            "armctl: no stats from namespace {:?} within {} s",
                            target.namespace, target.timeout
                        );
                        return Ok(ExitCode::from(NO_DAEMON));
                    }
                }
            }
            Ok(ExitCode::SUCCESS)
        }
        Cmd::List {
            config,
            namespace: None,
        } => {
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
                scenario::write_json(&o, &merged).map_err(|e| format!("{}: {e}", o.display()))?;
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
        Cmd::Cleanup { namespace } => {
            let (removed, failed) = ipc_types::cleanup_dead_nodes();
            if removed + failed > 0 {
                eprintln!("armctl cleanup: removed {removed} dead node(s), {failed} failed");
            }
            if let Some(ns) = namespace {
                let ns = ipc_types::Namespace::new(&ns).map_err(|e| e.to_string())?;
                // An observer still attached (an `armctl stats` or `monitor`
                // started just before the system stopped) keeps a service alive
                // until it notices and exits, within its --timeout (2 s by
                // default): give such live users a bounded moment, cleaning any
                // that die meanwhile, before calling what is left a leak.
                let deadline = std::time::Instant::now() + CLEANUP_GRACE;
                let mut left = ipc_types::services_left(&ns);
                while !left.is_empty() && std::time::Instant::now() < deadline {
                    std::thread::sleep(std::time::Duration::from_millis(50));
                    ipc_types::cleanup_dead_nodes();
                    left = ipc_types::services_left(&ns);
                }
                if !left.is_empty() {
                    eprintln!(
                        "armctl cleanup: services still present {} s after the stop: {} \
                         (held by a process that is still running, or leaked)",
                        CLEANUP_GRACE.as_secs(),
                        left.join(", ")
                    );
                    return Ok(ExitCode::FAILURE);
                }
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// How long `armctl cleanup --namespace` waits for live users of the
/// namespace's services (observers finishing) to leave.
const CLEANUP_GRACE: std::time::Duration = std::time::Duration::from_secs(5);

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
    if s.get("mode").and_then(Value::as_str) == Some("lockstep") && g("loop_wall_s") > 0.0 {
        println!(
            "lockstep throughput: {:.1} simulated s per wall s",
            g("duration_s") / g("loop_wall_s")
        );
    }
    println!(
        "max|e1| = {:.3e} rad   max|e2| = {:.3e} rad",
        g("max_abs_e1"),
        g("max_abs_e2")
    );
    println!(
        "deadline misses {}   missing setpoints {}   stale states {}   rejected messages {}   dropped records {}",
        f("deadline_misses"),
        f("missing_setpoints"),
        f("stale_states"),
        f("rejected_messages"),
        f("dropped_records")
    );
    if let Some(o) = s
        .get("outputs_failed")
        .and_then(Value::as_array)
        .filter(|a| !a.is_empty())
    {
        println!(
            "OUTPUT LOST: {}",
            serde_json::to_string(o).unwrap_or_default()
        );
    }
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
        "tick_work_ns",
        "swap_tick_work_ns",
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
    if let Some(sw) = s
        .get("swaps")
        .and_then(Value::as_array)
        .filter(|a| !a.is_empty())
    {
        let step = sw
            .iter()
            .filter_map(|w| w.get("torque_step").and_then(Value::as_array))
            .flat_map(|a| a.iter().filter_map(Value::as_f64))
            .fold(0.0, f64::max);
        println!("swaps: {} (largest torque step {:.3} N m)", sw.len(), step);
    }
    if let Some(ss) = s.get("safe_state").filter(|v| !v.is_null()) {
        println!("safe state at the end: {ss}");
    }
    if let Some(a) = s
        .get("alarms")
        .and_then(Value::as_array)
        .filter(|a| !a.is_empty())
    {
        println!("alarms: {}", serde_json::to_string(a).unwrap_or_default());
    }
    println!(
        "allocations on the control loop: {} ours, {} inside iceoryx2 publish",
        f("loop_allocations"),
        f("ipc_publish_allocations")
    );
    println!(
        "input gaps (README, \"Watchdogs\"): {}   {}",
        gap_text("state", s.get("state_gaps")),
        gap_text("setpoint", s.get("setpoint_gaps"))
    );
    if let Some(p) = s.get("plant") {
        println!(
            "plant: {} steps, {} late commands, {} zero-torque steps, {}",
            p.get("steps").cloned().unwrap_or(json!(null)),
            p.get("late_commands").cloned().unwrap_or(json!(null)),
            p.get("zero_torque_steps").cloned().unwrap_or(json!(null)),
            gap_text("command", p.get("command_gaps"))
        );
    }
}

/// "state: 12 bridged (0 past the grace, longest 4.1 ms), 0 latched".
fn gap_text(what: &str, g: Option<&Value>) -> String {
    let Some(g) = g.filter(|g| g.is_object()) else {
        return format!("{what}: -");
    };
    let n = |k: &str| g.get(k).and_then(Value::as_u64).unwrap_or(0);
    format!(
        "{what}: {} bridged ({} past the grace, longest {:.1} ms), {} latched",
        n("bridged"),
        n("over_grace"),
        n("max_ns") as f64 * 1e-6,
        n("latched")
    )
}

/// A subscriber to the daemon's rolling stats.
struct StatsSub {
    _node: ipc_types::IpcNode,
    sub: ipc_types::Sub<ipc_types::LoopStats>,
    last_tick: Option<u64>,
}

impl StatsSub {
    fn new(t: &Target) -> Result<Self, String> {
        let ns = ipc_types::Namespace::new(&t.namespace).map_err(|e| e.to_string())?;
        // Only a daemon creates its stats topic: an observer that created it
        // would keep a stopped system's service alive, and wait for nothing.
        let name = ns.service(ipc_types::topic::STATS);
        if !ipc_types::services_left(&ns).contains(&name) {
            return Err(format!(
                "no controller daemon is running in namespace {:?} (no {name} service)",
                t.namespace
            ));
        }
        let node = ipc_types::create_node("armctl").map_err(|e| e.to_string())?;
        let f = ipc_types::stats_service(&node, &ns).map_err(|e| e.to_string())?;
        let sub = ipc_types::subscriber(&f, "stats", 1).map_err(|e| e.to_string())?;
        Ok(Self {
            _node: node,
            sub,
            last_tick: None,
        })
    }

    /// The next summary newer than the last one seen, waiting at most the
    /// timeout (plus the one-second publishing period).
    fn next(&mut self, t: &Target) -> Result<Option<ipc_types::LoopStats>, String> {
        let deadline =
            std::time::Instant::now() + std::time::Duration::from_secs_f64(t.timeout + 1.0);
        while std::time::Instant::now() < deadline {
            if rt_timing::shutdown::requested() {
                return Ok(None);
            }
            let mut newest = None;
            while let Ok(Some(s)) = self.sub.receive() {
                newest = Some(*s);
            }
            if let Some(s) = newest {
                if self.last_tick != Some(s.tick) {
                    self.last_tick = Some(s.tick);
                    return Ok(Some(s));
                }
            }
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        Ok(None)
    }
}

fn dist_v(d: &ipc_types::DistNs) -> Value {
    json!({"count": d.count, "p50": d.p50, "p99": d.p99, "p999": d.p999, "max": d.max})
}

fn gaps_v(g: &ipc_types::GapCounts) -> Value {
    json!({"bridged": g.bridged, "over_grace": g.over_grace, "max_ns": g.max_ns, "latched": g.latched})
}

fn stats_json(s: &ipc_types::LoopStats) -> Value {
    json!({
        "controller": s.controller.as_str(),
        "tick": s.tick,
        "t": s.t,
        "e": s.e,
        "max_abs_e": s.max_abs_e,
        "deadline_misses": s.deadline_misses,
        "swaps": s.swaps,
        "safe_state": control_laws::control_core::SafeCause::from_code(s.safe_state).map(|c| c.as_str()),
        "dropped_records": s.dropped_records,
        "rejected_messages": s.rejected_messages,
        "publish_failures": s.publish_failures,
        "state_gaps": gaps_v(&s.state_gaps),
        "setpoint_gaps": gaps_v(&s.setpoint_gaps),
        "last_second": {
            "wake_lateness_ns": dist_v(&s.wake_lateness),
            "period_ns": dist_v(&s.period),
            "compute_ns": dist_v(&s.compute),
            "state_age_ns": dist_v(&s.state_age),
            "tick_work_ns": dist_v(&s.work),
        }
    })
}

fn stats_text(s: &ipc_types::LoopStats) -> String {
    let mut o = String::new();
    o += &format!(
        "law {}   tick {}   t = {:.2} s   swaps {}   deadline misses {}   safe state {}\n",
        s.controller.as_str(),
        s.tick,
        s.t,
        s.swaps,
        s.deadline_misses,
        match (
            s.safe_state,
            control_laws::control_core::SafeCause::from_code(s.safe_state)
        ) {
            (0, _) => "none".to_string(),
            (_, Some(c)) => format!("hold ({})", c.as_str()),
            (code, None) => format!("unknown code {code}"),
        }
    );
    if s.rejected_messages > 0 || s.publish_failures > 0 {
        o += &format!(
            "rejected input messages {}   samples not published {}\n",
            s.rejected_messages, s.publish_failures
        );
    }
    if s.dropped_records > 0 {
        o += &format!(
            "DROPPED RECORDS {}: ticks the daemon's reporter never got (statistics and series miss them)\n",
            s.dropped_records
        );
    }
    o += &format!(
        "input gaps over the run: {}   {}\n",
        gap_text("state", Some(&gaps_v(&s.state_gaps))),
        gap_text("setpoint", Some(&gaps_v(&s.setpoint_gaps)))
    );
    o += &format!(
        "e1 = {:+.3e} rad (max {:.3e})   e2 = {:+.3e} rad (max {:.3e})   over the last second\n",
        s.e[0], s.max_abs_e[0], s.e[1], s.max_abs_e[1]
    );
    o += &format!(
        "{:<16} {:>8} {:>10} {:>10} {:>10} {:>10}   (µs, last second)\n",
        "", "n", "p50", "p99", "p99.9", "max"
    );
    for (name, d) in [
        ("wake lateness", &s.wake_lateness),
        ("period", &s.period),
        ("compute", &s.compute),
        ("state age", &s.state_age),
        ("tick work", &s.work),
    ] {
        let us = |x: u64| format!("{:.2}", x as f64 / 1e3);
        o += &format!(
            "{:<16} {:>8} {:>10} {:>10} {:>10} {:>10}\n",
            name,
            d.count,
            us(d.p50),
            us(d.p99),
            us(d.p999),
            us(d.max)
        );
    }
    o
}
