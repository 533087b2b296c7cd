//! The core tested in-process with fake laws and a fake clock, the way
//! ros2_control tests its controller manager: every safety transition and
//! every fallback path, each in microseconds.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use arm_model::PlantState;
use nalgebra::Vector2;
use trajectory::Setpoint;

use super::*;
use crate::testutil::ctx;

const MS: u64 = 1_000_000;

/// A clock the test (or a slow law) moves by hand.
#[derive(Clone, Default)]
struct FakeClock(Arc<AtomicU64>);

impl FakeClock {
    fn advance(&self, ns: u64) {
        self.0.fetch_add(ns, Ordering::SeqCst);
    }
}
impl Clock for FakeClock {
    fn now_ns(&self) -> u64 {
        self.0.load(Ordering::SeqCst)
    }
}

#[derive(Clone, Copy, PartialEq)]
enum Mode {
    Ok,
    Err(LawError),
    Panic,
    Nan,
}

/// A law that answers `tau`, or fails as told from update `fail_from` on; it
/// may take `cost_ns` of the fake clock per update, and records its last input.
struct Fake {
    name: &'static str,
    tau: Vector2<f64>,
    mode: Mode,
    fail_from: u64,
    cost_ns: u64,
    clock: FakeClock,
    updates: Arc<AtomicU64>,
    activations: Arc<AtomicU64>,
    last_input: Arc<Mutex<Option<ControlInput>>>,
    learned: Vec<f64>,
}

impl Fake {
    fn new(name: &'static str, tau: [f64; 2]) -> Self {
        Self {
            name,
            tau: Vector2::from(tau),
            mode: Mode::Ok,
            fail_from: 0,
            cost_ns: 0,
            clock: FakeClock::default(),
            updates: Arc::default(),
            activations: Arc::default(),
            last_input: Arc::default(),
            learned: Vec::new(),
        }
    }
    fn failing(mut self, mode: Mode, from: u64) -> Self {
        self.mode = mode;
        self.fail_from = from;
        self
    }
    fn costing(mut self, clock: &FakeClock, ns: u64) -> Self {
        self.clock = clock.clone();
        self.cost_ns = ns;
        self
    }
    fn learned(mut self, v: &[f64]) -> Self {
        self.learned = v.to_vec();
        self
    }
}

impl Controller for Fake {
    fn name(&self) -> &'static str {
        self.name
    }
    fn activate(&mut self, _: &ControlInput) {
        self.activations.fetch_add(1, Ordering::SeqCst);
    }
    fn update(&mut self, input: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let n = self.updates.fetch_add(1, Ordering::SeqCst);
        *self.last_input.lock().unwrap() = Some(*input);
        self.clock.advance(self.cost_ns);
        if n >= self.fail_from {
            match self.mode {
                Mode::Ok => {}
                Mode::Err(e) => return Err(e),
                Mode::Panic => panic!("fake law panics"),
                Mode::Nan => return Ok(Vector2::new(f64::NAN, 0.0)),
            }
        }
        Ok(self.tau)
    }
    fn write_state(&self, out: &mut [f64]) -> usize {
        crate::state_io::write_all(out, &self.learned)
    }
    fn read_state(&mut self, v: &[f64]) -> Result<(), LawError> {
        crate::state_io::read_all(v, &mut self.learned)
    }
}

fn cfg() -> CoreConfig {
    CoreConfig {
        safety: SafetyCfg::default(),
        ctx: ctx(),
        period_ns: MS,
        residual_from: 0,
        qdd: crate::control_core::QddSource::Measured,
    }
}

type Core = ControlCore<'static, FakeClock>;

fn core_with(cfg: &CoreConfig, law: Fake, fallback: Option<Fake>) -> (Core, FakeClock) {
    let clock = FakeClock::default();
    let fb = fallback.map(|f| Box::new(f) as LawBox<'static>);
    (
        ControlCore::new(cfg, Box::new(law), fb, clock.clone()),
        clock,
    )
}

fn core(law: Fake, fallback: Option<Fake>) -> (Core, FakeClock) {
    core_with(&cfg(), law, fallback)
}

fn state(seq: u64, q: [f64; 2]) -> StateSample {
    StateSample {
        seq,
        epoch: 1,
        t: seq as f64 * 1e-3,
        stamp_ns: seq * MS,
        state: PlantState {
            q: Vector2::from(q),
            qd: Vector2::zeros(),
            qdd: Vector2::zeros(),
        },
    }
}

fn setpoint(tick: u64, q: [f64; 2]) -> SetpointSample {
    SetpointSample {
        tick,
        t: tick as f64 * 1e-3,
        sp: Setpoint {
            q: Vector2::from(q),
            qd: Vector2::zeros(),
            qdd: Vector2::zeros(),
        },
    }
}

/// A healthy tick `k`: fresh state and setpoint, both at rest at q = 0.1, on time.
fn good_tick(c: &mut Core, k: u64) -> TickOutput {
    c.offer_state(state(k, [0.1, 0.1]), false);
    c.offer_setpoint(setpoint(k, [0.1, 0.1]));
    c.tick(k, k * MS, k * MS).expect("a tick")
}

/// Takes every waiting event.
fn events(c: &mut Core) -> Vec<Event<'static>> {
    let mut v = Vec::new();
    c.drain_events(|e| {
        v.push(e);
        Ok(())
    });
    v
}

