//! One lockstep run of the three real processes (trajectory-gen,
//! controller-daemon, plant-sim) in its own namespace and folder.
//!
//! Every wait is bounded. The children run in their own process group, so a
//! Ctrl-C at the terminal reaches only this tool, which then stops them itself
//! (SIGTERM, then SIGKILL after a grace period) and removes the namespace's
//! iceoryx2 resources with `armctl cleanup`.

use std::fs::File;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use scenario::ControllerSummary;

/// Set by SIGINT/SIGTERM: every run stops its children and returns.
pub static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// Installs the SIGINT/SIGTERM handler (it only sets [`STOP`]).
pub fn install_signal_handlers() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
}

pub fn stopped() -> bool {
    STOP.load(Ordering::SeqCst)
}

/// What to run.
#[derive(Debug, Clone)]
pub struct RunSpec {
    pub law: String,
    pub horizon: f64,
    pub namespace: String,
    /// Logs and the three summaries go here.
    pub dir: PathBuf,
    /// The daemon's per-tick CSV (t,e1,e2,tau1,tau2,law).
    pub series_csv: PathBuf,
    pub bin_dir: PathBuf,
    pub config: Option<PathBuf>,
    pub traj_sine: Option<String>,
    /// Longest the whole run may take before it is stopped.
    pub timeout: Duration,
}

/// A finished run.
#[derive(Debug, Clone)]
pub struct RunOutcome {
    pub summary: ControllerSummary,
    pub wall: Duration,
}

/// A child stopped (TERM, then KILL) on drop if it is still running.
struct Kid {
    name: &'static str,
    child: Option<Child>,
    status: Option<ExitStatus>,
}

impl Kid {
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            if let Some(c) = self.child.as_mut() {
                if let Ok(Some(s)) = c.try_wait() {
                    self.status = Some(s);
                    self.child = None;
                }
            }
        }
        self.status
    }
    fn term(&self) {
        if let Some(c) = &self.child {
            // SAFETY: signalling our own child by its pid.
            unsafe { libc::kill(c.id() as i32, libc::SIGTERM) };
        }
    }
    /// Waits up to `grace` for exit after a TERM, then kills.
    fn stop(&mut self, grace: Duration) {
        if self.poll().is_some() {
            return;
        }
        self.term();
        let deadline = Instant::now() + grace;
        while Instant::now() < deadline {
            if self.poll().is_some() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        if let Some(mut c) = self.child.take() {
            let _ = c.kill();
            self.status = c.wait().ok();
        }
    }
}

impl Drop for Kid {
    fn drop(&mut self) {
        self.stop(Duration::from_secs(3));
    }
}

fn spawn(bin_dir: &Path, name: &'static str, args: &[String], log: &Path) -> Result<Kid> {
    let f = File::create(log).with_context(|| format!("create {}", log.display()))?;
    let child = Command::new(bin_dir.join(name))
        .args(args)
        .stdin(Stdio::null())
        .stdout(f.try_clone()?)
        .stderr(f)
        // own process group: a terminal Ctrl-C reaches us, and we stop them
        .process_group(0)
        .spawn()
        .with_context(|| format!("spawn {}", bin_dir.join(name).display()))?;
    Ok(Kid {
        name,
        child: Some(child),
        status: None,
    })
}

/// Checks that the binaries a run needs are in `bin_dir`.
pub fn check_binaries(bin_dir: &Path) -> Result<()> {
    for b in ["trajectory-gen", "controller-daemon", "plant-sim", "armctl"] {
        let p = bin_dir.join(b);
        if !p.is_file() {
            bail!(
                "{} missing: build with `cargo build --release --bins` (or pass --bin-dir)",
                p.display()
            );
        }
    }
    Ok(())
}

