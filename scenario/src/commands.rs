//! Operator commands scheduled at a tick: what `armctl replay` hands the
//! daemon (`controller-daemon --commands-file PATH`) so that every command a
//! recording holds (`armctl swap`, `set`, `reset`) takes effect at the tick
//! it took effect in the recorded run. The daemon builds each one before its
//! loop starts, as it builds `--swap-at`, and queues it with that tick; the
//! core holds it until the tick comes (`control_core::SwapCmd::at_tick`,
//! `Command::Reset::at_tick`), so in lockstep it lands on the same tick.
//!
//! What is not here, and why: `--resume` (the state it restores is the one
//! the law had when the daemon swapped it out, known only at run time) and
//! `load-state` (a recording does not hold the state); `armctl replay` names
//! such a command as skipped. `armctl plant set` goes to the plant as an
//! `[[events]]` entry of the replay's scenario instead.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The longest commands file the daemon reads (a recording's commands are a
/// few hundred bytes each).
pub const COMMANDS_FILE_MAX_BYTES: u64 = 16 << 20;

/// One command and the tick it takes effect at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ScheduledCommand {
    pub tick: u64,
    pub command: OperatorCommand,
}

/// What the operator asked, as the daemon's control service received it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum OperatorCommand {
    /// `armctl swap LAW [k=v ...] [--blend-ticks N]`: LAW with the scenario's
    /// parameters (the running ones, if LAW is running) and the overrides.
    Swap {
        law: String,
        /// `key=value` items, comma- or newline-separated.
        #[serde(default)]
        overrides: String,
        /// The blend the daemon used (the request's, else its default).
        #[serde(default)]
        blend_ticks: u32,
    },
    /// `armctl set k=v ...`: the running law rebuilt with the overrides, its
    /// learned state carried over.
    Set {
        overrides: String,
        #[serde(default)]
        blend_ticks: u32,
    },
    /// `armctl reset`.
    Reset,
}

impl OperatorCommand {
    /// How the command reads on the command line.
    pub fn describe(&self) -> String {
        match self {
            Self::Swap {
                law,
                overrides,
                blend_ticks,
            } => {
                let mut s = format!("swap {law}");
                if !overrides.is_empty() {
                    s.push(' ');
                    s.push_str(overrides);
                }
                if *blend_ticks > 0 {
                    s.push_str(&format!(" (blend {blend_ticks} ticks)"));
                }
                s
            }
            Self::Set { overrides, .. } => format!("set {overrides}"),
            Self::Reset => "reset".to_string(),
        }
    }
}

/// The file's shape: `{"commands": [...]}`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CommandsFile {
    pub commands: Vec<ScheduledCommand>,
}

/// Why a commands file was refused.
#[derive(Debug, thiserror::Error)]
pub enum CommandsFileError {
    #[error("--commands-file {}: {source}", path.display())]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("--commands-file {}: {size} bytes, more than the {max} a commands file may have", path.display())]
    TooBig { path: PathBuf, size: u64, max: u64 },
    #[error("--commands-file {}: {source}", path.display())]
    Parse {
        path: PathBuf,
        source: serde_json::Error,
    },
    /// Commands must come in the order they take effect.
    #[error("--commands-file {}: commands[{index}] at tick {tick} comes after one at tick {previous}; want ticks in order", path.display())]
    NotInOrder {
        path: PathBuf,
        index: usize,
        tick: u64,
        previous: u64,
    },
}

impl CommandsFile {
    /// Reads and checks `path` (JSON, at most [`COMMANDS_FILE_MAX_BYTES`],
    /// ticks not decreasing).
    pub fn load(path: &Path) -> Result<Self, CommandsFileError> {
        let read = |source| CommandsFileError::Read {
            path: path.to_path_buf(),
            source,
        };
        let size = std::fs::metadata(path).map_err(read)?.len();
        if size > COMMANDS_FILE_MAX_BYTES {
            return Err(CommandsFileError::TooBig {
                path: path.to_path_buf(),
                size,
                max: COMMANDS_FILE_MAX_BYTES,
            });
        }
        let text = std::fs::read_to_string(path).map_err(read)?;
        Self::parse(path, &text)
    }

    pub fn parse(path: &Path, text: &str) -> Result<Self, CommandsFileError> {
        let f: Self = serde_json::from_str(text).map_err(|source| CommandsFileError::Parse {
            path: path.to_path_buf(),
            source,
        })?;
        for (index, w) in f.commands.windows(2).enumerate() {
            if w[1].tick < w[0].tick {
                return Err(CommandsFileError::NotInOrder {
                    path: path.to_path_buf(),
                    index: index + 1,
                    tick: w[1].tick,
                    previous: w[0].tick,
                });
            }
        }
        Ok(f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_commands_file_reads_back_and_refuses_what_is_out_of_order_or_unknown() {
        let f = CommandsFile {
            commands: vec![
                ScheduledCommand {
                    tick: 5,
                    command: OperatorCommand::Swap {
                        law: "pd".into(),
                        overrides: "kp = 1.0".into(),
                        blend_ticks: 3,
                    },
                },
                ScheduledCommand {
                    tick: 9,
                    command: OperatorCommand::Reset,
                },
            ],
        };
        let p = Path::new("c.json");
        let text = serde_json::to_string(&f).unwrap();
        assert_eq!(CommandsFile::parse(p, &text).unwrap(), f);
        let swapped = text.replace("\"tick\":5", "\"tick\":10");
        let e = CommandsFile::parse(p, &swapped).unwrap_err().to_string();
        assert!(
            e.contains("commands[1] at tick 9 comes after one at tick 10"),
            "{e}"
        );
        let e = CommandsFile::parse(
            p,
            r#"{"commands":[{"tick":1,"command":{"kind":"load_state"}}]}"#,
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("c.json") && e.contains("load_state"), "{e}");
    }
}
