//! Authentication files (docs/remote.md, "Lock it down").
//!
//! Both checks are zenoh's own, at session opening, before any query reaches
//! the gateway: a peer that fails them never gets a session.
//! - user/password: zenoh's `usrpwd` authenticator. The gateway reads a
//!   dictionary file of `user:password` lines (zenoh's format); a client
//!   presents one user and password.
//! - mTLS: the gateway listens on `tls/...` with its certificate, and with
//!   `require_client_cert` it accepts only clients whose certificate is
//!   signed by `ca`. The client's certificate common name becomes the
//!   peer's name in the gateway's log.
//!
//! The files are TOML; relative paths are read from the file's folder.

use std::path::{Path, PathBuf};

use serde::Deserialize;

/// Why an auth file is refused.
#[derive(Debug, thiserror::Error)]
pub enum AuthError {
    #[error("{file}: {source}")]
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    #[error("{file}: {detail}")]
    Parse { file: PathBuf, detail: String },
    #[error("{file}: {key} = {value:?}: {why}")]
    Bad {
        file: PathBuf,
        key: &'static str,
        value: String,
        why: String,
    },
}

/// TLS settings of the gateway's listener.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerTls {
    /// The CA that signed the client certificates (and, usually, the gateway's).
    pub ca: PathBuf,
    /// The gateway's certificate and its key (PEM).
    pub cert: PathBuf,
    pub key: PathBuf,
    /// mTLS: refuse any client without a certificate signed by `ca`.
    #[serde(default = "yes")]
    pub require_client_cert: bool,
    /// Certificate common names that may change the system (`--allow-control`
    /// without a users file needs them: zenoh's access control admits a
    /// change only from the session whose certificate carries that name).
    #[serde(default)]
    pub operators: Vec<String>,
}

fn yes() -> bool {
    true
}

/// The gateway's auth file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GatewayAuth {
    /// zenoh usrpwd dictionary: one `user:password` per line.
    pub users_file: Option<PathBuf>,
    pub tls: Option<ServerTls>,
    /// The user names of `users_file` (read at load).
    #[serde(skip)]
    pub users: Vec<String>,
}

/// What may name an operator: it becomes one chunk of a zenoh key
/// (`arm/NS/control/op/NAME`) and a subject of zenoh's access control.
pub fn check_operator_name(name: &str) -> Result<(), BadOperatorName> {
    if name.is_empty() || name.len() > 64 {
        return Err(BadOperatorName::Length);
    }
    if !name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
    {
        return Err(BadOperatorName::Characters);
    }
    Ok(())
}

/// Why a name cannot be an operator's.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum BadOperatorName {
    #[error("must be 1 to 64 characters")]
    Length,
    #[error("only ASCII letters, digits, '-', '_' and '.' are allowed")]
    Characters,
}

/// TLS settings of a client.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientTls {
    /// The CA that signed the gateway's certificate.
    pub ca: PathBuf,
    /// This client's certificate and key (needed when the gateway requires mTLS).
    pub cert: Option<PathBuf>,
    pub key: Option<PathBuf>,
}

/// A remote `armctl`'s credentials file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ClientAuth {
    pub user: Option<String>,
    /// The password, or a file holding it (first line), so the credentials
    /// file itself can be shared without the secret.
    pub password: Option<String>,
    pub password_file: Option<PathBuf>,
    pub tls: Option<ClientTls>,
}

fn read_toml<T: for<'de> Deserialize<'de>>(file: &Path) -> Result<T, AuthError> {
    let text = std::fs::read_to_string(file).map_err(|source| AuthError::Read {
        file: file.to_path_buf(),
        source,
    })?;
    toml::from_str(&text).map_err(|e| AuthError::Parse {
        file: file.to_path_buf(),
        detail: e.to_string(),
    })
}

/// `p` as given if absolute, else from `base`'s folder; it must be a readable file.
fn resolve(file: &Path, key: &'static str, p: &Path) -> Result<PathBuf, AuthError> {
    let full = if p.is_absolute() {
        p.to_path_buf()
    } else {
        file.parent().unwrap_or(Path::new(".")).join(p)
    };
    match std::fs::metadata(&full) {
        Ok(m) if m.is_file() => Ok(full),
        Ok(_) => Err(bad(file, key, p, "not a regular file".into())),
        Err(e) => Err(bad(file, key, p, e.to_string())),
    }
}

fn bad(file: &Path, key: &'static str, value: &Path, why: String) -> AuthError {
    AuthError::Bad {
        file: file.to_path_buf(),
        key,
        value: value.display().to_string(),
        why,
    }
}