fn safe_states(ev: &[Event<'_>]) -> Vec<SafeCause> {
    ev.iter()
        .filter_map(|e| match e {
            Event::SafeState { cause, .. } => Some(*cause),
            _ => None,
        })
        .collect()
}

/// Ticks k in `ticks` on time with the state stream silent after `last_state`
/// (its state stays the newest) and the setpoints flowing.
fn silent_state_ticks(c: &mut Core, ticks: std::ops::Range<u64>) -> Vec<TickOutput> {
    ticks
        .map(|k| {
            c.offer_setpoint(setpoint(k, [0.1, 0.1]));
            c.tick(k, k * MS, k * MS).expect("a tick")
        })
        .collect()
}

// ---- start-up ---------------------------------------------------------------

#[test]
fn nothing_is_commanded_before_the_first_state() {
    let (mut c, _) = core(Fake::new("a", [1.0, 1.0]), None);
    c.offer_setpoint(setpoint(0, [0.0, 0.0]));
    assert!(c.tick(0, 0, 0).is_none());
}

#[test]
fn nothing_is_commanded_before_the_first_setpoint() {
    let (mut c, _) = core(Fake::new("a", [1.0, 1.0]), None);
    c.offer_state(state(0, [0.0, 0.0]), false);
    assert!(c.tick(0, 0, 0).is_none());
}

#[test]
fn the_law_is_activated_once_from_the_first_input() {
    let law = Fake::new("a", [1.0, 2.0]);
    let act = law.activations.clone();
    let (mut c, _) = core(law, None);
    for k in 0..5 {
        let out = good_tick(&mut c, k);
        assert_eq!(out.tau, Vector2::new(1.0, 2.0));
        assert_eq!(out.law, "a");
    }
    assert_eq!(act.load(Ordering::SeqCst), 1);
}

#[test]
fn every_torque_passes_the_limiter() {
    let (mut c, _) = core(Fake::new("a", [1e9, -1e9]), None);
    let mut last = Vector2::zeros();
    for k in 0..2000 {
        last = good_tick(&mut c, k).tau;
    }
    assert_eq!(last, Vector2::new(400.0, -150.0), "saturated at tau_max");
    // and the slew limit shaped the first step: 2e5 N·m/s over 1 ms
    let (mut c, _) = core(Fake::new("a", [1e9, 0.0]), None);
    let first = good_tick(&mut c, 0).tau;
    let second = good_tick(&mut c, 1).tau;
    assert!(
        (second[0] - first[0]).abs() <= 200.0 + 1e-9,
        "{first} -> {second}"
    );
}

#[test]
fn the_metrics_record_every_tick() {
    let (mut c, _) = core(Fake::new("a", [3.0, 4.0]), None);
    for k in 0..10 {
        c.offer_state(state(k, [0.0, 0.0]), false);
        c.offer_setpoint(setpoint(k, [0.1, -0.2]));
        c.tick(k, k * MS, k * MS).unwrap();
    }
    let m = c.metrics();
    assert_eq!(m.ticks(), 10);
    assert!((m.i()[0] - 0.01).abs() < 1e-12 && (m.i()[1] - 0.04).abs() < 1e-12);
}

#[test]
fn tick_torque_leaves_the_metrics_to_finish_tick_and_gives_the_same_torques_as_tick() {
    let run = |split: bool| {
        let (mut c, _) = core(Fake::new("a", [3.0, 4.0]), None);
        let mut taus = Vec::new();
        for k in 0..10 {
            c.offer_state(state(k, [0.0, 0.0]), false);
            c.offer_setpoint(setpoint(k, [0.1, -0.2]));
            if split {
                taus.push(c.tick_torque(k, k * MS, k * MS).unwrap().tau);
                // the torque is out before this tick counts in the metrics
                assert_eq!(
                    c.metrics().ticks(),
                    k,
                    "tick {k} recorded before finish_tick"
                );
                if k % 2 == 0 {
                    c.finish_tick();
                    assert_eq!(c.metrics().ticks(), k + 1);
                }
            } else {
                taus.push(c.tick(k, k * MS, k * MS).unwrap().tau);
            }
        }
        // an unfinished tick is finished by the next one, or here
        c.finish_tick();
        c.finish_tick();
        (taus, *c.metrics())
    };
    assert_eq!(run(true), run(false));
}

// ---- the input streams --------------------------------------------------------

#[test]
fn a_state_not_newer_is_refused_and_an_epoch_change_is_not() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    assert_eq!(c.offer_state(state(5, [0.0, 0.0]), false), Offer::Accepted);
    assert_eq!(c.offer_state(state(5, [0.0, 0.0]), false), Offer::NotNewer);
    assert_eq!(c.offer_state(state(4, [0.0, 0.0]), false), Offer::NotNewer);
    let mut restarted = state(0, [0.0, 0.0]);
    restarted.epoch = 2;
    assert_eq!(c.offer_state(restarted, false), Offer::Accepted);
    // a publisher that took the stream over starts its own numbering
    assert_eq!(c.offer_state(state(0, [0.0, 0.0]), true), Offer::Accepted);
}

#[test]
fn a_non_finite_setpoint_is_refused() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    let mut sp = setpoint(0, [0.0, 0.0]);
    sp.sp.qd[1] = f64::INFINITY;
    assert_eq!(c.offer_setpoint(sp), SetpointOffer::NonFinite);
    assert!(!c.has_setpoint(0));
}

#[test]
fn a_setpoint_not_newer_than_the_streams_newest_is_refused_until_a_new_stream() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    assert_eq!(
        c.offer_setpoint(setpoint(5, [0.1, 0.0])),
        SetpointOffer::Accepted
    );
    assert_eq!(
        c.offer_setpoint(setpoint(6, [0.2, 0.0])),
        SetpointOffer::Accepted
    );
    // a duplicate: dropped
    assert_eq!(
        c.offer_setpoint(setpoint(6, [9.0, 0.0])),
        SetpointOffer::NotNewer
    );
    // a tick one ring ahead takes 6's slot; the old tick 6 arriving late
    // again must not take it back from the tick to come
    let ahead = 6 + SETPOINT_SLOTS as u64;
    assert_eq!(
        c.offer_setpoint(setpoint(ahead, [0.3, 0.0])),
        SetpointOffer::Accepted
    );
    assert_eq!(
        c.offer_setpoint(setpoint(6, [9.0, 0.0])),
        SetpointOffer::NotNewer
    );
    assert!(c.has_setpoint(ahead) && !c.has_setpoint(6));
    // a new publisher numbers its own stream
    c.new_setpoint_stream();
    assert_eq!(
        c.offer_setpoint(setpoint(7, [0.4, 0.0])),
        SetpointOffer::Accepted
    );
}

