//! System rows: the real three processes (plant-sim, trajectory-gen,
//! controller-daemon) started side by side, their summary JSONs read back and
//! turned into one row.
//!
//! Row names are the interface (`scripts/bench.sh`, `docs/benchmarks.md`):
//! - `e2e-<rate>-<mode>[-<law>]`: `--trigger state`; the row's numbers are the
//!   plant's `e2e_ns` (plant publishes state k → plant receives the torque for k).
//! - `wake-lateness-<rate>-<mode>`: `--trigger clock`; the daemon's `wake_lateness_ns`.
//! - `lockstep-sim-seconds-per-second[-<law>]`: lockstep throughput, simulated
//!   seconds per wall second, the median of `--repeats` runs.
//!
//! The launcher crate starts, supervises and stops the three: when the run
//! fails or times out they are stopped in order (SIGKILL as the last resort),
//! they die with us (PR_SET_PDEATHSIG), and the namespace's iceoryx2
//! resources are removed afterwards.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Result};
use launcher::{
    BinDir, Event, Mode, Outcome, Pinning, Process, RunOptions, Stdout, System, SystemBuilder,
};

use rt_timing::{now_ns, WaitMode};
use serde_json::Value;

use crate::row::Row;
use crate::sys::proc_cpu_ns;

/// What a row name asks for.
#[derive(Debug, Clone, PartialEq)]
pub enum Kind {
    E2e {
        rate_hz: u32,
        mode: WaitMode,
        law: Option<String>,
    },
    Wake {
        rate_hz: u32,
        mode: WaitMode,
    },
    Lockstep {
        law: Option<String>,
    },
}

pub const LOCKSTEP_ROW: &str = "lockstep-sim-seconds-per-second";
pub const DEFAULT_LAW: &str = "ct-nominal";

fn parse_rate(s: &str) -> Option<u32> {
    if let Some(k) = s.strip_suffix("khz") {
        k.parse::<u32>().ok().map(|k| k * 1000)
    } else {
        s.strip_suffix("hz")?.parse().ok()
    }
    .filter(|&r| r > 0)
}

fn parse_mode(s: &str) -> Option<WaitMode> {
    s.parse().ok()
}

pub fn mode_name(m: WaitMode) -> &'static str {
    match m {
        WaitMode::Sleep => "sleep",
        WaitMode::Spin => "spin",
        WaitMode::Hybrid => "hybrid",
    }
}

/// A row name that names no row.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("row {0:?}: want e2e-<rate>-<mode>[-<law>], wake-lateness-<rate>-<mode> or {LOCKSTEP_ROW}[-<law>]")]
pub struct RowError(pub String);

/// A `--pin` value that names no placement.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("--pin {0:?}: want PLANT,DAEMON CPUs (e.g. 0,1), '-' for not pinned")]
pub struct PinError(pub String);

/// `e2e-1khz-spin` → E2e{1000, Spin, None}; `e2e-1khz-sleep-ct-nominal` → law
/// `ct-nominal` (law names may contain dashes: everything after the mode is the law).
pub fn parse_row(name: &str) -> Result<Kind, RowError> {
    let bad = || RowError(name.to_string());
    if let Some(rest) = name.strip_prefix(LOCKSTEP_ROW) {
        return match rest {
            "" => Ok(Kind::Lockstep { law: None }),
            r => r
                .strip_prefix('-')
                .filter(|l| !l.is_empty())
                .map(|l| Kind::Lockstep {
                    law: Some(l.to_string()),
                })
                .ok_or_else(bad),
        };
    }
    let (wake, rest) = if let Some(r) = name.strip_prefix("wake-lateness-") {
        (true, r)
    } else if let Some(r) = name.strip_prefix("e2e-") {
        (false, r)
    } else {
        return Err(bad());
    };
    let mut parts = rest.splitn(3, '-');
    let rate_hz = parts.next().and_then(parse_rate).ok_or_else(bad)?;
    let mode = parts.next().and_then(parse_mode).ok_or_else(bad)?;
    let law = parts.next().map(str::to_string);
    match (wake, law) {
        (true, None) => Ok(Kind::Wake { rate_hz, mode }),
        (true, Some(_)) => Err(bad()),
        (false, law) => {
            if law.as_deref() == Some("") {
                return Err(bad());
            }
            Ok(Kind::E2e { rate_hz, mode, law })
        }
    }
}

