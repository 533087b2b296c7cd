//! Outputs whose every write is checked. A run that lost output must say so
//! (`outputs_failed` in its summary, a non-zero exit), never end as if it had
//! written everything: a full disk would otherwise leave a truncated series
//! that plots like a short run.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// One output stream that failed: the first error, and where in the run.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct OutputFailure {
    pub path: String,
    pub error: String,
    /// The tick at which the first write failed (None: at open or at the end).
    pub at_tick: Option<u64>,
}

/// An output file that could not be created, naming it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {source}", .path.display())]
pub struct CreateError {
    pub path: PathBuf,
    #[source]
    pub source: std::io::Error,
}

/// A buffered text file whose first failed write (or flush) is kept, logged
/// once, and stops further writing; nothing after it is silently dropped.
pub struct CheckedWriter {
    path: PathBuf,
    w: Option<std::io::BufWriter<std::fs::File>>,
    failed: Option<OutputFailure>,
    /// Lines not written because the stream had failed.
    pub lines_lost: u64,
}

impl CheckedWriter {
    /// Creates (truncates) `path`; the error names the path.
    pub fn create(path: &Path) -> Result<Self, CreateError> {
        let f = std::fs::File::create(path).map_err(|source| CreateError {
            path: path.to_path_buf(),
            source,
        })?;
        Ok(Self {
            path: path.to_path_buf(),
            w: Some(std::io::BufWriter::new(f)),
            failed: None,
            lines_lost: 0,
        })
    }

    /// Writes one line; `tick` locates a failure in the run.
    pub fn line(&mut self, tick: Option<u64>, args: std::fmt::Arguments<'_>) {
        let Some(w) = self.w.as_mut() else {
            self.lines_lost += 1;
            return;
        };
        if let Err(e) = w.write_fmt(args).and_then(|()| w.write_all(b"\n")) {
            self.fail(tick, e);
        }
    }

    fn fail(&mut self, tick: Option<u64>, e: std::io::Error) {
        self.lines_lost += 1;
        // the buffer is dropped unwritten: flushing it again would fail again
        if let Some(w) = self.w.take() {
            let (_f, _unwritten) = w.into_parts();
        }
        tracing::error!(
            "output {}: {e}; nothing more is written to it (the run's summary lists it under outputs_failed)",
            self.path.display()
        );
        self.failed = Some(OutputFailure {
            path: self.path.display().to_string(),
            error: e.to_string(),
            at_tick: tick,
        });
    }

    /// Flushes and syncs what is buffered; returns the stream's failure, if any.
    pub fn finish(mut self, tick: Option<u64>) -> Option<OutputFailure> {
        if let Some(mut w) = self.w.take() {
            let r = w
                .flush()
                .and_then(|()| w.get_ref().sync_data().or_else(ignore_unsupported));
            if let Err(e) = r {
                self.w = Some(w);
                self.fail(tick, e);
            }
        }
        self.failed
    }

    pub fn failed(&self) -> Option<&OutputFailure> {
        self.failed.as_ref()
    }
}

/// fsync on a pipe or a character device is not supported (EINVAL): not a
/// failure of the output.
fn ignore_unsupported(e: std::io::Error) -> std::io::Result<()> {
    if e.kind() == std::io::ErrorKind::InvalidInput {
        Ok(())
    } else {
        Err(e)
    }
}

/// Writes a whole file, checked: atomically (a temp file beside it, then a
/// rename) for a regular file, directly for anything else (a device, a
/// pipe), which a rename would replace.
pub fn write_file(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let special = std::fs::metadata(path).is_ok_and(|m| !m.is_file());
    if special {
        let mut f = std::fs::OpenOptions::new().write(true).open(path)?;
        f.write_all(bytes)?;
        return f.flush();
    }
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = PathBuf::from(tmp);
    let r = (|| {
        let mut f = std::fs::File::create(&tmp)?;
        f.write_all(bytes)?;
        f.sync_data()?;
        std::fs::rename(&tmp, path)
    })();
    if r.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    r
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_device_fails_the_stream_once_with_its_path_and_tick() {
        let mut w = CheckedWriter::create(Path::new("/dev/full")).unwrap();
        // the buffer takes the first lines; the failure shows at the latest at the end
        for k in 0..10_000 {
            w.line(Some(k), format_args!("{k},0.1,0.2"));
        }
        let f = w.finish(Some(10_000)).expect("a failure on /dev/full");
        assert_eq!(f.path, "/dev/full");
        assert!(f.error.contains("No space left"), "{f:?}");
        assert!(f.at_tick.is_some_and(|t| t < 10_000), "{f:?}");
    }

    #[test]
    fn a_file_that_cannot_be_created_is_named_with_the_cause() {
        let p = Path::new("/nonexistent-dir/series.csv");
        let e = CheckedWriter::create(p)
            .err()
            .expect("created in a missing directory");
        assert_eq!(e.path, p);
        assert_eq!(e.source.kind(), std::io::ErrorKind::NotFound);
        assert!(
            e.to_string().starts_with("/nonexistent-dir/series.csv: "),
            "{e}"
        );
    }

    #[test]
    fn a_good_file_has_every_line() {
        let p = std::env::temp_dir().join(format!("checked-{}.csv", std::process::id()));
        let mut w = CheckedWriter::create(&p).unwrap();
        for k in 0..1000 {
            w.line(Some(k), format_args!("{k}"));
        }
        assert_eq!(w.finish(None), None);
        let text = std::fs::read_to_string(&p).unwrap();
        let _ = std::fs::remove_file(&p);
        assert_eq!(text.lines().count(), 1000);
    }

    #[test]
    fn write_file_to_a_device_writes_it_and_does_not_replace_it() {
        let e = write_file(Path::new("/dev/full"), b"{}").unwrap_err();
        assert!(e.to_string().contains("No space left"), "{e}");
        let m = std::fs::metadata("/dev/full").unwrap();
        assert!(!m.is_file(), "/dev/full was replaced by a file");
        // a regular file: atomic, complete
        let p = std::env::temp_dir().join(format!("wf-{}.json", std::process::id()));
        write_file(&p, b"{\"a\": 1}").unwrap();
        assert_eq!(std::fs::read(&p).unwrap(), b"{\"a\": 1}");
        let _ = std::fs::remove_file(&p);
    }
}
