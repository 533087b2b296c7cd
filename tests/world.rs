//! A world that changes (issue 11, item 4), through the real processes and
//! real iceoryx2 services: a scheduled payload step acts at its exact tick
//! in lockstep; `armctl plant set mp=5` changes a realtime run's arm (and a
//! hostile plant request changes nothing); seeded sensor noise is
//! bit-identical across lockstep runs; bad `[[events]]`, `[sensor]` and
//! `[actuator]` values are refused by every binary, naming file, key and value.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use system_tests::*;

const T: Duration = Duration::from_secs(60);

fn write(dir: &Scratch, name: &str, text: &str) -> PathBuf {
    let p = dir.path(name);
    std::fs::write(&p, text).unwrap();
    p
}

/// One lockstep run of `law` for `seconds` on `config`; returns its series
/// CSV (one row per tick: t,e1,e2,tau1,tau2,law) and the merged summaries.
fn lockstep(
    test: &str,
    config: &Path,
    law: &str,
    seconds: f64,
) -> (Vec<String>, serde_json::Value) {
    lockstep_with(test, config, law, seconds, &[])
}

/// [`lockstep`] with extra plant-sim arguments.
fn lockstep_with(
    test: &str,
    config: &Path,
    law: &str,
    seconds: f64,
    plant_extra: &[&str],
) -> (Vec<String>, serde_json::Value) {
    let scratch = Scratch::new(&format!("{test}-cfg"));
    let csv = scratch.path("series.csv");
    let mut run = Run::new(test, "lockstep", seconds, law).with_config(config);
    run.ctrl_extra = vec!["--series-csv".into(), csv.display().to_string()];
    run.plant_extra = plant_extra.iter().map(|s| s.to_string()).collect();
    let mut sys = run.start();
    sys.finish(T);
    let text = std::fs::read_to_string(&csv).unwrap();
    let rows: Vec<String> = text.lines().skip(1).map(str::to_string).collect();
    assert_eq!(rows.len() as f64, seconds * 1000.0, "one row per tick");
    (rows, sys.json("plant.json"))
}

/// The payload step 2 → 5 kg at t = 1.5 s acts from tick 1500 exactly: the
/// step that starts at tick 1500 is the first with the new arm, so every
/// error up to the state of tick 1500 equals the run without the event, and
/// the state of tick 1501 is the first that differs. A change applied one
/// tick early or late breaks one of the two.
#[test]
fn a_payload_step_in_the_scenario_acts_at_its_exact_tick_in_lockstep() {
    let dir = Scratch::new("world-step");
    let step = write(
        &dir,
        "step.toml",
        "base = \"canonical\"\n[[events]]\nat = 1.5\nplant = { mp = 5.0 }\n",
    );
    let plain = write(&dir, "plain.toml", "base = \"canonical\"\n");
    let (with, plant) = lockstep("world-step-a", &step, "ct-exact", 3.0);
    let (without, plant0) = lockstep("world-step-b", &plain, "ct-exact", 3.0);
    assert_eq!(
        with[..=1500],
        without[..=1500],
        "the arm changed before tick 1500"
    );
    assert_ne!(
        with[1501], without[1501],
        "the arm had not changed by the state of tick 1501"
    );
    let events = plant["plant_events"].as_array().unwrap();
    assert_eq!(events.len(), 1, "{plant}");
    assert_eq!(events[0]["tick"], 1500);
    assert_eq!(events[0]["source"], "events[0]");
    assert_eq!(events[0]["change"]["mp"], 5.0);
    assert_eq!(events[0]["mp"], 5.0);
    assert_eq!(plant0["plant_events"].as_array().unwrap().len(), 0);
}