#[test]
fn a_stale_state_within_grace_is_bridged_and_counted() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    let outs = silent_state_ticks(&mut c, 1..10);
    assert!(outs
        .iter()
        .all(|o| o.flags.state_bridged && !o.flags.over_grace));
    assert!(outs.iter().all(|o| o.safe_state.is_none()));
    assert_eq!(c.counters().stale_states, 9);
    good_tick(&mut c, 10);
    assert_eq!(c.state_gaps().bridged, 1, "the gap is counted when it ends");
}

#[test]
fn a_stale_state_past_grace_is_flagged() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    let outs = silent_state_ticks(&mut c, 1..30);
    assert!(
        !outs[18].flags.over_grace,
        "19 ms is within the 20 ms grace"
    );
    assert!(outs[20].flags.over_grace, "21 ms is past it");
    assert!(outs.iter().all(|o| o.safe_state.is_none()));
}

#[test]
fn a_stale_state_past_the_latch_holds() {
    let (mut c, _) = core(Fake::new("a", [5.0, 5.0]), None);
    good_tick(&mut c, 0);
    let outs = silent_state_ticks(&mut c, 1..300);
    let first = outs.iter().position(|o| o.safe_state.is_some()).unwrap();
    assert_eq!(outs[first].tick, 250, "latched at 250 ms");
    assert_eq!(outs[first].safe_state, Some(SafeCause::StaleState));
    assert_ne!(
        outs[first].tau,
        Vector2::new(5.0, 5.0),
        "the hold commands, not the law"
    );
    assert_eq!(safe_states(&events(&mut c)), [SafeCause::StaleState]);
}

#[test]
fn the_checkers_own_stall_does_not_latch() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    // one tick 300 ms late (woken long after its deadline), then two on time:
    // the gap is older than the latch but only two checks were on time
    c.offer_setpoint(setpoint(1, [0.1, 0.1]));
    let late = c.tick(1, 300 * MS, MS).unwrap();
    assert!(late.safe_state.is_none());
    for k in 301..303 {
        c.offer_setpoint(setpoint(k, [0.1, 0.1]));
        assert!(c.tick(k, k * MS, k * MS).unwrap().safe_state.is_none());
    }
    c.offer_setpoint(setpoint(303, [0.1, 0.1]));
    let third = c.tick(303, 303 * MS, 303 * MS).unwrap();
    assert_eq!(
        third.safe_state,
        Some(SafeCause::StaleState),
        "third on-time check"
    );
}

#[test]
fn a_missing_setpoint_holds_the_last_one() {
    let law = Fake::new("a", [0.0, 0.0]);
    let seen = law.last_input.clone();
    let (mut c, _) = core(law, None);
    c.offer_state(state(0, [0.0, 0.0]), false);
    c.offer_setpoint(setpoint(0, [0.3, 0.4]));
    c.tick(0, 0, 0).unwrap();
    c.offer_state(state(1, [0.0, 0.0]), false);
    let out = c.tick(1, MS, MS).unwrap();
    assert!(out.flags.setpoint_bridged);
    assert_eq!(seen.lock().unwrap().unwrap().q_d, Vector2::new(0.3, 0.4));
    assert_eq!(c.counters().missing_setpoints, 1);
}

#[test]
fn missing_setpoints_past_the_latch_hold() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    let mut latched = None;
    for k in 1..300 {
        c.offer_state(state(k, [0.1, 0.1]), false);
        let out = c.tick(k, k * MS, k * MS).unwrap();
        if out.safe_state.is_some() {
            latched = Some((k, out.safe_state));
            break;
        }
    }
    assert_eq!(latched, Some((250, Some(SafeCause::SetpointTimeout))));
}

#[test]
fn persistent_non_finite_states_hold() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    let mut nan = state(1, [f64::NAN, 0.0]);
    for _ in 0..2 {
        assert_eq!(c.offer_state(nan, false), Offer::NonFinite);
        nan.seq += 1;
    }
    c.offer_setpoint(setpoint(1, [0.1, 0.1]));
    assert!(
        c.tick(1, MS, MS).unwrap().safe_state.is_none(),
        "two are tolerated"
    );
    c.offer_state(nan, false);
    c.offer_setpoint(setpoint(2, [0.1, 0.1]));
    let out = c.tick(2, 2 * MS, 2 * MS).unwrap();
    assert_eq!(out.safe_state, Some(SafeCause::NonFiniteInput));
}

#[test]
fn a_good_state_clears_the_non_finite_count() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    for k in 0..10 {
        c.offer_state(state(100 + k, [f64::NAN, 0.0]), false);
        c.offer_state(state(100 + k, [f64::NAN, 0.0]), false);
        let out = good_tick(&mut c, k);
        assert!(out.safe_state.is_none(), "tick {k}");
    }
}

#[test]
fn a_joint_beyond_its_position_limit_holds() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    c.offer_state(state(0, [3.3, 0.0]), false);
    c.offer_setpoint(setpoint(0, [3.3, 0.0]));
    let out = c.tick(0, 0, 0).unwrap();
    assert_eq!(out.safe_state, Some(SafeCause::JointLimit));
}

#[test]
fn a_joint_beyond_its_velocity_limit_holds() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    let mut s = state(0, [0.0, 0.0]);
    s.state.qd[1] = -10.5;
    c.offer_state(s, false);
    c.offer_setpoint(setpoint(0, [0.0, 0.0]));
    assert_eq!(
        c.tick(0, 0, 0).unwrap().safe_state,
        Some(SafeCause::JointLimit)
    );
}

