//! The remote door opens only what it says (issue 23), tried the way a
//! foreign peer would: raw zenoh queries against the real gateway in front
//! of the real daemon, raw iceoryx2 requests on the local bus, and the
//! daemon run with its supervisor wedged.

use std::os::unix::fs::OpenOptionsExt as _;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use gateway::zenoh::{self, Wait as _};
use system_tests::*;

#[path = "remote_common.rs"]
mod remote_common;
use remote_common::*;

const T: Duration = Duration::from_secs(30);

/// Runs `armctl gateway ARGS` expecting it to refuse to start: its exit
/// status and output (bounded: a gateway that starts is stopped).
fn gateway_refusal(dir: &Path, tag: &str, args: &[&str]) -> (Option<i32>, String) {
    let mut gw = Proc::spawn(
        "armctl",
        &args.iter().map(|s| s.to_string()).collect::<Vec<_>>(),
        dir.join(format!("gateway-{tag}.log")),
    );
    let status = gw.wait_timeout(Duration::from_secs(10));
    if status.is_none() {
        gw.signal(libc::SIGINT);
        gw.wait_ok(T);
    }
    (status.and_then(|s| s.code()), gw.log_text())
}

#[test]
fn a_control_gateway_that_cannot_name_its_peers_refuses_to_start() {
    let dir = Scratch::new("door-refuse");
    let d = &dir.0;
    make_certs(d);
    write(d, "users.txt", "alice:correct-horse\n");
    let tls_open = write(
        d,
        "tls-open.toml",
        "[tls]\nca = \"ca.pem\"\ncert = \"gateway.pem\"\nkey = \"gateway-key.pem\"\nrequire_client_cert = false\n",
    );
    let tls_unnamed = write(
        d,
        "tls-unnamed.toml",
        "[tls]\nca = \"ca.pem\"\ncert = \"gateway.pem\"\nkey = \"gateway-key.pem\"\nrequire_client_cert = true\n",
    );
    let users_only = write(d, "users-only.toml", "users_file = \"users.txt\"\n");
    let port = free_port().to_string();
    let tls_ep = format!("tls/127.0.0.1:{port}");
    let tcp_ep = format!("tcp/127.0.0.1:{port}");
    let s = |p: &PathBuf| p.to_str().unwrap().to_string();
    let cases: [(&str, Vec<String>, &str); 4] = [
        (
            "TLS without client certificates",
            vec![
                "--listen".into(),
                tls_ep.clone(),
                "--auth".into(),
                s(&tls_open),
            ],
            "without proving who it is",
        ),
        (
            "client certificates but no operator named",
            vec![
                "--listen".into(),
                tls_ep.clone(),
                "--auth".into(),
                s(&tls_unnamed),
            ],
            "no operator is named",
        ),
        (
            "password only over plain tcp",
            vec![
                "--listen".into(),
                tcp_ep.clone(),
                "--auth".into(),
                s(&users_only),
            ],
            "--insecure-plaintext",
        ),
        (
            "behind a router",
            vec![
                "--connect".into(),
                tcp_ep.clone(),
                "--auth".into(),
                s(&users_only),
            ],
            "--connect",
        ),
    ];
    for (i, (what, extra, why)) in cases.iter().enumerate() {
        let mut args = vec!["gateway", "--namespace", "door-refuse", "--allow-control"];
        args.extend(extra.iter().map(String::as_str));
        let (code, log) = gateway_refusal(d, &i.to_string(), &args);
        assert!(
            code.is_some_and(|c| c != 0),
            "{what}: the gateway started (or was killed): {code:?}\n{log}"
        );
        assert!(log.contains(why), "{what}: not named: {log}");
    }
    // Password over plain tcp with the explicit flag: it starts, and warns.
    let mut gw = Proc::spawn(
        "armctl",
        &[
            "gateway",
            "--namespace",
            "door-refuse",
            "--allow-control",
            "--insecure-plaintext",
            "--listen",
            &tcp_ep,
            "--auth",
            users_only.to_str().unwrap(),
        ]
        .map(String::from),
        d.join("gateway-plain.log"),
    );
    wait_for("the plaintext gateway's start line", T, || {
        gw.log_text().contains("namespace door-refuse")
    });
    assert!(gw.log_text().contains("WARNING"), "{}", gw.log_text());
    gw.signal(libc::SIGINT);
    assert!(gw.wait_ok(T).success(), "{}", gw.log_text());
}

/// A raw zenoh session as a remote peer, with its credentials file.
struct Peer {
    session: zenoh::Session,
    ns: String,
}

