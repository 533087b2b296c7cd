//! One error enum per operation, each variant with the context a user needs.

use std::path::PathBuf;

use crate::role::Process;

/// Starting one process.
#[derive(Debug, thiserror::Error)]
pub enum SpawnError {
    #[error("{} missing (build with `cargo build --release --bins`, or pass --bin-dir)", path.display())]
    Missing { path: PathBuf },
    #[error("cannot start {}: {source}", path.display())]
    Spawn {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot open the log {}: {source}", path.display())]
    Log {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{name} (pid {pid}) is still running: stop it before starting it again")]
    StillRunning { name: String, pid: u32 },
    #[error("stdout cannot be `SameAsStdout`")]
    SameAsStdoutOnStdout,
    #[error("stderr `SameAsStdout` needs stdout to be a file")]
    SameAsStdoutWithoutFile,
}

/// Sending a signal to one process.
#[derive(Debug, thiserror::Error)]
pub enum KillError {
    #[error("{name} is not running")]
    NotRunning { name: String },
    #[error("kill({pid}, {signal}) of {name}: {source}")]
    Kill {
        name: String,
        pid: u32,
        signal: i32,
        source: std::io::Error,
    },
}

/// Finding the directory of the binaries.
#[derive(Debug, thiserror::Error)]
pub enum BinDirError {
    #[error("{} missing (run without --no-build, or pass --bin-dir DIR)", path.display())]
    Missing { path: PathBuf },
    #[error(
        "no directory with {wanted} found (looked in: {}); build with `cargo build --release --bins` or pass --bin-dir DIR",
        looked.iter().map(|p| p.display().to_string()).collect::<Vec<_>>().join(", ")
    )]
    NotFound {
        wanted: &'static str,
        looked: Vec<PathBuf>,
    },
}

/// Installing the signal handlers.
#[derive(Debug, thiserror::Error)]
pub enum SignalSetupError {
    #[error("sigaction({signal}): {source}")]
    Handler { signal: i32, source: std::io::Error },
    #[error("the signal self-pipe: {0}")]
    Pipe(std::io::Error),
}

/// A `--restart` value.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PolicyError {
    #[error("--restart '{value}': want PROCESS=POLICY, e.g. plant=on-failure,max=3")]
    Shape { value: String },
    #[error(
        "--restart '{value}': unknown process '{process}' (want plant, controller or trajectory)"
    )]
    UnknownProcess { value: String, process: String },
    #[error("--restart '{value}': unknown policy '{policy}' (want never, on-failure or on-failure,max=N)")]
    UnknownPolicy { value: String, policy: String },
    #[error("--restart '{value}': max '{max}' is not a whole number >= 0")]
    BadMax { value: String, max: String },
    #[error(
        "--restart '{value}': unknown option '{option}' (on-failure takes max=N; never takes none)"
    )]
    UnknownOption { value: String, option: String },
}

/// Building or starting a system.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error("namespace: {0}")]
    Namespace(#[from] ipc_types::IpcError),
    #[error("--out-dir '{}': cannot create it ({source}); nothing started", path.display())]
    OutDir {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--duration {0}: must be >= 0")]
    Duration(f64),
    #[error("--duration 0 (until Ctrl-C) is only for realtime; lockstep needs a duration")]
    LockstepForever,
    #[error("--restart {process}={policy}: restarting is for realtime runs (a lockstep run has no clock to rejoin)")]
    RestartInLockstep { process: Process, policy: String },
    #[error("starting {process}: {source}")]
    Spawn {
        process: Process,
        source: SpawnError,
    },
    #[error("--record {}: {what}; nothing else started", path.display())]
    Recorder { path: PathBuf, what: String },
}

/// Restarting one process of a running system.
#[derive(Debug, thiserror::Error)]
pub enum RestartError {
    #[error("{0} did not exit within 10 s of SIGKILL")]
    DidNotExit(Process),
    #[error("restarting {process}: {source}")]
    Spawn {
        process: Process,
        source: SpawnError,
    },
}

/// Removing a namespace's iceoryx2 resources.
#[derive(Debug, thiserror::Error)]
pub enum CleanupError {
    #[error("namespace: {0}")]
    Namespace(#[from] ipc_types::IpcError),
    #[error(
        "services of {namespace} still present {grace_s} s after the stop: {} (held by a process that is still running, or leaked)",
        services.join(", ")
    )]
    ServicesLeft {
        namespace: String,
        services: Vec<String>,
        grace_s: u64,
    },
}

/// Reading one process's summary JSON.
#[derive(Debug, thiserror::Error)]
pub enum SummaryError {
    #[error("{process} wrote no summary at {}: {source}", path.display())]
    Missing {
        process: Process,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{process}'s summary {}: {source}", path.display())]
    Parse {
        process: Process,
        path: PathBuf,
        source: serde_json::Error,
    },
    #[error("summaries were not requested for this system")]
    NotRequested,
}
