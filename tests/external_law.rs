//! The `external` law through the real processes (issue 29): a Python law
//! served by `python -m arm_control.run_law` answers the 1 kHz realtime loop,
//! and what happens when it is late, dies or has a rival.
//!
//! The Python venv comes from scripts/test.sh (`ARM_CONTROL_PYTHON`, made by
//! scripts/python-venv.sh with the package installed); without it the tests
//! fail naming the script.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use ipc_types::*;
use system_tests::*;

const T: Duration = Duration::from_secs(60);

fn python() -> PathBuf {
    let p = std::env::var_os("ARM_CONTROL_PYTHON").unwrap_or_else(|| {
        panic!(
            "ARM_CONTROL_PYTHON is not set: run the tests with scripts/test.sh \
             (it makes the venv with scripts/python-venv.sh)"
        )
    });
    PathBuf::from(p)
}

fn example(name: &str) -> String {
    repo_root()
        .join("python/examples")
        .join(name)
        .display()
        .to_string()
}

/// Starts a law process serving `law_file` in `ns`, and waits (bounded) for
/// it to say it serves.
fn law_process(ns: &str, law_file: &str, dir: &Scratch, tag: &str) -> Proc {
    let stats = dir.path(&format!("{tag}-stats.json")).display().to_string();
    let mut p = Proc::program(
        &python(),
        &[
            "-m",
            "arm_control.run_law",
            law_file,
            "--namespace",
            ns,
            "--stats-json",
            &stats,
        ],
        dir.path(&format!("{tag}.log")),
    );
    wait_for(&format!("law process {tag} serving"), T, || {
        assert!(p.alive(), "law process {tag} ended:\n{}", p.log_text());
        p.log_text().contains("run_law: serving")
    });
    p
}

/// The scenario with the nominal model made the true one: the Rust `pd`
/// reads the true model, and a law process only ever gets the nominal one,
/// so only with the two equal is the Python `pd` the same law.
fn models_equal() -> Vec<(String, String)> {
    vec![
        ("mp = 0.0\n".into(), "mp = 2.0\n".into()),
        (
            "v1 = 0.0\nv2 = 0.0\nc1 = 0.0\nc2 = 0.0".into(),
            "v1 = 4.0\nv2 = 2.0\nc1 = 1.5\nc2 = 0.8".into(),
        ),
    ]
}

fn run_with<'a>(test: &'a str, duration: f64, controller: &'a str) -> Run<'a> {
    let mut r = Run::new(test, "realtime", duration, controller);
    r.config_edits = models_equal();
    r
}

fn u(v: &serde_json::Value, k: &str) -> u64 {
    v[k].as_u64()
        .unwrap_or_else(|| panic!("no count {k} in {v}"))
}

/// Done means, first point: the Python `pd` runs a whole 1 kHz realtime run
/// (the daemon starts with it) and its I is within 5 % of the Rust `pd`'s
/// over a run of the same length. That the Python law answered is checked
/// too (at least 90 % of the ticks): a law that never answered would leave
/// the run to the fallback, which is the Rust `pd` itself.
#[test]
fn the_python_pd_tracks_within_five_percent_of_the_rust_pd() {
    let seconds = 8.0;
    let mut rust = run_with("extpd-rust", seconds, "pd").start();
    rust.finish(T);
    let r = rust.controller_summary();
    let ns = namespace("extpd-py");
    let dir = Scratch::new("extpd-law");
    let mut law = law_process(&ns, &example("pd.py"), &dir, "pd");
    let mut py = run_with("extpd-py", seconds, "external").start();
    assert_eq!(py.ns, ns);
    py.finish(T);
    let p = py.controller_summary();
    stop_ok(&mut law, Duration::from_secs(10));
    let stats = read_json(&dir.path("pd-stats.json"));
    assert_eq!(p["exit"], "completed", "{p}");
    assert_eq!(p["controller"], "external", "the law it started with: {p}");
    assert!(p["alarms"].as_array().unwrap().is_empty(), "{p}");
    let ticks = u(&p, "ticks");
    let stand_ins = u(&p, "stand_in_ticks");
    // A law that never answered would have answered nothing and stood in
    // for every tick up to the alarm; under load a loaded CI machine saw the
    // fallback stand in for 2.5 % of the ticks (196 of 7845), this one 0.5 %.
    assert!(
        u(&stats, "answered") >= ticks * 90 / 100 && stand_ins * 10 <= ticks,
        "the Python law answered {} of {ticks} ticks, the fallback stood in for {stand_ins}",
        stats["answered"]
    );
    for k in ["i1", "i2"] {
        let (a, b) = (f(&p, k), f(&r, k));
        let rel = (a / b - 1.0).abs();
        eprintln!(
            "{k}: python pd {a:.4e}, rust pd {b:.4e}, {:.2} %",
            rel * 100.0
        );
        assert!(
            rel < 0.05,
            "{k}: python pd {a:.4e} vs rust pd {b:.4e}: {:.1} % apart",
            rel * 100.0
        );
    }
}