/// CPU placement of the plant and the daemon (trajectory-gen always sleeps, unpinned).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pin {
    pub plant: Option<usize>,
    pub daemon: Option<usize>,
}

/// `0,1`, `0,0`, `-,-` (`-` = not pinned).
pub fn parse_pin(s: &str) -> Result<Pin, PinError> {
    let one = |x: &str| -> Result<Option<usize>, PinError> {
        match x.trim() {
            "-" | "" => Ok(None),
            v => v.parse().map(Some).map_err(|_| PinError(s.to_string())),
        }
    };
    let (a, b) = s.split_once(',').ok_or_else(|| PinError(s.to_string()))?;
    Ok(Pin {
        plant: one(a)?,
        daemon: one(b)?,
    })
}

/// The placement each kind of row uses unless `--pin` says otherwise.
///
/// - spin e2e: plant on CPU 0, daemon on CPU 1 (two spinners need two cores).
/// - sleep/hybrid e2e: both on CPU 0, like the `iceoryx2-pingpong-event` floor:
///   on this VM a wake across vCPUs costs ~35-40 µs per hop, and unpinned the
///   result swings between the one-core and the two-core figure.
/// - wake lateness: not pinned, as the bare-timer floor.
/// - lockstep: plant on CPU 0, daemon on CPU 1, as the launcher places them for
///   the hybrid hand-over (they poll each other).
pub fn default_pin(kind: &Kind) -> Pin {
    match kind {
        Kind::Lockstep { .. } => Pin {
            plant: Some(0),
            daemon: Some(1),
        },
        Kind::E2e {
            mode: WaitMode::Spin,
            ..
        } => Pin {
            plant: Some(0),
            daemon: Some(1),
        },
        Kind::E2e { .. } => Pin {
            plant: Some(0),
            daemon: Some(0),
        },
        _ => Pin {
            plant: None,
            daemon: None,
        },
    }
}

pub struct SysConfig {
    pub row: String,
    /// Realtime rows: seconds of the run; lockstep: simulated seconds per repeat.
    pub seconds: f64,
    pub repeats: u32,
    pub bin_dir: PathBuf,
    pub pin: Option<Pin>,
    pub hybrid_margin_us: u64,
    /// Extra wall time allowed past the expected end before everything is killed.
    pub grace_seconds: f64,
    /// Suffix of the row's name (`<row>-<tag>`): the same row measured again
    /// in one run, e.g. the pairs of an interleaved ratio.
    pub tag: Option<String>,
    /// Lockstep rows: the three processes' `--handshake` (default: theirs, auto).
    pub handshake: Option<String>,
}

/// Where `bench-floor` lives is where cargo put the other binaries too.
pub fn default_bin_dir() -> PathBuf {
    std::env::current_exe()
        .ok()
        .and_then(|p| p.parent().map(Path::to_path_buf))
        .unwrap_or_else(|| PathBuf::from("target/release"))
}

// ------------------------------------------------------------------ one run

/// The folder of one run's logs and summaries: removed afterwards unless
/// the run failed (then its logs are named in the error).
struct RunDir {
    path: PathBuf,
    keep: bool,
}

impl RunDir {
    fn new(ns: &str) -> Self {
        Self {
            path: std::env::temp_dir().join(format!("bench-system-{ns}")),
            keep: false,
        }
    }
}

impl Drop for RunDir {
    fn drop(&mut self) {
        if !self.keep {
            let _ = std::fs::remove_dir_all(&self.path);
        }
    }
}

