//! `arm-launch`: starts the three processes of one system, prints the
//! controller's status line, stops them in order on Ctrl-C/SIGTERM, leaves no
//! process and no iceoryx2 resource behind, and prints a summary at the end.
//! `scripts/launch.sh` builds and then runs it, with the same options.

use std::ffi::OsString;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;

use launcher::{
    parse_restart, BinDir, Child, ChildSpec, Event, Mode, Output, Pinning, Process, RunOptions,
    StopSignals, SystemBuilder,
};

const USAGE: &str = "\
usage: scripts/launch.sh [options] [-- extra controller-daemon options]
       arm-launch [options] [-- extra controller-daemon options]

  --controller NAME     control law (default ct-nominal; `armctl list` shows all)
  --mode MODE           realtime (default) or lockstep
  --rate-hz HZ          control rate (default: the scenario's, 1000)
  --duration S          simulated seconds; 0 = until Ctrl-C (default 0; lockstep needs > 0)
  --namespace NS        service-name prefix (default: arm-<pid>)
  --config PATH         scenario TOML (default: config/canonical.toml, compiled in);
                        a bare name not found here is looked up in the tree's config/
  --traj-sine A1,W1,A2,W2   trajectory q1d = A1 sin(W1 t), q2d = A2 sin(W2 t)
  --traj-file PATH      trajectory TOML ([trajectory] table)
  --traj-csv PATH       trajectory CSV playback
  --traj-random SEED    reproducible random sum of sines from SEED (3 terms per
                        joint, |q_d| <= 0.8 rad, omega <= 4 rad/s)
  --swap-at T:LAW       swap to LAW at simulated time T s (repeatable; T:LAW:key=value,...
                        sets parameters); exact ticks, so lockstep runs stay deterministic
  --blend-ticks N       blend old and new torque over N ticks at each swap (default 0)
  --summary-json PATH   write the merged JSON summary here
  --out-dir DIR         where the processes' logs and summaries go (default: a temp dir)
  --record PATH         record every topic into this MCAP file (docs/recording.md): the
                        recorder starts before tick 0 and stops last, finalising the file
  --restart PROC=POLICY what to do when PROC (plant, controller, trajectory) fails
                        (repeatable): `never` (the default for all three: any process
                        that fails stops the whole system), `on-failure` or
                        `on-failure,max=N`: start it again with the same arguments on
                        the same time origin (at most N times; after 100 ms, doubling
                        for quick failures in a row up to 3.2 s). Realtime only. A
                        restarted plant leaves the controller in hold (stale_state)
                        until `armctl reset --namespace NS`
  --handshake H         lockstep hand-over: auto (default: hybrid with two or more CPUs),
                        hybrid (poll up to 50 us, then block on the event) or event
                        (block at once); see docs/benchmarks.md, Lockstep hand-over
  --no-pin              lockstep: do not pin (by default, hybrid: plant on CPU 0 and
                        controller on CPU 1, polling each other; event: plant and
                        controller share CPU 0 and trajectory-gen takes CPU 1, since a
                        wake-up on another, halted vCPU costs ~35 us per hop on this VM)
  --bin-dir DIR         where the binaries are (default: next to this launcher, else
                        $CARGO_TARGET_DIR/release, else target/release)
  --no-build            launch.sh: do not run `cargo build --release` first
                        (arm-launch itself never builds)
  --no-probe            realtime: skip the 0.5 s timer probe that warns when this
                        machine stalls a 1 kHz loop beyond the watchdog grace
  -h, --help            this text

Ctrl-C or SIGTERM at any moment stops the system in order (the controller first,
then the plant and the trajectory; SIGKILL after 5 s) and exits 0.
Exit status: 0 if all three processes ended cleanly, non-zero otherwise
(2: bad options).
";

/// The options, with the meaning of launch.sh's.
#[derive(Debug, Default)]
struct Options {
    controller: Option<String>,
    mode: Option<String>,
    rate: Option<String>,
    duration: Option<String>,
    namespace: Option<String>,
    config: Option<PathBuf>,
    traj: Vec<OsString>,
    summary: Option<PathBuf>,
    swaps: Vec<(bool, OsString)>,
    out_dir: Option<PathBuf>,
    record: Option<PathBuf>,
    restart: Vec<String>,
    bin_dir: Option<PathBuf>,
    no_pin: bool,
    handshake: Option<String>,
    no_probe: bool,
    help: bool,
    extra: Vec<OsString>,
}

#[derive(Debug, thiserror::Error)]
enum UsageError {
    #[error("unknown option '{0}' (see --help)")]
    Unknown(String),
    #[error("{0} needs a value (see --help)")]
    MissingValue(String),
    #[error("--mode '{0}': want realtime or lockstep")]
    Mode(String),
    #[error("--duration '{0}': want seconds >= 0")]
    Duration(String),
    #[error("--traj-random '{0}': want a seed, an integer in [0, 2^64)")]
    Seed(String),
    #[error(transparent)]
    Restart(#[from] launcher::PolicyError),
    #[error("{0}")]
    Launch(#[from] launcher::LaunchError),
}

fn parse(args: Vec<OsString>) -> Result<Options, UsageError> {
    let mut o = Options::default();
    let mut it = args.into_iter();
    while let Some(a) = it.next() {
        let s = a.to_string_lossy().into_owned();
        let mut value = || it.next().ok_or_else(|| UsageError::MissingValue(s.clone()));
        match s.as_str() {
            "--controller" => o.controller = Some(value()?.to_string_lossy().into()),
            "--mode" => o.mode = Some(value()?.to_string_lossy().into()),
            "--rate-hz" => o.rate = Some(value()?.to_string_lossy().into()),
            "--duration" => o.duration = Some(value()?.to_string_lossy().into()),
            "--namespace" => o.namespace = Some(value()?.to_string_lossy().into()),
            "--config" => o.config = Some(value()?.into()),
            "--traj-sine" | "--traj-file" | "--traj-csv" => {
                let v = value()?;
                o.traj.push(a);
                o.traj.push(v);
            }
            "--traj-random" => {
                let v = value()?;
                let seed = v.to_string_lossy().into_owned();
                if seed.parse::<u64>().is_err() {
                    return Err(UsageError::Seed(seed));
                }
                o.traj.push(a);
                o.traj.push(v);
            }
            "--summary-json" => o.summary = Some(value()?.into()),
            "--swap-at" => o.swaps.push((true, value()?)),
            "--blend-ticks" => o.swaps.push((false, value()?)),
            "--out-dir" => o.out_dir = Some(value()?.into()),
            "--record" => o.record = Some(value()?.into()),
            "--restart" => o.restart.push(value()?.to_string_lossy().into()),
            "--bin-dir" => o.bin_dir = Some(value()?.into()),
            "--no-build" => {}
            "--no-pin" => o.no_pin = true,
            "--handshake" => o.handshake = Some(value()?.to_string_lossy().into()),
            "--no-probe" => o.no_probe = true,
            "-h" | "--help" => {
                o.help = true;
                return Ok(o);
            }
            "--" => {
                o.extra = it.collect();
                break;
            }
            _ => return Err(UsageError::Unknown(s)),
        }
    }
    Ok(o)
}

/// Writes a line, ignoring a closed reader (`| tee` ended by the same
/// Ctrl-C): the launcher must finish stopping the processes whatever happens
/// to its output.
fn out(line: &str) {
    let _ = writeln!(std::io::stdout(), "{line}");
}

fn err(line: &str) {
    let _ = writeln!(std::io::stderr(), "{line}");
}

fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// `path` relative to the working directory when it is below it.
fn shown(path: &Path) -> String {
    std::env::current_dir()
        .ok()
        .and_then(|cwd| path.strip_prefix(cwd).ok().map(Path::to_path_buf))
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or_else(|| path.to_path_buf())
        .display()
        .to_string()
}

/// Runs a side tool (the probe) to its end, or stops it when a signal comes.
/// Returns None if interrupted.
fn run_tool(spec: ChildSpec, signals: &StopSignals) -> Option<Result<bool, String>> {
    let mut c = match Child::spawn(spec) {
        Ok(c) => c,
        Err(e) => return Some(Err(e.to_string())),
    };
    loop {
        if signals.requested().is_some() {
            c.stop(Duration::from_secs(1));
            return None;
        }
        if let Some(e) = c.try_reap() {
            return Some(Ok(e.success()));
        }
        c.wait_or_signal(signals, Duration::from_secs(1));
    }
}

fn main() -> ExitCode {
    // Signals from the first instant: before anything else is done.
    let signals = match launcher::signals::install() {
        Ok(s) => s,
        Err(e) => {
            err(&format!("arm-launch: {e}"));
            return ExitCode::FAILURE;
        }
    };
    let mut argv = std::env::args_os();
    let prog = argv
        .next()
        .map(PathBuf::from)
        .and_then(|p| p.file_name().map(|f| f.to_string_lossy().into_owned()))
        .unwrap_or_else(|| "arm-launch".into());
    match launch(&prog, argv.collect(), signals) {
        Ok(code) => ExitCode::from(code),
        Err(e) => {
            err(&format!("{prog}: {e}"));
            ExitCode::from(2)
        }
    }
}

fn before_start(prog: &str, signals: &StopSignals) -> bool {
    if signals.requested().is_some() {
        err(&format!("{prog}: stopped before the run started"));
        return true;
    }
    false
}

/// `--config NAME` that is not a file here but one of the tree's scenarios
/// (`config/NAME`, next to the binaries' `target/release/../../config`):
/// that one, said once. Anything else is passed as given (the processes
/// name a missing file).
fn resolve_config(p: PathBuf, bin_dir: Option<&std::path::Path>) -> PathBuf {
    if p.exists() || p.is_absolute() || p.components().count() != 1 {
        return p;
    }
    let exe = std::env::current_exe().ok();
    let bins = bin_dir
        .map(std::path::Path::to_path_buf)
        .or_else(|| exe.as_ref().and_then(|e| e.parent().map(Into::into)));
    let mut candidates = vec![PathBuf::from("config").join(&p)];
    if let Some(b) = bins {
        candidates.push(b.join("../../config").join(&p));
    }
    match candidates.into_iter().find(|c| c.is_file()) {
        Some(c) => {
            eprintln!(
                "launch.sh: --config {}: no such file here, using {}",
                p.display(),
                c.display()
            );
            c
        }
        None => p,
    }
}

fn launch(prog: &str, args: Vec<OsString>, signals: StopSignals) -> Result<u8, UsageError> {
    let mut o = parse(args)?;
    if let Some(c) = o.config.take() {
        o.config = Some(resolve_config(c, o.bin_dir.as_deref()));
    }
    if o.help {
        out(USAGE.trim_end());
        return Ok(0);
    }
    let mode_s = o.mode.clone().unwrap_or_else(|| "realtime".into());
    let mode = Mode::parse(&mode_s).ok_or(UsageError::Mode(mode_s))?;
    let duration = match &o.duration {
        None => 0.0,
        Some(d) => d
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite() && *x >= 0.0)
            .ok_or_else(|| UsageError::Duration(d.clone()))?,
    };
    let ns = o
        .namespace
        .clone()
        .unwrap_or_else(|| format!("arm-{}", std::process::id()));
    let mut b = SystemBuilder::new(ns.clone()).mode(mode).duration(duration);
    if let Some(c) = &o.controller {
        b = b.controller(c);
    }
    if let Some(r) = &o.rate {
        b = b.rate_hz(r);
    }
    if let Some(c) = &o.config {
        b = b.config(c);
    }
    for (is_swap, v) in &o.swaps {
        b = if *is_swap {
            b.swap_at(v)
        } else {
            b.blend_ticks(v)
        };
    }
    b = b.trajectory(o.traj.iter().cloned());
    b = b.args(Process::Controller, o.extra.iter().cloned());
    if o.no_pin {
        b = b.pinning(Pinning::Off);
    }
    if let Some(h) = &o.handshake {
        b = b.handshake(h);
    }
    if let Some(r) = &o.record {
        b = b.record(r);
    }
    for r in &o.restart {
        let (p, policy) = parse_restart(r)?;
        b = b.restart(p, policy);
    }
    b.validate()?;

    let bins = match BinDir::locate(o.bin_dir.as_deref()) {
        Ok(d) => d,
        Err(e) => {
            err(&format!("{prog}: {e}"));
            return Ok(1);
        }
    };
    b = b.bin_dir(bins.clone());
    if let Some(d) = &o.out_dir {
        b = b.out_dir(d);
    }
    let outdir = match b.prepare_out_dir() {
        Ok(d) => d,
        Err(e) => {
            err(&format!("{prog}: {e}"));
            return Ok(1);
        }
    };
    if before_start(prog, &signals) {
        return Ok(0);
    }

    // Say what this machine can do before the watchdogs find out (realtime
    // only: lockstep has no clock to miss).
    if mode == Mode::Realtime && !o.no_probe {
        let mut spec = ChildSpec::new_tool(bins.armctl())
            .arg("probe")
            .stdout(Output::Inherit);
        if let Some(c) = &o.config {
            spec = spec.arg("--config").arg(c);
        }
        match run_tool(spec, &signals) {
            None => {
                err(&format!("{prog}: stopped before the run started"));
                return Ok(0);
            }
            Some(Ok(true)) => {}
            Some(Ok(false)) | Some(Err(_)) => {
                err(&format!("{prog}: the timer probe failed"));
                return Ok(1);
            }
        }
    }
    if before_start(prog, &signals) {
        return Ok(0);
    }

    out(&format!(
        "{prog}: namespace {ns}, {}; operate it with: {} status --namespace {ns}",
        mode.as_str(),
        shown(&bins.armctl())
    ));
    let mut sys = match b.spawn() {
        Ok(s) => s,
        Err(e) => {
            err(&format!("{prog}: {e}"));
            let _ = launcher::cleanup(&ns);
            return Ok(1);
        }
    };
    sys.watch_signals(signals);
    err(&format!(
        "{prog}: started {}; tick 0 in {} ms",
        Process::ALL
            .map(|p| format!("{p} (pid {})", sys.pid(p).unwrap_or(0)))
            .join(", "),
        sys.start_at_ns().saturating_sub(rt_timing::now_ns()) / 1_000_000
    ));
    let mut status = 0u8;
    let mut interrupted = false;
    // Whether tick 0 had come when the stop began, and who had to be killed:
    // what the final message says when no controller summary was written.
    let mut stopped_before_tick0 = false;
    let mut killed: Vec<Process> = Vec::new();
    let outcome = sys.run(&RunOptions::default(), &mut |e, s| match e {
        Event::Signal(_) => {
            interrupted = true;
            stopped_before_tick0 = rt_timing::now_ns() < s.start_at_ns();
            err(&format!("{prog}: stopping (signal)"));
        }
        Event::Restarting {
            process,
            exit,
            restart,
            delay,
        } => err(&format!(
            "{prog}: {process} exited with status {}; restarting it in {} ms (restart {restart}); \
             last lines of {}:\n{}",
            exit.code(),
            delay.as_millis(),
            s.log_path(*process).display(),
            tail(&s.log_path(*process), 5)
        )),
        Event::Restarted {
            process, pid, ..
        } => {
            let what = match process {
                Process::Plant => format!(
                    "the controller stays in hold (stale_state) until `armctl reset --namespace {}`",
                    s.namespace()
                ),
                Process::Controller => {
                    "the plant resumes when the new controller streams".to_string()
                }
                Process::Trajectory => {
                    "the controller takes the new setpoint stream past its latch".to_string()
                }
            };
            err(&format!(
                "{prog}: {process} restarted as pid {pid} (same arguments, same time origin); {what}"
            ));
        }
        Event::Failed { process, exit } => err(&format!(
            "{prog}: {process} failed (status {}); stopping the system",
            exit.code()
        )),
        Event::RestartFailed { process, error } => {
            err(&format!("{prog}: restarting {process} failed: {error}; stopping the system"))
        }
        Event::Killed { process, pid } => {
            status = 1;
            killed.push(*process);
            err(&format!(
                "{prog}: killing {process} (pid {pid}): it did not stop in time after the stop request"
            ));
        }
        Event::TimedOut | Event::Wake(_) => {}
    });
    if matches!(outcome, launcher::Outcome::Failed(_)) {
        status = 1;
    }
    for p in Process::ALL {
        let code = sys.exit(p).map(|e| e.code());
        if code != Some(0) {
            let log = sys.log_path(p);
            err(&format!(
                "{prog}: {p} exited with status {}; last lines of {}:",
                code.map_or("?".into(), |c| c.to_string()),
                log.display()
            ));
            err(&tail(&log, 5));
            status = 1;
        }
    }

    if let Some(r) = &o.record {
        match sys.recorder_exit() {
            Some(e) if e.success() => err(&format!("{prog}: recorded {}", r.display())),
            e => {
                let log = outdir.join("recorder.log");
                err(&format!(
                    "{prog}: the recorder failed (status {}); last lines of {}:\n{}",
                    e.map_or("?".into(), |e| e.code().to_string()),
                    log.display(),
                    tail(&log, 5)
                ));
                status = 1;
            }
        }
    }

    // A process that was killed leaves its resources; remove them, then make
    // sure nothing of this namespace is left.
    match sys.cleanup() {
        Ok(r) if r.removed_dead_nodes + r.failed_dead_nodes > 0 => err(&format!(
            "{prog}: cleanup: removed {} dead node(s), {} failed",
            r.removed_dead_nodes, r.failed_dead_nodes
        )),
        Ok(_) => {}
        Err(e) => {
            err(&format!("{prog}: cleanup: {e}"));
            status = 1;
        }
    }

    let ctrl = sys.summary_path(Process::Controller);
    // A stop before tick 0: the daemon ends with no tick (its summary, if
    // written, says 0), so there is no run to summarise.
    let no_tick_ran = ctrl.is_file()
        && std::fs::read(&ctrl)
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok())
            .is_some_and(|v| v["ticks"] == 0);
    if interrupted && no_tick_ran {
        out(&format!("{prog}: stopped before the run started"));
    } else if ctrl.is_file() {
        let mut spec = ChildSpec::new_tool(bins.armctl())
            .arg("summary")
            .arg("--controller")
            .arg(&ctrl)
            .stdout(Output::Inherit);
        for (p, flag) in [
            (Process::Plant, "--plant"),
            (Process::Trajectory, "--trajectory"),
        ] {
            let f = sys.summary_path(p);
            if f.is_file() {
                spec = spec.arg(flag).arg(f);
            }
        }
        if let Some(s) = &o.summary {
            spec = spec.arg("--out").arg(s);
        }
        match Child::spawn(spec).map(|mut c| c.wait_timeout(Duration::from_secs(30))) {
            Ok(Some(e)) if e.success() => {}
            _ => status = 1,
        }
    } else if killed.contains(&Process::Controller) {
        err(&format!(
            "{prog}: no controller summary: controller-daemon did not stop in time after the {} \
             and was killed (see {})",
            if interrupted { "stop request" } else { "run" },
            sys.log_path(Process::Controller).display()
        ));
        status = 1;
    } else if interrupted && stopped_before_tick0 {
        out(&format!("{prog}: stopped before the run started"));
    } else {
        err(&format!(
            "{prog}: no controller summary (see {})",
            sys.log_path(Process::Controller).display()
        ));
        status = 1;
    }
    out(&format!("logs: {}", outdir.display()));
    Ok(status)
}
