//! Two hosts on one machine: the system and its zenoh gateway on one side,
//! a remote `armctl` on the other that reaches the system only through zenoh
//! over loopback TLS (it creates no iceoryx2 node). The gateway requires
//! both a client certificate (mTLS) and a user/password.

use std::path::Path;
use std::time::{Duration, Instant};

use system_tests::*;

const T: Duration = Duration::from_secs(30);

#[path = "remote_common.rs"]
mod remote_common;
use remote_common::*;

fn controller(ns: &str) -> String {
    status(ns)["controller"]
        .as_str()
        .unwrap_or_default()
        .to_string()
}

#[test]
fn a_remote_armctl_reads_status_and_telemetry_and_swaps_only_when_authenticated() {
    let mut sys = Run::new("remote", "realtime", 0.0, "pd").start();
    let ns = sys.ns.clone();
    let dir = sys.dir.0.clone();
    make_certs(&dir);
    write(&dir, "users.txt", "alice:correct-horse\n");
    let auth = write(
        &dir,
        "gateway-auth.toml",
        "users_file = \"users.txt\"\n[tls]\nca = \"ca.pem\"\ncert = \"gateway.pem\"\nkey = \"gateway-key.pem\"\nrequire_client_cert = true\n",
    );
    let tls = "[tls]\nca = \"ca.pem\"\ncert = \"alice.pem\"\nkey = \"alice-key.pem\"\n";
    let good = write(
        &dir,
        "good.toml",
        &format!("user = \"alice\"\npassword = \"correct-horse\"\n{tls}"),
    );
    let no_creds = write(&dir, "no-creds.toml", tls);
    let wrong_pw = write(
        &dir,
        "wrong-pw.toml",
        &format!("user = \"alice\"\npassword = \"battery\"\n{tls}"),
    );
    let no_cert = write(
        &dir,
        "no-cert.toml",
        "user = \"alice\"\npassword = \"correct-horse\"\n[tls]\nca = \"ca.pem\"\n",
    );
    wait_for_daemon(&ns, Duration::from_secs(15));

    let port = free_port();
    let ep = format!("tls/127.0.0.1:{port}");
    let mut gw = spawn_gateway(&ns, &ep, &auth, &[], dir.join("gateway.log"));
    let remote = |auth: Option<&Path>, args: &[&str]| {
        let mut a = vec!["--remote", ep.as_str()];
        if let Some(f) = auth {
            a.extend(["--remote-auth", f.to_str().unwrap()]);
        }
        a.extend(args);
        a.extend(["--namespace", ns.as_str(), "--timeout", "3"]);
        armctl(&a)
    };
    // the gateway attaches within a second of the daemon's services
    let t0 = Instant::now();
    let status_json = loop {
        let (code, out, err) = remote(Some(&good), &["status", "--json"]);
        if code == 0 {
            break out;
        }
        assert!(
            t0.elapsed() < T,
            "no remote status: {code} {err}\n{}",
            gw.log_text()
        );
        std::thread::sleep(Duration::from_millis(200));
    };
    let st: serde_json::Value = serde_json::from_str(&status_json).unwrap();
    assert_eq!(st["controller"], "pd", "{st}");
    // same output as the local command (the text form, not only the JSON)
    let (code, out, _) = remote(Some(&good), &["status"]);
    assert_eq!(code, 0);
    assert!(out.starts_with("controller   pd\n"), "{out}");

    // ≥100 telemetry samples, from a process with no iceoryx2 node
    let mut tele = Proc::spawn(
        "armctl",
        &[
            "--remote",
            &ep,
            "--remote-auth",
            good.to_str().unwrap(),
            "telemetry",
            "--count",
            "150",
            "--namespace",
            &ns,
            "--timeout",
            "5",
        ]
        .map(String::from),
        dir.join("telemetry.log"),
    );
    let tele_pid = tele.pid() as u32;
    // Once it has connected and streams (its first sample printed), while it
    // runs: no node of its pid in iceoryx2's root (a live node is never
    // cleaned, so this cannot miss one), and no file of iceoryx2 open.
    wait_for("the remote armctl's first sample", T, || {
        tele.log_text().contains("\"tick\"")
    });
    assert!(
        tele.alive(),
        "it ended before the check: {}",
        tele.log_text()
    );
    let mine: Vec<_> = Leftovers::now()
        .nodes
        .into_iter()
        .filter(|n| n.pid == tele_pid)
        .collect();
    assert!(
        mine.is_empty(),
        "the remote armctl created an iceoryx2 node: {mine:?}"
    );
    let open: Vec<String> = std::fs::read_dir(format!("/proc/{tele_pid}/fd"))
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .map(|p| p.display().to_string())
        .filter(|p| p.starts_with("/dev/shm/"))
        .collect();
    assert!(
        open.is_empty(),
        "the remote armctl has shared memory open: {open:?}"
    );
    assert!(tele.wait_ok(T).success(), "{}", tele.log_text());
    let ticks: Vec<u64> = tele
        .log_text()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter_map(|v| v["tick"].as_u64())
        .collect();
    assert!(ticks.len() >= 100, "{} samples", ticks.len());
    assert!(
        ticks.windows(2).all(|w| w[0] < w[1]),
        "ticks not increasing"
    );

    // refusals: nothing changes
    let swaps_before = status(&ns)["swaps"].as_array().unwrap().len();
    for (what, creds) in [
        ("no credentials at all", None),
        ("a certificate but no password", Some(no_creds.as_path())),
        ("a wrong password", Some(wrong_pw.as_path())),
        ("no client certificate", Some(no_cert.as_path())),
    ] {
        let (code, out, err) = remote(creds, &["swap", "ct-nominal"]);
        assert_eq!(code, 1, "{what}: not refused: {out} {err}");
        assert!(err.contains("refused"), "{what}: {err}");
        assert_eq!(controller(&ns), "pd", "{what} changed the law");
    }
    assert_eq!(status(&ns)["swaps"].as_array().unwrap().len(), swaps_before);

    // nothing listening: exit 2, as without a daemon
    let (code, _, err) = armctl(&[
        "--remote",
        &format!("tcp/127.0.0.1:{}", free_port()),
        "status",
        "--namespace",
        &ns,
        "--timeout",
        "1",
    ]);
    assert_eq!(code, 2, "{err}");

    // The control events, through the gateway and locally: the same JSON.
    // A zenoh subscription reaches the gateway a moment after it is
    // declared, so refused swaps (an event of their own) are sent until one
    // shows in both streams; after that nothing may be missing.
    let events_proc = |args: &[&str], log: &str| {
        let mut a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        a.extend(["events", "--namespace", &ns, "--duration", "60"].map(String::from));
        Proc::spawn("armctl", &a, dir.join(log))
    };
    let mut ev_remote = events_proc(
        &["--remote", &ep, "--remote-auth", good.to_str().unwrap()],
        "events-remote.log",
    );
    let mut ev_local = events_proc(&[], "events-local.log");
    let events_of = |p: &Proc| -> Vec<serde_json::Value> {
        p.log_text()
            .lines()
            .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
            .collect()
    };
    let has = |p: &Proc, kind: &str, law: &str| {
        events_of(p)
            .iter()
            .any(|e| e["kind"] == kind && e["law"] == law)
    };
    let t0 = Instant::now();
    loop {
        let (code, _, err) = remote(Some(&good), &["swap", "no-such-law"]);
        assert_eq!(code, 1, "{err}");
        let t1 = Instant::now();
        while t1.elapsed() < Duration::from_secs(1)
            && !(has(&ev_remote, "swap_refused", "no-such-law")
                && has(&ev_local, "swap_refused", "no-such-law"))
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        if has(&ev_remote, "swap_refused", "no-such-law")
            && has(&ev_local, "swap_refused", "no-such-law")
        {
            break;
        }
        assert!(
            t0.elapsed() < T,
            "no swap_refused event within {T:?}\nremote:\n{}\nlocal:\n{}\ngateway:\n{}",
            ev_remote.log_text(),
            ev_local.log_text(),
            gw.log_text()
        );
    }

    // authenticated: the swap goes through and shows locally
    let (code, out, err) = remote(Some(&good), &["swap", "ct-nominal"]);
    assert_eq!(code, 0, "{out} {err}\n{}", gw.log_text());
    assert!(out.contains("accepted"), "{out}");
    let t0 = Instant::now();
    while controller(&ns) != "ct-nominal" {
        assert!(t0.elapsed() < T, "the swap does not show locally");
        std::thread::sleep(Duration::from_millis(50));
    }
    // a request the daemon refuses is refused remotely the same way
    let (code, _, err) = remote(Some(&good), &["swap", "no-such-law"]);
    assert_eq!(code, 1);
    assert!(err.contains("rejected"), "{err}");
    // the swap's two events, in order, in both streams, and the same objects
    let t0 = Instant::now();
    let applied = |p: &Proc| {
        events_of(p)
            .into_iter()
            .filter(|e| e["kind"] == "swap_requested" || e["kind"] == "swap")
            .filter(|e| e["law"] == "ct-nominal")
            .collect::<Vec<_>>()
    };
    while !(applied(&ev_remote).len() >= 2 && applied(&ev_local).len() >= 2) {
        assert!(
            t0.elapsed() < T,
            "the swap's events are missing\nremote:\n{}\nlocal:\n{}",
            ev_remote.log_text(),
            ev_local.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let (r, l) = (applied(&ev_remote), applied(&ev_local));
    assert_eq!(r, l, "remote and local events differ");
    assert_eq!(r.len(), 2, "{r:?}");
    assert_eq!(r[0]["kind"], "swap_requested", "{r:?}");
    assert_eq!(r[1]["kind"], "swap", "{r:?}");
    assert_eq!(r[1]["from"], "pd", "{r:?}");
    assert_eq!(r[1]["to"], "ct-nominal", "{r:?}");
    assert!(r[1]["tick"].as_u64().unwrap() >= r[0]["tick"].as_u64().unwrap());
    for p in [&ev_remote, &ev_local] {
        p.signal(libc::SIGINT);
    }
    assert!(ev_remote.wait_ok(T).success(), "{}", ev_remote.log_text());
    assert!(ev_local.wait_ok(T).success(), "{}", ev_local.log_text());

    gw.signal(libc::SIGINT);
    assert!(gw.wait_ok(T).success(), "{}", gw.log_text());
    let log = gw.log_text();
    assert!(
        log.lines()
            .any(|l| l.contains("ACCEPTED \"swap\" \"ct-nominal\"")
                && l.contains("from operator \"alice\"")),
        "{log}"
    );
    assert!(log.contains("stopped"), "{log}");

    // a read-only gateway (the default) answers status and refuses changes
    let port = free_port();
    let ro_ep = format!("tcp/127.0.0.1:{port}");
    let mut ro = Proc::spawn(
        "armctl",
        &["gateway", "--namespace", &ns, "--listen", &ro_ep].map(String::from),
        dir.join("gateway-ro.log"),
    );
    let t0 = Instant::now();
    loop {
        let (code, _, err) = armctl(&[
            "--remote",
            &ro_ep,
            "status",
            "--namespace",
            &ns,
            "--timeout",
            "2",
        ]);
        if code == 0 {
            break;
        }
        assert!(
            t0.elapsed() < T,
            "read-only gateway: {err}\n{}",
            ro.log_text()
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let (code, _, err) = armctl(&["--remote", &ro_ep, "swap", "pd", "--namespace", &ns]);
    assert_eq!(code, 1, "{err}");
    assert!(err.contains("read-only"), "{err}");
    assert_eq!(controller(&ns), "ct-nominal");
    ro.signal(libc::SIGTERM);
    assert!(ro.wait_ok(T).success(), "{}", ro.log_text());
    assert!(
        ro.log_text().contains("REFUSED \"swap\" \"pd\""),
        "{}",
        ro.log_text()
    );

    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        p.signal(libc::SIGTERM);
    }
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        assert!(p.wait_ok(T).success(), "{}", p.log_text());
    }
    let summary = sys.controller_summary();
    assert!(
        summary["swaps"]
            .as_array()
            .is_some_and(|a| a.iter().any(|s| s["to"] == "ct-nominal")),
        "{}",
        summary["swaps"]
    );
}
