//! Short lockstep runs started one after another must all complete: in
//! lockstep nothing resends a lost or rejected torque, so any race in the
//! start-up handshake or the plant's command checks shows as a hang (then the
//! peer timeout) or a named error. `scripts/lockstep-starts.sh` runs 300 of
//! these beside a CPU hog; this is the short version CI runs.

use std::time::Duration;

use system_tests::*;

#[test]
fn twenty_short_lockstep_starts_in_a_row_all_complete() {
    let cfg = scenario::ScenarioConfig::load(None).unwrap();
    let duration = 0.05;
    let want = (duration * cfg.timing.rate_hz).round() as u64;
    for i in 0..20 {
        let mut sys = Run::new(&format!("lss{i}"), "lockstep", duration, "ct-nominal").start();
        // generous: a run takes a fraction of a second; the peer timeout is 10 s
        sys.finish(Duration::from_secs(60));
        let s = sys.controller_summary();
        assert_eq!(s["exit"], "completed", "start {i}: {s}");
        assert_eq!(s["ticks"].as_u64(), Some(want), "start {i}: {s}");
        let p = sys.json("plant.json");
        assert_eq!(p["exit"], "completed", "start {i}: {p}");
        assert_eq!(p["steps"].as_u64(), Some(want), "start {i}: {p}");
    }
}
