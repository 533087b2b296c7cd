//! Where iceoryx2 keeps our processes' files: one root per user.
//!
//! iceoryx2 finds services through static files under its root path and
//! names its shared memory with its prefix. A root shared by every user (the
//! old fixed `/dev/shm/iceoryx2/`) can be prepared by another user: files
//! planted there would be read as our services and nodes. So each user gets
//! `/dev/shm/iceoryx2-<uid>/` (tmpfs, next to the shared memory itself, so
//! iceoryx2's fsyncs cost nothing) and the shared-memory prefix
//! `iox2_<uid>_`, and before a node is made the root must be a directory
//! owned by this user that no one else may write to; it is created 0700 if
//! it does not exist.
//!
//! A foreign client (iceoryx2's Python bindings, the `iox2` CLI) finds our
//! services only with both set (docs/architecture.md, "Talking to the
//! system from another language").
//!
//! `ARM_IOX_DOMAIN=NAME` in the environment gives the processes that see it
//! a domain of their own, `/dev/shm/iceoryx2-<uid>-NAME/` and
//! `iox2_<uid>_NAME_`: iceoryx2 lists, and cleans, the dead nodes of one
//! root and prefix only. The tests run each test binary in its own domain,
//! so that what a test leaves behind is seen before anyone else's start-up
//! cleans it (tests/support.rs, `Domain`).

use std::os::unix::fs::{DirBuilderExt as _, MetadataExt as _};
use std::sync::OnceLock;

/// The user this process runs as (the effective uid).
fn uid() -> u32 {
    // SAFETY: geteuid has no preconditions and cannot fail.
    unsafe { libc::geteuid() }
}

/// The environment variable naming a separate domain (module docs).
pub const DOMAIN_ENV: &str = "ARM_IOX_DOMAIN";

/// The longest domain name: the prefix must stay a short file name part.
const DOMAIN_MAX: usize = 32;

/// The domain named by [`DOMAIN_ENV`]: None when it is unset or empty;
/// an error naming the value when it is not 1 to 32 ASCII letters, digits,
/// '-' or '_' (it becomes part of a path and of file names).
pub fn domain() -> Result<Option<String>, RootError> {
    parse_domain(std::env::var_os(DOMAIN_ENV).map(|v| v.to_string_lossy().into_owned()))
}

fn parse_domain(v: Option<String>) -> Result<Option<String>, RootError> {
    let Some(v) = v.filter(|v| !v.is_empty()) else {
        return Ok(None);
    };
    if v.len() > DOMAIN_MAX
        || !v
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(RootError::BadDomain { value: v });
    }
    Ok(Some(v))
}

/// `/dev/shm/iceoryx2-<uid>/` (or `/dev/shm/iceoryx2-<uid>-<domain>/`):
/// iceoryx2's root path for this user. A bad domain name leaves the
/// default here; [`ensure_root`] refuses it before a node is made.
pub fn iox_root() -> String {
    match domain() {
        Ok(Some(d)) => format!("/dev/shm/iceoryx2-{}-{d}/", uid()),
        _ => format!("/dev/shm/iceoryx2-{}/", uid()),
    }
}

/// `iox2_<uid>_` (or `iox2_<uid>_<domain>_`): iceoryx2's prefix for this
/// user's shared memory names.
pub fn iox_prefix() -> String {
    match domain() {
        Ok(Some(d)) => format!("iox2_{}_{d}_", uid()),
        _ => format!("iox2_{}_", uid()),
    }
}

/// Why the root cannot be used.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RootError {
    #[error("iceoryx2 root {path}: {detail}")]
    Io { path: String, detail: String },
    #[error("iceoryx2 root {path} is not a directory")]
    NotADirectory { path: String },
    #[error(
        "iceoryx2 root {path} belongs to uid {owner}, not to this user (uid {me}): \
         another user made it; refusing to use it (remove it, as root or as its owner)"
    )]
    NotOurs { path: String, owner: u32, me: u32 },
    #[error(
        "iceoryx2 root {path} has mode {mode:o}: others may write to it; refusing to use it \
         (chmod 700 {path})"
    )]
    OpenToOthers { path: String, mode: u32 },
    #[error(
        "{env}={value:?}: a domain name is 1 to {max} ASCII letters, digits, '-' or '_'",
        env = DOMAIN_ENV,
        max = DOMAIN_MAX
    )]
    BadDomain { value: String },
}