#[test]
fn a_tracking_error_beyond_tolerance_holds_at_the_measured_position() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    c.offer_state(state(0, [0.2, -0.3]), false);
    c.offer_setpoint(setpoint(0, [1.3, -0.3]));
    let out = c.tick(0, 0, 0).unwrap();
    assert_eq!(out.safe_state, Some(SafeCause::TrackingError));
    assert_eq!(c.guard().hold.target, Vector2::new(0.2, -0.3));
}

#[test]
fn a_safe_state_is_reported_once() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    for k in 0..5 {
        c.offer_state(state(k, [0.0, 0.0]), false);
        c.offer_setpoint(setpoint(k, [2.0, 0.0]));
        c.tick(k, k * MS, k * MS).unwrap();
    }
    assert_eq!(safe_states(&events(&mut c)), [SafeCause::TrackingError]);
}

// ---- law failures and the fallback --------------------------------------------

fn fault_of(ev: &[Event<'_>]) -> Option<(u64, LawFault, &'static str)> {
    ev.iter().find_map(|e| match e {
        Event::Faulted {
            tick,
            fault,
            fallback,
            ..
        } => Some((*tick, *fault, *fallback)),
        _ => None,
    })
}

#[test]
fn a_law_error_hands_over_to_the_fallback_within_the_tick() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Err(LawError::SingularInertia), 3);
    let (mut c, _) = core(law, Some(Fake::new("fb", [7.0, 7.0])));
    for k in 0..3 {
        assert_eq!(good_tick(&mut c, k).law, "a");
    }
    let out = good_tick(&mut c, 3);
    assert_eq!((out.law, out.tau), ("fb", Vector2::new(7.0, 7.0)));
    assert!(out.safe_state.is_none());
    let ev = events(&mut c);
    assert_eq!(
        fault_of(&ev),
        Some((3, LawFault::Failed(LawError::SingularInertia), "fb"))
    );
    // the failed law itself comes back, to be freed off the control thread
    assert!(ev
        .iter()
        .any(|e| matches!(e, Event::Faulted { law, .. } if law.name() == "a")));
}

#[test]
fn a_panicking_law_hands_over_to_the_fallback() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Panic, 0);
    let (mut c, _) = core(law, Some(Fake::new("fb", [7.0, 7.0])));
    let hook = std::panic::take_hook();
    std::panic::set_hook(Box::new(|_| {}));
    let out = good_tick(&mut c, 0);
    std::panic::set_hook(hook);
    assert_eq!(out.law, "fb");
    assert_eq!(
        fault_of(&events(&mut c)).map(|f| f.1),
        Some(LawFault::Panicked)
    );
}

#[test]
fn a_non_finite_torque_hands_over_to_the_fallback() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Nan, 0);
    let (mut c, _) = core(law, Some(Fake::new("fb", [7.0, 7.0])));
    let out = good_tick(&mut c, 0);
    assert_eq!(out.tau, Vector2::new(7.0, 7.0));
    assert_eq!(
        fault_of(&events(&mut c)).map(|f| f.1),
        Some(LawFault::Failed(LawError::NonFinite))
    );
}

#[test]
fn repeated_overruns_hand_over_to_the_fallback() {
    let clock = FakeClock::default();
    let cost = 400_000; // 400 µs against a 300 µs budget
    let law = Fake::new("slow", [1.0, 1.0]).costing(&clock, cost);
    let c_cfg = cfg();
    let mut c: Core = ControlCore::new(
        &c_cfg,
        Box::new(law),
        Some(Box::new(Fake::new("fb", [7.0, 7.0]))),
        clock.clone(),
    );
    for k in 0..9 {
        assert_eq!(good_tick(&mut c, k).law, "slow", "tick {k}");
    }
    assert_eq!(good_tick(&mut c, 9).law, "fb", "the tenth overrun in a row");
    assert_eq!(c.counters().overruns, 10);
    assert_eq!(
        fault_of(&events(&mut c)).map(|f| f.1),
        Some(LawFault::Overran)
    );
}

#[test]
fn an_update_within_budget_restarts_the_overrun_count() {
    let clock = FakeClock::default();
    let slow = Fake::new("slow", [1.0, 1.0]).costing(&clock, 400_000);
    let c_cfg = cfg();
    let mut c: Core = ControlCore::new(
        &c_cfg,
        Box::new(slow),
        Some(Box::new(Fake::new("fb", [7.0, 7.0]))),
        clock.clone(),
    );
    for k in 0..9 {
        good_tick(&mut c, k);
    }
    assert_eq!(c.guard().overruns, 9);
    // a swap to a fast law: its first update is within budget
    c.submit(Command::Swap(Box::new(SwapCmd {
        id: 1,
        law: Box::new(Fake::new("fast", [2.0, 2.0])),
        at_tick: None,
        transfer: false,
        blend_ticks: 0,
        buf: state_buf(),
    })))
    .ok()
    .unwrap();
    events(&mut c);
    for k in 9..30 {
        assert_eq!(good_tick(&mut c, k).law, "fast");
    }
    assert_eq!(c.guard().overruns, 0);
}

#[test]
fn with_no_fallback_a_failing_law_holds() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Err(LawError::Diverged), 0);
    let (mut c, _) = core(law, None);
    let out = good_tick(&mut c, 0);
    assert_eq!(out.safe_state, Some(SafeCause::LawFault));
    let ev = events(&mut c);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::FaultNoFallback {
            fault: LawFault::Failed(LawError::Diverged),
            ..
        }
    )));
    assert_eq!(safe_states(&ev), [SafeCause::LawFault]);
    // and it stays held: the law is not asked again
    assert_eq!(good_tick(&mut c, 1).safe_state, Some(SafeCause::LawFault));
}

