//! Hot swap: over the real control service, with the three processes running.

use std::collections::BTreeMap;
use std::time::{Duration, Instant};

use ipc_types::*;
use system_tests::*;

const T: Duration = Duration::from_secs(90);

fn accepted_tick(out: &str) -> u64 {
    let rest = out
        .split("accepted at tick ")
        .nth(1)
        .unwrap_or_else(|| panic!("no tick in {out:?}"));
    rest.split(':').next().unwrap().trim().parse().unwrap()
}

#[test]
fn fifty_swaps_in_realtime_cycle_every_law_and_invalid_requests_change_nothing() {
    // every law of the daemon; `external` needs a law process (tests/external_law.rs)
    let laws: Vec<&str> = control_laws::REGISTRY
        .iter()
        .map(|l| l.name)
        .filter(|n| *n != control_laws::external::NAME)
        .collect();
    // The three run until the work is done and are then stopped (SIGTERM, a
    // controlled stop): a fixed --duration would have to guess how long 50
    // swaps and their status checks take on a loaded machine.
    let mut sys = Run::new("swap50", "realtime", 0.0, "ct-nominal").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    let rec = Recorder::start(&ns);
    // wait for the loop to run (tick 0 is 0.5 s after start)
    let t0 = Instant::now();
    while status(&ns)["tick"].as_u64().unwrap_or(0) < 200 {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "daemon does not tick"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    let mut valid: Vec<(u64, String)> = Vec::new();
    let mut rejected = 0;
    let start = Instant::now();
    let mut i = 0usize;
    // 10 s of requests: valid swaps cycling through every law, and every fourth
    // request an invalid one (unknown law, bad value, unknown key).
    while start.elapsed() < Duration::from_secs(10) || valid.len() < 50 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "too slow: {} swaps",
            valid.len()
        );
        let invalid = i % 4 == 3;
        if invalid {
            let before = status(&ns);
            let (code, out, err) = match (i / 4) % 3 {
                0 => armctl(&["swap", "no-such-law", "--namespace", &ns]),
                1 => armctl(&[
                    "swap",
                    "nn-feedforward",
                    "--set",
                    "eta=-1",
                    "--namespace",
                    &ns,
                ]),
                _ => armctl(&[
                    "swap",
                    "adaptive-direct",
                    "--set",
                    "omegaa=3",
                    "--namespace",
                    &ns,
                ]),
            };
            assert_eq!(code, 1, "invalid request not rejected: {out} {err}");
            assert!(err.contains("rejected"), "{err}");
            let after = status(&ns);
            assert_eq!(
                before["controller"], after["controller"],
                "a rejected request changed the law"
            );
            assert_eq!(
                before["swaps"], after["swaps"],
                "a rejected request was recorded as a swap"
            );
            rejected += 1;
        } else {
            let law = laws[valid.len() % laws.len()];
            let (code, out, err) = armctl(&["swap", law, "--namespace", &ns]);
            assert_eq!(code, 0, "swap to {law} refused: {out} {err}");
            valid.push((accepted_tick(&out), law.to_string()));
        }
        i += 1;
        std::thread::sleep(Duration::from_millis(120));
    }
    let final_status = status(&ns);
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        stop_ok(p, T);
    }
    let (torques, tele) = rec.finish();
    assert!(
        valid.len() >= 50 && rejected >= 12,
        "{} valid, {rejected} rejected",
        valid.len()
    );

    // A fallback or a safe state would show here first: name it.
    let summary = sys.controller_summary();
    // A learning law's guard may trip on a loaded machine (seen: nn-feedback
    // and nn-feedforward "internal state diverged" during a parallel build):
    // the prebuilt fallback then takes over in the same tick and an alarm
    // names the law. That is the designed response, not a swap's failure,
    // so it is accounted for here, and shown, never hidden: from its alarm's
    // tick to the next swap, the torques must name the fallback.
    let alarms: Vec<(u64, String, String)> = summary["alarms"]
        .as_array()
        .unwrap()
        .iter()
        .map(|a| {
            (
                a["tick"].as_u64().unwrap(),
                a["law"].as_str().unwrap().to_string(),
                a["fallback"].as_str().unwrap_or("").to_string(),
            )
        })
        .collect();
    if !alarms.is_empty() {
        println!("alarms (law fell back): {}", summary["alarms"]);
    }
    // Every torque command names the law that was active at its tick.
    let law_at = |tick: u64| -> String {
        let (mut since, mut law) = (0, "ct-nominal".to_string());
        for (t, l) in &valid {
            if *t <= tick {
                (since, law) = (*t, l.clone());
            }
        }
        match alarms
            .iter()
            .find(|(at, l, _)| *at >= since && *at <= tick && *l == law)
        {
            Some((_, _, fallback)) => fallback.clone(),
            None => law,
        }
    };
    let mut checked = 0;
    for c in &torques {
        assert_eq!(
            c.controller.as_str(),
            law_at(c.seq),
            "torque of tick {} named the wrong law; alarms {}, safe states {}",
            c.seq,
            summary["alarms"],
            summary["safe_states"]
        );
        checked += 1;
    }
    // The check covered the run: the recording holds nearly every command
    // the loop sent (a loaded machine skips periods; those send nothing).
    let ticks = summary["ticks"].as_u64().unwrap();
    assert!(
        ticks > 5000 && checked * 10 >= ticks * 9,
        "recorded {checked} torque commands of {ticks} ticks"
    );

    // The swap ticks: the recorded telemetry marks each one.
    let swap_ticks: BTreeMap<u64, &LoopTelemetry> = tele
        .iter()
        .filter(|r| r.flags & TELEMETRY_SWAP != 0)
        .map(|r| (r.tick, r))
        .collect();
    for (t, _) in &valid {
        assert!(
            swap_ticks.contains_key(t),
            "swap at tick {t} not marked in telemetry"
        );
    }
    // No deadline missed because of a swap: a swap tick's work (wake to torque
    // published) fits well inside the period. A VM stall can land on any tick,
    // so allow a few; the median shows the swap's own cost.
    let mut works: Vec<u64> = valid
        .iter()
        .filter_map(|(t, _)| swap_ticks.get(t).map(|r| r.work_ns))
        .collect();
    works.sort();
    let over = works.iter().filter(|w| **w >= 1_000_000).count();
    assert!(
        over * 10 <= works.len(),
        "{over} of {} swap ticks overran the period: {works:?}",
        works.len()
    );
    assert!(
        works[works.len() / 2] < 200_000,
        "median swap tick work {} ns",
        works[works.len() / 2]
    );

    // Tracking stays bounded throughout.
    // Tracking stays bounded while the laws run. The run ends with the
    // controlled stop (SIGTERM): its hold keeps the last position while the
    // trajectory moves on, so its error is the trajectory's distance, not a
    // law's; it must be the only safe state, and only at the end.
    let running = tele
        .iter()
        .position(|r| r.safe_state != 0)
        .unwrap_or(tele.len());
    if let Some(r) = tele[running..]
        .iter()
        .find(|r| r.safe_state != SafeCause::Shutdown as u32)
    {
        panic!(
            "safe state {} at tick {} (only the final controlled stop expected)",
            r.safe_state, r.tick
        );
    }
    assert!(
        tele.len() - running <= 1000,
        "the stop's hold began {} ticks before the end of the recording",
        tele.len() - running
    );
    let norm = |r: &LoopTelemetry| r.e[0].abs().max(r.e[1].abs());
    let worst = tele[..running]
        .iter()
        .max_by(|a, b| norm(a).total_cmp(&norm(b)))
        .expect("telemetry recorded");
    let max_e = norm(worst);
    // Name where the worst error was: the law active then and how long after
    // its swap, and what the loop saw on that tick.
    let since = valid
        .iter()
        .rev()
        .find(|(t, _)| *t <= worst.tick)
        .map_or(worst.tick, |(t, _)| worst.tick - t);
    println!(
        "max |e| {max_e:.4} rad at tick {} ({}, {since} ticks after its swap)",
        worst.tick,
        law_at(worst.tick)
    );
    assert!(
        max_e < 0.2,
        "max |e| {max_e} rad at tick {} under {} ({since} ticks after its swap; flags {:#x}, work {} ns)",
        worst.tick,
        law_at(worst.tick),
        worst.flags,
        worst.work_ns
    );
    let s = summary;
    assert_eq!(s["swaps"].as_array().unwrap().len(), valid.len());
    // Each armctl request woke the supervisor (ipc_types::control_wake)
    // instead of waiting for its next 5 ms round; there were more requests
    // than valid swaps.
    let woken = s["control_wakeups"].as_u64().unwrap();
    assert!(
        woken >= valid.len() as u64,
        "{woken} wake-ups for {} swaps",
        valid.len()
    );
    assert_eq!(final_status["swaps"].as_array().unwrap().len(), valid.len());
    eprintln!(
        "swap ticks: median work {} ns, max {} ns; normal ticks p50 {} ns; largest torque step {:?}",
        works[works.len() / 2],
        works[works.len() - 1],
        s["tick_work_ns"]["p50"],
        s["swaps"].as_array().unwrap().iter().map(|w| w["torque_step"][0].as_f64().unwrap().max(w["torque_step"][1].as_f64().unwrap())).fold(0.0, f64::max)
    );
}

