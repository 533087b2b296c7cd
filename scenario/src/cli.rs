//! Command-line options every process shares, so that the launcher can hand the
//! same words to all three.

use std::path::PathBuf;

use clap::{Args, ValueEnum};

use crate::{ArgError, ConfigFileError, ConfigFileErrorKind, ScenarioConfig};

/// How the plant paces the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum Mode {
    /// Wall-clock schedule: the plant runs on its own absolute deadlines, like
    /// hardware; late commands are counted.
    Realtime,
    /// The plant waits for the torque answering state k before stepping:
    /// deterministic, as fast as the machine allows.
    Lockstep,
}

impl Mode {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Realtime => "realtime",
            Self::Lockstep => "lockstep",
        }
    }
}

#[derive(Debug, Clone, Args)]
pub struct CommonArgs {
    /// Scenario file (TOML); default: the compiled-in canonical scenario
    /// (config/canonical.toml).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,

    /// Prefix of every service name: systems (and tests) with different
    /// namespaces never see each other.
    #[arg(long, default_value = "default", value_name = "NS")]
    pub namespace: String,

    /// realtime or lockstep.
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: Mode,

    /// Control rate, Hz (overrides timing.rate_hz of the config).
    #[arg(long, value_name = "HZ")]
    pub rate_hz: Option<f64>,

    /// Simulated seconds to run; 0 = until SIGINT/SIGTERM (realtime only).
    #[arg(long, default_value_t = 0.0, value_name = "S")]
    pub duration: f64,

    /// Realtime: CLOCK_MONOTONIC instant (ns) of tick 0, shared by the three
    /// processes so that ticks line up. Default: 300 ms after this process starts.
    #[arg(long, value_name = "NS")]
    pub start_at_ns: Option<u64>,

    /// Longest wait for a peer to appear (or, in lockstep, to answer), s.
    #[arg(long, default_value_t = 10.0, value_name = "S")]
    pub peer_timeout: f64,

    /// Run the loop under SCHED_FIFO at this priority (1-99); fails if not permitted.
    #[arg(long, value_name = "N")]
    pub rt_priority: Option<u32>,

    /// Pin the loop to this CPU; fails if it does not exist or is not allowed.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,

    /// mlockall the process so the loop never page-faults; fails if not permitted.
    #[arg(long)]
    pub lock_memory: bool,

    /// Lockstep: how the three hand a tick over (docs/benchmarks.md, "Lockstep
    /// hand-over"): hybrid = poll up to --handshake-spin-us, then block on the
    /// event; event = block at once; auto = event for a process on its own (the
    /// launcher resolves it: hybrid when it pins plant and controller apart).
    #[arg(long, value_enum, default_value = "auto")]
    pub handshake: crate::handshake::Handshake,

    /// Lockstep hybrid hand-over: how long a waiter polls before it blocks, µs
    /// (at most 1000).
    #[arg(long, default_value_t = crate::handshake::DEFAULT_SPIN_US, value_name = "US")]
    pub handshake_spin_us: u64,
}

impl CommonArgs {
    /// Loads and validates the scenario with the command-line overrides applied.
    pub fn scenario(&self) -> Result<ScenarioConfig, ConfigFileError> {
        let mut cfg = ScenarioConfig::load(self.config.as_deref())?;
        let file = self
            .config
            .as_ref()
            .map(|p| p.display().to_string())
            .unwrap_or_else(|| "<canonical>".into());
        if let Some(r) = self.rate_hz {
            cfg.timing.rate_hz = r;
            cfg.validate().map_err(|error| ConfigFileError {
                file: file.clone(),
                kind: ConfigFileErrorKind::Override {
                    option: "--rate-hz",
                    error,
                },
            })?;
        }
        Ok(cfg)
    }

    /// Checks the run-shape options, naming the bad one.
    pub fn check(&self) -> Result<(), ArgError> {
        if !(self.duration.is_finite() && self.duration >= 0.0) {
            return Err(ArgError::Duration(self.duration));
        }
        if self.mode == Mode::Lockstep && self.duration == 0.0 {
            return Err(ArgError::LockstepNeedsDuration);
        }
        if !(self.peer_timeout.is_finite() && self.peer_timeout > 0.0) {
            return Err(ArgError::PeerTimeout(self.peer_timeout));
        }
        if self.handshake_spin_us > crate::handshake::MAX_SPIN_US {
            return Err(ArgError::HandshakeSpin(self.handshake_spin_us));
        }
        Ok(())
    }