/// The launcher's builder for a bench run: logs in `dir`, stdout discarded
/// (our stdout carries only the JSON row), placement by the caller.
fn builder(cfg: &SysConfig, ns: &str, dir: &RunDir) -> SystemBuilder {
    SystemBuilder::new(ns)
        .bin_dir(BinDir::unchecked(&cfg.bin_dir))
        .out_dir(&dir.path)
        .stdout(Stdout::Null)
        .pinning(Pinning::Off)
}

/// Supervises a started system until all three have ended (or `deadline_ns`),
/// sampling CPU at the given instants. A child that fails stops the others;
/// so does the deadline. The namespace is cleaned up either way.
fn wait(
    sys: &mut System,
    dir: &mut RunDir,
    deadline_ns: u64,
    samples: &mut [CpuSample],
) -> Result<(), SysError> {
    let opts = RunOptions {
        deadline: Some(Instant::now() + Duration::from_nanos(deadline_ns.saturating_sub(now_ns()))),
        wake_at: samples.iter().map(|s| s.at_ns).collect(),
    };
    let mut left = Vec::new();
    let outcome = sys.run(&opts, &mut |e, s| match e {
        Event::Wake(i) => samples[*i].take(s),
        Event::TimedOut => {
            left = Process::ALL
                .into_iter()
                .filter(|p| s.pid(*p).is_some())
                .map(Process::bin_name)
                .collect()
        }
        _ => {}
    });
    let _ = sys.cleanup();
    match outcome {
        Outcome::Finished => Ok(()),
        Outcome::Failed(p) => {
            dir.keep = true;
            let log = sys.log_path(p);
            Err(SysError::Failed {
                process: p,
                status: sys.exit(p).map_or(-1, |e| e.code()),
                log: log.clone(),
                tail: tail(&log, 6),
            })
        }
        Outcome::TimedOut => {
            dir.keep = true;
            Err(SysError::TimedOut {
                left,
                dir: dir.path.clone(),
            })
        }
        Outcome::Interrupted(sig) => Err(SysError::Interrupted(sig)),
    }
}

/// A system run that did not give a row.
#[derive(Debug, thiserror::Error)]
pub enum SysError {
    #[error("{process} failed (status {status}); last lines of {}:\n{tail}", log.display())]
    Failed {
        process: Process,
        status: i32,
        log: PathBuf,
        tail: String,
    },
    #[error("timed out waiting for {left:?}; logs in {}", dir.display())]
    TimedOut {
        left: Vec<&'static str>,
        dir: PathBuf,
    },
    #[error("interrupted by signal {0}")]
    Interrupted(i32),
}

