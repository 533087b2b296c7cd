//! The foundation: three real processes over real iceoryx2 services.

use std::time::Duration;

use system_tests::*;

const T: Duration = Duration::from_secs(60);

#[test]
fn lockstep_across_processes_is_bit_identical_to_the_in_process_runner() {
    // Both hand-overs: how a tick is handed over must change only the speed.
    for (law, handshake) in [
        ("ct-nominal", "event"),
        ("pd", "event"),
        ("ct-nominal", "hybrid"),
        ("pd", "hybrid"),
    ] {
        let name = format!("bitident-{law}-{handshake}");
        let mut run = Run::new(&name, "lockstep", 3.0, law);
        run.common
            .extend(["--handshake".to_string(), handshake.to_string()]);
        let mut sys = run.start();
        sys.finish(T);
        let s = sys.controller_summary();
        let log = sys.ctrl.log_text();
        assert!(
            log.contains(&format!("lockstep hand-over {handshake}")),
            "{law}: the controller did not use the {handshake} hand-over:\n{log}"
        );
        let r = in_process(law, 3.0);
        let law = &format!("{law} ({handshake})");
        let i = r.metrics.i();
        assert_eq!(s["ticks"].as_u64().unwrap(), r.metrics.ticks(), "{law}");
        // exact equality: same code, same operations, same order
        assert_eq!(
            f(&s, "i1").to_bits(),
            i[0].to_bits(),
            "{law}: I1 {} vs {}",
            f(&s, "i1"),
            i[0]
        );
        assert_eq!(
            f(&s, "i2").to_bits(),
            i[1].to_bits(),
            "{law}: I2 {} vs {}",
            f(&s, "i2"),
            i[1]
        );
    }
}

#[test]
fn ct_exact_in_lockstep_matches_the_closed_form_within_2_percent() {
    let mut sys = Run::new("ctexact", "lockstep", 5.0, "ct-exact").start();
    sys.finish(T);
    let s = sys.controller_summary();
    let pi = std::f64::consts::PI;
    let cf = control_laws::closed_loop::closed_form_i(
        [50.0, 50.0].into(),
        [6.0, 15.0].into(),
        [0.4 * 0.4 * pi, -0.5 * 0.5 * pi].into(),
        5.0,
    );
    for (k, c) in [("i1", cf[0]), ("i2", cf[1])] {
        let got = f(&s, k);
        assert!(
            (got / c - 1.0).abs() < 0.02,
            "{k}: lockstep {got} vs closed form {c}"
        );
    }
    // and ct-nominal, same horizon, is clearly worse
    let mut nom = Run::new("ctnominal", "lockstep", 5.0, "ct-nominal").start();
    nom.finish(T);
    let n = nom.controller_summary();
    assert!(
        f(&n, "i1") > 2.0 * f(&s, "i1") && f(&n, "i2") > 10.0 * f(&s, "i2"),
        "nominal {n} vs exact {s}"
    );
}

#[test]
fn realtime_run_tracks_the_trajectory_and_reports_loop_timing() {
    let mut sys = Run::new("realtime", "realtime", 2.0, "ct-nominal").start();
    sys.finish(T);
    let s = sys.controller_summary();
    let ticks = s["ticks"].as_u64().unwrap();
    // A shared 2-core VM stalls; most of the 2000 ticks must still run.
    assert!(ticks > 1500 && ticks <= 2000, "ticks {ticks}");
    assert!(
        f(&s, "max_abs_e1") < 0.1 && f(&s, "max_abs_e2") < 0.15,
        "{s}"
    );
    for k in [
        "wake_lateness_ns",
        "compute_ns",
        "state_age_ns",
        "period_ns",
    ] {
        assert!(s[k]["count"].as_u64().unwrap() > 1000, "{k}: {}", s[k]);
        assert!(s[k]["p50"].as_u64().unwrap() <= s[k]["p99"].as_u64().unwrap());
    }
    let p = sys.json("plant.json");
    assert_eq!(p["steps"].as_u64().unwrap(), 2000);
    assert!(p["e2e_ns"]["count"].as_u64().unwrap() > 1000, "{p}");
    assert_eq!(s["exit"], "completed");
}

#[test]
fn unknown_controller_is_refused_with_its_name() {
    let (st, out) = run_to_end(
        "controller-daemon",
        &[
            "--namespace",
            &namespace("unknown-law"),
            "--controller",
            "pid-magic",
            "--duration",
            "1",
        ],
        T,
    );
    assert!(!st.success());
    assert!(
        out.contains("pid-magic") && out.contains("ct-nominal"),
        "{out}"
    );
}