/// Killing the law process: the first tick it does not answer is answered
/// by the fallback (its telemetry names it and carries the stand-in flag),
/// every tick has a torque, and after `overrun_limit` unanswered ticks in a
/// row the fallback takes over with an alarm naming `external`.
#[test]
fn killing_the_law_process_lets_the_fallback_act_in_the_same_tick_with_an_alarm() {
    let ns = namespace("extkill");
    let dir = Scratch::new("extkill-law");
    let mut law = law_process(&ns, &example("pd.py"), &dir, "pd");
    let mut sys = run_with("extkill", 5.0, "external").start();
    let rec = Recorder::start(&ns);
    wait_for("the loop runs on the python law", T, || {
        status(&ns)["tick"].as_u64().unwrap_or(0) > 1500
    });
    kill9(&mut law);
    sys.finish(T);
    let (_, tele) = rec.finish();
    let s = sys.controller_summary();
    let limit = canonical().safety.overrun_limit as usize;
    let alarms = s["alarms"].as_array().unwrap();
    assert_eq!(alarms.len(), 1, "{s}");
    assert_eq!(alarms[0]["law"], "external", "{s}");
    assert_eq!(alarms[0]["fallback"], "pd", "{s}");
    // the telemetry from the last answered tick on
    let name = |t: &LoopTelemetry| t.controller.as_str().to_string();
    let last = tele
        .iter()
        .rposition(|t| name(t) == "external")
        .expect("ticks answered by the python law");
    let after = &tele[last + 1..];
    assert!(after.len() > limit, "{} ticks after the kill", after.len());
    // every tick the loop ran has its record (a realtime loop that woke a
    // period late skips that tick's number, which is not a lost record)
    assert_eq!(u(&s, "dropped_records"), 0, "{s}");
    let mut prev = tele[last].tick;
    for t in after {
        assert!(t.tick > prev, "tick {} after {prev}", t.tick);
        prev = t.tick;
        assert_eq!(name(t), "pd", "tick {}", t.tick);
        assert!(t.tau.iter().all(|x| x.is_finite()));
    }
    // the first limit − 1 ticks: the fallback stands in; then it is the law
    let flagged: Vec<bool> = after[..limit + 1]
        .iter()
        .map(|t| t.flags & TELEMETRY_STAND_IN != 0)
        .collect();
    let mut want = vec![true; limit - 1];
    want.extend([false, false]);
    assert_eq!(
        flagged, want,
        "stand-in flags from the first unanswered tick"
    );
    assert_eq!(
        alarms[0]["tick"].as_u64(),
        Some(after[limit - 1].tick),
        "the alarm at the {limit}-th unanswered tick"
    );
}

const SLEEPY: &str = r#"
import time
import numpy as np
from arm_control.law import Law

class Sleepy(Law):
    """pd on the nominal model that sleeps 2 ms per update from t = 1 s on."""
    name = "sleepy"

    def configure(self, params, ctx):
        super().configure(params, ctx)
        self.j_d = np.diag(np.diag(ctx.model.inertia(np.zeros(2))))

    def update(self, inp):
        if inp.t >= 1.0:
            time.sleep(0.002)
        return self.j_d @ (self.ctx.kp * inp.e + self.ctx.kv * inp.ed) + self.ctx.model.gravity(inp.q)