fn tail(p: &Path, n: usize) -> String {
    let s = std::fs::read_to_string(p).unwrap_or_default();
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Per-process CPU time (ns) at one instant, read from /proc while they run.
struct CpuSample {
    at_ns: u64,
    wall_ns: u64,
    cpu: Option<Vec<u64>>,
}

impl CpuSample {
    fn at(at_ns: u64) -> Self {
        Self {
            at_ns,
            wall_ns: 0,
            cpu: None,
        }
    }
    fn take(&mut self, sys: &System) {
        self.wall_ns = now_ns();
        self.cpu = Some(
            Process::ALL
                .iter()
                .map(|p| sys.pid(*p).and_then(proc_cpu_ns).unwrap_or(0))
                .collect(),
        );
    }
}

/// (per-process CPU %, in [`Process::ALL`] order; sum) over the window
/// between two samples, or, if one is missing, over each process's lifetime
/// from wait4.
fn cpu_pcts(sys: &System, a: &CpuSample, b: &CpuSample, spawn_ns: u64) -> (Vec<f64>, f64) {
    let per: Vec<f64> = match (&a.cpu, &b.cpu) {
        (Some(x), Some(y)) if b.wall_ns > a.wall_ns => x
            .iter()
            .zip(y)
            .map(|(x, y)| crate::row::cpu_pct(y.saturating_sub(*x), b.wall_ns - a.wall_ns))
            .collect(),
        _ => Process::ALL
            .iter()
            .map(|p| {
                let e = sys.exit(*p);
                crate::row::cpu_pct(
                    e.map_or(0, |e| e.cpu_ns),
                    e.map_or(0, |e| e.at_ns).saturating_sub(spawn_ns),
                )
            })
            .collect(),
    };
    let sum = per.iter().sum();
    (per, sum)
}

fn dist(v: &Value, key: &str) -> Result<[u64; 5]> {
    let d = v
        .get(key)
        .ok_or_else(|| anyhow!("summary has no {key:?}"))?;
    let f = |k: &str| d.get(k).and_then(Value::as_u64).unwrap_or(0);
    Ok([f("count"), f("p50"), f("p99"), f("p999"), f("max")])
}

fn num(v: &Value, key: &str) -> u64 {
    v.get(key).and_then(Value::as_u64).unwrap_or(0)
}

fn row_from(name: &str, d: [u64; 5], cpu_pct: f64, missed: u64) -> Row {
    Row {
        name: name.to_string(),
        n: d[0],
        p50_ns: d[1],
        p99_ns: d[2],
        p999_ns: d[3],
        max_ns: d[4],
        cpu_pct: (cpu_pct * 10.0).round() / 10.0,
        missed,
        unit: None,
        note: None,
        compute_p50_ns: None,
    }
}

fn us(ns: u64) -> String {
    format!("{:.1} us", ns as f64 / 1000.0)
}

/// "plant spins on CPU 0, controller-daemon spins on CPU 1, trajectory-gen sleeps unpinned".
pub fn placement_note(plant_wait: &str, daemon_wait: &str, pin: Pin) -> String {
    let at = |c: Option<usize>| match c {
        Some(c) => format!("on CPU {c}"),
        None => "unpinned".to_string(),
    };
    let verb = |w: &str| match w {
        "spin" => "spins",
        "hybrid" => "sleeps then spins",
        "event" => "blocks on the state event",
        _ => "sleeps",
    };
    format!(
        "plant {} {}, controller-daemon {} {}, trajectory-gen sleeps unpinned",
        verb(plant_wait),
        at(pin.plant),
        verb(daemon_wait),
        at(pin.daemon)
    )
}

// ------------------------------------------------------------------ rows

pub fn run(cfg: &SysConfig) -> Result<String> {
    if !(cfg.seconds > 0.0 && cfg.seconds <= 600.0) {
        bail!("--seconds must be in (0, 600]");
    }
    let kind = parse_row(&cfg.row)?;
    let pin = cfg.pin.unwrap_or_else(|| default_pin(&kind));
    match &kind {
        Kind::E2e { rate_hz, mode, law } => {
            realtime(cfg, *rate_hz, *mode, true, law.as_deref(), pin).map(|r| r.to_json())
        }
        Kind::Wake { rate_hz, mode } => {
            realtime(cfg, *rate_hz, *mode, false, None, pin).map(|r| r.to_json())
        }
        Kind::Lockstep { law } => lockstep(cfg, law.as_deref(), pin),
    }
}

/// Service names must stay short and unique: a run tag, not the row name.
fn ns_name(_row: &str) -> String {
    crate::sys::unique_tag()
}

fn realtime(
    cfg: &SysConfig,
    rate_hz: u32,
    mode: WaitMode,
    e2e: bool,
    law: Option<&str>,
    pin: Pin,
) -> Result<Row> {
    let law_s = law.unwrap_or(DEFAULT_LAW);
    let ns = ns_name(&cfg.row);
    let mut dir = RunDir::new(&ns);
    let start_at = now_ns() + 800_000_000; // time for the three to start and connect
    let pin_args = |c: Option<usize>| -> Vec<String> {
        c.map(|c| vec!["--cpu".to_string(), c.to_string()])
            .unwrap_or_default()
    };
    // Plant: spins only in the spin e2e rows (the pair then takes both cores).
    let plant_wait = if e2e && mode == WaitMode::Spin {
        "spin"
    } else {
        "sleep"
    };
    let mut plant = vec!["--wait".to_string(), plant_wait.into()];
    plant.extend(pin_args(pin.plant));
    let mut daemon: Vec<String> = vec![
        "--trigger".into(),
        if e2e { "state" } else { "clock" }.into(),
        "--wait".into(),
        mode_name(mode).into(),
        "--hybrid-margin-us".into(),
        cfg.hybrid_margin_us.to_string(),
        "--status-interval".into(),
        "0".into(),
    ];
    daemon.extend(pin_args(pin.daemon));

    let spawn_ns = now_ns();
    let mut sys = builder(cfg, &ns, &dir)
        .mode(Mode::Realtime)
        .duration(cfg.seconds)
        .rate_hz(rate_hz.to_string())
        .start_at_ns(start_at)
        .controller(law_s)
        .args(Process::Plant, plant)
        .args(Process::Controller, daemon)
        .spawn()?;

    let dur = (cfg.seconds * 1e9) as u64;
    let warm = (dur / 5).min(300_000_000);
    let tail_cut = (dur / 10).min(200_000_000);
    let mut samples = [
        CpuSample::at(start_at + warm),
        CpuSample::at(start_at + dur - tail_cut),
    ];
    let deadline = start_at + dur + (cfg.grace_seconds * 1e9) as u64;
    wait(&mut sys, &mut dir, deadline, &mut samples)?;
    let (per, sum) = cpu_pcts(&sys, &samples[0], &samples[1], spawn_ns);
    let d = sys.summary(Process::Controller)?;
    let p = sys.summary(Process::Plant)?;

    // Under --trigger state the daemon blocks on the state event unless it spins.
    let daemon_wait = if e2e && mode != WaitMode::Spin {
        "event"
    } else {
        mode_name(mode)
    };
    let mut note = placement_note(plant_wait, daemon_wait, pin);
    note.push_str(&format!(
        "; cpu % traj/daemon/plant {:.1}/{:.1}/{:.1}",
        per[0], per[1], per[2]
    ));
    let compute = dist(&d, "compute_ns")?;
    let misses = num(&d, "deadline_misses");
    let ticks = num(&d, "ticks");
    let row = if e2e {
        let e = dist(&p, "e2e_ns")?;
        let age = dist(&d, "state_age_ns")?;
        let late = num(&p, "late_commands");
        note.push_str(&format!(
            "; law {law_s}, compute p50 {}, daemon state_age p50 {}; plant late_commands {late}, \
             zero_torque_steps {}, steps {}; daemon deadline_misses {misses} of {ticks} ticks",
            us(compute[1]),
            us(age[1]),
            num(&p, "zero_torque_steps"),
            num(&p, "steps"),
        ));
        if mode == WaitMode::Hybrid {
            note.push_str(
                "; --trigger state has no deadline to sleep to, so the daemon's hybrid waits like sleep (blocks on the event)",
            );
        }
        let mut r = row_from(&cfg.row, e, sum, late);
        r.compute_p50_ns = Some(compute[1]);
        r
    } else {
        let w = dist(&d, "wake_lateness_ns")?;
        note.push_str(&format!(
            "; trigger clock, law {law_s}, compute p50 {}, tick_work p50 {}; missed = daemon deadline_misses of {ticks} ticks",
            us(compute[1]),
            us(dist(&d, "tick_work_ns")?[1]),
        ));
        if mode == WaitMode::Hybrid {
            note.push_str(&format!(
                "; sleep to {} us before the deadline, then spin",
                cfg.hybrid_margin_us
            ));
        }
        row_from(&cfg.row, w, sum, misses)
    };
    Ok(row.with_note(note).tagged(cfg.tag.as_deref()))
}

/// Median of a non-empty slice (the mean of the middle two for an even count).
pub fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    if n == 0 {
        0.0
    } else if n % 2 == 1 {
        s[n / 2]
    } else {
        (s[n / 2 - 1] + s[n / 2]) / 2.0
    }
}

