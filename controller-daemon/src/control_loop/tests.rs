//! The loop tested as ros2_control tests its manager: with fake hardware.
//! [`FakePorts`] holds the messages a test schedules (each visible from its
//! instant on, as a subscriber would see it) and keeps what the loop sends;
//! [`FakeHost`] is a clock that only moves when the loop waits, so every run
//! is exact and instant. The core, the laws and the scenario are the real
//! ones (the canonical configuration).

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

use control_laws::control_core::{Clock, Event};
use crossbeam_channel::{bounded, Receiver, Sender};
use ipc_types::*;
use scenario::cli::Mode;
use scenario::handshake::Waiter;
use scenario::{Exit, ScenarioConfig, StopSignal};

use super::ports::{Host, Ports};
use super::{Daemon, LoopError, Pacing, Setup};
use crate::supervisor::{LoopCmd, Report, SwapCmd, TickRecord};

const MS: u64 = 1_000_000;
/// Tick 0's instant in the tests (the clock starts at 0).
const START: u64 = 10 * MS;
/// The followed plant and trajectory; a second publisher.
const PLANT: u128 = 0xA;
const TRAJ: u128 = 0xB;
const ROGUE: u128 = 0xC;
/// No test runs this long in simulated time: a loop still waiting past it
/// never ends, and the fake clock fails the test instead of hanging it.
const NEVER_NS: u64 = 120_000 * MS;

#[derive(Clone, Default)]
struct FakeHost(Arc<HostState>);

#[derive(Default)]
struct HostState {
    now: AtomicU64,
    /// A stop signal arrives at this instant (0: never).
    stop_at: AtomicU64,
}

impl FakeHost {
    fn advance_to(&self, t: u64) {
        self.0.now.fetch_max(t, Ordering::SeqCst);
        self.bounded();
    }
    fn advance(&self, dt: u64) {
        self.0.now.fetch_add(dt, Ordering::SeqCst);
        self.bounded();
    }
    fn bounded(&self) {
        let now = self.now_ns();
        assert!(
            now < NEVER_NS,
            "the loop still runs at {now} ns simulated: it never ends"
        );
    }
    fn sigterm_at(&self, t: u64) {
        self.0.stop_at.store(t, Ordering::SeqCst);
    }
}

impl Clock for FakeHost {
    fn now_ns(&self) -> u64 {
        self.0.now.load(Ordering::SeqCst)
    }
}

impl Host for FakeHost {
    fn wait_until(&self, deadline_ns: u64) -> u64 {
        self.advance_to(deadline_ns);
        self.now_ns()
    }
    fn spin(&self) {
        self.advance(1_000);
    }
    fn stop_requested(&self) -> bool {
        let at = self.0.stop_at.load(Ordering::SeqCst);
        at != 0 && self.now_ns() >= at
    }
    fn stop_signal(&self) -> Option<&'static str> {
        self.stop_requested().then_some("SIGTERM")
    }
}

/// A lockstep plant: answers the torque for state `s` with state `s + 1`,
/// flagged end of run at `end`; `silent_after`: answers no more from there.
struct Echo {
    end: u64,
    silent_after: Option<u64>,
}

struct FakePorts {
    host: FakeHost,
    states: VecDeque<(u64, JointState, u128)>,
    setpoints: VecDeque<(u64, Setpoint, u128)>,
    open: bool,
    sent: Vec<(u64, TorqueCommand)>,
    echo: Option<Echo>,
    /// Time a send takes (a slow publish), ns.
    send_cost: u64,
}

impl FakePorts {
    fn new(host: &FakeHost) -> Self {
        Self {
            host: host.clone(),
            states: VecDeque::new(),
            setpoints: VecDeque::new(),
            open: false,
            sent: Vec::new(),
            echo: None,
            send_cost: 0,
        }
    }

    fn push_state(&mut self, at: u64, st: JointState, origin: u128) {
        self.states.push_back((at, st, origin));
        self.states.make_contiguous().sort_by_key(|x| x.0);
    }

    fn push_setpoint(&mut self, at: u64, sp: Setpoint, origin: u128) {
        self.setpoints.push_back((at, sp, origin));
        self.setpoints.make_contiguous().sort_by_key(|x| x.0);
    }

    /// The commands sent, without the final one.
    fn torques(&self) -> Vec<TorqueCommand> {
        self.sent
            .iter()
            .map(|x| x.1)
            .filter(|c| c.flags & FLAG_FINAL_COMMAND == 0)
            .collect()
    }