"#;

/// A law that sleeps 2 ms in `update` (twice the period) is replaced by the
/// fallback after `overrun_limit` ticks, the fallback standing in for the
/// ones before.
#[test]
fn a_law_that_sleeps_2_ms_is_replaced_by_the_fallback_after_overrun_limit_ticks() {
    let ns = namespace("extslow");
    let dir = Scratch::new("extslow-law");
    let file = dir.path("sleepy.py");
    std::fs::write(&file, SLEEPY).unwrap();
    let mut law = law_process(&ns, &file.display().to_string(), &dir, "sleepy");
    let mut sys = run_with("extslow", 3.0, "external").start();
    let rec = Recorder::start(&ns);
    sys.finish(T);
    let (_, tele) = rec.finish();
    stop_ok(&mut law, Duration::from_secs(10));
    let s = sys.controller_summary();
    let limit = canonical().safety.overrun_limit as u64;
    let alarms = s["alarms"].as_array().unwrap();
    assert_eq!(alarms.len(), 1, "{s}");
    assert_eq!(alarms[0]["law"], "external", "{s}");
    assert!(
        alarms[0]["fault"].as_str().unwrap().contains("overran"),
        "{s}"
    );
    let at = alarms[0]["tick"].as_u64().unwrap();
    assert!(at >= 1000, "the alarm before the law slept: tick {at}");
    // the limit − 1 ticks before the alarm were stood in for
    let before: Vec<bool> = tele
        .iter()
        .filter(|t| t.tick + limit > at && t.tick < at)
        .map(|t| t.flags & TELEMETRY_STAND_IN != 0)
        .collect();
    assert_eq!(before, vec![true; limit as usize - 1], "{s}");
    assert!(
        u(&s, "overruns") >= limit && u(&s, "stand_in_ticks") >= limit - 1,
        "{s}"
    );
}

