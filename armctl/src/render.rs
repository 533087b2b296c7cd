//! What armctl prints for a person: the daemon's typed replies
//! ([`ipc_types::api`]) and the run summaries, as text. Pure functions, so
//! the unit tests below see exactly what the operator sees.

use std::fmt::Write as _;

use ipc_types::api::{self, SafeState};
use serde_json::Value;

/// `armctl status` without `--json`.
pub fn status(s: &api::Status) -> String {
    let mut o = String::new();
    let _ = writeln!(o, "controller   {}", s.controller);
    let _ = writeln!(o, "tick         {}  (t = {:.3} s)", s.tick, s.t);
    let _ = writeln!(o, "safe_state   {}", SafeState::describe(s.safe_state));
    if let Some(a) = &s.alarm {
        let _ = writeln!(o, "alarm        {a}");
    }
    let _ = writeln!(
        o,
        "since swap   {}",
        s.since_last_swap_s
            .map_or("no swap yet".to_string(), |x| format!("{x:.3} s"))
    );
    let _ = writeln!(
        o,
        "swaps        {}{}",
        s.swaps.len(),
        if s.swap_pending { " (one pending)" } else { "" }
    );
    let _ = writeln!(o, "misses       {}", s.deadline_misses);
    let _ = writeln!(o, "state gaps   {}", gaps("state", &s.state_gaps));
    let _ = writeln!(o, "sp. gaps     {}", gaps("setpoint", &s.setpoint_gaps));
    let l = &s.timing;
    for (k, d) in [
        ("wake_lateness_ns", l.wake_lateness_ns),
        ("compute_ns", l.compute_ns),
        ("state_age_ns", l.state_age_ns),
        ("tick_work_ns", l.tick_work_ns),
        ("swap_tick_work_ns", l.swap_tick_work_ns),
    ] {
        let _ = writeln!(
            o,
            "{:<18} p50 {:>8} p99 {:>8} max {:>8} ns",
            k, d.p50, d.p99, d.max
        );
    }
    o
}

/// `armctl list`, from the daemon or from the scenario: one unindented line
/// per law (scripts/bench.sh greps them), its parameters indented below.
pub fn list(l: &api::List) -> String {
    let mut o = String::new();
    for law in &l.laws {
        let _ = writeln!(o, "{:<20} {}", law.name, law.summary);
        for (k, p) in &law.params {
            let v = p.value.as_deref().unwrap_or_default();
            let _ = writeln!(o, "    {k:<18} = {v:<14} {}", p.doc);
        }
    }
    let _ = writeln!(
        o,
        "\nshared by every law: gains.kp = {:?}, gains.kv = {:?}",
        l.gains.kp, l.gains.kv
    );
    o
}

/// "state: 12 bridged (0 past the grace), 0 latched, longest 4.1 ms": the
/// longest gap after the latched count, since a gap that latched is not a
/// bridged one ("0 past the grace, longest 1005 ms" read as a contradiction).
pub fn gaps(what: &str, g: &api::Gaps) -> String {
    format!(
        "{what}: {} bridged ({} past the grace), {} latched, longest {:.1} ms",
        g.bridged,
        g.over_grace,
        g.latched,
        g.max_ns as f64 * 1e-6
    )
}

/// `armctl stats` and each update of `armctl monitor`.
pub fn stats(s: &api::StatsSnapshot) -> String {
    let mut o = String::new();
    let _ = writeln!(
        o,
        "law {}   tick {}   t = {:.2} s   swaps {}   deadline misses {}   safe state {}",
        s.controller,
        s.tick,
        s.t,
        s.swaps,
        s.deadline_misses,
        SafeState::describe(s.safe_state)
    );
    if s.rejected_messages > 0 || s.publish_failures > 0 {
        let _ = writeln!(
            o,
            "rejected input messages {}   samples not published {}",
            s.rejected_messages, s.publish_failures
        );
    }
    if s.dropped_records > 0 {
        let _ = writeln!(
            o,
            "DROPPED RECORDS {}: ticks the daemon's reporter never got (statistics and series miss them)",
            s.dropped_records
        );
    }
    let _ = writeln!(
        o,
        "input gaps over the run: {}   {}",
        gaps("state", &s.state_gaps),
        gaps("setpoint", &s.setpoint_gaps)
    );
    let _ = writeln!(
        o,
        "e1 = {:+.3e} rad (max {:.3e})   e2 = {:+.3e} rad (max {:.3e})   over the last second",
        s.e[0], s.max_abs_e[0], s.e[1], s.max_abs_e[1]
    );
    let _ = writeln!(
        o,
        "{:<16} {:>8} {:>10} {:>10} {:>10} {:>10}   (µs, last second)",
        "", "n", "p50", "p99", "p99.9", "max"
    );
    let w = &s.last_second;
    for (name, d) in [
        ("wake lateness", w.wake_lateness_ns),
        ("period", w.period_ns),
        ("compute", w.compute_ns),
        ("state age", w.state_age_ns),
        ("tick work", w.tick_work_ns),
    ] {
        let us = |x: u64| format!("{:.2}", x as f64 / 1e3);
        let _ = writeln!(
            o,
            "{:<16} {:>8} {:>10} {:>10} {:>10} {:>10}",
            name,
            d.count,
            us(d.p50),
            us(d.p99),
            us(d.p999),
            us(d.max)
        );
    }
    o
}