/// A file with a secret that others can read is worth a warning, not a refusal
/// (a test's temporary folder, a container): say which file.
fn warn_if_readable_by_others(p: &Path) {
    use std::os::unix::fs::PermissionsExt;
    if let Ok(m) = std::fs::metadata(p) {
        if m.permissions().mode() & 0o077 != 0 {
            eprintln!(
                "gateway: warning: {} holds a secret and is readable by group/others (chmod 600)",
                p.display()
            );
        }
    }
}

impl GatewayAuth {
    pub fn load(file: &Path) -> Result<Self, AuthError> {
        let mut a: Self = read_toml(file)?;
        if a.users_file.is_none() && a.tls.is_none() {
            return Err(bad(
                file,
                "users_file",
                Path::new(""),
                "neither users_file nor [tls] is set: the file must require at least one check"
                    .into(),
            ));
        }
        if let Some(u) = &a.users_file {
            let p = resolve(file, "users_file", u)?;
            let text = std::fs::read_to_string(&p)
                .map_err(|e| bad(file, "users_file", u, e.to_string()))?;
            let users = text.lines().filter(|l| !l.trim().is_empty()).count();
            for (i, l) in text
                .lines()
                .enumerate()
                .filter(|(_, l)| !l.trim().is_empty())
            {
                match l.split_once(':') {
                    Some((u, pw)) if !u.is_empty() && !pw.is_empty() => {
                        check_operator_name(u).map_err(|why| {
                            bad(
                                file,
                                "users_file",
                                &p,
                                format!("line {}: user {u:?}: {why}", i + 1),
                            )
                        })?;
                        a.users.push(u.to_string());
                    }
                    _ => {
                        return Err(bad(
                            file,
                            "users_file",
                            &p,
                            format!("line {}: not user:password", i + 1),
                        ))
                    }
                }
            }
            if users == 0 {
                return Err(bad(file, "users_file", &p, "no user in it".into()));
            }
            warn_if_readable_by_others(&p);
            a.users_file = Some(p);
        }
        if let Some(t) = &mut a.tls {
            t.ca = resolve(file, "tls.ca", &t.ca)?;
            t.cert = resolve(file, "tls.cert", &t.cert)?;
            t.key = resolve(file, "tls.key", &t.key)?;
            warn_if_readable_by_others(&t.key);
            for n in &t.operators {
                check_operator_name(n)
                    .map_err(|why| bad(file, "tls.operators", Path::new(n), why.to_string()))?;
            }
        }
        Ok(a)
    }

    /// Can every session be told apart by who it is? usrpwd names every
    /// session's user; mTLS names its certificate.
    pub fn every_session_has_an_identity(&self) -> bool {
        !self.users.is_empty() || self.tls.as_ref().is_some_and(|t| t.require_client_cert)
    }

    /// The certificate names allowed to control (empty without mTLS).
    pub fn cert_operators(&self) -> &[String] {
        match &self.tls {
            Some(t) if t.require_client_cert => &t.operators,
            _ => &[],
        }
    }

    /// Applies it to the gateway's zenoh configuration.
    pub fn apply(&self, c: &mut zenoh::Config) -> Result<(), crate::GatewayError> {
        if let Some(u) = &self.users_file {
            crate::set(c, "transport/auth/usrpwd/dictionary_file", &json_path(u))?;
        }
        if let Some(t) = &self.tls {
            crate::set(
                c,
                "transport/link/tls/root_ca_certificate",
                &json_path(&t.ca),
            )?;
            crate::set(
                c,
                "transport/link/tls/listen_certificate",
                &json_path(&t.cert),
            )?;
            crate::set(
                c,
                "transport/link/tls/listen_private_key",
                &json_path(&t.key),
            )?;
            crate::set(
                c,
                "transport/link/tls/enable_mtls",
                if t.require_client_cert {
                    "true"
                } else {
                    "false"
                },
            )?;
        }
        Ok(())
    }

    pub fn describe(&self) -> String {
        let mut v = Vec::new();
        if let Some(u) = &self.users_file {
            v.push(format!("user/password ({})", u.display()));
        }
        if let Some(t) = &self.tls {
            v.push(if t.require_client_cert {
                format!("TLS with client certificates signed by {}", t.ca.display())
            } else {
                "TLS (no client certificate required)".to_string()
            });
        }
        v.join(" + ")
    }
}

impl ClientAuth {
    /// The name this client controls under (`arm/NS/control/op/NAME`): its
    /// user, else its certificate's common name. The gateway's access
    /// control lets the request through only if the session really is that.
    pub fn operator(&self) -> Option<String> {
        if let Some(u) = &self.user {
            return Some(u.clone());
        }
        let cert = self.tls.as_ref()?.cert.as_ref()?;
        let pem = std::fs::read(cert).ok()?;
        let (_, pem) = x509_parser::pem::parse_x509_pem(&pem).ok()?;
        let x509 = pem.parse_x509().ok()?;
        let cn = x509
            .subject()
            .iter_common_name()
            .next()?
            .as_str()
            .ok()?
            .to_string();
        Some(cn)
    }

