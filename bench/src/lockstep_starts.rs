//! `bench-floor lockstep-starts`: many short lockstep runs in a row, each
//! beside a CPU hog pinned to one CPU in turn, counting the ones that do not
//! complete. A lockstep run has no clock to fall back on: a torque answer
//! that is rejected or lost would stop it, so this is the test that the
//! start-up handshake and the stamp checks cannot deadlock on a loaded
//! machine. `scripts/lockstep-starts.sh` only execs this.
//!
//! A run counts as complete when [`judge`] finds nothing wrong in its
//! summary: every tick ran, the controller and the plant completed, and no
//! safe state was entered.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use launcher::{Child, ChildSpec, Output, StopSignals};
use serde::Deserialize;
use vocab::Exit;

use crate::pyjson::J;

#[derive(Debug, Clone, clap::Args)]
pub struct StartsArgs {
    /// Lockstep runs, one after the other.
    #[arg(long, default_value = "300")]
    pub runs: String,
    /// Simulated seconds per run.
    #[arg(long, default_value = "0.05")]
    pub duration: String,
    /// No CPU hog beside the runs.
    #[arg(long)]
    pub no_hog: bool,
    /// Where arm-launch, the three processes and armctl are (default: next
    /// to this binary).
    #[arg(long)]
    pub bin_dir: Option<PathBuf>,
}

/// The part of a run's summary (the launcher's, the plant's nested in it)
/// that says whether it completed.
#[derive(Debug, Deserialize)]
struct Ended {
    ticks: Option<u64>,
    exit: Option<Exit>,
    #[serde(default)]
    plant: Option<PlantEnded>,
}

#[derive(Debug, Deserialize)]
struct PlantEnded {
    exit: Option<Exit>,
}

fn exit_repr(e: &Option<Exit>) -> String {
    match e {
        Some(e) => J::Str(e.to_string()).repr(),
        None => "None".into(),
    }
}

/// What is wrong with a run that should have made `want_ticks` ticks
/// (empty: it completed). `summary` is its JSON text.
pub fn judge(summary: &str, want_ticks: u64) -> Vec<String> {
    let ended: Ended = match serde_json::from_str(summary) {
        Ok(e) => e,
        Err(e) => return vec![format!("summary: {e}")],
    };
    let raw = crate::pyjson::parse(summary).unwrap_or(J::Null);
    let mut bad = Vec::new();
    if ended.ticks != Some(want_ticks) {
        let t = ended.ticks.map_or("None".into(), |t| t.to_string());
        bad.push(format!("ticks {t} != {want_ticks}"));
    }
    if ended.exit != Some(Exit::Completed) {
        bad.push(format!("exit {}", exit_repr(&ended.exit)));
    }
    if let Some(s) = raw.get("safe_states").filter(|s| s.truthy()) {
        bad.push(format!("safe states {}", s.repr()));
    }
    let plant_exit = ended.plant.and_then(|p| p.exit);
    if plant_exit != Some(Exit::Completed) {
        bad.push(format!("plant exit {}", exit_repr(&plant_exit)));
    }
    bad
}

/// `--runs`: a positive whole number.
pub fn parse_runs(s: &str) -> Option<u64> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    s.parse().ok().filter(|n| *n >= 1)
}

/// Ticks of a run of `duration` simulated seconds at the canonical 1 kHz
/// (rounded as Python's `round`: ties to even).
pub fn ticks_for(duration: f64) -> u64 {
    (duration * 1000.0).round_ties_even() as u64
}

/// The last `n` lines of `text`, each followed by a space (`tail -n 3 | tr '\n' ' '`).
fn tail(text: &str, n: usize) -> String {
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..]
        .iter()
        .map(|l| format!("{l} "))
        .collect()
}

fn copy_dir(from: &Path, to: &Path) -> std::io::Result<()> {
    std::fs::create_dir_all(to)?;
    for e in std::fs::read_dir(from)? {
        let e = e?;
        let dest = to.join(e.file_name());
        if e.file_type()?.is_dir() {
            copy_dir(&e.path(), &dest)?;
        } else {
            std::fs::copy(e.path(), dest)?;
        }
    }
    Ok(())
}

/// A `yes` pinned to `cpu`, its output thrown away.
fn hog(cpu: usize) -> Option<Child> {
    let spec = ChildSpec::new_tool(PathBuf::from("taskset"))
        .args(["-c".to_string(), cpu.to_string(), "yes".to_string()])
        .stdout(Output::Null)
        .stderr(Output::Null);
    Child::spawn(spec).ok()
}

/// One lockstep run through the launcher, bounded to 60 s: its exit status
/// (None: it did not end in time and was killed).
fn launch(bin: &Path, duration: &str, ns: &str, out: &Path, log: &Path, signals: &StopSignals) -> Option<i32> {
    let spec = ChildSpec::new_tool(bin.join("arm-launch"))
        .args(["--bin-dir".into(), bin.as_os_str().to_owned()])
        .args(["--mode", "lockstep"])
        .args(["--duration", duration, "--namespace", ns])
        .arg("--out-dir")
        .arg(out)
        .arg("--summary-json")
        .arg(out.join("s.json"))
        .log(log);
    let mut c = Child::spawn(spec).ok()?;
    let until = Instant::now() + Duration::from_secs(60);
    while Instant::now() < until {
        if let Some(e) = c.wait_or_signal(signals, until - Instant::now()) {
            return Some(e.code());
        }
        if signals.requested().is_some() {
            return None;
        }
    }
    let _ = c.kill();
    None
}

