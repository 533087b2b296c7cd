//! The control-event topic through the real processes, into a recording: a
//! realtime run with a scheduled payload step (plant-sim), an `armctl set`
//! and an `armctl swap` while it runs (the daemon's supervisor) has each of
//! them in the MCAP file's /events channel, at its tick, with its values, in
//! order, and `armctl inspect` lists them.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use recorder::read::{inspect, Recording};
use serde_json::Value;
use system_tests::*;

/// The payload step of config/payload-step.toml (m_p 2 -> 5 kg), at 1 s
/// instead of 10 s so that the run stays short.
const STEP: &str = "base = \"canonical\"\n[[events]]\nat = 1.0\nplant = { mp = 5.0 }\n";

fn of_kind<'a>(events: &'a [Value], kind: &str) -> Vec<&'a Value> {
    events.iter().filter(|e| e["kind"] == kind).collect()
}

#[test]
fn a_set_a_swap_and_a_payload_step_are_in_the_recording_at_their_ticks_with_their_values() {
    let test = "events-rec";
    let dir = Scratch::new(test);
    let ns = namespace(test);
    let cfg: PathBuf = dir.path("step.toml");
    std::fs::write(&cfg, STEP).unwrap();
    let path = dir.path("run.mcap");
    let mut sys = system_builder(&ns, &dir)
        .mode(launcher::Mode::Realtime)
        .duration(6.0)
        .config(&cfg)
        .controller("adaptive-indirect")
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .record(&path)
        .spawn()
        .unwrap_or_else(|e| panic!("start: {e}"));
    wait_for("tick 300", Duration::from_secs(30), || tick_of(&ns) > 300);
    let (code, out, err) = armctl(&["set", "theta_bound=500", "--namespace", &ns]);
    assert_eq!(code, 0, "armctl set: {out} {err}");
    let (code, out, err) = armctl(&["swap", "pd", "--namespace", &ns]);
    assert_eq!(code, 0, "armctl swap: {out} {err}");
    let outcome = sys.run(
        &launcher::RunOptions {
            deadline: Some(Instant::now() + Duration::from_secs(120)),
            ..Default::default()
        },
        &mut |_, _| {},
    );
    assert_eq!(outcome, launcher::Outcome::Finished);
    let summary = sys.summary(launcher::Process::Controller).unwrap();
    sys.cleanup().unwrap();

    let rec = Recording::open(&path).unwrap();
    let i = inspect(&rec).unwrap();
    let ev = &i.events;
    let recorder = rec.metadata("recorder").unwrap().unwrap();
    let lost: Value = serde_json::from_str(&recorder["lost"]).unwrap();
    assert_eq!(lost["/events"], 0, "{recorder:?}");

    // The set: requested, applied as a swap to the same law, and the one
    // parameter it changed with its old (the law's default) and new value.
    let swaps = summary["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2, "the set and the swap: {summary}");
    let set_tick = &swaps[0]["tick"];
    let req = of_kind(ev, "swap_requested");
    assert_eq!(req.len(), 2, "{ev:?}");
    assert_eq!(req[0]["law"], "adaptive-indirect");
    assert_eq!(req[0]["detail"], "theta_bound=500");
    assert_eq!(req[1]["law"], "pd");
    assert_eq!(req[1]["other"], "adaptive-indirect");
    let params = of_kind(ev, "param_changed");
    assert_eq!(params.len(), 1, "{ev:?}");
    let p = params[0];
    assert_eq!(
        (&p["param"], &p["old"], &p["new"], &p["tick"]),
        (
            &Value::from("theta_bound"),
            &Value::from(100.0),
            &Value::from(500.0),
            set_tick
        ),
        "{p}"
    );
    // Both swaps, at the summary's ticks.
    let applied = of_kind(ev, "swap");
    assert_eq!(applied.len(), 2, "{ev:?}");
    assert_eq!(&applied[0]["tick"], set_tick);
    assert_eq!(applied[0]["from"], "adaptive-indirect");
    assert_eq!(applied[0]["to"], "adaptive-indirect");
    assert_eq!(applied[1]["tick"], swaps[1]["tick"]);
    assert_eq!(applied[1]["to"], "pd");
    // The payload step, from the state of tick 1000 on.
    let plant = of_kind(ev, "plant_change");
    assert_eq!(plant.len(), 1, "{ev:?}");
    let c = plant[0];
    assert_eq!(c["source"], "plant");
    assert_eq!(
        (&c["param"], &c["old"], &c["new"], &c["tick"], &c["detail"]),
        (
            &Value::from("mp"),
            &Value::from(2.0),
            &Value::from(5.0),
            &Value::from(1000),
            &Value::from("events[0]")
        ),
        "{c}"
    );
    // In order of their ticks (a request names the newest tick the
    // supervisor knew, before the swap it asked for).
    let ticks: Vec<u64> = ev
        .iter()
        .filter(|e| e["source"] == "daemon")
        .map(|e| e["tick"].as_u64().unwrap())
        .collect();
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ev:?}");
    let pos = |k: &str| ev.iter().position(|e| e["kind"] == k).unwrap();
    assert!(pos("swap_requested") < pos("param_changed"), "{ev:?}");

    let (code, out, err) = armctl(&["inspect", path.to_str().unwrap()]);
    assert_eq!(code, 0, "{out}{err}");
    for line in [
        "adaptive-indirect parameter theta_bound: 100.0 -> 500.0",
        "plant mp: 2.0 -> 5.0 (events[0])",
        "swap adaptive-indirect -> pd",
    ] {
        assert!(out.contains(line), "{line:?} missing: {out}");
    }
}