    fn last(&self) -> TorqueCommand {
        self.sent.last().expect("something was sent").1
    }
}

fn pop_due<T: Copy>(q: &mut VecDeque<(u64, T, u128)>, now: u64) -> Option<(T, u128)> {
    if q.front().is_some_and(|x| x.0 <= now) {
        q.pop_front().map(|x| (x.1, x.2))
    } else {
        None
    }
}

fn next_due<T>(q: &VecDeque<(u64, T, u128)>) -> u64 {
    q.front().map_or(u64::MAX, |x| x.0)
}

impl Ports for FakePorts {
    fn receive_state(&mut self) -> Option<(JointState, u128)> {
        pop_due(&mut self.states, self.host.now_ns())
    }
    fn receive_setpoint(&mut self) -> Option<(Setpoint, u128)> {
        pop_due(&mut self.setpoints, self.host.now_ns())
    }
    fn open_torque(&mut self) -> Result<(), IpcError> {
        self.open = true;
        Ok(())
    }
    fn torque_open(&self) -> bool {
        self.open
    }
    fn send_torque(&mut self, cmd: TorqueCommand) -> bool {
        self.host.advance(self.send_cost);
        let now = self.host.now_ns();
        self.sent.push((now, cmd));
        if let Some(e) = &self.echo {
            let next = cmd.state_seq + 1;
            let silent = e.silent_after.is_some_and(|s| next > s);
            if cmd.flags & FLAG_FINAL_COMMAND == 0 && !silent && next <= e.end {
                let flags = if next == e.end { FLAG_END_OF_RUN } else { 0 };
                self.push_state(now, state(next, flags), PLANT);
            }
        }
        true
    }
    fn prepare_torque(&mut self) {}
    fn refresh_torque(&self) {}
    fn notify_torque(&self) {}
    fn wait_state(&self, until_ns: u64) {
        self.host.advance_to(until_ns.min(next_due(&self.states)));
    }
    fn wait_setpoint(&self, until_ns: u64) {
        self.host
            .advance_to(until_ns.min(next_due(&self.setpoints)));
    }
}

fn state(seq: u64, flags: u32) -> JointState {
    JointState {
        seq,
        t: seq as f64 * 1e-3,
        stamp_ns: START + seq * MS,
        flags,
        ..Default::default()
    }
}

fn setpoint(cfg: &ScenarioConfig, k: u64) -> Setpoint {
    let traj = cfg.trajectory.build().expect("the canonical trajectory");
    let t = k as f64 * cfg.dt();
    let s = traj.sample(t);
    Setpoint {
        seq: k,
        t,
        q_d: s.q.into(),
        qd_d: s.qd.into(),
        qdd_d: s.qdd.into(),
        ..Default::default()
    }
}

/// A loop under test: the daemon on fakes, the channels' far ends.
struct Rig {
    cfg: ScenarioConfig,
    host: FakeHost,
    ports: FakePorts,
    reports: Receiver<Report>,
    tx: Sender<Report>,
    cmd_tx: Sender<LoopCmd>,
    cmd_rx: Receiver<LoopCmd>,
    record_wait_ns: Option<u64>,
}

/// What a run left.
struct Ran {
    res: Result<(), String>,
    ports: FakePorts,
    summary: scenario::ControllerSummary,
    records: Vec<TickRecord>,
    events: Vec<Event<'static>>,
    takeovers: Vec<(u64, &'static str, u128, u128)>,
}

impl Rig {
    fn new(report_capacity: usize) -> Self {
        let cfg = ScenarioConfig::load(None).expect("the canonical scenario");
        let host = FakeHost::default();
        let ports = FakePorts::new(&host);
        let (tx, reports) = bounded(report_capacity);
        let (cmd_tx, cmd_rx) = bounded(64);
        Self {
            cfg,
            host,
            ports,
            reports,
            tx,
            cmd_tx,
            cmd_rx,
            record_wait_ns: None,
        }
    }

    /// Setpoints 0..n from the trajectory, all queued at time 0 (the
    /// generator publishes them ahead of need).
    fn setpoints(mut self, n: u64) -> Self {
        for k in 0..n {
            let sp = setpoint(&self.cfg, k);
            self.ports.push_setpoint(0, sp, TRAJ);
        }
        self
    }

    /// A realtime plant: state k published at tick k's instant, for k in `ks`.
    fn plant(mut self, ks: impl IntoIterator<Item = u64>) -> Self {
        for k in ks {
            self.ports.push_state(START + k * MS, state(k, 0), PLANT);
        }
        self
    }