#[test]
fn config_with_unknown_key_is_refused_naming_file_and_key() {
    let dir = Scratch::new("badcfg");
    let bad = dir.path("bad.toml");
    let text = scenario::CANONICAL_TOML.replace("substeps = 10", "substeps = 10\nsub_steps = 4");
    std::fs::write(&bad, text).unwrap();
    for b in ["controller-daemon", "plant-sim", "trajectory-gen"] {
        let (st, out) = run_to_end(
            b,
            &[
                "--namespace",
                &namespace("badcfg"),
                "--config",
                bad.to_str().unwrap(),
            ],
            T,
        );
        assert!(!st.success(), "{b} accepted a bad config");
        assert!(
            out.contains("sub_steps") && out.contains("bad.toml"),
            "{b}: {out}"
        );
    }
}

fn our_processes(ns: &str) -> Vec<String> {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        if let Ok(cmd) = std::fs::read(e.path().join("cmdline")) {
            let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
            if cmd.contains(ns) && !cmd.contains("launch.sh") {
                found.push(cmd);
            }
        }
    }
    found
}

/// Ctrl-C at start-up, before tick 0 and while running: every time, the
/// launcher exits cleanly and leaves no process and no service behind.
#[test]
fn sigint_to_the_launcher_at_any_moment_leaves_nothing_behind() {
    for (i, delay_ms) in [50u64, 400, 1500].iter().enumerate() {
        let ns = namespace(&format!("sigint{i}"));
        let dir = Scratch::new(&format!("sigint{i}"));
        let args: Vec<String> = [
            "scripts/launch.sh",
            "--no-build",
            "--namespace",
            &ns,
            "--out-dir",
            dir.0.to_str().unwrap(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        let log = dir.path("launch.out");
        let f = std::fs::File::create(&log).unwrap();
        let child = std::process::Command::new("bash")
            .args(&args)
            .current_dir(repo_root())
            .stdin(std::process::Stdio::null())
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap();
        let mut launcher = Proc::from_child("launch.sh", child, log.clone());
        std::thread::sleep(Duration::from_millis(*delay_ms));
        launcher.signal(libc::SIGINT);
        let st = launcher.wait_ok(Duration::from_secs(20));
        let out = launcher.log_text();
        assert!(
            st.success(),
            "delay {delay_ms} ms: launcher exited {st}:\n{out}"
        );
        let left = our_processes(&ns);
        assert!(
            left.is_empty(),
            "delay {delay_ms} ms: processes left: {left:?}"
        );
        let ns_ = ipc_types::Namespace::new(&ns).unwrap();
        let services = ipc_types::services_left(&ns_);
        assert!(
            services.is_empty(),
            "delay {delay_ms} ms: services left: {services:?}\n{out}"
        );
    }
}

/// A user's `scripts/launch.sh | tee log` ended by Ctrl-C: the reader dies
/// with the launcher's signal. Neither the launcher nor the daemon may die of
/// the broken pipe half-way through the stop (they did: the launcher was
/// killed by SIGPIPE in its handler and left all three processes running).
#[test]
fn sigint_to_the_launcher_whose_output_reader_died_still_stops_everything() {
    let ns = namespace("sigpipe");
    let dir = Scratch::new("sigpipe");
    let mut child = std::process::Command::new("bash")
        .args([
            "-c",
            // stdout and stderr into the one pipe, as `2>&1 | tee` does
            &format!(
                "exec scripts/launch.sh --no-build --namespace {ns} --out-dir {} 2>&1",
                dir.0.display()
            ),
        ])
        .current_dir(repo_root())
        .stdin(std::process::Stdio::null())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    // Read the first lines (the system is up once the namespace is named),
    // then close the pipe, as a dead `tee` does.
    {
        use std::io::BufRead;
        let out = child.stdout.take().unwrap();
        let mut lines = std::io::BufReader::new(out).lines();
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while std::time::Instant::now() < deadline {
            match lines.next() {
                Some(Ok(l)) if l.starts_with("t=") => break,
                Some(Ok(_)) => {}
                _ => break,
            }
        }
    }
    std::thread::sleep(Duration::from_millis(1500));
    let mut launcher = Proc::from_child("launch.sh", child, dir.path("none.log"));
    launcher.signal(libc::SIGINT);
    launcher.wait_ok(Duration::from_secs(20));
    let left = our_processes(&ns);
    if !left.is_empty() {
        // the test's own mess: stop the orphans before failing
        for e in std::fs::read_dir("/proc").unwrap().flatten() {
            let cmd = std::fs::read(e.path().join("cmdline")).unwrap_or_default();
            if String::from_utf8_lossy(&cmd).contains(&ns) {
                if let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() {
                    // SAFETY: signalling a process this test started (its namespace).
                    unsafe { libc::kill(pid, libc::SIGTERM) };
                }
            }
        }
        std::thread::sleep(Duration::from_secs(3));
    }
    assert!(left.is_empty(), "processes left: {left:?}");
    let s = read_json(&dir.path("controller.json"));
    assert_eq!(s["exit"], "SIGTERM", "{s}");
    let services = ipc_types::services_left(&ipc_types::Namespace::new(&ns).unwrap());
    assert!(services.is_empty(), "services left: {services:?}");
}