impl Peer {
    /// Opens a session, retrying while the gateway is still starting.
    fn open(ep: &str, auth: &Path, ns: &str) -> Peer {
        let auth = gateway::auth::ClientAuth::load(auth).unwrap();
        let t0 = Instant::now();
        loop {
            let c = gateway::client_config(ep, Some(&auth)).unwrap();
            match zenoh::open(c).wait() {
                Ok(session) => {
                    return Peer {
                        session,
                        ns: ns.to_string(),
                    }
                }
                Err(e) if t0.elapsed() > T => panic!("no zenoh session with {ep}: {e}"),
                Err(_) => std::thread::sleep(Duration::from_millis(200)),
            }
        }
    }

    fn zid(&self) -> String {
        self.session.zid().to_string()
    }

    /// The gateway's reply to `body` on `arm/NS/<topic>`, or None when
    /// nothing answered within `within`.
    fn ask(&self, topic: &str, body: Vec<u8>, within: Duration) -> Option<serde_json::Value> {
        let key = format!("arm/{}/{topic}", self.ns);
        let replies = self
            .session
            .get(&key)
            .payload(body)
            .timeout(within)
            .wait()
            .unwrap();
        let r = replies.recv().ok()?;
        match r.result() {
            Ok(s) => Some(serde_json::from_slice(&s.payload().to_bytes()).unwrap()),
            // zenoh's own reply when nobody answered in time
            Err(e) if e.payload().to_bytes().as_ref() == b"Timeout" => None,
            Err(e) => Some(serde_json::json!({
                "outcome": "error",
                "text": String::from_utf8_lossy(&e.payload().to_bytes()),
            })),
        }
    }

    fn request(
        &self,
        topic: &str,
        kind: &str,
        law: &str,
        text: &str,
        zid: &str,
    ) -> Option<serde_json::Value> {
        let body = serde_json::json!({
            "service": "control", "kind": kind, "law": law, "text": text, "zid": zid,
        });
        self.ask(topic, body.to_string().into_bytes(), Duration::from_secs(3))
    }
}

fn text(r: &Option<serde_json::Value>) -> String {
    r.as_ref()
        .map(|v| v["text"].as_str().unwrap_or_default().to_string())
        .unwrap_or_default()
}