#[test]
fn scheduled_swaps_in_lockstep_give_identical_results_on_every_run() {
    let mut results = Vec::new();
    for run_i in 0..2 {
        let name = format!("sched{run_i}");
        let mut run = Run::new(&name, "lockstep", 4.0, "ct-nominal");
        run.ctrl_extra = vec![
            "--swap-at".into(),
            "1:adaptive-indirect".into(),
            "--swap-at".into(),
            "2.5:nn-feedforward".into(),
        ];
        let mut sys = run.start();
        sys.finish(T);
        let s = sys.controller_summary();
        let swaps = s["swaps"].as_array().unwrap().clone();
        assert_eq!(swaps.len(), 2, "{s}");
        assert_eq!(swaps[0]["tick"], 1000);
        assert_eq!(swaps[1]["tick"], 2500);
        // The loop, swaps included, allocates nothing itself. iceoryx2 0.10's
        // publish path allocates one small object per sample: the loop
        // publishes only the torque (the supervisor thread the telemetry), so
        // one per tick, and a few more when peers (dis)connect.
        assert_eq!(s["loop_allocations"], 0, "{s}");
        let ipc = s["ipc_publish_allocations"].as_u64().unwrap();
        let ticks = s["ticks"].as_u64().unwrap();
        assert!(ipc >= ticks && ipc < ticks + 1000, "{s}");
        results.push((f(&s, "i1").to_bits(), f(&s, "i2").to_bits(), swaps));
    }
    assert_eq!(
        results[0], results[1],
        "two lockstep runs with the same schedule differ"
    );
}