/// A summary's gap counts (`state_gaps`, the plant's `command_gaps`), if present.
fn summary_gaps(what: &str, v: Option<&Value>) -> String {
    match v.and_then(|g| serde_json::from_value::<api::Gaps>(g.clone()).ok()) {
        Some(g) => gaps(what, &g),
        None => format!("{what}: -"),
    }
}

/// A summary value as text: strings without their quotes, absent as `-`.
fn field(s: &Value, k: &str) -> String {
    match s.get(k) {
        None | Some(Value::Null) => "-".into(),
        Some(Value::String(t)) => t.clone(),
        Some(v) => v.to_string(),
    }
}

fn us(v: &Value, key: &str, q: &str) -> String {
    v.get(key)
        .and_then(|d| d.get(q))
        .and_then(Value::as_f64)
        .map(|x| format!("{:.1}", x / 1e3))
        .unwrap_or("-".into())
}

/// `armctl summary`: the merged run summary for a person.
pub fn summary(s: &Value) -> String {
    let mut o = String::new();
    let f = |k: &str| field(s, k);
    let _ = writeln!(o, "== run summary ==");
    let _ = writeln!(
        o,
        "controller {}  mode {}  rate {} Hz  {} ticks ({} s simulated)  exit: {}",
        f("controller"),
        f("mode"),
        f("rate_hz"),
        f("ticks"),
        // ticks × period in f64 prints as 115.81400000000001: the run's
        // resolution is one tick, so three decimals at 1 kHz (ms) say it all
        s.get("duration_s")
            .and_then(Value::as_f64)
            .map_or_else(|| f("duration_s"), |d| format!("{d:.3}")),
        f("exit")
    );
    let g = |k: &str| s.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
    let _ = writeln!(
        o,
        "I1 = {:.3e}   I2 = {:.3e}   (eqs 45-46)",
        g("i1"),
        g("i2")
    );
    if s.get("mode").and_then(Value::as_str) == Some("lockstep") && g("loop_wall_s") > 0.0 {
        let _ = writeln!(
            o,
            "lockstep throughput: {:.1} simulated s per wall s",
            g("duration_s") / g("loop_wall_s")
        );
    }
    let _ = writeln!(
        o,
        "max|e1| = {:.3e} rad   max|e2| = {:.3e} rad",
        g("max_abs_e1"),
        g("max_abs_e2")
    );
    let _ = writeln!(
        o,
        "deadline misses {}   missing setpoints {}   stale states {}   rejected messages {}   dropped records {}",
        f("deadline_misses"),
        f("missing_setpoints"),
        f("stale_states"),
        f("rejected_messages"),
        f("dropped_records")
    );
    // An external law another law had to stand in for says so.
    let stood_in = s.get("stand_in_ticks").and_then(Value::as_u64).unwrap_or(0);
    if stood_in > 0 {
        let _ = writeln!(
            o,
            "STOOD IN for {stood_in} ticks the external law did not answer in time \
             (the law a swap replaced until the first answer, else the fallback; overruns {})",
            f("overruns")
        );
    }
    if let Some(a) = s
        .get("outputs_failed")
        .and_then(Value::as_array)
        .filter(|a| !a.is_empty())
    {
        let _ = writeln!(o, "OUTPUT LOST: {}", Value::Array(a.clone()));
    }
    let _ = writeln!(
        o,
        "{:<18} {:>9} {:>9} {:>9} {:>9}   (µs)",
        "", "p50", "p99", "p99.9", "max"
    );
    for k in [
        "wake_lateness_ns",
        "period_ns",
        "compute_ns",
        "state_age_ns",
        "e2e_ns",
        "tick_work_ns",
        "swap_tick_work_ns",
    ] {
        if s.get(k).is_some_and(|v| !v.is_null()) {
            let _ = writeln!(
                o,
                "{:<18} {:>9} {:>9} {:>9} {:>9}",
                k.trim_end_matches("_ns"),
                us(s, k, "p50"),
                us(s, k, "p99"),
                us(s, k, "p999"),
                us(s, k, "max")
            );
        }
    }
    if let Some(sw) = s.get("swaps").and_then(|v| {
        serde_json::from_value::<Vec<api::SwapRecord>>(v.clone())
            .ok()
            .filter(|a| !a.is_empty())
    }) {
        let step = sw.iter().flat_map(|w| w.torque_step).fold(0.0, f64::max);
        let _ = writeln!(
            o,
            "swaps: {} (largest torque step {:.3} N m)",
            sw.len(),
            step
        );
    }
    if let Some(ss) = s.get("safe_state").and_then(Value::as_str) {
        let _ = writeln!(o, "safe state at the end: hold ({ss})");
    }
    if let Some(a) = s
        .get("alarms")
        .and_then(Value::as_array)
        .filter(|a| !a.is_empty())
    {
        let _ = writeln!(o, "alarms: {}", Value::Array(a.clone()));
    }
    let _ = writeln!(
        o,
        "allocations on the control loop: {} ours, {} inside iceoryx2 publish",
        f("loop_allocations"),
        f("ipc_publish_allocations")
    );
    let _ = writeln!(
        o,
        "input gaps (README, \"Watchdogs\"): {}   {}",
        summary_gaps("state", s.get("state_gaps")),
        summary_gaps("setpoint", s.get("setpoint_gaps"))
    );
    if let Some(p) = s.get("plant") {
        let _ = writeln!(
            o,
            "plant: {} steps, {} late commands, {} zero-torque steps, {}",
            field(p, "steps"),
            field(p, "late_commands"),
            field(p, "zero_torque_steps"),
            summary_gaps("command", p.get("command_gaps"))
        );
        if let Some(ss) = p.get("safe_state").and_then(Value::as_str) {
            let _ = writeln!(o, "plant safe state at the end: {ss}");
        }
        // a failed integration (issue 31): what failed, where, and how it ended
        if let Some(f) = p.get("plant_fault").filter(|f| !f.is_null()) {
            let _ = writeln!(
                o,
                "PLANT FAULT at step {}: {}; the plant kept its last finite state (q = {}) and stopped; exit: {}",
                field(f, "tick"),
                field(f, "detail"),
                field(f, "q"),
                field(p, "exit")
            );
        }
        // the world's changes (issue 11): one line each, only when there were any
        for e in p
            .get("plant_events")
            .and_then(Value::as_array)
            .into_iter()
            .flatten()
        {
            let change: Vec<String> = e
                .get("change")
                .and_then(Value::as_object)
                .into_iter()
                .flatten()
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            let _ = writeln!(
                o,
                "plant event: tick {} (t = {} s) {} ({})",
                field(e, "tick"),
                field(e, "t"),
                change.join(" "),
                e.get("source").and_then(Value::as_str).unwrap_or("?")
            );
        }
    }
    o
}

