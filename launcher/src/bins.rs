//! Where the binaries are: an explicit directory, else next to the running
//! executable (the launcher, a tool or a test in `deps/`), else
//! `$CARGO_TARGET_DIR/release` when that is set, else `target/release` of
//! this workspace. cargo puts them in `$CARGO_TARGET_DIR` when it is set, not
//! in `./target` (the old launch.sh built there and then found nothing).

use std::path::{Path, PathBuf};

use crate::error::BinDirError;
use crate::role::Process;

/// A directory holding the three binaries (and `armctl`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BinDir(PathBuf);

const NEEDED: [&str; 4] = ["trajectory-gen", "controller-daemon", "plant-sim", "armctl"];

impl BinDir {
    /// `dir`, checked: every binary of a system must be in it.
    pub fn new(dir: impl Into<PathBuf>) -> Result<Self, BinDirError> {
        let d = Self(dir.into());
        d.check()?;
        Ok(d)
    }

    /// `dir` as given, unchecked (a spawn then names what is missing).
    pub fn unchecked(dir: impl Into<PathBuf>) -> Self {
        Self(dir.into())
    }

    /// The candidates in the order they are tried, for `profile` (`release`).
    pub fn candidates(profile: &str) -> Vec<PathBuf> {
        let mut v = Vec::new();
        if let Ok(exe) = std::env::current_exe() {
            if let Some(dir) = exe.parent() {
                v.push(dir.to_path_buf());
                // a test executable lives in target/<profile>/deps
                if dir.file_name().is_some_and(|n| n == "deps") {
                    if let Some(up) = dir.parent() {
                        v.push(up.to_path_buf());
                    }
                }
            }
        }
        if let Some(t) = std::env::var_os("CARGO_TARGET_DIR").filter(|t| !t.is_empty()) {
            v.push(PathBuf::from(t).join(profile));
        }
        let ws = Path::new(env!("CARGO_MANIFEST_DIR"))
            .parent()
            .unwrap_or(Path::new("."));
        v.push(ws.join("target").join(profile));
        v
    }

    /// `explicit` if given (checked), else the first candidate that holds
    /// every binary.
    pub fn locate(explicit: Option<&Path>) -> Result<Self, BinDirError> {
        if let Some(d) = explicit {
            return Self::new(d);
        }
        let looked = Self::candidates("release");
        looked
            .iter()
            .find(|d| NEEDED.iter().all(|b| d.join(b).is_file()))
            .map(|d| Self(d.clone()))
            .ok_or(BinDirError::NotFound {
                wanted: "trajectory-gen, controller-daemon, plant-sim and armctl",
                looked,
            })
    }

    /// Names the first binary that is missing.
    pub fn check(&self) -> Result<(), BinDirError> {
        for b in NEEDED {
            let p = self.0.join(b);
            if !p.is_file() {
                return Err(BinDirError::Missing { path: p });
            }
        }
        Ok(())
    }

    pub fn path(&self) -> &Path {
        &self.0
    }

    pub fn of(&self, p: Process) -> PathBuf {
        self.0.join(p.bin_name())
    }

    pub fn armctl(&self) -> PathBuf {
        self.0.join("armctl")
    }
}
