//! What the remote tests share: free ports, certificates made at test time,
//! files that hold secrets.

#![allow(dead_code)] // each test binary that includes it uses a part

use std::path::{Path, PathBuf};

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// A CA, the gateway's certificate (for 127.0.0.1) and a client's
/// (`operator-alice`), written as PEM into `dir`.
pub fn make_certs(dir: &Path) {
    make_certs_for(dir, &[("alice", "operator-alice")]);
}

/// A CA, the gateway's certificate (for 127.0.0.1) and one client
/// certificate per `(file name, common name)`, written as PEM into `dir`.
pub fn make_certs_for(dir: &Path, clients: &[(&str, &str)]) {
    use rcgen::{BasicConstraints, CertificateParams, DnType, IsCa, Issuer, KeyPair};
    let ca_key = KeyPair::generate().unwrap();
    let mut ca = CertificateParams::new(Vec::<String>::new()).unwrap();
    ca.is_ca = IsCa::Ca(BasicConstraints::Unconstrained);
    ca.distinguished_name
        .push(DnType::CommonName, "remote-test CA");
    let ca_cert = ca.self_signed(&ca_key).unwrap();
    std::fs::write(dir.join("ca.pem"), ca_cert.pem()).unwrap();
    let issuer = Issuer::new(ca, ca_key);
    let mut certs = vec![(
        "gateway".to_string(),
        vec!["127.0.0.1".to_string(), "localhost".into()],
        "gateway".to_string(),
    )];
    for (name, cn) in clients {
        certs.push((
            name.to_string(),
            vec![format!("{name}.example")],
            cn.to_string(),
        ));
    }
    for (name, sans, cn) in certs {
        let key = KeyPair::generate().unwrap();
        let mut p = CertificateParams::new(sans).unwrap();
        p.distinguished_name.push(DnType::CommonName, cn);
        let cert = p.signed_by(&key, &issuer).unwrap();
        std::fs::write(dir.join(format!("{name}.pem")), cert.pem()).unwrap();
        write(dir, &format!("{name}-key.pem"), &key.serialize_pem());
    }
}

/// Writes a file only its owner reads (they hold secrets).
pub fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
    use std::os::unix::fs::PermissionsExt;
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    std::fs::set_permissions(&p, std::fs::Permissions::from_mode(0o600)).unwrap();
    p
}

/// `armctl gateway` for namespace `ns` on `ep`, control allowed, with the
/// auth file `auth` and any `extra` flags, logging into `log`.
pub fn spawn_gateway(
    ns: &str,
    ep: &str,
    auth: &Path,
    extra: &[&str],
    log: PathBuf,
) -> system_tests::Proc {
    let mut args = vec![
        "gateway",
        "--namespace",
        ns,
        "--listen",
        ep,
        "--allow-control",
    ];
    args.extend_from_slice(extra);
    args.extend(["--auth", auth.to_str().unwrap()]);
    let args: Vec<String> = args.iter().map(|a| a.to_string()).collect();
    system_tests::Proc::spawn("armctl", &args, log)
}