#[cfg(test)]
mod tests {
    use super::*;
    use ipc_types::{LoopStats, SafeCause};

    /// A `status` reply as the daemon before the typed API wrote it
    /// (serde_json::json!, keys sorted): armctl must still read it.
    const OLD_STATUS: &str = r#"{"alarm":null,"alarms":[],"controller":"ct-nominal","deadline_misses":2,"dropped_records":0,"e":[1e-4,-2e-4],"loop":{"compute_ns":{"count":10,"max":9000,"p50":3000,"p99":8000,"p999":9000},"period_ns":{"count":9,"max":1,"p50":1,"p99":1,"p999":1},"state_age_ns":{"count":10,"max":1,"p50":1,"p99":1,"p999":1},"swap_tick_work_ns":{"count":0,"max":0,"p50":0,"p99":0,"p999":0},"tick_work_ns":{"count":10,"max":1,"p50":1,"p99":1,"p999":1},"wake_lateness_ns":{"count":10,"max":1,"p50":1,"p99":1,"p999":1}},"publish_failures":0,"rejected_messages":0,"rejected_requests":1,"rejected_requests_by_cause":{"unknown_kind":1},"safe_state":"stale_state","setpoint_gaps":{"bridged":0,"bridged_checks":0,"latched":0,"max_ns":0,"over_grace":0},"since_last_swap_s":null,"state_gaps":{"bridged":3,"bridged_checks":7,"latched":1,"max_ns":251000000,"over_grace":1},"swap_pending":false,"swaps":[],"t":0.01,"takeovers":[],"tick":10}"#;