/// Checks (once per process) that the root is ours and closed, creating it
/// 0700 when it is missing.
pub fn ensure_root() -> Result<(), RootError> {
    static CHECKED: OnceLock<Result<(), RootError>> = OnceLock::new();
    CHECKED
        .get_or_init(|| {
            domain()?;
            check(&iox_root(), uid())
        })
        .clone()
}

fn check(path: &str, me: u32) -> Result<(), RootError> {
    let io = |e: std::io::Error| RootError::Io {
        path: path.to_string(),
        detail: e.to_string(),
    };
    match std::fs::DirBuilder::new().mode(0o700).create(path) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => {}
        Err(e) => return Err(io(e)),
    }
    // not followed: a symlink planted in /dev/shm is not our directory
    let m = std::fs::symlink_metadata(path).map_err(io)?;
    if !m.file_type().is_dir() {
        return Err(RootError::NotADirectory {
            path: path.to_string(),
        });
    }
    if m.uid() != me {
        return Err(RootError::NotOurs {
            path: path.to_string(),
            owner: m.uid(),
            me,
        });
    }
    let mode = m.mode() & 0o7777;
    if mode & 0o022 != 0 {
        return Err(RootError::OpenToOthers {
            path: path.to_string(),
            mode,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::fs::PermissionsExt as _;

    fn dir(tag: &str) -> String {
        let d = std::env::temp_dir().join(format!("iox-root-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        format!("{}/", d.display())
    }

    #[test]
    fn a_domain_name_is_checked_before_it_becomes_a_path() {
        for bad in ["../x", "a/b", "a b", &"x".repeat(33), "é", "a.b"] {
            let e = parse_domain(Some(bad.into())).unwrap_err();
            assert!(
                e.to_string().contains(DOMAIN_ENV) && e.to_string().contains(bad),
                "{e}"
            );
        }
        assert_eq!(
            parse_domain(Some("t-42_a".into())).unwrap().as_deref(),
            Some("t-42_a")
        );
        assert_eq!(parse_domain(Some(String::new())).unwrap(), None);
        assert_eq!(parse_domain(None).unwrap(), None);
    }

    #[test]
    fn a_missing_root_is_made_ours_and_closed() {
        let d = dir("new");
        check(&d, uid()).unwrap();
        let m = std::fs::metadata(&d).unwrap();
        assert_eq!(m.mode() & 0o777, 0o700);
        assert_eq!(m.uid(), uid());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_root_of_another_user_or_open_to_others_or_not_a_directory_is_refused_by_name() {
        let d = dir("other");
        check(&d, uid()).unwrap();
        let e = check(&d, uid() + 1).unwrap_err();
        assert!(matches!(e, RootError::NotOurs { .. }), "{e}");
        assert!(e.to_string().contains(&d), "{e}");
        std::fs::set_permissions(&d, std::fs::Permissions::from_mode(0o777)).unwrap();
        let e = check(&d, uid()).unwrap_err();
        assert!(e.to_string().contains("mode 777"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
        let f = dir("file");
        let f = f.trim_end_matches('/');
        std::fs::write(f, "").unwrap();
        assert!(matches!(
            check(f, uid()).unwrap_err(),
            RootError::NotADirectory { .. }
        ));
        let _ = std::fs::remove_file(f);
        let l = dir("link");
        let l = l.trim_end_matches('/');
        std::os::unix::fs::symlink("/tmp", l).unwrap();
        assert!(matches!(
            check(l, uid()).unwrap_err(),
            RootError::NotADirectory { .. }
        ));
        let _ = std::fs::remove_file(l);
    }
}