    pub fn load(file: &Path) -> Result<Self, AuthError> {
        let mut a: Self = read_toml(file)?;
        if a.password.is_some() && a.password_file.is_some() {
            return Err(bad(
                file,
                "password_file",
                a.password_file.as_deref().unwrap_or(Path::new("")),
                "give password or password_file, not both".into(),
            ));
        }
        if let Some(pf) = &a.password_file {
            let p = resolve(file, "password_file", pf)?;
            warn_if_readable_by_others(&p);
            let text = std::fs::read_to_string(&p)
                .map_err(|e| bad(file, "password_file", pf, e.to_string()))?;
            a.password = Some(text.lines().next().unwrap_or_default().to_string());
        }
        if a.password.is_some() != a.user.is_some() {
            return Err(bad(
                file,
                "user",
                Path::new(a.user.as_deref().unwrap_or("")),
                "user and password go together".into(),
            ));
        }
        if let Some(t) = &mut a.tls {
            t.ca = resolve(file, "tls.ca", &t.ca)?;
            if t.cert.is_some() != t.key.is_some() {
                return Err(bad(
                    file,
                    "tls.cert",
                    Path::new(""),
                    "tls.cert and tls.key go together".into(),
                ));
            }
            if let Some(c) = &t.cert {
                t.cert = Some(resolve(file, "tls.cert", c)?);
            }
            if let Some(k) = &t.key {
                let k = resolve(file, "tls.key", k)?;
                warn_if_readable_by_others(&k);
                t.key = Some(k);
            }
        }
        Ok(a)
    }

    pub fn apply(&self, c: &mut zenoh::Config) -> Result<(), crate::GatewayError> {
        if let (Some(u), Some(p)) = (&self.user, &self.password) {
            crate::set(c, "transport/auth/usrpwd/user", &json_str(u))?;
            crate::set(c, "transport/auth/usrpwd/password", &json_str(p))?;
        }
        if let Some(t) = &self.tls {
            crate::set(
                c,
                "transport/link/tls/root_ca_certificate",
                &json_path(&t.ca),
            )?;
            if let (Some(cert), Some(key)) = (&t.cert, &t.key) {
                crate::set(
                    c,
                    "transport/link/tls/connect_certificate",
                    &json_path(cert),
                )?;
                crate::set(c, "transport/link/tls/connect_private_key", &json_path(key))?;
                // zenoh sends the client certificate only in mTLS mode
                crate::set(c, "transport/link/tls/enable_mtls", "true")?;
            }
        }
        Ok(())
    }
}

fn json_str(s: &str) -> String {
    serde_json::to_string(s).expect("a string serializes")
}

fn json_path(p: &Path) -> String {
    json_str(&p.display().to_string())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gw-auth-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_gateway_auth_file_must_require_something_and_names_bad_keys_and_files() {
        let d = dir("gw");
        let f = d.join("auth.toml");
        std::fs::write(&f, "").unwrap();
        let e = GatewayAuth::load(&f).unwrap_err().to_string();
        assert!(e.contains("at least one check"), "{e}");
        std::fs::write(&f, "users_fil = \"u\"").unwrap();
        let e = GatewayAuth::load(&f).unwrap_err().to_string();
        assert!(e.contains("users_fil"), "{e}");
        std::fs::write(&f, "users_file = \"missing.txt\"").unwrap();
        let e = GatewayAuth::load(&f).unwrap_err().to_string();
        assert!(e.contains("users_file") && e.contains("missing.txt"), "{e}");
        std::fs::write(d.join("users.txt"), "alice\n").unwrap();
        std::fs::write(&f, "users_file = \"users.txt\"").unwrap();
        let e = GatewayAuth::load(&f).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
        std::fs::write(d.join("users.txt"), "alice:s3cret\n").unwrap();
        let a = GatewayAuth::load(&f).unwrap();
        assert_eq!(a.users_file.unwrap(), d.join("users.txt"));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn a_client_file_reads_the_password_from_its_file_and_pairs_user_with_password() {
        let d = dir("cl");
        let f = d.join("me.toml");
        std::fs::write(d.join("pw"), "s3cret\n").unwrap();
        std::fs::write(&f, "user = \"alice\"\npassword_file = \"pw\"").unwrap();
        let a = ClientAuth::load(&f).unwrap();
        assert_eq!(a.password.as_deref(), Some("s3cret"));
        std::fs::write(&f, "user = \"alice\"").unwrap();
        let e = ClientAuth::load(&f).unwrap_err().to_string();
        assert!(e.contains("go together"), "{e}");
        let _ = std::fs::remove_dir_all(&d);
    }
}