/// `armctl plant set mp=5` on a realtime run: accepted with the tick it acts
/// from, visible in `armctl plant get`, listed in the plant's summary with
/// that tick; bad keys and values are refused naming them (exit 1), a
/// namespace without a plant is exit 2, and requests with a hostile kind,
/// flags or text are refused by the plant itself, which keeps running.
#[test]
fn armctl_plant_set_changes_the_payload_of_a_realtime_run() {
    // Realtime until this test stops it, after its last request.
    let mut sys = Run::new("world-rt", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(20));
    let (code, out, err) = armctl(&["plant", "set", "mp=5", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{out} {err}");
    let tick: u64 = out
        .trim()
        .rsplit(' ')
        .next()
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("no tick in {out:?}"));
    assert!(out.contains("mp=5 from tick"), "{out}");
    let (code, out, err) = armctl(&["plant", "get", "--namespace", &ns, "--timeout", "5"]);
    assert_eq!(code, 0, "{out} {err}");
    let got: serde_json::Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(got["mp"], 5.0, "{got}");

    for (arg, named) in [
        ("mq=5", "\"mq\""),
        ("mp=heavy", "mp = \"heavy\""),
        ("mp=-5", "mp = -5"),
        ("mp", "\"mp\""),
    ] {
        let (code, out, err) = armctl(&["plant", "set", arg, "--namespace", &ns]);
        assert_eq!(code, 1, "{arg}: {out} {err}");
        assert!(err.contains(named), "{arg}: {err}");
    }
    let (code, _, err) = armctl(&[
        "plant",
        "set",
        "mp=5",
        "--namespace",
        &namespace("world-nobody"),
        "--timeout",
        "1",
    ]);
    assert_eq!(code, 2, "{err}");

    // hostile peers: what a foreign client can put on the bus
    let replies = raw_plant_requests(&ns);
    for (what, (ok, text)) in &replies {
        assert!(!ok, "{what} accepted: {text}");
    }
    assert!(
        replies[0].1 .1.contains("unknown plant request kind 99"),
        "{replies:?}"
    );
    assert!(replies[1].1 .1.contains("flag bits 0x8"), "{replies:?}");
    assert!(replies[2].1 .1.contains("text_len 100000"), "{replies:?}");
    assert!(replies[3].1 .1.contains("not valid UTF-8"), "{replies:?}");

    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        stop_ok(p, T);
    }
    let plant = sys.json("plant.json");
    let events = plant["plant_events"].as_array().unwrap();
    assert_eq!(events.len(), 1, "{plant}");
    assert_eq!(events[0]["tick"], tick);
    assert_eq!(events[0]["source"], "armctl");
    assert_eq!(events[0]["mp"], 5.0);
    let refused = &plant["plant_requests_refused"];
    assert_eq!(refused["unknown_kind"], 1, "{plant}");
    assert_eq!(refused["unknown_flags"], 1, "{plant}");
    assert_eq!(refused["text_too_long"], 1, "{plant}");
    assert_eq!(refused["text_not_utf8"], 1, "{plant}");
    assert!(plant["exit"] == "SIGTERM", "{plant}");
}

/// Sends four malformed plant requests with a raw client; (accepted, text) of each.
fn raw_plant_requests(ns: &str) -> Vec<(&'static str, (bool, String))> {
    use ipc_types::{PlantRequest, PlantRequestKind};
    let ns = ipc_types::Namespace::new(ns).unwrap();
    let node = ipc_types::create_node("test-hostile-plant").unwrap();
    let svc = ipc_types::plant_control_service(&node, &ns).unwrap();
    let client = svc.client_builder().create().unwrap();
    let base = PlantRequest::new(PlantRequestKind::Set, "mp=1");
    let mut kind = base;
    kind.kind = 99;
    let mut flags = base;
    flags.flags = 8;
    let mut long = base;
    long.text_len = 100_000;
    let mut utf8 = base;
    utf8.text[0] = 0xff;
    let mut out = Vec::new();
    for (what, req) in [
        ("kind 99", kind),
        ("flags 0x8", flags),
        ("text_len 100000", long),
        ("bad utf-8", utf8),
    ] {
        let pending = client.send_copy(req).unwrap();
        let deadline = Instant::now() + Duration::from_secs(5);
        let reply = loop {
            if let Ok(Some(r)) = pending.receive() {
                break (r.ok == 1, r.text().unwrap_or("?").to_string());
            }
            assert!(Instant::now() < deadline, "{what}: no reply");
            std::thread::sleep(Duration::from_millis(2));
        };
        out.push((what, reply));
    }
    out
}

/// The same seed gives bit-identical lockstep runs with sensor noise and
/// quantisation (every error and torque of every tick), another seed
/// another run.
#[test]
fn seeded_sensor_noise_is_bit_identical_across_lockstep_runs() {
    let dir = Scratch::new("world-noise");
    let noisy = |seed: u64| {
        format!(
            "base = \"canonical\"\n[sensor]\nnoise_q = 1e-4\nnoise_qd = 1e-3\nquantum_q = 1e-4\nseed = {seed}\n"
        )
    };
    let a = write(&dir, "a.toml", &noisy(7));
    let b = write(&dir, "b.toml", &noisy(8));
    let (r1, p1) = lockstep("world-noise-1", &a, "adaptive-indirect", 2.0);
    let (r2, _) = lockstep("world-noise-2", &a, "adaptive-indirect", 2.0);
    let (r3, _) = lockstep("world-noise-3", &b, "adaptive-indirect", 2.0);
    assert_eq!(r1, r2, "two runs with seed 7 differ");
    assert_ne!(
        r1, r3,
        "seeds 7 and 8 gave the same run: no noise reached the controller"
    );
    assert_eq!(p1["sensor"]["seed"], 7);
    assert_eq!(p1["sensor"]["noise_q"], 1e-4);
}