    fn run(self, mode: Mode, trigger_state: bool, ticks: Option<u64>) -> Ran {
        let law = self.cfg.build_law("pd").expect("pd builds");
        let setup = Setup {
            law,
            fallback: None,
            tx: self.tx.clone(),
            cmd_rx: self.cmd_rx,
            mode,
            record_wait_ns: self.record_wait_ns,
            handshake: Waiter::event(),
        };
        let pacing = Pacing::new(&self.cfg, ticks, START, 2_000 * MS);
        let mut d = Daemon::new(&self.cfg, ticks, self.ports, self.host.clone(), setup);
        if mode == Mode::Realtime {
            d.ports.open_torque().unwrap();
        }
        let res = match (mode, trigger_state) {
            (Mode::Lockstep, _) => d.lockstep(&pacing),
            (Mode::Realtime, false) => d.realtime(&pacing),
            (Mode::Realtime, true) => d.realtime_on_state(&pacing, false),
        };
        let res_text = res.as_ref().map(|_| ()).map_err(LoopError::to_string);
        d.end_of_run(&res, mode);
        // `summary` consumes the daemon: take the ports' record first.
        let ports = core::mem::replace(&mut d.ports, FakePorts::new(&self.host));
        let summary = d.summary(res, self.cfg.dt());
        let (mut records, mut events, mut takeovers) = (vec![], vec![], vec![]);
        drop(self.tx);
        while let Ok(r) = self.reports.try_recv() {
            match r {
                Report::Tick(t) => records.push(t),
                Report::Event(e) => events.push(e),
                Report::Takeover {
                    tick,
                    input,
                    from,
                    to,
                } => takeovers.push((tick, input, from, to)),
                Report::LoopUp | Report::Done => {}
            }
        }
        drop(self.cmd_tx);
        Ran {
            res: res_text,
            ports,
            summary,
            records,
            events,
            takeovers,
        }
    }
}

fn lockstep_rig(n: u64) -> Rig {
    let mut r = Rig::new(1 << 12).setpoints(n + 1);
    r.ports.push_state(0, state(0, 0), PLANT);
    r.ports.echo = Some(Echo {
        end: n,
        silent_after: None,
    });
    r
}

// ---- ordering -----------------------------------------------------------

#[test]
fn lockstep_answers_each_state_once_in_order_with_the_setpoint_of_its_tick() {
    let r = lockstep_rig(20);
    let cfg = r.cfg.clone();
    let ran = r.run(Mode::Lockstep, false, Some(20));
    assert_eq!(ran.res, Ok(()));
    let t = ran.ports.torques();
    assert_eq!(t.len(), 20);
    for (k, c) in t.iter().enumerate() {
        assert_eq!((c.seq, c.state_seq), (k as u64, k as u64), "torque {k}");
    }
    assert_eq!(ran.records.len(), 20);
    for (k, rec) in ran.records.iter().enumerate() {
        let k = k as u64;
        assert_eq!((rec.tick, rec.state_seq), (k, k));
        // e = q_d(k) - q with the plant at rest at q = 0
        let sp = setpoint(&cfg, k);
        assert_eq!(rec.e, sp.q_d, "tick {k}: the setpoint of its own tick");
        assert_eq!(rec.flags & TELEMETRY_SETPOINT_BRIDGED, 0);
    }
    // Lockstep sends no final command (the plant ends the run).
    assert_eq!(ran.ports.sent.len(), 20);
    assert_eq!(ran.summary.exit, Exit::Completed);
    assert_eq!(ran.summary.ticks, 20);
    assert_eq!(ran.summary.missing_setpoints, 0);
}

#[test]
fn lockstep_holds_its_answer_until_the_setpoint_of_that_tick_arrives() {
    let mut r = lockstep_rig(10);
    // setpoints from 5 on come late, at 40 ms, in order (a stream that sent
    // 6 before 5 would have 5 refused as not newer: README failure row 5)
    r.ports.setpoints.retain(|x| x.1.seq < 5);
    let cfg = r.cfg.clone();
    for k in 5..10 {
        let late = setpoint(&r.cfg, k);
        r.ports.push_setpoint(40 * MS, late, TRAJ);
    }
    let ran = r.run(Mode::Lockstep, false, Some(10));
    assert_eq!(ran.res, Ok(()));
    let (at, c) = ran.ports.sent[5];
    assert_eq!(c.seq, 5);
    assert!(
        at >= 40 * MS,
        "torque 5 went out at {at} ns, before its setpoint"
    );
    assert!(ran.ports.sent[4].0 < 40 * MS);
    assert_eq!(ran.records[5].e, setpoint(&cfg, 5).q_d);
    assert_eq!(
        ran.summary.missing_setpoints, 0,
        "no tick ran without its setpoint"
    );
}

#[test]
fn realtime_ticks_on_its_own_deadlines_on_the_state_published_before_it() {
    let ran = Rig::new(1 << 12)
        .setpoints(40)
        .plant(0..40)
        .run(Mode::Realtime, false, Some(30));
    assert_eq!(ran.res, Ok(()));
    let offset = (0.25 * MS as f64) as u64; // controller.phase_offset
    assert_eq!(ran.records.len(), 30);
    for (k, rec) in ran.records.iter().enumerate() {
        let k = k as u64;
        assert_eq!(rec.tick, k);
        assert_eq!(
            rec.wake_ns,
            START + k * MS + offset,
            "tick {k} woke off its deadline"
        );
        assert_eq!(rec.lateness_ns, 0);
        assert_eq!(rec.state_seq, k, "tick {k} used another state");
        if k > 0 {
            assert_eq!(rec.period_ns, MS as i64);
        }
    }
    let t = ran.ports.torques();
    assert_eq!(
        t.iter().map(|c| c.seq).collect::<Vec<_>>(),
        (0..30).collect::<Vec<_>>()
    );
    assert_eq!(ran.summary.deadline_misses, 0);
}

#[test]
fn realtime_on_state_ticks_once_per_new_state_numbered_by_the_state() {
    // the plant's states come irregularly: 0, 1, 2, then 5, 6
    let ran =
        Rig::new(1 << 12)
            .setpoints(20)
            .plant([0, 1, 2, 5, 6])
            .run(Mode::Realtime, true, Some(7));
    assert_eq!(ran.res, Ok(()));
    let ticked: Vec<(u64, u64)> = ran.records.iter().map(|r| (r.tick, r.state_seq)).collect();
    // 3 and 4 are ticks of a silent plant (one and a half periods each), on state 2
    assert_eq!(
        ticked,
        [(0, 0), (1, 1), (2, 2), (3, 2), (4, 2), (5, 5), (6, 6)]
    );
    for r in &ran.records {
        // lateness counts from the state's due instant
        assert!(r.lateness_ns >= 0, "{r:?}");
    }
}

#[test]
fn realtime_skips_the_periods_it_can_no_longer_meet_and_counts_them() {
    let mut r = Rig::new(1 << 12).setpoints(40).plant(0..40);
    // every publish takes 2.5 periods
    r.ports.send_cost = 2_500_000;
    let ran = r.run(Mode::Realtime, false, Some(12));
    let ticks: Vec<u64> = ran.records.iter().map(|r| r.tick).collect();
    // woken at k + 0.25 ms, done at k + 2.75: k+1 and k+2 are gone, k+3 runs
    assert_eq!(ticks, [0, 3, 6, 9]);
    assert_eq!(ran.summary.deadline_misses, 8);
}

// ---- a missing state ----------------------------------------------------

#[test]
fn realtime_sends_no_torque_before_the_first_state() {
    let ran = Rig::new(1 << 12)
        .setpoints(40)
        .run(Mode::Realtime, false, Some(20));
    assert_eq!(ran.res, Ok(()));
    assert!(ran.records.is_empty());
    assert!(ran.ports.torques().is_empty(), "a torque without a state");
    // ... and the run still ends with its final zero torque
    assert_eq!(ran.ports.sent.len(), 1);
    assert_eq!(ran.ports.last().flags, FLAG_FINAL_COMMAND);
}

#[test]
fn realtime_bridges_a_silent_plant_then_latches_stale_state_and_holds() {
    let latch_ticks = 250; // safety.state_latch_ms at 1 kHz
    let ran = Rig::new(1 << 12)
        .setpoints(400)
        .plant(0..5)
        .run(Mode::Realtime, false, Some(400));
    assert_eq!(ran.records.len(), 400, "every tick ran, state or not");
    for r in &ran.records[5..] {
        assert_eq!(r.state_seq, 4, "tick {}: the last state", r.tick);
        assert_ne!(
            r.flags & TELEMETRY_STATE_BRIDGED,
            0,
            "tick {} not flagged",
            r.tick
        );
    }
    let first_held = ran
        .records
        .iter()
        .find(|r| r.safe_state == SafeCause::StaleState.code())
        .expect("stale_state latched");
    assert!(
        (latch_ticks..latch_ticks + 10).contains(&first_held.tick),
        "latched at tick {}",
        first_held.tick
    );
    assert!(ran
        .records
        .iter()
        .rev()
        .take(100)
        .all(|r| r.safe_state == SafeCause::StaleState.code()));
    assert_eq!(ran.summary.safe_state.as_deref(), Some("stale_state"));
    assert_eq!(
        ran.ports.torques().len(),
        400,
        "the hold still sends its torque"
    );
}

#[test]
fn realtime_on_state_gives_a_silent_plant_a_tick_every_period_and_a_half() {
    let ran = Rig::new(1 << 12)
        .setpoints(400)
        .plant(0..3)
        .run(Mode::Realtime, true, Some(300));
    // ticks keep coming on the last state, and the watchdog latches
    assert!(ran.records.len() > 150, "{} ticks", ran.records.len());
    assert!(ran.records[3..].iter().all(|r| r.state_seq == 2));
    let gaps: Vec<u64> = ran
        .records
        .windows(2)
        .skip(3)
        .map(|w| w[1].wake_ns - w[0].wake_ns)
        .collect();
    assert!(
        gaps.iter().all(|g| *g == 1_500_000),
        "waits: {:?}",
        &gaps[..5]
    );
    assert_eq!(ran.summary.safe_state.as_deref(), Some("stale_state"));
}

#[test]
fn lockstep_gives_up_on_a_silent_plant_after_the_peer_timeout() {
    let mut r = lockstep_rig(20);
    r.ports.echo.as_mut().unwrap().silent_after = Some(5);
    let ran = r.run(Mode::Lockstep, false, Some(20));
    assert_eq!(
        ran.res,
        Err("the plant published no new state within --peer-timeout".into())
    );
    assert_eq!(ran.ports.torques().len(), 6);
    assert_eq!(
        ran.summary.exit,
        Exit::Error("the plant published no new state within --peer-timeout".into())
    );
}

#[test]
fn lockstep_without_setpoint_0_never_announces_readiness_and_names_the_generator() {
    let mut r = Rig::new(1 << 12);
    r.ports.push_state(0, state(0, 0), PLANT);
    let ran = r.run(Mode::Lockstep, false, Some(20));
    assert_eq!(ran.res, Err(LoopError::NoFirstSetpoint.to_string()));
    assert!(ran.res.unwrap_err().contains("is trajectory-gen running?"));
    assert!(!ran.ports.open, "the torque port (readiness) was opened");
    assert!(ran.ports.sent.is_empty());
}

// ---- a rejected input ---------------------------------------------------

#[test]
fn a_non_finite_state_is_refused_counted_and_the_tick_runs_on_the_last_good_one() {
    let mut r = Rig::new(1 << 12).setpoints(40).plant((0..3).chain(4..20));
    let mut bad = state(3, 0);
    bad.q[0] = f64::NAN;
    r.ports.push_state(START + 3 * MS, bad, PLANT);
    let ran = r.run(Mode::Realtime, false, Some(10));
    assert_eq!(ran.summary.rejected_states.non_finite, 1);
    assert_eq!(ran.summary.rejected_messages, 1);
    assert_eq!(ran.records[3].state_seq, 2);
    assert_ne!(ran.records[3].flags & TELEMETRY_STATE_BRIDGED, 0);
    assert!(ran
        .ports
        .torques()
        .iter()
        .all(|c| c.tau.iter().all(|x| x.is_finite())));
    assert_eq!(ran.summary.safe_state, None, "one NaN is below the limit");
}

#[test]
fn a_second_publisher_is_refused_while_the_followed_one_lives_and_cannot_end_the_run() {
    let mut r = Rig::new(1 << 12).setpoints(40).plant(0..20);
    for k in 0..20 {
        let mut st = state(100 + k, 0);
        st.q = [1.0, 1.0];
        if k == 5 {
            st.flags = FLAG_END_OF_RUN;
        }
        r.ports.push_state(START + k * MS + 100_000, st, ROGUE);
    }
    let ran = r.run(Mode::Realtime, false, Some(15));
    assert_eq!(
        ran.records.len(),
        15,
        "the rogue's end-of-run flag ended the run"
    );
    assert!(ran
        .records
        .iter()
        .enumerate()
        .all(|(k, r)| r.state_seq == k as u64));
    assert!(ran.summary.rejected_states.other_stream >= 15);
    assert_eq!(
        ran.summary.rejected.other_stream,
        ran.summary.rejected_states.other_stream
    );
    assert!(ran.takeovers.is_empty());
}

#[test]
fn a_state_not_newer_than_the_last_is_refused() {
    let mut r = Rig::new(1 << 12).setpoints(40).plant(0..10);
    r.ports.push_state(START + 5 * MS + 1, state(3, 0), PLANT);
    let ran = r.run(Mode::Realtime, false, Some(8));
    assert_eq!(ran.summary.rejected_states.not_newer, 1);
    assert_eq!(ran.records[5].state_seq, 5);
    assert_eq!(ran.records[6].state_seq, 6);
}

#[test]
fn a_non_finite_setpoint_is_refused_and_the_tick_holds_the_last_setpoint() {
    let mut r = Rig::new(1 << 12).plant(0..20);
    for k in 0..20 {
        let mut sp = setpoint(&r.cfg, k);
        if k == 4 {
            sp.q_d[1] = f64::INFINITY;
        }
        r.ports.push_setpoint(0, sp, TRAJ);
    }
    let cfg = r.cfg.clone();
    let ran = r.run(Mode::Realtime, false, Some(8));
    assert_eq!(ran.summary.rejected_setpoints.non_finite, 1);
    assert_ne!(ran.records[4].flags & TELEMETRY_SETPOINT_BRIDGED, 0);
    assert_eq!(
        ran.records[4].e,
        setpoint(&cfg, 3).q_d,
        "tick 4 held setpoint 3"
    );
    assert!(ran.records[4].tau.iter().all(|x| x.is_finite()));
    assert_eq!(ran.summary.missing_setpoints, 1);
}

#[test]
fn lockstep_answers_a_tick_whose_setpoint_was_refused_with_the_last_setpoint() {
    // A NaN setpoint for tick 4 is dropped at the boundary; lockstep must
    // not wait for it (it never comes: the plant would end on its
    // --peer-timeout), but hold setpoint 3 for that tick, as realtime does.
    let mut r = lockstep_rig(10);
    let cfg = r.cfg.clone();
    for x in r.ports.setpoints.iter_mut() {
        if x.1.seq == 4 {
            x.1.q_d[0] = f64::NAN;
        }
    }
    let ran = r.run(Mode::Lockstep, false, Some(10));
    assert_eq!(ran.res, Ok(()));
    assert_eq!(ran.ports.torques().len(), 10, "the run stalled");
    assert_eq!(ran.summary.rejected_setpoints.non_finite, 1);
    assert_ne!(ran.records[4].flags & TELEMETRY_SETPOINT_BRIDGED, 0);
    assert_eq!(
        ran.records[4].e,
        setpoint(&cfg, 3).q_d,
        "tick 4 held setpoint 3"
    );
    assert_eq!(ran.records[5].e, setpoint(&cfg, 5).q_d);
    assert_eq!(ran.summary.missing_setpoints, 1);
}

#[test]
fn a_publisher_that_proves_itself_after_the_followed_one_fell_silent_takes_over() {
    // the first plant stops at 5; a restarted one starts at 300 ms (past the
    // 250 ms latch) with a new epoch
    let mut r = Rig::new(1 << 12).setpoints(400).plant(0..5);
    for k in 300..320 {
        let mut st = state(k, 0);
        st.epoch = 1;
        r.ports.push_state(START + k * MS, st, ROGUE);
    }
    let ran = r.run(Mode::Realtime, false, Some(320));
    assert_eq!(ran.takeovers.len(), 1, "{:?}", ran.takeovers);
    let (tick, input, from, to) = ran.takeovers[0];
    assert_eq!((input, from, to), ("joint_state", PLANT, ROGUE));
    let flagged: Vec<u64> = ran
        .records
        .iter()
        .filter(|r| r.flags & TELEMETRY_TAKEOVER != 0)
        .map(|r| r.tick)
        .collect();
    assert_eq!(flagged.len(), 1, "one tick carries the flag: {flagged:?}");
    assert!(flagged[0] >= tick);
    assert!(
        ran.records.last().unwrap().state_seq >= 303,
        "the new stream is used"
    );
}

// ---- a swap mid-run -----------------------------------------------------

#[test]
fn a_swap_takes_effect_at_its_tick_and_the_old_law_leaves_the_loop_in_a_report() {
    let r = Rig::new(1 << 12).setpoints(40).plant(0..40);
    let new = r.cfg.build_law("ct-nominal").unwrap();
    r.cmd_tx
        .try_send(LoopCmd::Swap(Box::new(SwapCmd {
            id: 7,
            law: new,
            at_tick: Some(5),
            transfer: false,
            blend_ticks: 0,
            buf: crate::supervisor::state_buf(),
        })))
        .unwrap();
    let ran = r.run(Mode::Realtime, false, Some(10));
    let names: Vec<String> = ran
        .ports
        .torques()
        .iter()
        .map(|c| c.controller.as_str().to_string())
        .collect();
    assert_eq!(&names[..5], ["pd"; 5]);
    assert_eq!(&names[5..], ["ct-nominal"; 5]);
    assert!(ran.records[5].swap && ran.records[5].flags & TELEMETRY_SWAP != 0);
    assert!(ran.records.iter().filter(|r| r.swap).count() == 1);
    assert_eq!(ran.records[5].law, "ct-nominal");
    assert!(ran
        .events
        .iter()
        .any(|e| matches!(e, Event::SwapDone { id: 7, tick: 5, .. })));
    // the old law is handed back, to be freed off the control thread
    assert!(ran
        .events
        .iter()
        .any(|e| matches!(e, Event::Returned { old, .. } if old.name() == "pd")));
    assert_eq!(
        ran.summary.controller, "pd",
        "the summary names the law it started with"
    );
}

#[test]
fn events_the_report_channel_has_no_room_for_wait_in_the_core_and_are_never_dropped() {
    // room for 2 reports, and nobody takes them: the swap's events stay
    // in the core's outbox (they own a law), the loop goes on
    let r = Rig::new(2).setpoints(40).plant(0..40);
    let new = r.cfg.build_law("ct-nominal").unwrap();
    r.cmd_tx
        .try_send(LoopCmd::Swap(Box::new(SwapCmd {
            id: 1,
            law: new,
            at_tick: Some(3),
            transfer: false,
            blend_ticks: 0,
            buf: crate::supervisor::state_buf(),
        })))
        .unwrap();
    let ran = r.run(Mode::Realtime, false, Some(20));
    assert_eq!(ran.ports.torques().len(), 20, "the loop blocked");
    assert_eq!(ran.ports.torques()[19].controller.as_str(), "ct-nominal");
    assert_eq!(ran.records.len(), 2);
    assert!(ran.summary.dropped_records >= 18);
}

// ---- the stop path ------------------------------------------------------

#[test]
fn sigterm_in_realtime_holds_for_stop_hold_s_then_sends_one_flagged_zero_torque() {
    let r = Rig::new(1 << 12).setpoints(1000).plant(0..1000);
    let stop_at = START + 100 * MS + 500_000;
    r.host.sigterm_at(stop_at);
    let ran = r.run(Mode::Realtime, false, None);
    assert_eq!(ran.res, Ok(()));
    let held: Vec<&TickRecord> = ran
        .records
        .iter()
        .filter(|r| r.safe_state == SafeCause::Shutdown.code())
        .collect();
    // stop_hold_s = 0.2 at 1 kHz: 200 ticks of hold, from the tick after the signal
    assert_eq!(held.first().map(|r| r.tick), Some(101));
    assert_eq!(held.len(), 200);
    let last = ran.ports.last();
    assert_eq!(last.flags, FLAG_FINAL_COMMAND);
    assert_eq!(last.tau, [0.0, 0.0]);
    assert_eq!(
        ran.ports
            .sent
            .iter()
            .filter(|x| x.1.flags == FLAG_FINAL_COMMAND)
            .count(),
        1
    );
    assert!(ran.summary.final_zero_torque);
    assert_eq!(ran.summary.exit, Exit::Stopped(StopSignal::Term));
    assert!(ran.events.iter().any(|e| matches!(
        e,
        Event::SafeState {
            cause: SafeCause::Shutdown,
            ..
        }
    )));
}

#[test]
fn sigterm_before_tick_0_ends_the_run_with_no_tick_and_no_hold() {
    for on_state in [false, true] {
        let r = Rig::new(1 << 12).setpoints(1000).plant(0..1000);
        // 8 ms before tick 0 (the fake clock starts at 0): the loop is
        // still sleeping towards it, in slices of 5 ms
        r.host.sigterm_at(START - 8 * MS);
        let ran = r.run(Mode::Realtime, on_state, None);
        assert_eq!(ran.res, Ok(()));
        assert!(ran.records.is_empty(), "ticks ran: {:?}", ran.records.len());
        assert!(ran.ports.torques().is_empty(), "a law's torque was sent");
        assert!(
            !ran.events
                .iter()
                .any(|e| matches!(e, Event::SafeState { .. })),
            "a hold latched before the run started: {:?}",
            ran.events
        );
        assert_eq!(ran.summary.exit, Exit::Stopped(StopSignal::Term));
        // one final zero torque, sent when it noticed the stop: within one
        // start-up slice of the signal, not at tick 0
        assert_eq!(ran.ports.sent.len(), 1);
        let (at, last) = ran.ports.sent[0];
        assert_eq!((last.flags, last.tau), (FLAG_FINAL_COMMAND, [0.0; 2]));
        assert!(at < START, "the loop slept until tick 0 before it looked");
    }
}

#[test]
fn sigterm_in_realtime_on_state_takes_the_same_controlled_stop() {
    let r = Rig::new(1 << 12).setpoints(1000).plant(0..1000);
    r.host.sigterm_at(START + 50 * MS + 100);
    let ran = r.run(Mode::Realtime, true, None);
    assert_eq!(ran.res, Ok(()));
    let held: Vec<&TickRecord> = ran
        .records
        .iter()
        .filter(|r| r.safe_state == SafeCause::Shutdown.code())
        .collect();
    assert_eq!(held.len(), 200);
    // the hold lasts stop_hold_s on the plant's clock, one tick per state,
    // not 200 ticks in a burst
    let span = held[199].wake_ns - held[0].wake_ns;
    assert_eq!(span, 199 * MS, "the hold took {span} ns");
    assert!(held
        .windows(2)
        .all(|w| w[1].state_seq == w[0].state_seq + 1));
    assert_eq!(ran.ports.last().flags, FLAG_FINAL_COMMAND);
}

#[test]
fn a_bounded_realtime_run_ends_with_the_flagged_zero_torque() {
    let mut r = Rig::new(1 << 12).setpoints(40).plant(0..30);
    // the plant's end-of-run state after the last tick
    r.ports
        .push_state(START + 30 * MS, state(30, FLAG_END_OF_RUN), PLANT);
    let ran = r.run(Mode::Realtime, false, Some(30));
    assert_eq!(ran.ports.torques().len(), 30);
    let last = ran.ports.last();
    assert_eq!(
        (last.flags, last.tau, last.seq),
        (FLAG_FINAL_COMMAND, [0.0; 2], 30)
    );
    assert!(ran.summary.final_zero_torque);
    assert_eq!(ran.summary.exit, Exit::Completed);
}

#[test]
fn a_supervisor_that_takes_no_reports_never_blocks_the_realtime_loop() {
    // room for 4 reports, nobody reading: every tick still runs and
    // sends its torque; the records that find no room are counted
    let mut r = Rig::new(4).setpoints(60).plant(0..50);
    r.ports
        .push_state(START + 50 * MS, state(50, FLAG_END_OF_RUN), PLANT);
    let ran = r.run(Mode::Realtime, false, Some(50));
    assert_eq!(ran.ports.torques().len(), 50);
    assert_eq!(ran.ports.last().flags, FLAG_FINAL_COMMAND);
    assert_eq!(ran.records.len(), 4);
    assert_eq!(ran.summary.dropped_records, 46);
}

#[test]
fn lockstep_waits_a_bounded_time_for_a_full_report_channel_then_counts_the_record_dropped() {
    let mut r = lockstep_rig(10);
    let (tx, reports) = bounded(3);
    r.tx = tx;
    r.reports = reports;
    r.record_wait_ns = Some(MS);
    let t0 = std::time::Instant::now();
    let ran = r.run(Mode::Lockstep, false, Some(10));
    assert_eq!(ran.res, Ok(()));
    assert_eq!(ran.ports.torques().len(), 10);
    assert_eq!(ran.summary.dropped_records, 7);
    assert!(t0.elapsed() < std::time::Duration::from_secs(5));
}

#[test]
fn sigterm_in_lockstep_ends_the_loop_at_once() {
    let mut r = lockstep_rig(100);
    // each tick takes 1 us; the signal comes in the 10th
    r.ports.send_cost = 1_000;
    r.host.sigterm_at(9_500);
    let ran = r.run(Mode::Lockstep, false, Some(100));
    assert_eq!(ran.res, Ok(()));
    assert_eq!(ran.ports.torques().len(), 10);
    assert_eq!(ran.ports.sent.len(), 10, "lockstep sends no final command");
    assert_eq!(ran.summary.exit, Exit::Stopped(StopSignal::Term));
}