    pub fn rt_options(&self) -> rt_timing::RtOptions {
        rt_timing::RtOptions {
            rt_priority: self.rt_priority,
            cpu: self.cpu,
            lock_memory: self.lock_memory,
        }
    }

    /// The lockstep hand-over of this process.
    pub fn waiter(&self) -> crate::handshake::Waiter {
        crate::handshake::Waiter::new(self.handshake, self.handshake_spin_us)
    }

    pub fn peer_timeout_ns(&self) -> u64 {
        (self.peer_timeout * 1e9) as u64
    }

    /// Ticks of the run (`None`: unbounded).
    pub fn ticks(&self, cfg: &ScenarioConfig) -> Option<u64> {
        (self.duration > 0.0).then(|| cfg.ticks_for(self.duration))
    }

    pub fn start_ns(&self) -> u64 {
        self.start_at_ns
            .unwrap_or_else(|| rt_timing::now_ns() + 300_000_000)
    }
}

/// Logging to stderr, level from `RUST_LOG` (default `info`).
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .try_init();
}

/// A run's summary knows how it ended.
pub trait RunOutcome: serde::Serialize {
    fn exit(&self) -> &vocab::Exit;
    /// True if some output of the run was lost (the process then fails).
    fn lost_output(&self) -> bool {
        false
    }
}

impl RunOutcome for crate::ControllerSummary {
    fn exit(&self) -> &vocab::Exit {
        &self.exit
    }
    fn lost_output(&self) -> bool {
        !self.outputs_failed.is_empty()
    }
}
impl RunOutcome for crate::PlantSummary {
    fn exit(&self) -> &vocab::Exit {
        &self.exit
    }
}
impl RunOutcome for crate::TrajectorySummary {
    fn exit(&self) -> &vocab::Exit {
        &self.exit
    }
}

/// The end of every process's `main`: writes the summary, maps the outcome to
/// the exit code. A stop request during start-up interrupts iceoryx2's service
/// creation: that is a clean stop, not a failure. The error is logged with
/// `{}`: every error of ours already says its cause in its own message (an
/// `anyhow::Error` built from one prints exactly that message).
pub fn finish<S: RunOutcome, E: core::fmt::Display>(
    result: Result<S, E>,
    summary_json: Option<&std::path::Path>,
) -> std::process::ExitCode {
    use std::process::ExitCode;
    match result {
        Ok(s) => {
            if let Some(p) = summary_json {
                if let Err(e) = crate::write_json(p, &s) {
                    tracing::error!("cannot write {}: {e}", p.display());
                    return ExitCode::FAILURE;
                }
            }
            if s.lost_output() {
                tracing::error!("output was lost (outputs_failed in the summary): failing the run");
                ExitCode::FAILURE
            } else if s.exit().is_error() {
                ExitCode::FAILURE
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(_) if rt_timing::shutdown::requested() => {
            tracing::info!(
                "stopped during start-up ({})",
                rt_timing::shutdown::signal_name().unwrap_or("signal")
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            tracing::error!("{e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct T {
        #[command(flatten)]
        common: CommonArgs,
    }

    fn args(a: &[&str]) -> CommonArgs {
        T::parse_from(std::iter::once("t").chain(a.iter().copied())).common
    }

    #[test]
    fn run_shape_options_are_refused_by_kind_naming_the_option() {
        assert_eq!(args(&[]).check(), Ok(()));
        let e = args(&["--duration=-1"]).check().unwrap_err();
        assert_eq!(e, ArgError::Duration(-1.0));
        assert_eq!(e.to_string(), "--duration -1: must be >= 0");
        assert_eq!(
            args(&["--mode", "lockstep"]).check(),
            Err(ArgError::LockstepNeedsDuration)
        );
        let e = args(&["--peer-timeout=0"]).check().unwrap_err();
        assert_eq!(e, ArgError::PeerTimeout(0.0));
        assert_eq!(e.to_string(), "--peer-timeout 0: must be > 0");
    }

    #[test]
    fn a_rate_override_that_breaks_the_scenario_names_the_option_and_the_key() {
        let e = args(&["--rate-hz", "0"]).scenario().unwrap_err();
        assert!(
            matches!(
                e.kind,
                ConfigFileErrorKind::Override {
                    option: "--rate-hz",
                    ..
                }
            ),
            "{e}"
        );
        assert!(
            e.to_string()
                .starts_with("config <canonical>: --rate-hz: timing.rate_hz = 0: "),
            "{e}"
        );
    }
}