/// Issue 28: a robot sensor measures no q̈, so no law reads the state's.
/// Under the sensor-noise scenario a plant that publishes the true,
/// noise-free q̈ on the bus (as a forging peer would) changes no torque of
/// nn-feedforward or adaptive-direct, whose updates read q̈ (eq 30, eq 13);
/// the same scenario with an accelerometer (σ = 0: that same true q̈,
/// measured) changes them, so the laws do read a q̈ when one is measured.
#[test]
fn under_sensor_noise_a_true_qdd_on_the_bus_changes_nothing_the_laws_do() {
    let dir = Scratch::new("world-qdd");
    let noisy = "base = \"canonical\"\n[sensor]\nnoise_q = 1e-4\nnoise_qd = 1e-3\nquantum_q = 9.587379924285257e-5\nseed = 1\n";
    let a = write(&dir, "noise.toml", noisy);
    let b = write(&dir, "accel.toml", &format!("{noisy}accel_noise = 0.0\n"));
    for law in ["nn-feedforward", "adaptive-direct"] {
        let (plain, _) = lockstep(&format!("world-qdd-{law}-1"), &a, law, 2.0);
        let (forged, _) = lockstep_with(
            &format!("world-qdd-{law}-2"),
            &a,
            law,
            2.0,
            &["--test-publish-true-qdd"],
        );
        assert_eq!(plain, forged, "{law}: the q̈ on the bus changed the torques");
        let (measured, _) = lockstep(&format!("world-qdd-{law}-3"), &b, law, 2.0);
        let differ = plain.iter().zip(&measured).filter(|(x, y)| x != y).count();
        assert!(
            differ > 1000,
            "{law}: a measured q̈ changed only {differ} of 2000 ticks"
        );
    }
}

/// A bad world is refused by every binary at start, naming the file, the
/// key and the value; nothing runs.
#[test]
fn bad_events_sensor_and_actuator_are_refused_naming_file_key_and_value() {
    let dir = Scratch::new("world-bad");
    let cases = [
        (
            "[[events]]\nat = 10.0\nplant = { mp = -5.0 }\n",
            "events[0].plant.mp = -5",
        ),
        ("[[events]]\nat = 10.0\nplant = { mass = 5.0 }\n", "mass"),
        (
            "[[events]]\nat = nan\nplant = { mp = 5.0 }\n",
            "events[0].at = NaN",
        ),
        ("[sensor]\nnoise_q = -1e-4\n", "sensor.noise_q = -0.0001"),
        ("[sensor]\nnoize_q = 1e-4\n", "noize_q"),
        (
            "[actuator]\ntau_max = [0.0, 100.0]\n",
            "actuator.tau_max[0] = 0",
        ),
        (
            "[actuator]\ndelay_ticks = 5000\n",
            "actuator.delay_ticks = 5000",
        ),
    ];
    for (i, (text, named)) in cases.iter().enumerate() {
        let file = format!("bad{i}.toml");
        let p = write(&dir, &file, &format!("base = \"canonical\"\n{text}"));
        for b in ["controller-daemon", "plant-sim", "trajectory-gen"] {
            let (st, out) = run_to_end(
                b,
                &[
                    "--namespace",
                    &namespace("world-bad"),
                    "--config",
                    p.to_str().unwrap(),
                ],
                T,
            );
            assert!(!st.success(), "{b} accepted {text:?}");
            assert!(
                out.contains(named) && out.contains(&file),
                "{b} on {text:?}: {out}"
            );
        }
    }
}

/// `--traj-random SEED` draws the same trajectory in every run for a seed
/// (the runs are bit-identical) and another for another seed; the launcher
/// refuses a seed that is not an integer, naming it (exit 2, nothing started).
#[test]
fn a_random_trajectory_is_the_same_for_a_seed_and_another_for_another() {
    let series = |test: &str, seed: &str| {
        let scratch = Scratch::new(&format!("{test}-csv"));
        let csv = scratch.path("series.csv");
        let mut run = Run::new(test, "lockstep", 1.0, "ct-exact");
        run.ctrl_extra = vec!["--series-csv".into(), csv.display().to_string()];
        run.traj_extra = vec!["--traj-random".into(), seed.into()];
        let mut sys = run.start();
        sys.finish(T);
        std::fs::read_to_string(&csv).unwrap()
    };
    let a = series("world-rand-a", "5");
    let b = series("world-rand-b", "5");
    let c = series("world-rand-c", "6");
    assert_eq!(a.lines().count(), 1001);
    assert_eq!(a, b, "seed 5 gave two trajectories");
    assert_ne!(a, c, "seeds 5 and 6 gave the same trajectory");
    let (st, out) = run_to_end(
        "arm-launch",
        &[
            "--mode",
            "lockstep",
            "--duration",
            "1",
            "--traj-random",
            "five",
        ],
        T,
    );
    assert_eq!(st.code(), Some(2), "{out}");
    assert!(out.contains("--traj-random 'five'"), "{out}");
}