#[test]
fn a_fallback_that_fails_too_holds() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Err(LawError::Diverged), 0);
    let fb = Fake::new("fb", [1.0, 1.0]).failing(Mode::Nan, 0);
    let (mut c, _) = core(law, Some(fb));
    let out = good_tick(&mut c, 0);
    assert_eq!(out.safe_state, Some(SafeCause::LawFault));
    assert!(out.tau.iter().all(|x| x.is_finite()));
}

#[test]
fn the_fallback_is_used_once_until_a_new_one_arrives() {
    let law = Fake::new("a", [1.0, 1.0]).failing(Mode::Err(LawError::Diverged), 0);
    let fb = Fake::new("fb", [2.0, 2.0]).failing(Mode::Err(LawError::Diverged), 1);
    let (mut c, _) = core(law, Some(fb));
    assert_eq!(good_tick(&mut c, 0).law, "fb");
    events(&mut c);
    c.submit(Command::Fallback(Box::new(Fake::new("fb2", [3.0, 3.0]))))
        .ok()
        .unwrap();
    // the fallback fails on its second update: the new fallback takes over
    let out = good_tick(&mut c, 1);
    assert_eq!((out.law, out.tau), ("fb2", Vector2::new(3.0, 3.0)));
}

#[test]
fn a_new_fallback_sends_the_old_one_back() {
    let (mut c, _) = core(
        Fake::new("a", [0.0, 0.0]),
        Some(Fake::new("fb", [0.0, 0.0])),
    );
    c.submit(Command::Fallback(Box::new(Fake::new("fb2", [0.0, 0.0]))))
        .ok()
        .unwrap();
    good_tick(&mut c, 0);
    let ev = events(&mut c);
    assert!(ev
        .iter()
        .any(|e| matches!(e, Event::Dropped { law } if law.name() == "fb")));
}

// ---- reset ------------------------------------------------------------------

fn latch_tracking_error(c: &mut Core) {
    c.offer_state(state(0, [0.0, 0.0]), false);
    c.offer_setpoint(setpoint(0, [2.0, 0.0]));
    assert_eq!(
        c.tick(0, 0, 0).unwrap().safe_state,
        Some(SafeCause::TrackingError)
    );
    events(c);
}

fn reset_result(c: &mut Core) -> Result<Option<SafeCause>, SafeCause> {
    events(c)
        .into_iter()
        .find_map(|e| match e {
            Event::ResetDone { result, .. } => Some(result),
            _ => None,
        })
        .expect("a reset reply")
}

#[test]
fn a_reset_leaves_the_hold_and_reenters_from_the_held_position() {
    let law = Fake::new("a", [0.0, 0.0]);
    let seen = law.last_input.clone();
    let act = law.activations.clone();
    let (mut c, _) = core(law, None);
    latch_tracking_error(&mut c);
    c.submit(Command::Reset {
        id: 9,
        at_tick: None,
    })
    .ok()
    .unwrap();
    c.offer_state(state(1, [0.0, 0.0]), false);
    c.offer_setpoint(setpoint(1, [0.5, 0.0]));
    let out = c.tick(1, MS, MS).unwrap();
    assert!(out.safe_state.is_none());
    assert_eq!(reset_result(&mut c), Ok(Some(SafeCause::TrackingError)));
    let input = seen.lock().unwrap().unwrap();
    assert_eq!(
        input.q_d,
        Vector2::new(0.0, 0.0),
        "the setpoint starts at the hold's target"
    );
    assert_eq!(input.qd_d, Vector2::zeros());
    assert_eq!(act.load(Ordering::SeqCst), 2, "re-activated at the reset");
    // ... and fades onto the trajectory over REENTRY_S
    for k in 2..2100 {
        c.offer_state(state(k, [0.0, 0.0]), false);
        c.offer_setpoint(setpoint(k, [0.5, 0.0]));
        c.tick(k, k * MS, k * MS).unwrap();
    }
    assert_eq!(seen.lock().unwrap().unwrap().q_d, Vector2::new(0.5, 0.0));
}

/// A replayed `armctl reset` waits for the tick it was answered at in the
/// recording, and holds the command slot until then, as a scheduled swap does.
#[test]
fn a_scheduled_reset_takes_effect_at_its_tick_and_not_before() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    latch_tracking_error(&mut c);
    c.submit(Command::Reset {
        id: 3,
        at_tick: Some(5),
    })
    .ok()
    .unwrap();
    for k in 1..5 {
        c.offer_state(state(k, [0.0, 0.0]), false);
        c.offer_setpoint(setpoint(k, [0.0, 0.0]));
        assert!(c.tick(k, k * MS, k * MS).unwrap().safe_state.is_some());
        assert!(!c.accepts_command(), "tick {k}: the reset still waits");
        assert!(events(&mut c).is_empty(), "tick {k}");
    }
    c.offer_state(state(5, [0.0, 0.0]), false);
    c.offer_setpoint(setpoint(5, [0.0, 0.0]));
    assert!(c.tick(5, 5 * MS, 5 * MS).unwrap().safe_state.is_none());
    let done: Vec<_> = events(&mut c)
        .into_iter()
        .filter_map(|e| match e {
            Event::ResetDone { id, tick, result } => Some((id, tick, result)),
            _ => None,
        })
        .collect();
    assert_eq!(done, [(3, 5, Ok(Some(SafeCause::TrackingError)))]);
}

#[test]
fn a_reset_is_refused_while_the_state_is_still_stale() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    silent_state_ticks(&mut c, 1..260);
    assert_eq!(c.latched(), Some(SafeCause::StaleState));
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    silent_state_ticks(&mut c, 260..261);
    assert_eq!(reset_result(&mut c), Err(SafeCause::StaleState));
    assert_eq!(c.latched(), Some(SafeCause::StaleState));
}

