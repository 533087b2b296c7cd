//! What a recording says about its run: enough for `armctl replay` to start
//! the same system again (the launcher writes it, the recorder embeds it),
//! and where the recording came from (version, machine).

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

/// The launcher's description of a run (`<out>/record-run.json`, written by
/// `launcher::SystemBuilder` with these keys; the launcher does not link this
/// crate, so the keys are the contract).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunMeta {
    pub namespace: String,
    /// `realtime` or `lockstep`.
    pub mode: String,
    /// `--controller` (None: the scenario's).
    pub controller: Option<String>,
    /// Simulated seconds; 0 = until stopped.
    pub duration_s: f64,
    /// `--rate-hz` as given (None: the scenario's).
    pub rate_hz: Option<String>,
    /// `--config` (None: the canonical scenario, compiled in).
    pub config_path: Option<String>,
    /// `--swap-at` specs `T:LAW[:key=value,...]`, in order.
    pub swaps: Vec<String>,
    /// `--blend-ticks` (None: 0).
    pub blend_ticks: Option<String>,
    /// trajectory-gen's trajectory options (`--traj-sine ...`).
    pub trajectory_args: Vec<String>,
    /// Extra arguments per process, in launcher order (trajectory,
    /// controller, plant).
    pub extra_args: [Vec<String>; 3],
    /// Where the controller writes its summary (read when the recording ends).
    pub controller_summary_path: Option<String>,
}

/// Index of the controller in [`RunMeta::extra_args`].
pub const CONTROLLER: usize = 1;

impl RunMeta {
    /// The value of `--opt V` in the controller's extra arguments.
    pub fn controller_arg(&self, opt: &str) -> Option<String> {
        arg_value(&self.extra_args[CONTROLLER], opt)
    }

    /// The scenario file: `--config`, else one given as an extra argument.
    pub fn config(&self) -> Option<String> {
        self.config_path
            .clone()
            .or_else(|| self.controller_arg("--config"))
    }

    /// The rate: `--rate-hz`, else one given as an extra argument.
    pub fn rate(&self) -> Option<String> {
        self.rate_hz
            .clone()
            .or_else(|| self.controller_arg("--rate-hz"))
    }

    /// Every scheduled swap: `--swap-at` of the builder and of the extras.
    pub fn all_swaps(&self) -> Vec<String> {
        let mut v = self.swaps.clone();
        let a = &self.extra_args[CONTROLLER];
        for (i, x) in a.iter().enumerate() {
            if x == "--swap-at" {
                if let Some(s) = a.get(i + 1) {
                    v.push(s.clone());
                }
            }
        }
        v
    }

    /// `--blend-ticks` of the builder or of the extras (0 if none).
    pub fn blend(&self) -> u32 {
        self.blend_ticks
            .clone()
            .or_else(|| self.controller_arg("--blend-ticks"))
            .and_then(|s| s.parse().ok())
            .unwrap_or(0)
    }
}

/// The value following `opt` in `args` (`--opt V`), the last one if repeated.
pub fn arg_value(args: &[String], opt: &str) -> Option<String> {
    let mut found = None;
    for (i, a) in args.iter().enumerate() {
        if a == opt {
            found = args.get(i + 1).cloned();
        }
    }
    found
}

/// `git describe` of the tree this was built from.
pub const VERSION: &str = env!("RECORDER_GIT_DESCRIBE");

/// The machine a recording was made on.
pub fn machine() -> BTreeMap<String, String> {
    let read = |p: &str| {
        std::fs::read_to_string(p)
            .map(|s| s.trim().to_string())
            .unwrap_or_default()
    };
    let cpu = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default();
    let mut m = BTreeMap::new();
    m.insert("hostname".into(), read("/proc/sys/kernel/hostname"));
    m.insert("kernel".into(), read("/proc/sys/kernel/osrelease"));
    m.insert("arch".into(), std::env::consts::ARCH.into());
    m.insert("cpu".into(), cpu);
    m.insert(
        "cpus".into(),
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
            .to_string(),
    );
    m
}