fn lockstep(cfg: &SysConfig, law: Option<&str>, pin: Pin) -> Result<String> {
    let law_s = law.unwrap_or(DEFAULT_LAW);
    let repeats = cfg.repeats.max(1);
    let mut rates = Vec::new();
    let mut cpus = Vec::new();
    let mut ticks = 0;
    for _ in 0..repeats {
        let ns = ns_name(&cfg.row);
        let mut dir = RunDir::new(&ns);
        let pin_args = |c: Option<usize>| -> Vec<String> {
            c.map(|c| vec!["--cpu".to_string(), c.to_string()])
                .unwrap_or_default()
        };
        let mut daemon = vec!["--status-interval".to_string(), "0".into()];
        daemon.extend(pin_args(pin.daemon));
        let plant = pin_args(pin.plant);
        // Plant and daemon hand over on one CPU (a wake-up on the other, halted
        // vCPU costs ~35 µs per hop here); the trajectory, woken every tick
        // too, goes to the other one so it does not take their CPU.
        let mut traj = Vec::new();
        if let (Some(p), Some(d)) = (pin.plant, pin.daemon) {
            if p == d {
                traj.extend(pin_args(Some(1 - p.min(1))));
            }
        }
        let t0 = now_ns();
        let mut b = builder(cfg, &ns, &dir);
        if let Some(h) = &cfg.handshake {
            b = b.handshake(h);
        }
        let mut sys = b
            .mode(Mode::Lockstep)
            .duration(cfg.seconds)
            .controller(law_s)
            .args(Process::Trajectory, traj)
            .args(Process::Controller, daemon)
            .args(Process::Plant, plant)
            .spawn()?;
        // Bound: far slower than realtime would be a fault.
        let deadline = t0 + ((cfg.seconds + cfg.grace_seconds) * 1e9) as u64;
        wait(&mut sys, &mut dir, deadline, &mut [])?;
        let exits: Vec<_> = Process::ALL.iter().filter_map(|p| sys.exit(*p)).collect();
        let wall = exits.iter().map(|e| e.at_ns).max().unwrap_or(t0) - t0;
        let d = sys.summary(Process::Controller)?;
        let sim = d.get("duration_s").and_then(Value::as_f64).unwrap_or(0.0);
        ticks = num(&d, "ticks");
        if sim <= 0.0 || wall == 0 {
            bail!("lockstep run simulated {sim} s in {wall} ns");
        }
        // The daemon's own first-to-last tick time, without the processes'
        // start-up and handshake; the whole wall time only as a fallback.
        let loop_wall = d
            .get("loop_wall_s")
            .and_then(Value::as_f64)
            .filter(|w| *w > 0.0);
        rates.push(sim / loop_wall.unwrap_or(wall as f64 * 1e-9));
        let cpu: u64 = exits.iter().map(|e| e.cpu_ns).sum();
        cpus.push(crate::row::cpu_pct(cpu, wall));
    }
    let r2 = |x: f64| (x * 100.0).round() / 100.0;
    let p50 = median(&rates);
    let max = rates.iter().cloned().fold(f64::MIN, f64::max);
    let min = rates.iter().cloned().fold(f64::MAX, f64::min);
    let pinned = |c: Option<usize>| {
        c.map(|c| format!("on CPU {c}"))
            .unwrap_or("unpinned".into())
    };
    let note = format!(
        "higher is faster; {} s simulated ({ticks} ticks) per run, {repeats} run(s): {} sim-s/s \
         (min {:.2}); wall = the daemon's first to last tick (loop_wall_s, no start-up); law {law_s}; \
         hand-over {}: plant {}, controller-daemon {}, trajectory-gen on the other CPU when both are on one, else unpinned",
        cfg.seconds,
        rates
            .iter()
            .map(|r| format!("{r:.2}"))
            .collect::<Vec<_>>()
            .join(", "),
        min,
        match cfg.handshake.as_deref().unwrap_or("auto") {
            "hybrid" => "hybrid (poll up to 50 us, then block on the event; a notify only to a blocked peer)",
            _ => "event (block on the iceoryx2 event, every sample notified)",
        },
        pinned(pin.plant),
        pinned(pin.daemon),
    );
    // Values are not ns and a fraction matters, so this row has float values
    // (p99 = p99.9 = max = the fastest run: the nearest rank of a few samples).
    let row = FloatRow {
        name: match cfg.tag.as_deref().filter(|t| !t.is_empty()) {
            Some(t) => format!("{}-{t}", cfg.row),
            None => cfg.row.clone(),
        },
        n: repeats as u64,
        p50_ns: r2(p50),
        p99_ns: r2(max),
        p999_ns: r2(max),
        max_ns: r2(max),
        cpu_pct: (median(&cpus) * 10.0).round() / 10.0,
        missed: 0,
        unit: "sim_s_per_s",
        note,
    };
    Ok(serde_json::to_string(&row).expect("a row always serializes"))
}