#[test]
fn a_reset_is_refused_while_a_joint_is_out_of_limits() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    c.offer_state(state(0, [3.3, 0.0]), false);
    c.offer_setpoint(setpoint(0, [3.3, 0.0]));
    c.tick(0, 0, 0).unwrap();
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    c.offer_state(state(1, [3.3, 0.0]), false);
    c.offer_setpoint(setpoint(1, [3.3, 0.0]));
    c.tick(1, MS, MS).unwrap();
    assert_eq!(reset_result(&mut c), Err(SafeCause::JointLimit));
}

/// A state flagged by the plant as a failed integration holds on the tick
/// that uses it, with its own cause, before anything else it leads to; a
/// reset is refused while the states stay flagged and works once they do not
/// (a restarted plant).
#[test]
fn a_plant_fault_flag_holds_at_once_and_a_reset_waits_for_unflagged_states() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    assert!(good_tick(&mut c, 1).safe_state.is_none());
    c.offer_state(state(2, [0.0, 0.0]), false);
    c.plant_fault(true);
    c.offer_setpoint(setpoint(2, [0.0, 0.0]));
    let out = c.tick(2, 2 * MS, 2 * MS).unwrap();
    assert_eq!(out.safe_state, Some(SafeCause::PlantFault));
    assert_eq!(safe_states(&events(&mut c)), [SafeCause::PlantFault]);
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    good_tick(&mut c, 3);
    assert_eq!(reset_result(&mut c), Err(SafeCause::PlantFault));
    c.plant_fault(false);
    c.submit(Command::Reset {
        id: 2,
        at_tick: None,
    })
    .ok()
    .unwrap();
    good_tick(&mut c, 4);
    assert_eq!(reset_result(&mut c), Ok(Some(SafeCause::PlantFault)));
    assert_eq!(SafeCause::from_code(8), Some(SafeCause::PlantFault));
    assert_eq!(SafeCause::PlantFault.as_str(), "plant_fault");
}

#[test]
fn a_reset_without_a_safe_state_changes_nothing() {
    let law = Fake::new("a", [0.0, 0.0]);
    let act = law.activations.clone();
    let (mut c, _) = core(law, None);
    good_tick(&mut c, 0);
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    good_tick(&mut c, 1);
    assert_eq!(reset_result(&mut c), Ok(None));
    assert_eq!(act.load(Ordering::SeqCst), 1);
}

// ---- the controlled stop ------------------------------------------------------

#[test]
fn the_controlled_stop_holds_then_ends_and_cannot_be_reset() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    let mut steps = 0;
    while !c.stop_step(1) {
        steps += 1;
        assert!(steps < 1000);
    }
    assert_eq!(steps, 200, "stop_hold_s = 0.2 s at 1 kHz");
    assert_eq!(c.latched(), Some(SafeCause::Shutdown));
    assert_eq!(safe_states(&events(&mut c)), [SafeCause::Shutdown]);
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    good_tick(&mut c, 1);
    assert_eq!(reset_result(&mut c), Err(SafeCause::Shutdown));
}

// ---- swaps ------------------------------------------------------------------

fn swap_to(
    law: impl Controller + 'static,
    at: Option<u64>,
    transfer: bool,
    blend: u32,
) -> Command<'static> {
    Command::Swap(Box::new(SwapCmd {
        id: 7,
        law: Box::new(law),
        at_tick: at,
        transfer,
        blend_ticks: blend,
        buf: state_buf(),
    }))
}

#[test]
fn a_scheduled_swap_takes_effect_at_its_tick() {
    let new = Fake::new("b", [2.0, 2.0]);
    let act = new.activations.clone();
    let (mut c, _) = core(Fake::new("a", [1.0, 1.0]), None);
    c.submit(swap_to(new, Some(5), false, 0)).ok().unwrap();
    for k in 0..5 {
        let out = good_tick(&mut c, k);
        assert_eq!((out.law, out.flags.swap), ("a", false), "tick {k}");
    }
    let out = good_tick(&mut c, 5);
    assert_eq!(
        (out.law, out.flags.swap, out.tau),
        ("b", true, Vector2::new(2.0, 2.0))
    );
    assert_eq!(out.torque_step, Vector2::new(1.0, 1.0));
    assert_eq!(
        act.load(Ordering::SeqCst),
        1,
        "activated from the swap tick's input"
    );
    let ev = events(&mut c);
    assert!(ev.iter().any(|e| matches!(
        e,
        Event::SwapDone {
            id: 7,
            tick: 5,
            from: "a",
            to: "b",
            ..
        }
    )));
    assert!(ev
        .iter()
        .any(|e| matches!(e, Event::Returned { old, .. } if old.name() == "a")));
}

#[test]
fn a_swap_waits_while_events_wait() {
    let law = Fake::new("a", [1.0, 1.0]);
    let (mut c, _) = core(law, None);
    // a tracking error latches: its event waits, untaken
    c.offer_state(state(0, [0.0, 0.0]), false);
    c.offer_setpoint(setpoint(0, [2.0, 0.0]));
    c.tick(0, 0, 0).unwrap();
    c.submit(swap_to(Fake::new("b", [2.0, 2.0]), None, false, 0))
        .ok()
        .unwrap();
    assert_eq!(good_tick(&mut c, 1).law, "a", "deferred: an event waits");
    assert!(!c.accepts_command());
    events(&mut c);
    assert_eq!(good_tick(&mut c, 2).law, "b");
}

#[test]
fn a_swap_with_transfer_carries_the_learned_state() {
    let (mut c, _) = core(Fake::new("a", [1.0, 1.0]).learned(&[1.0, 2.0, 3.0]), None);
    good_tick(&mut c, 0);
    c.submit(swap_to(
        Fake::new("a2", [1.0, 1.0]).learned(&[0.0; 3]),
        None,
        true,
        0,
    ))
    .ok()
    .unwrap();
    good_tick(&mut c, 1);
    events(&mut c);
    let mut out = [0.0; 8];
    let n = c.law().write_state(&mut out);
    assert_eq!(&out[..n], &[1.0, 2.0, 3.0]);
}