    #[test]
    fn status_shows_the_safe_state_by_name_and_strings_without_json_quotes() {
        let s: api::Status = serde_json::from_str(OLD_STATUS).unwrap();
        let t = status(&s);
        assert!(t.contains("controller   ct-nominal\n"), "{t}");
        assert!(t.contains("safe_state   hold (stale_state)\n"), "{t}");
        assert!(t.contains("since swap   no swap yet\n"), "{t}");
        assert!(
            t.contains(
                "state gaps   state: 3 bridged (1 past the grace), 1 latched, longest 251.0 ms"
            ),
            "{t}"
        );
        assert!(
            t.contains("compute_ns         p50     3000 p99     8000 max     9000 ns"),
            "{t}"
        );
        assert!(!t.contains('"'), "{t}");
        let running = api::Status {
            safe_state: None,
            ..s
        };
        assert!(status(&running).contains("safe_state   none\n"));
    }

    #[test]
    fn stats_and_monitor_name_the_safe_state_instead_of_its_code() {
        let ls = LoopStats {
            safe_state: SafeCause::NonFiniteInput as u32,
            ..Default::default()
        };
        let t = stats(&api::StatsSnapshot::from(&ls));
        let first = t.lines().next().unwrap();
        assert!(
            first.ends_with("safe state hold (non_finite_input)"),
            "{first}"
        );
        let t = stats(&api::StatsSnapshot::from(&LoopStats::default()));
        assert!(
            t.lines().next().unwrap().ends_with("safe state none"),
            "{t}"
        );
        assert!(!t.contains("DROPPED"), "{t}");
        let t = stats(&api::StatsSnapshot::from(&LoopStats {
            dropped_records: 5,
            ..Default::default()
        }));
        assert!(t.contains("DROPPED RECORDS 5"), "{t}");
    }

    #[test]
    fn the_law_lines_of_list_are_the_only_unindented_ones_that_bench_sh_greps() {
        let cfg = scenario::ScenarioConfig::load(None).unwrap();
        let t = list(&crate::local_list(&cfg));
        let laws: Vec<&str> = t
            .lines()
            .filter(|l| l.starts_with(|c: char| c.is_ascii_lowercase()))
            .filter(|l| !l.starts_with("shared "))
            .map(|l| l.split_whitespace().next().unwrap())
            .collect();
        let names: Vec<&str> = control_laws::REGISTRY.iter().map(|l| l.name).collect();
        assert_eq!(laws, names);
        assert!(t.contains("\n    "), "no parameter lines: {t}");
        assert!(t.contains("shared by every law: gains.kp = ["), "{t}");
    }

    #[test]
    fn the_summary_reads_gaps_swaps_and_the_safe_state_typed_and_prints_no_json_quotes() {
        let s: Value = serde_json::from_str(
            r#"{"controller":"pd","mode":"lockstep","exit":"completed","safe_state":"tracking_error",
                "swaps":[{"tick":5,"from":"pd","to":"ct-exact","torque_step":[0.25,1.5]}],
                "state_gaps":{"bridged":2,"over_grace":0,"bridged_checks":4,"max_ns":3000000,"latched":0},
                "plant":{"steps":10,"command_gaps":{"bridged":1,"over_grace":1,"bridged_checks":1,"max_ns":1,"latched":0}}}"#,
        )
        .unwrap();
        let t = summary(&s);
        assert!(t.contains("controller pd  mode lockstep"), "{t}");
        assert!(t.contains("exit: completed"), "{t}");
        assert!(
            t.contains("swaps: 1 (largest torque step 1.500 N m)"),
            "{t}"
        );
        assert!(
            t.contains("safe state at the end: hold (tracking_error)"),
            "{t}"
        );
        assert!(
            t.contains("state: 2 bridged (0 past the grace), 0 latched, longest 3.0 ms"),
            "{t}"
        );
        assert!(t.contains("setpoint: -"), "{t}");
        assert!(t.contains("plant: 10 steps, - late commands"), "{t}");
        assert!(t.contains("command: 1 bridged"), "{t}");
    }
}
