//! `armctl save-state` / `load-state`: the learned state's file lives on
//! this side. The daemon sends and takes the state itself in the messages
//! of its learned-state service, so it never opens a path (a peer's, or
//! ours); this process reads and writes the file with its user's rights.
//!
//! Reading is bounded in size and never waits: the file is opened
//! non-blocking and must be a regular file, so a FIFO or a device is refused
//! by name at once instead of hanging the command or filling memory.

use std::io::{Read as _, Write as _};
use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};

use ipc_types::api::SavedState;

/// The largest state file read: a whole state (4096 numbers) as JSON is
/// ~100 KiB, so this is ten times that.
pub const MAX_FILE_BYTES: u64 = 1 << 20;

/// Why a state file cannot be read or written.
#[derive(Debug, thiserror::Error)]
pub enum StateFileError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: not a regular file ({kind}); a state file is a regular file")]
    NotRegular { path: PathBuf, kind: &'static str },
    #[error("{path}: {len} bytes is more than a state file can be ({max} bytes)")]
    TooBig { path: PathBuf, len: u64, max: u64 },
    #[error("{path}: not a saved state: {detail}")]
    Parse { path: PathBuf, detail: String },
    #[error("{path} exists; give --force to replace it")]
    Exists { path: PathBuf },
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> StateFileError + '_ {
    move |source| StateFileError::Io {
        path: path.to_path_buf(),
        source,
    }
}

fn kind_of(t: std::fs::FileType) -> &'static str {
    use std::os::unix::fs::FileTypeExt as _;
    if t.is_dir() {
        "a directory"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_symlink() {
        "a symbolic link"
    } else {
        "not a file"
    }
}

/// Reads a saved state: a regular file of at most [`MAX_FILE_BYTES`].
pub fn read(path: &Path) -> Result<SavedState, StateFileError> {
    // O_NONBLOCK: opening a FIFO with no writer returns at once instead of
    // waiting for one; the type check below then refuses it.
    let mut f = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(path)
        .map_err(io(path))?;
    let meta = f.metadata().map_err(io(path))?;
    if !meta.file_type().is_file() {
        return Err(StateFileError::NotRegular {
            path: path.to_path_buf(),
            kind: kind_of(meta.file_type()),
        });
    }
    if meta.len() > MAX_FILE_BYTES {
        return Err(StateFileError::TooBig {
            path: path.to_path_buf(),
            len: meta.len(),
            max: MAX_FILE_BYTES,
        });
    }
    let mut text = String::new();
    // bounded even if the file grows while we read it
    (&mut f)
        .take(MAX_FILE_BYTES + 1)
        .read_to_string(&mut text)
        .map_err(io(path))?;
    if text.len() as u64 > MAX_FILE_BYTES {
        return Err(StateFileError::TooBig {
            path: path.to_path_buf(),
            len: text.len() as u64,
            max: MAX_FILE_BYTES,
        });
    }
    serde_json::from_str(&text).map_err(|e| StateFileError::Parse {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })
}

/// Writes a saved state as JSON. An existing file is replaced only with
/// `force`, and then atomically (a new file renamed over it, so a reader
/// never sees half a state and a symlink there is replaced, not followed).
pub fn write(path: &Path, saved: &SavedState, force: bool) -> Result<(), StateFileError> {
    let mut text = serde_json::to_string_pretty(saved).map_err(|e| StateFileError::Parse {
        path: path.to_path_buf(),
        detail: e.to_string(),
    })?;
    text.push('\n');
    match std::fs::symlink_metadata(path) {
        Ok(_) if !force => {
            return Err(StateFileError::Exists {
                path: path.to_path_buf(),
            })
        }
        Ok(m) if !(m.file_type().is_file() || m.file_type().is_symlink()) => {
            return Err(StateFileError::NotRegular {
                path: path.to_path_buf(),
                kind: kind_of(m.file_type()),
            })
        }
        _ => {}
    }
    let name = path.file_name().unwrap_or_default().to_string_lossy();
    let tmp = path.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let written = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .mode(0o644)
        .open(&tmp)
        .and_then(|mut f| f.write_all(text.as_bytes()).and_then(|()| f.sync_all()))
        .and_then(|()| {
            if force {
                std::fs::rename(&tmp, path)
            } else {
                // create_new semantics for the final name too: a file that
                // appeared meanwhile is not replaced
                std::fs::hard_link(&tmp, path).and_then(|()| std::fs::remove_file(&tmp))
            }
        });
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written.map_err(|e| {
        if e.kind() == std::io::ErrorKind::AlreadyExists {
            StateFileError::Exists {
                path: path.to_path_buf(),
            }
        } else {
            io(path)(e)
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("armctl-state-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn saved() -> SavedState {
        SavedState {
            law: "adaptive-indirect".into(),
            tick: 12,
            params: toml::from_str("omega_f = 20.0").unwrap(),
            state: vec![1.0, 2.0, -0.5],
        }
    }

    #[test]
    fn a_state_round_trips_and_an_existing_file_is_kept_without_force() {
        let d = dir("rt");
        let p = d.join("s.json");
        write(&p, &saved(), false).unwrap();
        assert_eq!(read(&p).unwrap(), saved());
        let e = write(&p, &saved(), false).unwrap_err();
        assert!(matches!(e, StateFileError::Exists { .. }), "{e}");
        let mut other = saved();
        other.tick = 99;
        write(&p, &other, true).unwrap();
        assert_eq!(read(&p).unwrap().tick, 99);
        // no temporary file is left next to it
        assert_eq!(std::fs::read_dir(&d).unwrap().count(), 1);
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_fifo_a_device_a_directory_and_a_huge_file_are_refused_by_name_without_waiting() {
        let d = dir("bad");
        let fifo = d.join("fifo");
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        // SAFETY: a valid NUL-terminated path.
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        let e = read(&fifo).unwrap_err().to_string();
        assert!(e.contains("a FIFO"), "{e}");
        let e = read(Path::new("/dev/zero")).unwrap_err().to_string();
        assert!(e.contains("a character device"), "{e}");
        let e = read(&d).unwrap_err().to_string();
        assert!(e.contains("a directory"), "{e}");
        let big = d.join("big.json");
        let f = std::fs::File::create(&big).unwrap();
        f.set_len(MAX_FILE_BYTES + 1).unwrap();
        let e = read(&big).unwrap_err().to_string();
        assert!(e.contains("more than a state file can be"), "{e}");
        let e = write(&fifo, &saved(), true).unwrap_err().to_string();
        assert!(e.contains("a FIFO"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
