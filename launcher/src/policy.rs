//! Restart policies: what the launcher does when one process ends in failure.

use std::time::Duration;

use crate::error::PolicyError;
use crate::role::Process;

/// What happens when a process exits with a failure (non-zero status or a
/// signal). A clean exit (status 0) is never restarted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RestartPolicy {
    /// The default: a failure stops the whole system (in order) and the
    /// launcher exits non-zero.
    #[default]
    Never,
    /// Start it again with the same arguments (the same time origin), at most
    /// `max` times (`None`: no limit); once the limit is reached, a failure
    /// stops the whole system as with [`RestartPolicy::Never`].
    OnFailure { max: Option<u32> },
}

impl RestartPolicy {
    /// Whether the `n`-th restart (1-based) is allowed.
    pub fn allows(&self, n: u32) -> bool {
        match self {
            Self::Never => false,
            Self::OnFailure { max } => max.is_none_or(|m| n <= m),
        }
    }
}

impl std::fmt::Display for RestartPolicy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Never => f.write_str("never"),
            Self::OnFailure { max: None } => f.write_str("on-failure"),
            Self::OnFailure { max: Some(m) } => write!(f, "on-failure,max={m}"),
        }
    }
}

/// Delay before a restart: 100 ms, doubled for each failure in a row of a run
/// shorter than [`STABLE_RUN`], at most 3.2 s, so a process that cannot start
/// does not turn into a fork loop.
pub fn backoff(consecutive_quick_failures: u32) -> Duration {
    Duration::from_millis(100) * 2u32.pow(consecutive_quick_failures.min(5))
}

/// A run at least this long resets the backoff.
pub const STABLE_RUN: Duration = Duration::from_secs(10);

/// Parses one `--restart` value: `PROCESS=POLICY`, with PROCESS one of
/// `plant`, `controller`, `trajectory` (or the executable names) and POLICY
/// `never`, `on-failure` or `on-failure,max=N`.
pub fn parse_restart(s: &str) -> Result<(Process, RestartPolicy), PolicyError> {
    let (who, what) = s.split_once('=').ok_or_else(|| PolicyError::Shape {
        value: s.to_string(),
    })?;
    let process = Process::from_name(who).ok_or_else(|| PolicyError::UnknownProcess {
        value: s.to_string(),
        process: who.to_string(),
    })?;
    let mut parts = what.split(',');
    let kind = parts.next().unwrap_or_default();
    let policy = match kind {
        "never" => {
            if let Some(extra) = parts.next() {
                return Err(PolicyError::UnknownOption {
                    value: s.to_string(),
                    option: extra.to_string(),
                });
            }
            RestartPolicy::Never
        }
        "on-failure" => {
            let mut max = None;
            for opt in parts {
                match opt.split_once('=') {
                    Some(("max", n)) => {
                        max = Some(n.parse::<u32>().map_err(|_| PolicyError::BadMax {
                            value: s.to_string(),
                            max: n.to_string(),
                        })?)
                    }
                    _ => {
                        return Err(PolicyError::UnknownOption {
                            value: s.to_string(),
                            option: opt.to_string(),
                        })
                    }
                }
            }
            RestartPolicy::OnFailure { max }
        }
        other => {
            return Err(PolicyError::UnknownPolicy {
                value: s.to_string(),
                policy: other.to_string(),
            })
        }
    };
    Ok((process, policy))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn restart_values_parse_and_bad_ones_are_named() {
        assert_eq!(
            parse_restart("plant=on-failure").unwrap(),
            (Process::Plant, RestartPolicy::OnFailure { max: None })
        );
        assert_eq!(
            parse_restart("plant-sim=on-failure,max=3").unwrap(),
            (Process::Plant, RestartPolicy::OnFailure { max: Some(3) })
        );
        assert_eq!(
            parse_restart("controller=never").unwrap(),
            (Process::Controller, RestartPolicy::Never)
        );
        assert_eq!(
            parse_restart("trajectory=on-failure,max=0").unwrap(),
            (
                Process::Trajectory,
                RestartPolicy::OnFailure { max: Some(0) }
            )
        );
        for (bad, named) in [
            ("plant", "plant"),
            ("pump=never", "pump"),
            ("plant=always", "always"),
            ("plant=on-failure,max=x", "x"),
            ("plant=on-failure,tries=2", "tries=2"),
            ("plant=never,max=2", "max=2"),
        ] {
            let e = parse_restart(bad).unwrap_err().to_string();
            assert!(e.contains(named), "{bad}: {e}");
        }
        let p = RestartPolicy::OnFailure { max: Some(2) };
        assert!(p.allows(1) && p.allows(2) && !p.allows(3));
        assert!(!RestartPolicy::Never.allows(1));
        assert!(RestartPolicy::OnFailure { max: None }.allows(1000));
        assert_eq!(p.to_string(), "on-failure,max=2");
        assert_eq!(backoff(0), Duration::from_millis(100));
        assert_eq!(backoff(9), Duration::from_millis(3200));
    }
}