#[test]
fn a_swap_whose_law_refuses_the_state_fails_and_keeps_the_old_law() {
    let (mut c, _) = core(Fake::new("a", [1.0, 1.0]).learned(&[1.0, 2.0, 3.0]), None);
    good_tick(&mut c, 0);
    c.submit(swap_to(
        Fake::new("b", [2.0, 2.0]).learned(&[0.0; 2]),
        None,
        true,
        0,
    ))
    .ok()
    .unwrap();
    let out = good_tick(&mut c, 1);
    assert_eq!((out.law, out.flags.swap), ("a", false));
    let ev = events(&mut c);
    assert!(ev.iter().any(|e| matches!(e,
        Event::SwapFailed { id: 7, error: LawError::IncompatibleState, new, .. } if new.name() == "b")));
}

#[test]
fn a_blended_swap_mixes_the_torques_then_returns_the_old_law() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    good_tick(&mut c, 0);
    c.submit(swap_to(Fake::new("b", [4.0, 8.0]), None, false, 4))
        .ok()
        .unwrap();
    let taus: Vec<f64> = (1..6).map(|k| good_tick(&mut c, k).tau[0]).collect();
    assert_eq!(taus, [1.0, 2.0, 3.0, 4.0, 4.0]);
    let returned: Vec<_> = events(&mut c)
        .into_iter()
        .filter_map(|e| match e {
            Event::Returned { old, .. } => Some(old.name()),
            _ => None,
        })
        .collect();
    assert_eq!(returned, ["a"], "after the blend, once");
}

#[test]
fn save_state_copies_the_learned_state_out() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]).learned(&[4.0, 5.0]), None);
    good_tick(&mut c, 0);
    c.submit(Command::SaveState {
        id: 3,
        buf: state_buf(),
    })
    .ok()
    .unwrap();
    good_tick(&mut c, 1);
    let saved = events(&mut c).into_iter().find_map(|e| match e {
        Event::StateSaved {
            id, law, n, buf, ..
        } => Some((id, law, buf[..n].to_vec())),
        _ => None,
    });
    assert_eq!(saved, Some((3, "a", vec![4.0, 5.0])));
}

#[test]
fn a_second_command_is_refused_while_one_waits() {
    let (mut c, _) = core(Fake::new("a", [0.0, 0.0]), None);
    c.submit(Command::Reset {
        id: 1,
        at_tick: None,
    })
    .ok()
    .unwrap();
    assert!(c
        .submit(Command::Reset {
            id: 2,
            at_tick: None
        })
        .is_err());
}

// ---- the outbox -------------------------------------------------------------

#[test]
fn the_outbox_keeps_what_the_manager_cannot_take_in_order() {
    let mut o = Outbox::new();
    for tick in 0..3 {
        o.push(Event::SafeState {
            tick,
            cause: SafeCause::JointLimit,
        });
    }
    let mut taken = Vec::new();
    o.drain(|e| {
        if taken.len() == 1 {
            return Err(e);
        }
        taken.push(e);
        Ok(())
    });
    assert_eq!(o.len(), 2);
    let mut rest = Vec::new();
    o.drain(|e| {
        if let Event::SafeState { tick, .. } = e {
            rest.push(tick);
        }
        Ok(())
    });
    assert_eq!(rest, [1, 2]);
    for tick in 0..(OUTBOX as u64 + 2) {
        o.push(Event::SafeState {
            tick,
            cause: SafeCause::JointLimit,
        });
    }
    assert_eq!((o.len(), o.lost), (OUTBOX, 2));
}

/// A law that answers some ticks and not others (`external` whose process
/// is late): `silent[k]` says whether update k gives no answer.
struct Patchy {
    silent: Vec<bool>,
    k: usize,
}
impl Controller for Patchy {
    fn name(&self) -> &'static str {
        "external"
    }
    fn activate(&mut self, _: &ControlInput) {}
    fn update(&mut self, _: &ControlInput) -> Result<Vector2<f64>, LawError> {
        let silent = self.silent.get(self.k).copied().unwrap_or(false);
        self.k += 1;
        if silent {
            Err(LawError::NoAnswer)
        } else {
            Ok(Vector2::new(1.0, 1.0))
        }
    }
}

fn patchy_core(silent: Vec<bool>, fb: Fake) -> Core {
    ControlCore::new(
        &cfg(),
        Box::new(Patchy { silent, k: 0 }),
        Some(Box::new(fb)),
        FakeClock::default(),
    )
}

#[test]
fn a_missing_answer_is_an_overrun_and_the_fallback_stands_in_for_that_tick_only() {
    let fb = Fake::new("fb", [7.0, 7.0]);
    let activations = fb.activations.clone();
    let mut c = patchy_core(vec![false, true, true, false], fb);
    let outs: Vec<TickOutput> = (0..4).map(|k| good_tick(&mut c, k)).collect();
    let tau: Vec<f64> = outs.iter().map(|o| o.tau[0]).collect();
    assert_eq!(
        tau,
        [1.0, 7.0, 7.0, 1.0],
        "the fallback's torque on the silent ticks"
    );
    let law: Vec<&str> = outs.iter().map(|o| o.law).collect();
    assert_eq!(
        law,
        ["external", "fb", "fb", "external"],
        "the tick names who answered"
    );
    let flagged: Vec<bool> = outs.iter().map(|o| o.flags.stand_in).collect();
    assert_eq!(flagged, [false, true, true, false]);
    assert_eq!((c.counters().overruns, c.counters().stand_ins), (2, 2));
    // activated once for the run of two silent ticks, bumpless from its first
    assert_eq!(activations.load(Ordering::SeqCst), 1);
    // no alarm: the law answered again before the limit, and is still the law
    assert!(fault_of(&events(&mut c)).is_none());
    assert_eq!(c.law().name(), "external");
    assert_eq!(c.guard().overruns, 0, "an answer restarts the count");
}

