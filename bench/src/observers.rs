//! `bench-observers`: what an observer costs the control loop. Starts a
//! realtime system (the three processes, through the launcher), then
//! alternates phase A (no observer) and phase B (the observer running, or
//! attaching and leaving `--churn N` times) `--pairs` times in the one run,
//! and reports per phase the daemon's tick work p99/max and state age p99
//! from its stats topic, and the median of the per-pair B/A ratios.
//!
//! The stats topic is published by the daemon's supervisor thread, so this
//! program's own subscription is not an observer of the loop. Each stats
//! sample covers the ticks since the previous one (about a second); a sample
//! counts for a phase only if all its ticks fall inside it.
//!
//! The observer is any long-running command (`armctl monitor`, `recorder`,
//! `armctl foxglove`, ...), run through `sh -c 'exec …'` with the system's
//! binary directory first on PATH; `{ns}` is replaced by the namespace,
//! `{out}` by a scratch directory and `{i}` by the attach number. It is
//! stopped with SIGINT, then SIGKILL after `--stop-timeout-ms`.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Parser;
use ipc_types::{DistNs, LoopStats, Namespace, Sub};
use launcher::{BinDir, Pinning, Process, Stdout, SystemBuilder};
use serde_json::{json, Value};

#[derive(Parser, Debug)]
#[command(
    name = "bench-observers",
    about = "Tick work of a 1 kHz realtime system with and without an observer, phases A/B interleaved"
)]
struct Cli {
    /// The observer's command; {ns} = namespace, {out} = scratch dir, {i} = attach number.
    #[arg(long, default_value = "armctl monitor --namespace {ns}")]
    observer: String,
    /// Attach and leave the observer N times during each phase B (0: it runs through the phase).
    #[arg(long, default_value_t = 0)]
    churn: u32,
    /// A/B pairs (at least 5 for a median that holds still).
    #[arg(long, default_value_t = 5)]
    pairs: u32,
    /// Length of each phase, s (phase B lasts at least until its churn is done).
    #[arg(long, default_value_t = 4.0)]
    phase_s: f64,
    /// Run time before the first phase, s.
    #[arg(long, default_value_t = 2.0)]
    warmup_s: f64,
    #[arg(long, default_value = "1000")]
    rate_hz: String,
    /// The law (default: the scenario's).
    #[arg(long)]
    controller: Option<String>,
    /// Extra controller-daemon arguments (one string, split on spaces).
    #[arg(long, allow_hyphen_values = true)]
    daemon_args: Option<String>,
    /// Directory holding the binaries (default: the launcher's search).
    #[arg(long)]
    bin_dir: Option<PathBuf>,
    /// Run this controller-daemon instead of the one in the binary directory
    /// (e.g. a copy built from an earlier commit).
    #[arg(long)]
    daemon_bin: Option<PathBuf>,
    /// Bound of the wait for an observer to exit after SIGINT, ms (then SIGKILL).
    #[arg(long, default_value_t = 3000)]
    stop_timeout_ms: u64,
    /// Pin plant and daemon as the launcher's auto placement does (default: not pinned).
    #[arg(long)]
    pin: bool,
    /// Write the result (one JSON object) here; `-` for stdout (the table then goes to stderr).
    #[arg(long)]
    json: Option<PathBuf>,
}

/// One phase: its tick range and what the stats windows inside it said.
#[derive(Debug, Clone)]
struct Phase {
    name: &'static str,
    pair: u32,
    from_tick: u64,
    to_tick: u64,
    attaches: u32,
    /// Observer runs that ended by themselves before their stop, or needed SIGKILL.
    observer_failures: u32,
    windows: Vec<LoopStats>,
}