/// Without a law process `external` is refused by name; with one it swaps
/// in; a second law process in the namespace is refused; after a swap back
/// the first law process can stop.
#[test]
fn a_second_law_process_is_refused_and_external_needs_one() {
    let mut sys = Run::new("extone", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, T);
    let (code, _, err) = armctl(&["swap", "external", "--namespace", &ns]);
    assert_eq!(code, 1, "{err}");
    assert!(
        err.contains("no external law process serves this namespace"),
        "{err}"
    );
    let dir = Scratch::new("extone-law");
    let mut first = law_process(&ns, &example("pd.py"), &dir, "first");
    let (code, out, err) = armctl(&["swap", "external", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    assert!(out.contains("-> external"), "{out}");
    let mut second = Proc::program(
        &python(),
        &[
            "-m",
            "arm_control.run_law",
            &example("ct.py"),
            "--namespace",
            &ns,
        ],
        dir.path("second.log"),
    );
    let st = second.wait_ok(T);
    let log = second.log_text();
    assert_eq!(st.code(), Some(2), "{log}");
    assert!(
        log.contains(&format!("another law process serves namespace {ns}")),
        "{log}"
    );
    // the first still answers: the loop stays on it
    let t0 = status(&ns)["tick"].as_u64().unwrap();
    let until = Instant::now() + Duration::from_secs(1);
    while Instant::now() < until {
        std::thread::sleep(Duration::from_millis(50));
    }
    let s = status(&ns);
    assert_eq!(s["controller"], "external", "{s}");
    assert!(s["tick"].as_u64().unwrap() > t0 + 500, "{s}");
    let (code, _, err) = armctl(&["swap", "ct-nominal", "--namespace", &ns]);
    assert_eq!(code, 0, "{err}");
    stop_ok(&mut first, Duration::from_secs(10));
    for p in [&sys.traj, &sys.ctrl, &sys.plant] {
        p.signal(libc::SIGTERM);
    }
    sys.finish(T);
    assert!(sys.controller_summary()["alarms"]
        .as_array()
        .unwrap()
        .is_empty());
}

/// Swaps into and out of the Python computed torque, from and to the same
/// law in Rust (`ct-nominal`), mid-run: every swap is bumpless. A law
/// process's first answers after a swap can be late (it wakes from idle);
/// the law the swap replaces stands in until the first answer, and the swap
/// takes effect there, so its step is between two computations of one law.
/// (With the fallback, `pd`, standing in on the swap's tick, 3 of 8 such
/// swaps had steps of 20-22 N·m.) A swap out right after a tick the fallback
/// stood in for is a step from `pd`: those are left out.
#[test]
fn swaps_into_and_out_of_the_python_ct_are_bumpless() {
    let mut sys = Run::new("extbump", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, T);
    let dir = Scratch::new("extbump-law");
    let mut law = law_process(&ns, &example("ct.py"), &dir, "ct");
    let rec = Recorder::start(&ns);
    let pause = |ms| std::thread::sleep(Duration::from_millis(ms));
    let swap = |to: &str| {
        let (code, out, err) = armctl(&["swap", to, "--namespace", &ns]);
        assert_eq!(code, 0, "swap {to}: {out} {err}");
    };
    wait_for("the loop runs", T, || {
        status(&ns)["tick"].as_u64().unwrap_or(0) > 500
    });
    let rounds = 4;
    for _ in 0..rounds {
        swap("external");
        pause(400);
        swap("ct-nominal");
        // long enough for the law process to go cold (the bench's 5 s
        // segments made its first answer late in 3 of 8 swaps in)
        pause(2000);
    }
    for p in [&sys.traj, &sys.ctrl, &sys.plant] {
        p.signal(libc::SIGTERM);
    }
    sys.finish(T);
    let (_, tele) = rec.finish();
    stop_ok(&mut law, Duration::from_secs(10));
    let s = sys.controller_summary();
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 2 * rounds, "{s}");
    // A loaded machine may leave the law process unanswered for
    // `overrun_limit` ticks in a row: the fallback (`pd`) takes over, with
    // an alarm, and the swap after it is one from `pd`, not checked.
    let alarms = s["alarms"].as_array().unwrap().len();
    let flags_at = |tick: u64| tele.iter().find(|t| t.tick == tick).map(|t| t.flags);
    let mut checked = (0, 0);
    for w in swaps {
        let (tick, from, to) = (w["tick"].as_u64().unwrap(), &w["from"], &w["to"]);
        let step = w["torque_step"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .fold(0.0, f64::max);
        let stood_in_before = flags_at(tick - 1).is_none_or(|f| f & TELEMETRY_STAND_IN != 0);
        match (from.as_str().unwrap(), to.as_str().unwrap()) {
            ("ct-nominal", "external") => checked.0 += 1,
            ("external", "ct-nominal") if !stood_in_before => checked.1 += 1,
            ("external", "ct-nominal") => continue,
            ("pd", _) if alarms > 0 => continue,
            other => panic!("a swap {other:?}: {s}"),
        }
        eprintln!("swap at {tick}: {from} -> {to}, step {step:.3} N·m");
        assert!(
            step < 1.0,
            "swap at {tick} {from} -> {to}: step {step} N·m: {s}"
        );
    }
    assert!(
        checked.0 + alarms >= rounds,
        "swaps in checked: {checked:?}: {s}"
    );
    // the ticks the law process missed before its first answer were
    // answered by the law it replaced
    let mut missed = 0;
    for w in swaps.iter().filter(|w| w["to"] == "external") {
        let mut k = w["tick"].as_u64().unwrap() - 1;
        while let Some(t) = tele.iter().find(|t| t.tick == k) {
            if t.flags & TELEMETRY_STAND_IN == 0 {
                break;
            }
            assert_eq!(t.controller.as_str(), "ct-nominal", "tick {k}");
            missed += 1;
            k -= 1;
        }
    }
    eprintln!("{missed} ticks before first answers, answered by ct-nominal");
}