/// Runs them all; exit code 0 if every run completed.
pub fn main(a: &StartsArgs, signals: &StopSignals) -> std::process::ExitCode {
    use std::process::ExitCode;
    let Some(runs) = parse_runs(&a.runs) else {
        eprintln!("lockstep-starts: --runs '{}': want a positive integer", a.runs);
        return ExitCode::from(2);
    };
    let Some(duration) = a.duration.parse::<f64>().ok().filter(|d| d.is_finite() && *d > 0.0) else {
        eprintln!("lockstep-starts: --duration '{}': want seconds > 0", a.duration);
        return ExitCode::from(2);
    };
    let bin = crate::system::bin_dir_or_default(a.bin_dir.as_deref());
    for b in ["plant-sim", "trajectory-gen", "controller-daemon", "armctl", "arm-launch"] {
        if !bin.join(b).is_file() {
            eprintln!(
                "lockstep-starts: {}/{b} missing: cargo build --release --bins",
                bin.display()
            );
            return ExitCode::FAILURE;
        }
    }
    let ticks = ticks_for(duration);
    let tmp = std::env::var_os("TMPDIR").map_or_else(|| PathBuf::from("/tmp"), PathBuf::from);
    let pid = std::process::id();
    let work = tmp.join(format!("lockstep-starts.{pid}"));
    if let Err(e) = std::fs::create_dir_all(&work) {
        eprintln!("lockstep-starts: {}: {e}", work.display());
        return ExitCode::FAILURE;
    }
    let cpus = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (mut ok, mut bad) = (0u64, 0u64);
    let t0 = Instant::now();
    for i in 1..=runs {
        let cpu = (!a.no_hog).then_some(i as usize % cpus);
        let hog = cpu.and_then(hog);
        let out = work.join(format!("run{i}"));
        let log = work.join(format!("run{i}.log"));
        let code = launch(&bin, &a.duration, &format!("lss-{pid}-{i}"), &out, &log, signals);
        if signals.requested().is_some() {
            drop(hog);
            let _ = std::fs::remove_dir_all(&work);
            eprintln!("lockstep-starts: interrupted");
            return ExitCode::from(130);
        }
        let complete = code == Some(0) && {
            let why = match std::fs::read_to_string(out.join("s.json")) {
                Ok(s) => judge(&s, ticks),
                Err(e) => vec![format!("summary: {e}")],
            };
            if !why.is_empty() {
                println!("{}", why.join("; "));
            }
            why.is_empty()
        };
        if complete {
            ok += 1;
        } else {
            bad += 1;
            let log_text = std::fs::read_to_string(&log).unwrap_or_default();
            let on = cpu.map_or("none".to_string(), |c| c.to_string());
            println!("run {i} (hog on CPU {on}) failed: {}", tail(&log_text, 3));
            let kept = tmp.join(format!("lockstep-starts-failed-{pid}-{i}"));
            if copy_dir(&out, &kept).is_ok() {
                println!("  kept: {}", kept.display());
            }
        }
        drop(hog);
        let _ = std::fs::remove_dir_all(&out);
        let _ = std::fs::remove_file(&log);
    }
    let _ = std::fs::remove_dir_all(&work);
    println!(
        "lockstep-starts: {runs} runs of {} s in {} s, hog={}",
        a.duration,
        t0.elapsed().as_secs(),
        u8::from(!a.no_hog)
    );
    println!("{ok} passed, {bad} failed");
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"ticks": 50, "exit": "completed", "safe_states": [],
        "plant": {"exit": "completed", "steps": 50}}"#;

    #[test]
    fn a_completed_run_with_every_tick_and_no_safe_state_passes() {
        assert_eq!(judge(GOOD, 50), Vec::<String>::new());
    }

    #[test]
    fn each_way_of_not_completing_is_named() {
        assert_eq!(judge(GOOD, 51), ["ticks 50 != 51"]);
        let signalled = GOOD.replacen("\"completed\"", "\"SIGTERM\"", 1);
        assert_eq!(judge(&signalled, 50), ["exit 'SIGTERM'"]);
        let failed = GOOD.replacen("\"completed\"", "\"error: no setpoint for tick 0\"", 1);
        assert_eq!(judge(&failed, 50), ["exit 'error: no setpoint for tick 0'"]);
        let held = GOOD.replace(
            "\"safe_states\": []",
            "\"safe_states\": [{\"tick\": 3, \"cause\": \"stale_state\"}]",
        );
        assert_eq!(
            judge(&held, 50),
            ["safe states [{'tick': 3, 'cause': 'stale_state'}]"]
        );
        let plant = GOOD.replace("\"completed\", \"steps\"", "\"SIGTERM\", \"steps\"");
        assert_eq!(judge(&plant, 50), ["plant exit 'SIGTERM'"]);
        let no_plant = r#"{"ticks": 50, "exit": "completed", "safe_states": []}"#;
        assert_eq!(judge(no_plant, 50), ["plant exit None"]);
        assert_eq!(
            judge(r#"{"exit": "completed", "plant": {"exit": "completed"}}"#, 50),
            ["ticks None != 50"]
        );
    }

    #[test]
    fn runs_must_be_a_positive_whole_number_and_ticks_round_to_even() {
        assert_eq!(parse_runs("300"), Some(300));
        for bad in ["0", "-1", "1.5", "x", ""] {
            assert_eq!(parse_runs(bad), None, "{bad}");
        }
        assert_eq!(ticks_for(0.05), 50);
        assert_eq!(ticks_for(0.0025), 2);
        assert_eq!(ticks_for(0.0035), 4);
        assert_eq!(tail("a\nb\nc\nd\n", 3), "b c d ");
    }
}