#[test]
fn resume_brings_back_learned_state_and_a_plain_swap_starts_fresh() {
    let mut sys = Run::new("resume", "realtime", 0.0, "adaptive-direct").start();
    let ns = sys.ns.clone();
    wait_for_daemon(&ns, Duration::from_secs(10));
    std::thread::sleep(Duration::from_millis(2000));
    let dir = Scratch::new("resume-files");
    let norm = |p: &std::path::Path| -> f64 {
        let v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(p).unwrap()).unwrap();
        v["state"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap().powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let save = |name: &str| {
        let p = dir.path(name);
        let (code, out, err) = armctl(&["save-state", p.to_str().unwrap(), "--namespace", &ns]);
        assert_eq!(code, 0, "{out} {err}");
        p
    };
    let learned = norm(&save("learned.json"));
    assert_eq!(armctl(&["swap", "pd", "--namespace", &ns]).0, 0);
    let (code, out, err) = armctl(&["swap", "adaptive-direct", "--resume", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    let resumed = norm(&save("resumed.json"));
    assert_eq!(armctl(&["swap", "pd", "--namespace", &ns]).0, 0);
    assert_eq!(
        armctl(&["swap", "adaptive-direct", "--namespace", &ns]).0,
        0
    );
    let fresh = norm(&save("fresh.json"));
    assert!(
        learned > 0.5,
        "adaptive-direct learned nothing in 2 s: |θ̂| = {learned}"
    );
    assert!(
        (resumed - learned).abs() < 0.3 * learned,
        "resume lost the state: {resumed} vs {learned}"
    );
    assert!(
        fresh < 0.5 * learned,
        "plain swap did not start fresh: {fresh} vs {learned}"
    );
    // load-state brings a saved state into a running system
    let (code, out, err) = armctl(&[
        "load-state",
        dir.path("learned.json").to_str().unwrap(),
        "--namespace",
        &ns,
    ]);
    assert_eq!(code, 0, "{out} {err}");
    let loaded = norm(&save("loaded.json"));
    assert!(
        (loaded - learned).abs() < 0.3 * learned,
        "load-state: {loaded} vs {learned}"
    );
    // set: a parameter change keeps the learned state
    let (code, out, err) = armctl(&["set", "theta_bound=500", "--namespace", &ns]);
    assert_eq!(code, 0, "{out} {err}");
    let after_set = norm(&save("after_set.json"));
    assert!(
        (after_set - loaded).abs() < 0.3 * loaded,
        "set lost the state: {after_set} vs {loaded}"
    );
    sys.ctrl.signal(libc::SIGTERM);
    sys.plant.signal(libc::SIGTERM);
    sys.traj.signal(libc::SIGTERM);
    for p in [&mut sys.ctrl, &mut sys.plant, &mut sys.traj] {
        assert!(
            p.wait_ok(Duration::from_secs(10)).success(),
            "{}",
            p.log_text()
        );
    }
}

#[test]
fn armctl_without_a_daemon_times_out_with_exit_code_2() {
    let ns = namespace("nodaemon");
    let (code, _, err) = armctl(&["status", "--namespace", &ns, "--timeout", "0.3"]);
    assert_eq!(code, 2);
    assert!(
        err.contains("no controller daemon") && err.contains(&ns),
        "{err}"
    );
}

/// README, "Bumpless transfer": the table of largest torque step, I1 and I2
/// for blends of 0, 20 and 100 ticks, end to end through `scripts/launch.sh`
/// exactly as its command line says. A regression check of the printed
/// digits (lockstep is deterministic: the same build gives the same bits),
/// and the claims drawn from it: a 20-tick blend removes 95 % of the step at
/// an I2 cost of +0.7 %.
#[test]
fn the_bumpless_table_of_the_readme_end_to_end_with_blend_ticks() {
    let ex = exclusive();
    let dir = Scratch::new("bumpless");
    // (blend, largest step N m, I1, I2) as the README prints them
    let table = [
        ("0", "46.44", "1.755e-4", "9.750e-4"),
        ("20", "2.334", "1.753e-4", "9.814e-4"),
        ("100", "0.477", "1.740e-4", "1.004e-3"),
    ];
    let mut got = Vec::new();
    for (blend, step, i1, i2) in table {
        let ns = namespace(&format!("bumpless{blend}"));
        let out = dir.path(&format!("blend{blend}.json"));
        let mut l = Proc::program(
            &repo_root().join("scripts/launch.sh"),
            &[
                "--no-build",
                "--namespace",
                &ns,
                "--out-dir",
                dir.path(&format!("run{blend}")).to_str().unwrap(),
                "--mode",
                "lockstep",
                "--duration",
                "5",
                "--swap-at",
                "2:pd",
                "--swap-at",
                "3:ct-exact",
                "--swap-at",
                "4:nn-nonmodel",
                "--blend-ticks",
                blend,
                "--summary-json",
                out.to_str().unwrap(),
            ],
            dir.path(&format!("launch{blend}.log")),
        );
        let st = l.wait_ok(T);
        assert!(st.success(), "blend {blend}: {st}\n{}", l.log_text());
        let s = read_json(&out);
        let swaps = s["swaps"].as_array().unwrap();
        assert_eq!(swaps.len(), 3, "{s}");
        // the largest |torque step| of the swaps, and where it was
        let (largest, to) = swaps
            .iter()
            .map(|w| {
                let step = w["torque_step"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap().abs())
                    .fold(0.0, f64::max);
                (step, w["to"].as_str().unwrap().to_string())
            })
            .fold((0.0, String::new()), |a, b| if b.0 > a.0 { b } else { a });
        // as many decimals as the README prints
        let decimals = step.split('.').nth(1).map_or(0, str::len);
        let row = (
            format!("{largest:.decimals$}"),
            sci(f(&s, "i1")),
            sci(f(&s, "i2")),
        );
        println!(
            "blend {blend}: largest step {largest} N m (-> {to}), I1 {}, I2 {}",
            row.1, row.2
        );
        // regression check against the README's digits
        assert_eq!(
            (row.0.as_str(), row.1.as_str(), row.2.as_str()),
            (step, i1, i2),
            "blend {blend}: the README's row"
        );
        if blend == "0" {
            assert_eq!(
                to, "nn-nonmodel",
                "the largest step is the one to nn-nonmodel"
            );
        }
        got.push((largest, f(&s, "i2")));
    }
    let removed = 1.0 - got[1].0 / got[0].0;
    let cost = got[1].1 / got[0].1 - 1.0;
    println!(
        "a 20-tick blend removes {:.1} % of the step, I2 {:+.2} %",
        removed * 100.0,
        cost * 100.0
    );
    assert_eq!(
        format!("{:.0}", removed * 100.0),
        "95",
        "README: removes 95 %"
    );
    assert_eq!(format!("{:+.1}", cost * 100.0), "+0.7", "README: I2 +0.7 %");
    ex.assert_nothing_left("after the three runs");
}

/// `x` as the README prints it: four significant digits, `1.755e-4`.
fn sci(x: f64) -> String {
    format!("{x:.3e}")
}
