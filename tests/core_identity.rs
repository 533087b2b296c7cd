//! The control core is one: a lockstep run through the three processes and
//! the in-process runner drive the same `ControlCore` with the same inputs,
//! so every law gives bit-identical figures both ways, and so does a
//! scheduled swap.

use std::time::Duration;

use control_laws::control_core::{state_buf, Command, SwapCmd};
use system_tests::*;

const T: Duration = Duration::from_secs(120);
const SECONDS: f64 = 2.0;

/// Every figure of the run that is a float, bit for bit, and the tick count.
fn compare(
    what: &str,
    s: &serde_json::Value,
    r: &control_laws::closed_loop::RunResult,
) -> Vec<String> {
    let m = &r.metrics;
    let mut bad = Vec::new();
    if s["ticks"].as_u64() != Some(m.ticks()) {
        bad.push(format!("{what}: ticks {} vs {}", s["ticks"], m.ticks()));
    }
    let pairs = [
        ("i1", m.i()[0]),
        ("i2", m.i()[1]),
        ("residual_i1", m.residual()[0]),
        ("residual_i2", m.residual()[1]),
        ("max_abs_e1", m.max_abs_e()[0]),
        ("max_abs_e2", m.max_abs_e()[1]),
        ("rms_tau1", m.rms_tau()[0]),
        ("rms_tau2", m.rms_tau()[1]),
    ];
    for (k, v) in pairs {
        if f(s, k).to_bits() != v.to_bits() {
            bad.push(format!(
                "{what}: {k} {} (processes) vs {v} (in-process)",
                f(s, k)
            ));
        }
    }
    let theta: Option<Vec<f64>> = s["theta_hat"]
        .as_array()
        .map(|a| a.iter().map(|x| x.as_f64().unwrap()).collect());
    let theta_ip = r.theta_hat.map(|t| t.iter().copied().collect::<Vec<_>>());
    if theta.map(|v| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>())
        != theta_ip.map(|v| v.iter().map(|x| x.to_bits()).collect())
    {
        bad.push(format!(
            "{what}: theta_hat {} vs {:?}",
            s["theta_hat"], r.theta_hat
        ));
    }
    bad
}

#[test]
fn every_law_through_the_processes_is_bit_identical_to_the_in_process_core() {
    let mut bad = Vec::new();
    // `external` answers from another process: tests/external_law.rs
    for law in scenario::law_names()
        .into_iter()
        .filter(|l| *l != control_laws::external::NAME)
    {
        let mut sys = Run::new(&format!("core-{law}"), "lockstep", SECONDS, law).start();
        sys.finish(T);
        let s = sys.controller_summary();
        assert_eq!(s["exit"], "completed", "{law}: {s}");
        let r = in_process(law, SECONDS);
        assert!(
            r.events.is_empty(),
            "{law}: the in-process run had {:?}",
            r.events
        );
        bad.extend(compare(law, &s, &r));
    }
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn a_scheduled_swap_is_bit_identical_through_the_processes_and_in_process() {
    let (from, to, at) = ("pd", "adaptive-indirect", 0.5);
    let mut run = Run::new("core-swap", "lockstep", SECONDS, from);
    run.ctrl_extra = vec!["--swap-at".into(), format!("{at}:{to}")];
    let mut sys = run.start();
    sys.finish(T);
    let s = sys.controller_summary();
    assert_eq!(s["swaps"][0]["to"], to, "{s}");

    let cfg = canonical();
    let ticks = cfg.ticks_for(SECONDS);
    let swap = Command::Swap(Box::new(SwapCmd {
        id: 0,
        law: cfg.build_law(to).unwrap(),
        at_tick: Some(cfg.ticks_for(at)),
        transfer: false,
        blend_ticks: 0,
        buf: state_buf(),
    }));
    let r = control_laws::closed_loop::run_guarded(
        &cfg.core_config(Some(ticks)),
        cfg.build_law(from).unwrap(),
        cfg.build_fallback().unwrap(),
        &cfg.run_spec(ticks, false),
        vec![swap],
    );
    assert_eq!(r.law, to);
    assert_eq!(s["swaps"][0]["tick"].as_u64(), Some(cfg.ticks_for(at)));
    let bad = compare("swap", &s, &r);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
}

#[test]
fn a_payload_step_is_bit_identical_through_the_processes_and_in_process_and_is_learnt_within_2_s() {
    // config/payload-step.toml: m_p 2 -> 5 kg at t = 10 s, tick 10000.
    let path = repo_root().join("config/payload-step.toml");
    let (law, seconds) = ("adaptive-indirect", 12.0);
    let mut sys = Run::new("core-payload", "lockstep", seconds, law)
        .with_config(&path)
        .start();
    sys.finish(T);
    let s = sys.controller_summary();
    assert_eq!(s["exit"], "completed", "{s}");
    let cfg = scenario::ScenarioConfig::load(Some(&path)).unwrap();
    let ticks = cfg.ticks_for(seconds);
    let r = cfg
        .run_in_process(cfg.build_law(law).unwrap(), ticks, false)
        .unwrap();
    assert!(r.events.is_empty(), "{:?}", r.events);
    let bad = compare("payload step", &s, &r);
    assert!(bad.is_empty(), "{}", bad.join("\n"));
    // θ̂'s payload 2 s after the step, through the processes.
    let mp = s["theta_hat"][0].as_f64().unwrap();
    assert!(
        (mp - 5.0).abs() <= 0.02 * 5.0,
        "m_p estimate {mp} at t = 12 s"
    );
}