/// A control request with a path in its text, straight onto the local bus
/// (what a foreign iceoryx2 client can send): the daemon's reply text.
fn raw_local_request(ns: &str, kind: u32, path: &str) -> String {
    let ns = ipc_types::Namespace::new(ns).unwrap();
    let node = ipc_types::create_node("door-test").unwrap();
    let svc = ipc_types::control_service(&node, &ns).unwrap();
    let client = svc.client_builder().create().unwrap();
    let mut req = ipc_types::ControlRequest::new(ipc_types::RequestKind::Status, "", path);
    req.kind = kind;
    let until = Instant::now() + T;
    loop {
        let pending = client.send_copy(req).unwrap();
        if pending.number_of_server_connections() > 0 {
            while Instant::now() < until {
                if let Some(r) = pending.receive().unwrap() {
                    assert_eq!(r.ok, 0, "a raw kind {kind} was accepted");
                    return r.text().unwrap().to_string();
                }
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        assert!(Instant::now() < until, "no reply on the local bus");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn a_peer_can_neither_touch_a_file_nor_pass_as_another_and_its_input_is_bounded() {
    let mut sys = Run::new("door", "realtime", 0.0, "pd").start();
    let ns = sys.ns.clone();
    let d = sys.dir.0.clone();
    make_certs_for(&d, &[("alice", "operator-alice"), ("bob", "operator-bob")]);
    write(&d, "users.txt", "alice:correct-horse\nbob:battery-staple\n");
    let auth = write(
        &d,
        "gateway-auth.toml",
        "users_file = \"users.txt\"\n[tls]\nca = \"ca.pem\"\ncert = \"gateway.pem\"\nkey = \"gateway-key.pem\"\nrequire_client_cert = true\n",
    );
    let creds = |who: &str, pw: &str| {
        write(
            &d,
            &format!("{who}.toml"),
            &format!("user = \"{who}\"\npassword = \"{pw}\"\n[tls]\nca = \"ca.pem\"\ncert = \"{who}.pem\"\nkey = \"{who}-key.pem\"\n"),
        )
    };
    let (alice_auth, bob_auth) = (
        creds("alice", "correct-horse"),
        creds("bob", "battery-staple"),
    );
    wait_for_daemon(&ns, Duration::from_secs(15));
    let ep = format!("tls/127.0.0.1:{}", free_port());
    let mut gw = spawn_gateway(&ns, &ep, &auth, &[], d.join("gateway.log"));
    let alice = Peer::open(&ep, &alice_auth, &ns);
    let bob = Peer::open(&ep, &bob_auth, &ns);
    wait_for("a status through the gateway", T, || {
        alice
            .request("control", "status", "", "", "")
            .is_some_and(|r| r["ok"] == true)
    });

    // -- 1. no file access: every path form, both kinds, both keys, and the local bus
    let absent = d.join("new.json");
    let existing = d.join("existing.json");
    std::fs::write(&existing, "keep me\n").unwrap();
    let mtime = std::fs::metadata(&existing).unwrap().modified().unwrap();
    let link_target = d.join("through-the-link.json");
    std::os::unix::fs::symlink(&link_target, d.join("link.json")).unwrap();
    let fifo = d.join("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    std::fs::create_dir_all(d.join("sub")).unwrap();
    let paths = [
        absent.display().to_string(),
        format!("{}/sub/../dotdot.json", d.display()),
        "../../door-relative.json".to_string(),
        d.join("link.json").display().to_string(),
        fifo.display().to_string(),
        "/dev/zero".to_string(),
        existing.display().to_string(),
    ];
    for kind in ["save-state", "load-state"] {
        for p in &paths {
            for topic in ["control", "control/op/alice"] {
                let r = alice.request(topic, kind, "", p, &alice.zid());
                let t = text(&r);
                assert!(
                    r.as_ref().is_some_and(|v| v["ok"] == false)
                        && t.contains(&format!("\"{kind}\" is not forwarded")),
                    "{kind} {p} on {topic}: {r:?}\n{}",
                    gw.log_text()
                );
            }
        }
    }
    for (kind, name) in [(4, "save-state"), (5, "load-state")] {
        for p in &paths {
            let t = raw_local_request(&ns, kind, p);
            assert!(
                t.contains(&format!("unknown request kind {kind}")),
                "{name} {p}: {t}"
            );
        }
    }
    for never in [&absent, &d.join("dotdot.json"), &link_target] {
        assert!(!never.exists(), "{} was created", never.display());
    }
    assert_eq!(std::fs::read_to_string(&existing).unwrap(), "keep me\n");
    assert_eq!(
        std::fs::metadata(&existing).unwrap().modified().unwrap(),
        mtime
    );
    // nobody holds the FIFO open for reading: a non-blocking writer finds no reader
    let w = std::fs::OpenOptions::new()
        .write(true)
        .custom_flags(libc::O_NONBLOCK)
        .open(&fifo);
    assert_eq!(
        w.err().and_then(|e| e.raw_os_error()),
        Some(libc::ENXIO),
        "the FIFO was opened"
    );
    let log = gw.log_text();
    assert!(
        log.contains("REFUSED \"save-state\"") && log.contains("REFUSED \"load-state\""),
        "{log}"
    );
    assert!(
        !log.contains("FORWARDED \"save-state\"") && !log.contains("FORWARDED \"load-state\""),
        "{log}"
    );

    // -- 2. bounded input: a body over the limit is refused before it is parsed
    // (a valid status request, which would be answered if it were parsed)
    let padded = serde_json::json!({
        "service": "control", "kind": "status", "text": "x".repeat(9000), "zid": "",
    })
    .to_string();
    let r = alice.ask("control", padded.into_bytes(), Duration::from_secs(3));
    assert!(
        text(&r).contains("over the gateway's limit of 8192 bytes"),
        "{r:?}"
    );
    // a message over zenoh's limit never reaches the gateway, which stays up
    let r = alice.ask("control", vec![b' '; 200 * 1024], Duration::from_secs(2));
    assert!(r.is_none(), "a 200 KiB message was answered: {r:?}");
    assert!(alice
        .request("control", "status", "", "", "")
        .is_some_and(|r| r["ok"] == true));
    // a change without an operator identity (the shared key) is refused
    let r = alice.request("control", "swap", "ct-nominal", "", &alice.zid());
    assert!(
        text(&r).contains("a change needs an operator identity"),
        "{r:?}"
    );
    assert_eq!(status(&ns)["controller"], "pd");

    // -- 3. identity from the transport: bob claiming alice's zid is logged as bob,
    // and alice's key does not take bob's requests
    let r = bob.request("control/op/bob", "swap", "ct-nominal", "", &alice.zid());
    assert!(
        r.as_ref().is_some_and(|v| v["ok"] == true),
        "{r:?}\n{}",
        gw.log_text()
    );
    let r = bob.request("control/op/alice", "swap", "pd", "", &alice.zid());
    assert!(
        r.is_none(),
        "bob's request on alice's key got through: {r:?}"
    );
    assert_eq!(status(&ns)["controller"], "ct-nominal");
    let log = gw.log_text();
    let accepted: Vec<&str> = log
        .lines()
        .filter(|l| l.contains("ACCEPTED \"swap\""))
        .collect();
    assert_eq!(accepted.len(), 1, "{log}");
    assert!(
        accepted[0].contains("from operator \"bob\"")
            && !accepted[0].contains("operator \"alice\""),
        "{}",
        accepted[0]
    );
    assert!(
        accepted[0].contains(&format!("claims zid \"{}\"", alice.zid())),
        "{}",
        accepted[0]
    );

    // -- 4. a rate per operator
    let refused = (0..60)
        .filter_map(|_| alice.request("control/op/alice", "status", "", "", ""))
        .filter(|r| text(&Some(r.clone())).contains("too many requests"))
        .count();
    assert!(refused > 0, "60 back-to-back requests, none refused");

    gw.signal(libc::SIGINT);
    assert!(gw.wait_ok(T).success(), "{}", gw.log_text());
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        p.signal(libc::SIGTERM);
    }
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
}

#[test]
fn load_state_of_a_fifo_or_a_device_is_refused_at_once_and_status_answers_after() {
    let mut sys = Run::new("door-fifo", "realtime", 0.0, "pd").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(15));
    let fifo = sys.dir.path("fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    for (p, what) in [
        (fifo.to_str().unwrap(), "a FIFO"),
        ("/dev/zero", "a character device"),
        (sys.dir.0.to_str().unwrap(), "a directory"),
    ] {
        let t0 = Instant::now();
        let (code, out, err) = armctl(&["load-state", p, "--namespace", &ns, "--timeout", "2"]);
        println!("load-state {p}: answered in {:?}", t0.elapsed());
        assert_eq!(code, 1, "{p}: {out} {err}");
        assert!(err.contains(what), "{p}: {err}");
        let (code, out, err) = armctl(&["status", "--namespace", &ns, "--json"]);
        assert_eq!(code, 0, "status after load-state {p}: {out} {err}");
    }
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        p.signal(libc::SIGTERM);
    }
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
}

/// The last torque command a recorder saw.
fn last_command(rec: Recorder) -> ipc_types::TorqueCommand {
    let (torques, _) = rec.finish();
    *torques.last().expect("torques recorded")
}

#[test]
fn a_wedged_supervisor_does_not_keep_the_run_from_its_end_its_stop_or_its_summary() {
    // Ends at its duration.
    let mut run = Run::new("door-wedge", "realtime", 3.0, "ct-nominal");
    run.ctrl_extra = vec!["--test-supervisor-wedge-after-s".into(), "1".into()];
    let mut sys = run.start();
    let rec = Recorder::start(&sys.ns);
    let s = sys
        .ctrl
        .wait_timeout(T)
        .expect("the daemon did not end after its duration");
    assert!(
        !s.success(),
        "a run without its supervisor is not a success"
    );
    let last = last_command(rec);
    assert!(
        last.flags & ipc_types::FLAG_FINAL_COMMAND != 0 && last.tau == [0.0; 2],
        "last command: {last:?}"
    );
    let c = sys.controller_summary();
    assert_eq!(
        c["unresponsive_threads"],
        serde_json::json!(["supervisor"]),
        "{c}"
    );
    assert_eq!(c["final_zero_torque"], true, "{c}");
    assert!(c["exit"].as_str().unwrap().contains("supervisor"), "{c}");
    // It ran to its 3 s end (the wall time of its loop: a loaded machine
    // skips late ticks, so their count is no measure of the run's length).
    assert!(c["loop_wall_s"].as_f64().unwrap() >= 2.95, "{c}");
    assert!(sys.plant.wait_ok(T).success(), "{}", sys.plant.log_text());
    assert!(sys.traj.wait_ok(T).success(), "{}", sys.traj.log_text());

    // Stopped by SIGTERM: hold, final zero torque, summary.
    let mut run = Run::new("door-wedge-term", "realtime", 0.0, "ct-nominal");
    run.ctrl_extra = vec!["--test-supervisor-wedge-after-s".into(), "1".into()];
    let mut sys = run.start();
    let rec = Recorder::start(&sys.ns);
    wait_for("the wedge", T, || {
        sys.ctrl.log_text().contains("blocks for good")
    });
    sys.ctrl.signal(libc::SIGTERM);
    let s = sys
        .ctrl
        .wait_timeout(T)
        .expect("the daemon did not stop on SIGTERM");
    assert!(!s.success());
    let last = last_command(rec);
    assert!(
        last.flags & ipc_types::FLAG_FINAL_COMMAND != 0 && last.tau == [0.0; 2],
        "last command: {last:?}"
    );
    let c = sys.controller_summary();
    assert_eq!(c["safe_state"], "shutdown", "{c}");
    assert_eq!(
        c["unresponsive_threads"],
        serde_json::json!(["supervisor"]),
        "{c}"
    );
    assert_eq!(c["final_zero_torque"], true, "{c}");
    for p in [&mut sys.plant, &mut sys.traj] {
        p.signal(libc::SIGTERM);
    }
    for p in [&mut sys.plant, &mut sys.traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
}