#[test]
fn overrun_limit_missing_answers_in_a_row_hand_over_to_the_fallback_with_an_alarm() {
    let limit = SafetyCfg::default().overrun_limit as usize;
    let mut c = patchy_core(vec![true; 100], Fake::new("fb", [7.0, 7.0]));
    for k in 0..limit as u64 - 1 {
        let out = good_tick(&mut c, k);
        assert!(out.flags.stand_in && out.tau[0] == 7.0, "tick {k}");
        assert_eq!(c.law().name(), "external", "tick {k}: still the law");
    }
    let out = good_tick(&mut c, limit as u64 - 1);
    assert_eq!(out.tau[0], 7.0);
    assert!(!out.flags.stand_in, "now the fallback is the law");
    assert_eq!(c.law().name(), "fb");
    let f = fault_of(&events(&mut c)).expect("an alarm");
    assert_eq!((f.0, f.1), (limit as u64 - 1, LawFault::Overran));
    assert_eq!(c.counters().overruns, limit as u64);
}

#[test]
fn with_no_fallback_a_missing_answer_holds() {
    let mut c: Core = ControlCore::new(
        &cfg(),
        Box::new(Patchy {
            silent: vec![true],
            k: 0,
        }),
        None,
        FakeClock::default(),
    );
    assert_eq!(good_tick(&mut c, 0).safe_state, Some(SafeCause::LawFault));
    assert!(events(&mut c).iter().any(|e| matches!(
        e,
        Event::FaultNoFallback {
            law: "external",
            fault: LawFault::Failed(LawError::NoAnswer),
            ..
        }
    )));
}

/// The law a swap brings in misses its first ticks (a law process slow to
/// wake): the old law, which ran the tick before, stands in until the first
/// answer, the swap takes effect there, and its step is that tick's.
#[test]
fn a_swapped_in_law_that_misses_its_first_ticks_has_the_old_law_stand_in_until_it_answers() {
    let old = Fake::new("a", [3.0, 3.0]);
    let old_updates = old.updates.clone();
    let fb = Fake::new("fb", [7.0, 7.0]);
    let fb_activations = fb.activations.clone();
    let (mut c, _) = core(old, Some(fb));
    good_tick(&mut c, 0);
    let silent = Patchy {
        silent: vec![true, true, false],
        k: 0,
    };
    c.submit(swap_to(silent, None, false, 0)).ok().unwrap();
    let outs: Vec<TickOutput> = (1..5).map(|k| good_tick(&mut c, k)).collect();
    let seen: Vec<(f64, &str, bool, bool)> = outs
        .iter()
        .map(|o| (o.tau[0], o.law, o.flags.stand_in, o.flags.swap))
        .collect();
    assert_eq!(
        seen,
        [
            (3.0, "a", true, false),
            (3.0, "a", true, false),
            (1.0, "external", false, true),
            (1.0, "external", false, false)
        ],
        "the old law's torque until the first answer"
    );
    assert_eq!(outs[2].torque_step, Vector2::new(2.0, 2.0));
    assert_eq!(
        old_updates.load(Ordering::SeqCst),
        3,
        "tick 0 and two stand-ins"
    );
    assert_eq!(
        fb_activations.load(Ordering::SeqCst),
        0,
        "the fallback is not needed"
    );
    assert_eq!((c.counters().overruns, c.counters().stand_ins), (2, 2));
    let ev = events(&mut c);
    let names: Vec<String> = ev
        .iter()
        .map(|e| match e {
            Event::SwapDone {
                id,
                tick,
                from,
                to,
                torque_step,
            } => format!("swap {id} at {tick}: {from} -> {to}, step {torque_step:?}"),
            Event::Returned { old, .. } => format!("returned {}", old.name()),
            _ => "other".into(),
        })
        .collect();
    assert_eq!(
        names,
        ["returned a", "swap 7 at 3: a -> external, step [2.0, 2.0]"]
    );
}

/// A swapped-in law that never answers: the old law stands in up to the
/// overrun limit; then the swap is reported (no step of its own: it never
/// commanded), the alarm names it, and the fallback takes over.
#[test]
fn a_swapped_in_law_that_never_answers_is_reported_swapped_then_replaced_by_the_fallback() {
    let limit = SafetyCfg::default().overrun_limit as u64;
    let (mut c, _) = core(
        Fake::new("a", [3.0, 3.0]),
        Some(Fake::new("fb", [7.0, 7.0])),
    );
    good_tick(&mut c, 0);
    let silent = Patchy {
        silent: vec![true; 100],
        k: 0,
    };
    c.submit(swap_to(silent, None, false, 0)).ok().unwrap();
    for k in 1..limit {
        let o = good_tick(&mut c, k);
        assert_eq!(
            (o.tau[0], o.law, o.flags.stand_in),
            (3.0, "a", true),
            "tick {k}"
        );
    }
    let o = good_tick(&mut c, limit);
    assert_eq!((o.tau[0], o.law, o.flags.stand_in), (7.0, "fb", false));
    let ev = events(&mut c);
    let order: Vec<String> = ev
        .iter()
        .map(|e| match e {
            Event::SwapDone {
                tick,
                to,
                torque_step,
                ..
            } => format!("swap at {tick} to {to}, step {torque_step:?}"),
            Event::Returned { old, .. } => format!("returned {}", old.name()),
            Event::Faulted {
                tick,
                law,
                fallback,
                ..
            } => format!("fault at {tick}: {} -> {fallback}", law.name()),
            _ => "other".into(),
        })
        .collect();
    assert_eq!(
        order,
        [
            "returned a".to_string(),
            format!("swap at {limit} to external, step [0.0, 0.0]"),
            format!("fault at {limit}: external -> fb"),
        ]
    );
}
