//! The foundation: three real processes over real iceoryx2 services.

use std::time::{Duration, Instant};

use system_tests::*;

#[path = "sigint_phases.rs"]
mod sigint_phases;
use sigint_phases::*;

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
fn ct_exact_in_lockstep_matches_the_closed_form_within_2_percent_and_the_readme_table() {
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
    // Regression check of README's "Ground truth" table, to its printed
    // digits: lockstep is deterministic (the same build gives the same
    // bits), so a changed digit is a changed system, and the table must be
    // measured again. The closed form above is the oracle; these are not.
    let sci = |x: f64| format!("{x:.3e}");
    let pct = |x: f64, c: f64, d: usize| format!("{:+.d$} %", (x / c - 1.0) * 100.0);
    let table = [
        (
            "closed form",
            sci(cf[0]),
            sci(cf[1]),
            "8.422e-5",
            "8.225e-5",
        ),
        (
            "ct-exact",
            sci(f(&s, "i1")),
            sci(f(&s, "i2")),
            "8.423e-5",
            "8.176e-5",
        ),
        (
            "ct-nominal",
            sci(f(&n, "i1")),
            sci(f(&n, "i2")),
            "2.114e-4",
            "3.502e-3",
        ),
    ];
    for (row, i1, i2, want1, want2) in &table {
        println!("{row}: I1 {i1}, I2 {i2}");
        assert_eq!(
            (i1.as_str(), i2.as_str()),
            (*want1, *want2),
            "README ground truth, {row}"
        );
    }
    // and the row's comparisons, as printed
    assert_eq!(pct(f(&s, "i1"), cf[0], 2), "+0.01 %");
    assert_eq!(pct(f(&s, "i2"), cf[1], 1), "-0.6 %");
    assert_eq!(format!("{:.1}×", f(&n, "i1") / cf[0]), "2.5×");
    assert_eq!(format!("{:.0}×", f(&n, "i2") / cf[1]), "43×");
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
    // Every tick is timed: each histogram holds one sample per tick whose
    // record reached the supervisor (the ticks less the dropped records;
    // the period none for the first tick), and the period's median is the
    // configured 1 ms within a tenth.
    let timed = ticks - s["dropped_records"].as_u64().unwrap();
    for k in ["wake_lateness_ns", "compute_ns", "state_age_ns"] {
        assert_eq!(s[k]["count"].as_u64().unwrap(), timed, "{k}: {}", s[k]);
    }
    let periods = s["period_ns"]["count"].as_u64().unwrap();
    assert!(
        periods + 1 >= timed && periods <= timed,
        "{periods} periods for {timed} timed ticks"
    );
    let p50 = s["period_ns"]["p50"].as_u64().unwrap();
    assert!(
        p50.abs_diff(1_000_000) < 100_000,
        "median period {p50} ns at 1 kHz"
    );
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

/// Ctrl-C to `scripts/launch.sh --no-probe` (as a user runs it) while the
/// three start up, after they have set up but before tick 0, and while the
/// loop runs: each phase is found, then signalled, and the test asserts
/// that it was that phase; every time the launcher exits 0 and leaves no
/// process and nothing of iceoryx2 behind (tests/launcher.rs does the
/// same for `arm-launch` itself, the probe included).
#[test]
fn sigint_to_the_launcher_at_any_moment_leaves_nothing_behind() {
    let ex = exclusive();
    let launch = repo_root().join("scripts/launch.sh");
    for phase in [Phase::Starting, Phase::BeforeTick0, Phase::Running] {
        sigint_in(&ex, &launch, &["--no-build"], false, phase);
    }
}

/// A user's `scripts/launch.sh | tee log` ended by Ctrl-C: the reader dies
/// with the launcher's signal. Neither the launcher nor the daemon may die of
/// the broken pipe half-way through the stop (they did: the launcher was
/// killed by SIGPIPE in its handler and left all three processes running).
#[test]
fn sigint_to_the_launcher_whose_output_reader_died_still_stops_everything() {
    let ex = exclusive();
    let ns = namespace("sigpipe");
    let dir = Scratch::new("sigpipe");
    // The pipe: a FIFO whose reading end this test holds open (non-blocking,
    // so that neither the open nor a read can hang), stdout and stderr of
    // the launcher into its writing end, as `2>&1 | tee` does.
    let fifo = dir.path("out.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a NUL-terminated path; mkfifo touches nothing else.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0, "mkfifo");
    let reader = {
        use std::os::unix::fs::OpenOptionsExt;
        std::fs::OpenOptions::new()
            .read(true)
            .custom_flags(libc::O_NONBLOCK)
            .open(&fifo)
            .unwrap()
    };
    let launch = repo_root().join("scripts/launch.sh");
    let spec = launcher::ChildSpec::new_tool(launch)
        .args([
            "--no-build",
            "--no-probe",
            "--namespace",
            &ns,
            "--out-dir",
            dir.0.to_str().unwrap(),
        ])
        .log(&fifo);
    let launcher = launcher::Child::spawn(spec).expect("start launch.sh");
    let mut launcher = Proc::launched(launcher, dir.path("none.log"));
    // Read (bounded: poll with a deadline) until the first status line: the
    // system is up.
    let mut seen = String::new();
    let deadline = Instant::now() + Duration::from_secs(20);
    while !seen.lines().any(|l| l.starts_with("t=")) {
        assert!(
            Instant::now() < deadline,
            "no status line within 20 s: {seen}"
        );
        let mut pfd = libc::pollfd {
            fd: std::os::fd::AsRawFd::as_raw_fd(&reader),
            events: libc::POLLIN,
            revents: 0,
        };
        // SAFETY: one valid pollfd.
        unsafe { libc::poll(&mut pfd, 1, 100) };
        let mut buf = [0u8; 4096];
        match std::io::Read::read(&mut &reader, &mut buf) {
            Ok(n) => seen.push_str(&String::from_utf8_lossy(&buf[..n])),
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            Err(e) => panic!("reading the launcher's output: {e}"),
        }
    }
    // The reader dies: the pipe has no reader any more.
    drop(reader);
    std::thread::sleep(Duration::from_millis(1500));
    launcher.signal(libc::SIGINT);
    launcher.wait_ok(Duration::from_secs(20));
    let left = processes_of(&ns, -1);
    assert!(left.is_empty(), "processes left: {left:?}");
    let s = read_json(&dir.path("controller.json"));
    assert_eq!(s["exit"], "SIGTERM", "{s}");
    ex.assert_nothing_left("after the launcher's exit");
}