/// A [`Row`] whose values are not integral ns (same fields, same order).
#[derive(serde::Serialize)]
struct FloatRow {
    name: String,
    n: u64,
    p50_ns: f64,
    p99_ns: f64,
    p999_ns: f64,
    max_ns: f64,
    cpu_pct: f64,
    missed: u64,
    unit: &'static str,
    note: String,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::row::rate_name;

    #[test]
    fn row_names_parse() {
        assert_eq!(
            parse_row("e2e-1khz-spin"),
            Ok(Kind::E2e {
                rate_hz: 1000,
                mode: WaitMode::Spin,
                law: None
            })
        );
        assert_eq!(
            parse_row("e2e-1khz-sleep-ct-nominal"),
            Ok(Kind::E2e {
                rate_hz: 1000,
                mode: WaitMode::Sleep,
                law: Some("ct-nominal".into())
            })
        );
        assert_eq!(
            parse_row("e2e-100hz-sleep"),
            Ok(Kind::E2e {
                rate_hz: 100,
                mode: WaitMode::Sleep,
                law: None
            })
        );
        assert_eq!(
            parse_row("wake-lateness-10khz-hybrid"),
            Ok(Kind::Wake {
                rate_hz: 10000,
                mode: WaitMode::Hybrid
            })
        );
        assert_eq!(
            parse_row("lockstep-sim-seconds-per-second"),
            Ok(Kind::Lockstep { law: None })
        );
        assert_eq!(
            parse_row("lockstep-sim-seconds-per-second-pd"),
            Ok(Kind::Lockstep {
                law: Some("pd".into())
            })
        );
        for bad in [
            "e2e",
            "e2e-1khz",
            "e2e-fast-spin",
            "e2e-1khz-nap",
            "e2e-1khz-spin-",
            "wake-lateness-1khz-spin-pd",
            "lockstep-sim-seconds-per-second-",
            "foo",
        ] {
            assert!(parse_row(bad).is_err(), "{bad}");
        }
        // round trip with the floor's own rate names
        assert_eq!(parse_rate(&rate_name(10000)), Some(10000));
        assert_eq!(parse_rate(&rate_name(100)), Some(100));
    }

    #[test]
    fn pins_and_placement() {
        assert_eq!(
            parse_pin("0,1"),
            Ok(Pin {
                plant: Some(0),
                daemon: Some(1)
            })
        );
        assert_eq!(
            parse_pin("-,-"),
            Ok(Pin {
                plant: None,
                daemon: None
            })
        );
        assert!(parse_pin("0").is_err());
        assert!(parse_pin("x,1").is_err());
        let k = parse_row("e2e-1khz-spin").unwrap();
        assert_eq!(
            placement_note("spin", "spin", default_pin(&k)),
            "plant spins on CPU 0, controller-daemon spins on CPU 1, trajectory-gen sleeps unpinned"
        );
        let k = parse_row("wake-lateness-1khz-sleep").unwrap();
        assert_eq!(default_pin(&k).daemon, None);
    }

    #[test]
    fn median_of_few() {
        assert_eq!(median(&[3.0, 1.0, 2.0]), 2.0);
        assert_eq!(median(&[4.0, 1.0]), 2.5);
        assert_eq!(median(&[]), 0.0);
    }
}