fn tail(path: &Path, n: usize) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    let lines: Vec<&str> = text.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs one law for one horizon; returns the controller's summary.
pub fn run_one(spec: &RunSpec) -> Result<RunOutcome> {
    std::fs::create_dir_all(&spec.dir)?;
    let started = Instant::now();
    let mut common: Vec<String> = vec![
        "--namespace".into(),
        spec.namespace.clone(),
        "--mode".into(),
        "lockstep".into(),
        "--duration".into(),
        spec.horizon.to_string(),
    ];
    if let Some(c) = &spec.config {
        common.push("--config".into());
        common.push(c.display().to_string());
    }
    let with = |extra: Vec<String>, summary: &str| {
        let mut v = common.clone();
        v.extend(extra);
        v.push("--summary-json".into());
        v.push(spec.dir.join(summary).display().to_string());
        v
    };
    let mut traj_extra = vec![];
    if let Some(s) = &spec.traj_sine {
        traj_extra.push("--traj-sine".into());
        traj_extra.push(s.clone());
    }
    let ctrl_extra = vec![
        "--controller".into(),
        spec.law.clone(),
        "--status-interval".into(),
        "0".into(),
        "--series-csv".into(),
        spec.series_csv.display().to_string(),
    ];
    let result = (|| -> Result<Option<String>> {
        let mut kids = [
            spawn(
                &spec.bin_dir,
                "trajectory-gen",
                &with(traj_extra, "trajectory.json"),
                &spec.dir.join("trajectory.log"),
            )?,
            spawn(
                &spec.bin_dir,
                "controller-daemon",
                &with(ctrl_extra, "controller.json"),
                &spec.dir.join("controller.log"),
            )?,
            spawn(
                &spec.bin_dir,
                "plant-sim",
                &with(vec![], "plant.json"),
                &spec.dir.join("plant.log"),
            )?,
        ];
        let deadline = started + spec.timeout;
        let mut failed: Option<String> = None;
        loop {
            let mut running = 0;
            for k in kids.iter_mut() {
                match k.poll() {
                    None => running += 1,
                    Some(s) if !s.success() && failed.is_none() => {
                        failed = Some(format!("{} exited with {s}", k.name));
                    }
                    Some(_) => {}
                }
            }
            if running == 0 {
                break;
            }
            if failed.is_some() {
                // one failed: stop the others rather than wait for their peer timeout
                for k in kids.iter_mut() {
                    k.stop(Duration::from_secs(5));
                }
                break;
            }
            if stopped() {
                for k in kids.iter_mut() {
                    k.term();
                }
                for k in kids.iter_mut() {
                    k.stop(Duration::from_secs(5));
                }
                bail!("interrupted");
            }
            if Instant::now() >= deadline {
                for k in kids.iter_mut() {
                    k.stop(Duration::from_secs(5));
                }
                bail!(
                    "timed out after {:?} (raise --timeout); logs in {}",
                    spec.timeout,
                    spec.dir.display()
                );
            }
            std::thread::sleep(Duration::from_millis(25));
        }
        Ok(failed)
    })();
    // Whatever happened, leave nothing of this namespace behind.
    let cleanup = Command::new(spec.bin_dir.join("armctl"))
        .args(["cleanup", "--namespace", &spec.namespace])
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status();
    let failed = result?;
    if !matches!(cleanup, Ok(s) if s.success()) {
        bail!("armctl cleanup --namespace {} failed", spec.namespace);
    }
    let path = spec.dir.join("controller.json");
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(_) => {
            // A law that fails still writes its summary (exit = "error: ...");
            // no summary at all means the system itself did not run.
            let log = spec.dir.join("controller.log");
            bail!(
                "{}; no controller summary; last lines of {}:\n{}",
                failed.unwrap_or_else(|| "no process failed".into()),
                log.display(),
                tail(&log, 5)
            );
        }
    };
    let summary: ControllerSummary =
        serde_json::from_str(&text).with_context(|| format!("parse {}", path.display()))?;
    Ok(RunOutcome {
        summary,
        wall: started.elapsed(),
    })
}