impl Phase {
    fn agg(&self, f: impl Fn(&LoopStats) -> &DistNs, g: impl Fn(&DistNs) -> u64) -> Option<u64> {
        self.windows.iter().map(|w| g(f(w))).max()
    }
    fn work_p99(&self) -> Option<u64> {
        self.agg(|w| &w.work, |d| d.p99)
    }
    fn work_max(&self) -> Option<u64> {
        self.agg(|w| &w.work, |d| d.max)
    }
    fn age_p99(&self) -> Option<u64> {
        self.agg(|w| &w.state_age, |d| d.p99)
    }
    fn json(&self) -> Value {
        json!({
            "phase": self.name,
            "pair": self.pair,
            "ticks": [self.from_tick, self.to_tick],
            "windows": self.windows.len(),
            "attaches": self.attaches,
            "observer_failures": self.observer_failures,
            "tick_work_p99_ns": self.work_p99(),
            "tick_work_max_ns": self.work_max(),
            "state_age_p99_ns": self.age_p99(),
            "deadline_misses_end": self.windows.last().map(|w| w.deadline_misses),
        })
    }
}

/// The stats topic, read without blocking.
struct StatsReader {
    _node: ipc_types::IpcNode,
    sub: Sub<LoopStats>,
    last: Option<u64>,
    /// (first tick, sample) of every window seen.
    seen: Vec<(u64, LoopStats)>,
}

impl StatsReader {
    fn open(ns: &Namespace, timeout: Duration) -> Result<Self> {
        let name = ns.service(ipc_types::topic::STATS);
        let t0 = Instant::now();
        // Only the daemon creates the topic (a reader that did would wait for nothing).
        while !ipc_types::services_left(ns).contains(&name) {
            if t0.elapsed() > timeout {
                bail!("no stats topic {name} within {timeout:?}: the daemon did not come up");
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let node = ipc_types::create_node("bench-observers")?;
        let f = ipc_types::stats_service(&node, ns)?;
        let sub = ipc_types::subscriber(&f, "stats", 1).context("the stats topic")?;
        Ok(Self {
            _node: node,
            sub,
            last: None,
            seen: Vec::new(),
        })
    }

    fn poll(&mut self) {
        while let Ok(Some(s)) = self.sub.receive() {
            let s = *s;
            if self.last.is_some_and(|l| s.tick <= l) {
                continue;
            }
            // the first sample's window start is unknown: not used
            if let Some(l) = self.last {
                self.seen.push((l + 1, s));
            }
            self.last = Some(s.tick);
        }
    }
}

/// One run of the observer command.
struct Observer {
    child: launcher::Child,
    started: Instant,
}

fn expand(template: &str, ns: &str, out: &Path, i: u32) -> String {
    template
        .replace("{ns}", ns)
        .replace("{out}", &out.display().to_string())
        .replace("{i}", &i.to_string())
}

impl Observer {
    fn start(cmd: &str, bin: &Path, log: &Path) -> Result<Self> {
        // The command finds our binaries first; it dies with us
        // (PR_SET_PDEATHSIG, launcher::Child).
        let script = format!(
            "PATH={}:\"$PATH\"; exec {cmd}",
            shell_quote(&bin.display().to_string())
        );
        let child = launcher::Child::spawn(
            launcher::ChildSpec::new_tool(PathBuf::from("/bin/sh"))
                .args(["-c", &script])
                .log(log),
        )
        .with_context(|| format!("spawn observer {cmd:?}"))?;
        Ok(Self {
            child,
            started: Instant::now(),
        })
    }

    /// True if it was still running when asked to stop.
    fn running(&mut self) -> bool {
        self.child.try_reap().is_none()
    }

    /// SIGINT, at most `timeout` for it to exit, then SIGKILL. Returns false
    /// if it had ended by itself before or had to be killed.
    fn stop(mut self, timeout: Duration, stats: &mut StatsReader) -> bool {
        let was_running = self.running();
        if was_running {
            let _ = self.child.signal(libc::SIGINT);
        }
        let t0 = Instant::now();
        while t0.elapsed() < timeout {
            if !self.running() {
                return was_running;
            }
            // a stats sample must not be overwritten while we wait (buffer 1)
            stats.poll();
            std::thread::sleep(Duration::from_millis(2));
        }
        self.child.kill();
        false
    }
}

/// `s` in single quotes for sh.
fn shell_quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', "'\\''"))
}

fn median(v: &mut [f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(|a, b| a.total_cmp(b));
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Median, min and max of the per-pair B/A ratios of `f`.
fn ratio(phases: &[Phase], f: impl Fn(&Phase) -> Option<u64>) -> Value {
    let mut r: Vec<f64> = phases
        .chunks(2)
        .filter_map(|p| match p {
            [a, b] => match (f(a), f(b)) {
                (Some(a), Some(b)) if a > 0 => Some(b as f64 / a as f64),
                _ => None,
            },
            _ => None,
        })
        .collect();
    let pairs = r.len();
    let med = median(&mut r);
    json!({
        "median": med,
        "min": r.first(),
        "max": r.last(),
        "pairs": pairs,
    })
}

/// A directory with the system's binaries, the daemon replaced by `daemon`.
fn bin_dir_with(base: &Path, daemon: &Path, dir: &Path) -> Result<PathBuf> {
    let d = dir.join("bin");
    std::fs::create_dir_all(&d)?;
    for b in ["trajectory-gen", "plant-sim", "armctl", "recorder"] {
        let src = base.join(b);
        if src.is_file() {
            std::os::unix::fs::symlink(&src, d.join(b))
                .with_context(|| format!("link {}", src.display()))?;
        }
    }
    let daemon = daemon
        .canonicalize()
        .with_context(|| format!("--daemon-bin {}", daemon.display()))?;
    std::os::unix::fs::symlink(&daemon, d.join("controller-daemon"))?;
    Ok(d)
}

fn uptime_load() -> Option<String> {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    if cli.pairs == 0 || cli.phase_s.is_nan() || cli.phase_s <= 1.5 {
        bail!(
            "--pairs {} / --phase-s {}: want at least one pair and phases over 1.5 s (the stats windows are 1 s)",
            cli.pairs,
            cli.phase_s
        );
    }
    rt_timing::shutdown::install();
    let base = BinDir::locate(cli.bin_dir.as_deref()).map_err(|e| anyhow!("{e}"))?;
    let base_path = base.path().to_path_buf();
    let ns = format!(
        "obs{}x{}",
        std::process::id(),
        rt_timing::now_ns() % 1_000_000
    );
    let scratch = std::env::temp_dir().join(format!("bench-observers-{ns}"));
    std::fs::create_dir_all(&scratch)?;
    let bins = match &cli.daemon_bin {
        Some(d) => bin_dir_with(&base_path, d, &scratch)?,
        None => base_path.clone(),
    };
    let mut b = SystemBuilder::new(&ns)
        .bin_dir(BinDir::new(&bins).map_err(|e| anyhow!("{e}"))?)
        .out_dir(scratch.join("run"))
        .stdout(Stdout::Log)
        .pinning(if cli.pin { Pinning::Auto } else { Pinning::Off })
        .rate_hz(cli.rate_hz.clone())
        .duration(0.0);
    if let Some(l) = &cli.controller {
        b = b.controller(l.clone());
    }
    if let Some(a) = &cli.daemon_args {
        b = b.args(Process::Controller, a.split_whitespace());
    }
    let load_before = uptime_load();
    let mut sys = b.spawn().map_err(|e| anyhow!("start the system: {e}"))?;
    let result = measure(&cli, &mut sys, &ns, &bins, &scratch);
    let killed = sys.stop();
    let _ = sys.cleanup();
    let daemon = sys.summary(Process::Controller).ok();
    let plant = sys.summary(Process::Plant).ok();
    let phases = result?;
    if !killed.is_empty() {
        eprintln!("bench-observers: had to kill {killed:?}");
    }
    let out = report(
        &cli,
        &phases,
        daemon.as_ref(),
        plant.as_ref(),
        load_before,
        &ns,
    );
    let table = table(&cli, &phases, &out);
    match cli.json.as_deref() {
        Some(p) if p == Path::new("-") => {
            eprint!("{table}");
            println!("{}", serde_json::to_string(&out)?);
        }
        Some(p) => {
            print!("{table}");
            std::fs::write(p, serde_json::to_string_pretty(&out)? + "\n")
                .with_context(|| p.display().to_string())?;
        }
        None => print!("{table}"),
    }
    let _ = std::fs::remove_dir_all(&scratch);
    Ok(())
}

/// The phases, each with the stats windows that fall entirely inside it.
fn measure(
    cli: &Cli,
    sys: &mut launcher::System,
    ns: &str,
    bins: &Path,
    scratch: &Path,
) -> Result<Vec<Phase>> {
    let rate: f64 = cli
        .rate_hz
        .parse()
        .map_err(|_| anyhow!("--rate-hz {:?}: want a number", cli.rate_hz))?;
    let period_ns = (1e9 / rate) as u64;
    let start = sys.start_at_ns();
    let tick_now = || rt_timing::now_ns().saturating_sub(start) / period_ns;
    let mut stats = StatsReader::open(&Namespace::new(ns)?, Duration::from_secs(15))?;
    let alive = |sys: &mut launcher::System| -> Result<()> {
        for p in Process::ALL {
            if let Some(e) = sys.child_mut(p).try_reap() {
                bail!(
                    "{} ended during the measurement ({e:?}); log {}",
                    p.bin_name(),
                    sys.log_path(p).display()
                );
            }
        }
        if rt_timing::shutdown::requested() {
            bail!("interrupted");
        }
        Ok(())
    };
    let sleep_until = |t: Instant, stats: &mut StatsReader| {
        while Instant::now() < t {
            stats.poll();
            std::thread::sleep(Duration::from_millis(10).min(t - Instant::now()));
        }
    };
    sleep_until(
        Instant::now() + Duration::from_secs_f64(cli.warmup_s),
        &mut stats,
    );
    alive(sys)?;
    let phase = Duration::from_secs_f64(cli.phase_s);
    let stop_timeout = Duration::from_millis(cli.stop_timeout_ms);
    let mut phases = Vec::new();
    let mut n_attach = 0u32;
    for pair in 0..cli.pairs {
        // A: nobody attached
        let from = tick_now();
        sleep_until(Instant::now() + phase, &mut stats);
        alive(sys)?;
        phases.push(Phase {
            name: "A",
            pair,
            from_tick: from,
            to_tick: tick_now(),
            attaches: 0,
            observer_failures: 0,
            windows: Vec::new(),
        });
        // B: the observer
        let from = tick_now();
        let t0 = Instant::now();
        let (mut attaches, mut failures) = (0, 0);
        let run = |i: u32, hold: Duration, stats: &mut StatsReader| -> Result<bool> {
            let cmd = expand(&cli.observer, ns, scratch, i);
            let log = scratch.join(format!("observer-{}.log", i % 4));
            let mut o = Observer::start(&cmd, bins, &log)?;
            sleep_until(o.started + hold, stats);
            Ok(o.running() && o.stop(stop_timeout, stats))
        };
        if cli.churn == 0 {
            let ok = run(n_attach, phase, &mut stats)?;
            n_attach += 1;
            attaches += 1;
            failures += u32::from(!ok);
        } else {
            let cycle = phase / cli.churn;
            for _ in 0..cli.churn {
                let due = Instant::now() + cycle;
                let ok = run(n_attach, cycle / 2, &mut stats)?;
                n_attach += 1;
                attaches += 1;
                failures += u32::from(!ok);
                sleep_until(due, &mut stats);
            }
            sleep_until(t0 + phase, &mut stats);
        }
        alive(sys)?;
        phases.push(Phase {
            name: "B",
            pair,
            from_tick: from,
            to_tick: tick_now(),
            attaches,
            observer_failures: failures,
            windows: Vec::new(),
        });
    }
    // the last phase's last window
    sleep_until(Instant::now() + Duration::from_millis(1300), &mut stats);
    for (first, s) in &stats.seen {
        if let Some(p) = phases
            .iter_mut()
            .find(|p| *first >= p.from_tick && s.tick < p.to_tick)
        {
            p.windows.push(*s);
        }
    }
    if let Some(p) = phases.iter().find(|p| p.windows.is_empty()) {
        bail!(
            "phase {}{} (ticks {}..{}) holds no whole stats window: make --phase-s longer",
            p.name,
            p.pair,
            p.from_tick,
            p.to_tick
        );
    }
    Ok(phases)
}

fn report(
    cli: &Cli,
    phases: &[Phase],
    daemon: Option<&Value>,
    plant: Option<&Value>,
    load_before: Option<String>,
    ns: &str,
) -> Value {
    let get = |v: Option<&Value>, k: &str| v.and_then(|v| v.get(k)).cloned();
    let ticks = get(daemon, "ticks").and_then(|v| v.as_u64());
    let ipc = get(daemon, "ipc_publish_allocations").and_then(|v| v.as_u64());
    json!({
        "observer": cli.observer,
        "churn": cli.churn,
        "pairs": cli.pairs,
        "phase_s": cli.phase_s,
        "rate_hz": cli.rate_hz,
        "daemon_bin": cli.daemon_bin.as_ref().map(|p| p.display().to_string()),
        "namespace": ns,
        "load_before": load_before,
        "load_after": uptime_load(),
        "phases": phases.iter().map(Phase::json).collect::<Vec<_>>(),
        "ratios": {
            "tick_work_p99_b_over_a": ratio(phases, Phase::work_p99),
            "tick_work_max_b_over_a": ratio(phases, Phase::work_max),
            "state_age_p99_b_over_a": ratio(phases, Phase::age_p99),
        },
        "run": {
            "ticks": ticks,
            "tick_work_ns": get(daemon, "tick_work_ns"),
            "loop_allocations": get(daemon, "loop_allocations"),
            "ipc_publish_allocations": ipc,
            "ipc_publish_allocations_per_tick": match (ipc, ticks) {
                (Some(i), Some(t)) if t > 0 => Some(i as f64 / t as f64),
                _ => None,
            },
            "dropped_records": get(daemon, "dropped_records"),
            "deadline_misses": get(daemon, "deadline_misses"),
            "e2e_ns": get(plant, "e2e_ns"),
        },
    })
}

fn table(cli: &Cli, phases: &[Phase], out: &Value) -> String {
    use std::fmt::Write;
    let us = |v: Option<u64>| v.map_or("-".into(), |v| format!("{:.2}", v as f64 / 1e3));
    let mut s = String::new();
    let _ = writeln!(
        s,
        "bench-observers: observer {:?}, churn {}, {} pairs of {} s phases, {} Hz{}",
        cli.observer,
        cli.churn,
        cli.pairs,
        cli.phase_s,
        cli.rate_hz,
        cli.daemon_bin
            .as_ref()
            .map(|p| format!(", daemon {}", p.display()))
            .unwrap_or_default()
    );
    let _ = writeln!(
        s,
        "{:<6} {:>8} {:>14} {:>14} {:>14} {:>9}",
        "phase", "windows", "work p99 µs", "work max µs", "age p99 µs", "attaches"
    );
    for p in phases {
        let _ = writeln!(
            s,
            "{:<6} {:>8} {:>14} {:>14} {:>14} {:>9}",
            format!("{}{}", p.name, p.pair),
            p.windows.len(),
            us(p.work_p99()),
            us(p.work_max()),
            us(p.age_p99()),
            if p.observer_failures > 0 {
                format!("{}({}!)", p.attaches, p.observer_failures)
            } else {
                p.attaches.to_string()
            }
        );
    }
    let r = &out["ratios"];
    let f = |v: &Value| v.as_f64().map_or("-".into(), |x| format!("{x:.2}"));
    for (name, k) in [
        ("tick work p99", "tick_work_p99_b_over_a"),
        ("tick work max", "tick_work_max_b_over_a"),
        ("state age p99", "state_age_p99_b_over_a"),
    ] {
        let _ = writeln!(
            s,
            "B/A {name}: median {} (min {}, max {}, {} pairs)",
            f(&r[k]["median"]),
            f(&r[k]["min"]),
            f(&r[k]["max"]),
            r[k]["pairs"]
        );
    }
    let run = &out["run"];
    let _ = writeln!(
        s,
        "run: {} ticks, loop_allocations {}, ipc_publish_allocations {} ({} per tick), e2e p50/p99 {}/{} ns, load {} → {}",
        run["ticks"],
        run["loop_allocations"],
        run["ipc_publish_allocations"],
        f(&run["ipc_publish_allocations_per_tick"]),
        run["e2e_ns"]["p50"],
        run["e2e_ns"]["p99"],
        out["load_before"].as_str().unwrap_or("-"),
        out["load_after"].as_str().unwrap_or("-"),
    );
    s
}
