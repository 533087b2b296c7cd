//! The daemon's non-real-time side, one thread: it serves the control service
//! (iceoryx2 request-response), builds and configures laws (parsing,
//! allocation, loading state all happen here), hands them to the loop through a
//! bounded channel the loop polls with `try_recv`, takes back the laws swapped
//! out (so they are dropped here, not on the control thread), keeps the timing
//! histograms, prints the status line and writes the optional series CSV.
//!
//! The loop feeds it over a bounded channel with `try_send`. This thread never
//! blocks on that channel (it polls it every few ms), so a send from the loop
//! never has to wake anyone: no syscall on the tick.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use control_laws::Controller;
use crossbeam_channel::{Receiver, Sender, TryRecvError};
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::ipc;
use ipc_types::*;
use rt_timing::watchdog::GapStats;
use rt_timing::{Distribution, Histogram};
use scenario::ScenarioConfig;
use serde::{Deserialize, Serialize};
use serde_json::json;

pub use control_laws::control_core::{state_buf, Event};

/// A command for the loop's core (laws built here, on this thread).
pub type LoopCmd = control_laws::control_core::Command<'static>;
pub type SwapCmd = control_laws::control_core::SwapCmd<'static>;

/// What the loop tells this thread each tick.
#[derive(Debug, Clone, Copy, Default)]
pub struct TickRecord {
    pub tick: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub lateness_ns: i64,
    pub period_ns: i64,
    pub compute_ns: u64,
    pub state_age_ns: u64,
    pub work_ns: u64,
    pub deadline_misses: u64,
    pub swap: bool,
    pub law: &'static str,
    /// Records the channel had no room for before this one.
    pub dropped_records: u64,
    /// Input messages rejected at the boundary, and samples not published, so far.
    pub rejected_messages: u64,
    pub publish_failures: u64,
    /// The input streams' gaps so far (README, "Watchdogs").
    pub state_gaps: rt_timing::watchdog::GapStats,
    pub setpoint_gaps: rt_timing::watchdog::GapStats,
}

pub enum Report {
    Tick(TickRecord),
    /// What the core reported (swaps, faults, safe states, laws to free here).
    Event(Event<'static>),
    /// Another publisher took over `input` (`joint_state`, `setpoint`) at `tick`.
    Takeover {
        tick: u64,
        input: &'static str,
        from: u128,
        to: u128,
    },
    Done,
}

/// A latched alarm: a law that failed and what replaced it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Alarm {
    pub tick: u64,
    pub law: String,
    pub fault: String,
    pub fallback: String,
}

/// One swap in the run's record.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SwapRecord {
    pub tick: u64,
    pub from: String,
    pub to: String,
    /// |τ(k) − τ(k−1)| per joint at the swap tick, N·m.
    pub torque_step: [f64; 2],
}

/// A learned state saved to a file (`armctl save-state`).
#[derive(Debug, Clone, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedState {
    pub law: String,
    pub tick: u64,
    pub params: toml::Table,
    pub state: Vec<f64>,
}

#[derive(Default)]
pub struct Stats {
    pub wake_lateness: Histogram,
    pub period: Histogram,
    pub compute: Histogram,
    pub state_age: Histogram,
    /// Work of ticks without a swap, and of the ticks on which a swap happened.
    pub work: Histogram,
    pub swap_work: Histogram,
    pub swaps: Vec<SwapRecord>,
    pub rejected_requests: u64,
    /// The same, by cause (`unknown_kind`, `text_not_utf8`, ..., `refused` for
    /// a well-formed request the daemon said no to).
    pub rejected_requests_by_cause: std::collections::BTreeMap<&'static str, u64>,
    pub alarms: Vec<Alarm>,
    pub takeovers: Vec<scenario::TakeoverEntry>,
    /// Safe states entered, in order: (tick, cause).
    pub safe_states: Vec<(u64, &'static str)>,
    /// The safe state latched at the end (None: running normally).
    pub final_safe_state: Option<&'static str>,
    /// Outputs that lost data (the series CSV).
    pub outputs_failed: Vec<scenario::output::OutputFailure>,
}

impl Stats {
    fn count_rejected(&mut self, cause: &'static str) {
        self.rejected_requests += 1;
        *self.rejected_requests_by_cause.entry(cause).or_default() += 1;
    }
}

/// The longest blend a request may ask for: a minute of ticks (a longer one
/// would keep a swap pending, and every later swap refused, for that long).
fn max_blend_ticks(cfg: &ScenarioConfig) -> u32 {
    (cfg.timing.rate_hz * 60.0).min(u32::MAX as f64) as u32
}

struct Pending {
    req: ActiveRequest<ipc::Service, ControlRequest, (), ControlReply, ()>,
    kind: RequestKind,
    path: String,
}

pub struct Supervisor {
    pub cfg: ScenarioConfig,
    pub rx: Receiver<Report>,
    pub cmd_tx: Sender<LoopCmd>,
    pub namespace: Namespace,
    pub status_interval: Option<Duration>,
    pub series: Option<scenario::output::CheckedWriter>,
    pub default_blend_ticks: u32,
    /// Test hook (`--test-supervisor-stall-ms`): extra sleep per round.
    pub test_stall: Duration,
    /// The first `next_id` ids were used by scheduled swaps.
    pub next_id: u64,
    /// The law running at start.
    pub law: String,
    /// Told once the control service is served (or why it cannot be).
    pub ready: std::sync::mpsc::Sender<Result<(), String>>,
}

impl Supervisor {
    /// Runs until the loop says `Done`.
    pub fn run(mut self) -> Stats {
        let mut st = Stats::default();
        let mut state = State {
            law: self.law.clone(),
            law_params: self.cfg.law_params(&self.law),
            tick: 0,
            t: 0.0,
            last_swap_tick: None,
            deadline_misses: 0,
            state_gaps: GapStats::default(),
            setpoint_gaps: GapStats::default(),
            dropped_records: 0,
            rejected_messages: 0,
            publish_failures: 0,
            shelf: HashMap::new(),
            pending: HashMap::new(),
            e: [0.0; 2],
            params_in_flight: None,
            safe: None,
            safe_code: 0,
            alarm: None,
        };
        // The control service and the stats topic. Without them the daemon
        // still controls; say so once.
        let node = create_node("controller-daemon-supervisor")
            .map_err(|e| tracing::warn!("control service unavailable (no swaps from armctl): {e}"))
            .ok();
        let server = match node.as_ref().map(|n| control_service(n, &self.namespace)) {
            Some(Ok(svc)) => match svc.server_builder().create() {
                Ok(srv) => Some((svc, srv)),
                Err(e) => {
                    let msg = if format!("{e:?}").contains("ExceedsMaxSupportedServers") {
                        format!(
                            "another controller-daemon already commands namespace {:?} (one active commander per namespace)",
                            self.namespace.as_str()
                        )
                    } else {
                        format!("cannot serve the control service: {e:?}")
                    };
                    let _ = self.ready.send(Err(msg));
                    return st;
                }
            },
            Some(Err(e)) => {
                let _ = self
                    .ready
                    .send(Err(format!("cannot open the control service: {e}")));
                return st;
            }
            None => {
                let _ = self
                    .ready
                    .send(Err("cannot create the supervisor's iceoryx2 node".into()));
                return st;
            }
        };
        let _ = self.ready.send(Ok(()));
        let stats_pub = node.as_ref().and_then(|n| {
            stats_service(n, &self.namespace)
                .and_then(|f| publisher(&f, &self.namespace.service(topic::STATS)).map(|p| (f, p)))
                .map_err(|e| {
                    tracing::warn!("stats topic unavailable (no armctl stats/monitor): {e}")
                })
                .ok()
        });
        let mut win = Window::default();
        let mut last_stats = Instant::now();
        if let Some(w) = self.series.as_mut() {
            w.line(None, format_args!("t,e1,e2,tau1,tau2,law"));
        }
        let mut window_max = [0.0f64; 2];
        let mut last_print = Instant::now();
        loop {
            std::thread::sleep(Duration::from_millis(5) + self.test_stall);
            // Reports from the loop first, so replies name the newest tick.
            loop {
                match self.rx.try_recv() {
                    Ok(Report::Tick(r)) => {
                        st.wake_lateness.record(r.lateness_ns.max(0) as u64);
                        if r.period_ns > 0 {
                            st.period.record(r.period_ns as u64);
                        }
                        st.compute.record(r.compute_ns);
                        st.state_age.record(r.state_age_ns);
                        win.record(&r);
                        if r.swap {
                            st.swap_work.record(r.work_ns);
                        } else {
                            st.work.record(r.work_ns);
                        }
                        for (m, e) in window_max.iter_mut().zip(r.e) {
                            *m = m.max(e.abs());
                        }
                        if let Some(w) = self.series.as_mut() {
                            w.line(
                                Some(r.tick),
                                format_args!(
                                    "{},{:e},{:e},{:e},{:e},{}",
                                    r.t, r.e[0], r.e[1], r.tau[0], r.tau[1], r.law
                                ),
                            );
                        }
                        state.tick = r.tick;
                        state.t = r.t;
                        state.e = r.e;
                        state.deadline_misses = r.deadline_misses;
                        state.state_gaps = r.state_gaps;
                        state.dropped_records = r.dropped_records;
                        state.rejected_messages = r.rejected_messages;
                        state.publish_failures = r.publish_failures;
                        state.setpoint_gaps = r.setpoint_gaps;
                    }
                    Ok(Report::Event(Event::Returned { old, mut buf })) => {
                        // The old law ends here, off the control thread; its
                        // learned state stays on the shelf for a `--resume`.
                        let n = old.write_state(&mut buf[..]);
                        state
                            .shelf
                            .insert(old.name().to_string(), buf[..n].to_vec());
                        drop(old);
                    }
                    Ok(Report::Event(Event::SwapDone {
                        id,
                        tick,
                        from,
                        to,
                        torque_step,
                    })) => {
                        st.swaps.push(SwapRecord {
                            tick,
                            from: from.into(),
                            to: to.into(),
                            torque_step,
                        });
                        state.law = to.to_string();
                        state.last_swap_tick = Some(tick);
                        if let Some(params) = state.params_in_flight.take() {
                            state.law_params = params;
                        }
                        if let Some(p) = state.pending.remove(&id) {
                            let _ = p.req.send_copy(ControlReply::new(
                                true,
                                tick,
                                &format!(
                                    "accepted at tick {tick}: {from} -> {to}, torque step [{:.3}, {:.3}] N m",
                                    torque_step[0], torque_step[1]
                                ),
                            ));
                        }
                    }
                    Ok(Report::Event(Event::SwapFailed {
                        id,
                        tick,
                        error,
                        new,
                    })) => {
                        drop(new);
                        st.count_rejected("refused");
                        state.params_in_flight = None;
                        if let Some(p) = state.pending.remove(&id) {
                            let _ = p.req.send_copy(ControlReply::new(
                                false,
                                tick,
                                &format!(
                                    "rejected at tick {tick}: {error}; {} keeps running",
                                    state.law
                                ),
                            ));
                        }
                    }
                    Ok(Report::Event(Event::SafeState { tick, cause })) => {
                        if cause == control_laws::control_core::SafeCause::Shutdown {
                            tracing::info!("tick {tick}: stopping: hold, then a final zero torque");
                        } else {
                            tracing::warn!(
                                "safe state at tick {tick}: hold ({}); `armctl reset` to leave it",
                                cause.as_str()
                            );
                        }
                        state.safe = Some(cause.as_str());
                        state.safe_code = cause as u32;
                        st.safe_states.push((tick, cause.as_str()));
                        if cause == control_laws::control_core::SafeCause::StaleState {
                            // A dead plant leaves its resources; clean them here,
                            // off the control thread.
                            let (removed, _) = cleanup_dead_nodes();
                            if removed > 0 {
                                tracing::info!("removed the resources of {removed} dead node(s)");
                            }
                        }
                    }
                    Ok(Report::Event(Event::Faulted {
                        tick,
                        law,
                        fault,
                        fallback,
                    })) => {
                        tracing::error!(
                            "law {} failed at tick {tick} ({fault}); fallback {fallback} took over",
                            law.name()
                        );
                        st.alarms.push(Alarm {
                            tick,
                            law: law.name().into(),
                            fault: fault.to_string(),
                            fallback: fallback.into(),
                        });
                        state.alarm = Some(format!("{}: {fault}", law.name()));
                        state.law = fallback.to_string();
                        drop(law);
                        // Arm the next fallback.
                        if self.cfg.safety.fallback != "hold" {
                            if let Ok(fb) = self.cfg.build_law(&self.cfg.safety.fallback) {
                                let _ = self.cmd_tx.try_send(LoopCmd::Fallback(fb));
                            }
                        }
                    }
                    Ok(Report::Event(Event::FaultNoFallback { tick, law, fault })) => {
                        tracing::error!(
                            "law {law} failed at tick {tick} ({fault}); no fallback: holding"
                        );
                        st.alarms.push(Alarm {
                            tick,
                            law: law.into(),
                            fault: fault.to_string(),
                            fallback: "hold".into(),
                        });
                        state.alarm = Some(format!("{law}: {fault}"));
                    }
                    Ok(Report::Event(Event::ResetDone { id, tick, result })) => {
                        let (ok, text) = match result {
                            Ok(Some(c)) => {
                                state.safe = None;
                                state.safe_code = 0;
                                tracing::info!("reset at tick {tick}: left hold ({})", c.as_str());
                                (true, format!("accepted at tick {tick}: left hold ({}); re-entering the trajectory from the measured state", c.as_str()))
                            }
                            Ok(None) => (true, format!("accepted at tick {tick}: no safe state was latched")),
                            Err(c) => (false, format!("rejected at tick {tick}: the cause {} is still present; still holding", c.as_str())),
                        };
                        if ok {
                            state.alarm = None;
                        }
                        if let Some(p) = state.pending.remove(&id) {
                            let _ = p.req.send_copy(ControlReply::new(ok, tick, &text));
                        }
                    }
                    Ok(Report::Event(Event::Dropped { law })) => drop(law),
                    Ok(Report::Event(Event::StateSaved {
                        id,
                        tick,
                        law,
                        n,
                        buf,
                    })) => {
                        if let Some(p) = state.pending.remove(&id) {
                            let saved = SavedState {
                                law: law.into(),
                                tick,
                                params: state.law_params.clone(),
                                state: buf[..n].to_vec(),
                            };
                            let reply = match serde_json::to_string_pretty(&saved)
                                .map_err(|e| e.to_string())
                                .and_then(|t| std::fs::write(&p.path, t + "\n").map_err(|e| format!("{}: {e}", p.path)))
                            {
                                Ok(()) => ControlReply::new(true, tick, &format!("saved {n} numbers of {law}'s learned state at tick {tick} to {}", p.path)),
                                Err(e) => ControlReply::new(false, tick, &format!("cannot save: {e}")),
                            };
                            let _ = p.req.send_copy(reply);
                        }
                    }
                    Ok(Report::Takeover {
                        tick,
                        input,
                        from,
                        to,
                    }) => {
                        tracing::warn!(
                            "tick {tick}: input {input} taken over by publisher {to:032x} \
                             (the followed one, {from:032x}, was silent for its latch time)"
                        );
                        st.takeovers.push(scenario::TakeoverEntry {
                            tick,
                            input: input.into(),
                            from: format!("{from:032x}"),
                            to: format!("{to:032x}"),
                        });
                    }
                    Ok(Report::Done) | Err(TryRecvError::Disconnected) => {
                        st.final_safe_state = state.safe;
                        for (_, p) in state.pending.drain() {
                            let _ = p.req.send_copy(ControlReply::new(
                                false,
                                state.tick,
                                "the daemon is stopping",
                            ));
                        }
                        if let Some(w) = self.series.take() {
                            st.outputs_failed.extend(w.finish(Some(state.tick)));
                        }
                        return st;
                    }
                    Err(TryRecvError::Empty) => break,
                }
            }
            if last_stats.elapsed() >= Duration::from_secs(1) {
                if let Some((_, p)) = &stats_pub {
                    send(p, win.stats(&state, st.swaps.len() as u64));
                }
                win.reset();
                last_stats = Instant::now();
            }
            if let Some((_, srv)) = &server {
                while let Ok(Some(req)) = srv.receive() {
                    // A copy of plain integers and bytes: any bit pattern a peer
                    // wrote is a valid ControlRequest; `decode` judges it.
                    let r = *req;
                    let (kind, law, text) = match self.decode(&r) {
                        Ok(d) => d,
                        Err(e) => {
                            st.count_rejected(e.cause());
                            let _ = req.send_copy(ControlReply::new(
                                false,
                                state.tick,
                                &format!("rejected: {e}"),
                            ));
                            continue;
                        }
                    };
                    match self.handle(kind, &law, &text, &r, &mut state, &st) {
                        Handled::Reply(ok, text) => {
                            if !ok {
                                st.count_rejected("refused");
                            }
                            let _ = req.send_copy(ControlReply::new(ok, state.tick, &text));
                        }
                        Handled::Deferred(id, path) => {
                            state.pending.insert(id, Pending { req, kind, path });
                        }
                    }
                }
            }
            if let Some(iv) = self.status_interval {
                if last_print.elapsed() >= iv && st.compute.count() > 0 {
                    let (w, c) = (st.wake_lateness.summary(), st.compute.summary());
                    // Not println!: a reader that went away (a `| tee` ended by
                    // the same Ctrl-C) must not panic this thread mid-stop.
                    use std::io::Write as _;
                    let written = writeln!(
                        std::io::stdout().lock(),
                        "t={:7.2}s law={:<18} |e1|max={:.2e} |e2|max={:.2e} wake p50={:.1}us p99={:.1}us compute p50={:.2}us misses={} {} swaps={}{}{}",
                        state.t,
                        state.law,
                        window_max[0],
                        window_max[1],
                        w.p50 as f64 / 1e3,
                        w.p99 as f64 / 1e3,
                        c.p50 as f64 / 1e3,
                        state.deadline_misses,
                        gaps_text(&state.state_gaps, &state.setpoint_gaps),
                        st.swaps.len(),
                        drops_text(&state),
                        state.safe.map(|c| format!("  SAFE STATE: hold ({c}); `armctl reset` to leave")).unwrap_or_default()
                    );
                    if let Err(e) = written {
                        tracing::warn!("status line: stdout is gone ({e}); no more status lines");
                        self.status_interval = None;
                    }
                    window_max = [0.0; 2];
                    last_print = Instant::now();
                }
            }
        }
    }

    /// Checks every field a peer controls before anything acts on it: the
    /// kind, the flags, the law name, the text and the blend window.
    fn decode(&self, r: &ControlRequest) -> Result<(RequestKind, String, String), RequestError> {
        let kind = r.kind()?;
        if r.flags & !REQUEST_FLAGS != 0 {
            return Err(RequestError::UnknownFlags(r.flags & !REQUEST_FLAGS));
        }
        let law = r.law.parse().map_err(RequestError::LawName)?;
        let text = r.text().map_err(RequestError::Text)?;
        let max = max_blend_ticks(&self.cfg);
        if r.blend_ticks > max {
            return Err(RequestError::BlendTooLong {
                got: r.blend_ticks,
                max,
            });
        }
        Ok((kind, law.to_string(), text.to_string()))
    }

    fn handle(
        &mut self,
        kind: RequestKind,
        law: &str,
        text: &str,
        r: &ControlRequest,
        s: &mut State,
        st: &Stats,
    ) -> Handled {
        let law = law.to_string();
        match kind {
            RequestKind::List => Handled::Reply(true, list_json(&self.cfg).to_string()),
            RequestKind::Status => Handled::Reply(true, status_json(s, st, &self.cfg).to_string()),
            RequestKind::Reset => {
                let id = self.next_id;
                match self.cmd_tx.try_send(LoopCmd::Reset { id }) {
                    Ok(()) => {
                        self.next_id += 1;
                        Handled::Deferred(id, String::new())
                    }
                    Err(_) => Handled::Reply(false, "rejected: the loop is busy; try again".into()),
                }
            }
            RequestKind::Swap | RequestKind::Set | RequestKind::LoadState if s.swap_pending() => {
                Handled::Reply(
                    false,
                    "rejected: a swap is already pending; try again when it has taken effect"
                        .into(),
                )
            }
            RequestKind::Swap => {
                let resume = r.flags & REQUEST_RESUME != 0;
                match self.prepare(&law, text, resume, s) {
                    Ok((built, params)) => self.send_swap(built, params, false, r.blend_ticks, s),
                    Err(e) => Handled::Reply(false, format!("rejected: {e}")),
                }
            }
            RequestKind::Set => {
                let current = s.law.clone();
                match self.prepare(&current, text, false, s) {
                    Ok((built, params)) => self.send_swap(built, params, true, 0, s),
                    Err(e) => Handled::Reply(false, format!("rejected: {e}")),
                }
            }
            RequestKind::SaveState => {
                let path = text.to_string();
                if path.is_empty() {
                    return Handled::Reply(false, "rejected: save-state needs a file path".into());
                }
                let id = self.next_id;
                match self.cmd_tx.try_send(LoopCmd::SaveState {
                    id,
                    buf: state_buf(),
                }) {
                    Ok(()) => {
                        self.next_id += 1;
                        Handled::Deferred(id, path)
                    }
                    Err(_) => Handled::Reply(false, "rejected: the loop is busy; try again".into()),
                }
            }
            RequestKind::LoadState => match self.load(text) {
                Ok((built, params)) => self.send_swap(built, params, false, r.blend_ticks, s),
                Err(e) => Handled::Reply(false, format!("rejected: {e}")),
            },
        }
    }

    /// Builds `law` with the scenario's parameters plus `overrides`
    /// (`key=value` per line or comma-separated), optionally restoring the
    /// learned state it had when it was last swapped out.
    fn prepare(
        &self,
        law: &str,
        overrides: &str,
        resume: bool,
        s: &State,
    ) -> Result<(Box<dyn Controller>, toml::Table), String> {
        let spec = control_laws::find(law).ok_or_else(|| {
            format!(
                "unknown law {law:?}; known: {}",
                scenario::law_names().join(", ")
            )
        })?;
        let mut params = if law == s.law {
            s.law_params.clone()
        } else {
            self.cfg.law_params(law)
        };
        let defaults = (spec.defaults)();
        for item in overrides
            .split(['\n', ','])
            .map(str::trim)
            .filter(|x| !x.is_empty())
        {
            let (k, v) = item
                .split_once('=')
                .ok_or_else(|| format!("override {item:?}: want key=value"))?;
            let (k, v) = (k.trim(), v.trim());
            if !defaults.contains_key(k) {
                let known: Vec<&String> = defaults.keys().collect();
                return Err(format!(
                    "law {law} has no parameter {k:?}; its parameters: {}",
                    if known.is_empty() {
                        "none".to_string()
                    } else {
                        known
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    }
                ));
            }
            let value: toml::Table = toml::from_str(&format!("v = {v}"))
                .map_err(|_| format!("{k} = {v}: not a TOML value"))?;
            params.insert(k.to_string(), value["v"].clone());
        }
        let mut built = control_laws::build(law, &params, &self.cfg.law_context())
            .map_err(|e| e.to_string())?;
        if resume {
            let saved = s.shelf.get(law).ok_or_else(|| {
                format!("--resume: {law} has not run before in this daemon; nothing to resume")
            })?;
            built
                .read_state(saved)
                .map_err(|e| format!("--resume {law}: {e}"))?;
        }
        Ok((built, params))
    }

    fn load(&self, path: &str) -> Result<(Box<dyn Controller>, toml::Table), String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("load-state {path}: {e}"))?;
        let saved: SavedState =
            serde_json::from_str(&text).map_err(|e| format!("load-state {path}: {e}"))?;
        let mut built = control_laws::build(&saved.law, &saved.params, &self.cfg.law_context())
            .map_err(|e| format!("load-state {path}: {e}"))?;
        built
            .read_state(&saved.state)
            .map_err(|e| format!("load-state {path}: {e}"))?;
        Ok((built, saved.params))
    }

    fn send_swap(
        &mut self,
        law: Box<dyn Controller>,
        params: toml::Table,
        transfer: bool,
        blend: u32,
        s: &mut State,
    ) -> Handled {
        let id = self.next_id;
        let blend_ticks = if blend > 0 {
            blend
        } else {
            self.default_blend_ticks
        };
        let cmd = SwapCmd {
            id,
            law,
            at_tick: None,
            transfer,
            blend_ticks,
            buf: state_buf(),
        };
        match self.cmd_tx.try_send(LoopCmd::Swap(Box::new(cmd))) {
            Ok(()) => {
                self.next_id += 1;
                s.params_in_flight = Some(params);
                Handled::Deferred(id, String::new())
            }
            // The rejected law is dropped here, off the control thread.
            Err(_) => Handled::Reply(
                false,
                "rejected: the loop is busy with earlier commands; try again".into(),
            ),
        }
    }
}

enum Handled {
    Reply(bool, String),
    Deferred(u64, String),
}

struct State {
    law: String,
    law_params: toml::Table,
    tick: u64,
    t: f64,
    last_swap_tick: Option<u64>,
    deadline_misses: u64,
    state_gaps: GapStats,
    setpoint_gaps: GapStats,
    dropped_records: u64,
    rejected_messages: u64,
    publish_failures: u64,
    shelf: HashMap<String, Vec<f64>>,
    pending: HashMap<u64, Pending>,
    e: [f64; 2],
    /// Parameters of the law in flight to the loop (become `law_params` when it lands).
    params_in_flight: Option<toml::Table>,
    /// The latched safe state, and the latest alarm.
    safe: Option<&'static str>,
    safe_code: u32,
    alarm: Option<String>,
}

impl State {
    fn swap_pending(&self) -> bool {
        self.pending.values().any(|p| {
            matches!(
                p.kind,
                RequestKind::Swap | RequestKind::Set | RequestKind::LoadState
            )
        })
    }
}

fn dist(d: Distribution) -> serde_json::Value {
    serde_json::to_value(d).unwrap_or_default()
}

fn status_json(s: &State, st: &Stats, cfg: &ScenarioConfig) -> serde_json::Value {
    json!({
        "controller": s.law,
        "tick": s.tick,
        "t": s.t,
        "since_last_swap_s": s.last_swap_tick.map(|k| (s.tick.saturating_sub(k)) as f64 * cfg.dt()),
        "safe_state": s.safe,
        "alarm": s.alarm,
        "alarms": st.alarms,
        "swap_pending": s.swap_pending(),
        "e": s.e,
        "swaps": st.swaps,
        "deadline_misses": s.deadline_misses,
        "state_gaps": s.state_gaps,
        "setpoint_gaps": s.setpoint_gaps,
        "dropped_records": s.dropped_records,
        "rejected_messages": s.rejected_messages,
        "publish_failures": s.publish_failures,
        "rejected_requests": st.rejected_requests,
        "rejected_requests_by_cause": st.rejected_requests_by_cause,
        "takeovers": st.takeovers,
        "loop": {
            "wake_lateness_ns": dist(st.wake_lateness.summary()),
            "period_ns": dist(st.period.summary()),
            "compute_ns": dist(st.compute.summary()),
            "state_age_ns": dist(st.state_age.summary()),
            "tick_work_ns": dist(st.work.summary()),
            "swap_tick_work_ns": dist(st.swap_work.summary()),
        }
    })
}

fn list_json(cfg: &ScenarioConfig) -> serde_json::Value {
    let laws: Vec<serde_json::Value> = control_laws::REGISTRY
        .iter()
        .map(|l| {
            let mut params = (l.defaults)();
            for (k, v) in cfg.law_params(l.name) {
                params.insert(k, v);
            }
            let docs: serde_json::Map<String, serde_json::Value> = l
                .param_docs
                .iter()
                .map(|(k, d)| {
                    (
                        (*k).to_string(),
                        json!({"value": params.get(*k).map(|v| v.to_string()), "doc": d}),
                    )
                })
                .collect();
            json!({"name": l.name, "summary": l.summary, "params": docs})
        })
        .collect();
    json!({"laws": laws, "gains": {"kp": cfg.gains.kp, "kv": cfg.gains.kv}})
}

/// The last second's distributions, for the rolling summary.
#[derive(Default)]
struct Window {
    wake: Histogram,
    period: Histogram,
    compute: Histogram,
    age: Histogram,
    work: Histogram,
    max_abs_e: [f64; 2],
}

/// The status line's losses, each only when non-zero: nothing is lost
/// without a word.
fn drops_text(s: &State) -> String {
    let mut t = String::new();
    if s.rejected_messages > 0 {
        t += &format!(" rejected={}", s.rejected_messages);
    }
    if s.dropped_records > 0 {
        t += &format!(
            " DROPPED RECORDS={} (statistics and series miss them)",
            s.dropped_records
        );
    }
    if s.publish_failures > 0 {
        t += &format!(" PUBLISH FAILURES={}", s.publish_failures);
    }
    t
}

fn gap_counts(g: GapStats) -> GapCounts {
    GapCounts {
        bridged: g.bridged,
        over_grace: g.over_grace,
        max_ns: g.max_ns,
        latched: g.latched,
    }
}

/// The status line's watchdog part: gaps bridged (and past the grace) per input.
fn gaps_text(state: &GapStats, setpoint: &GapStats) -> String {
    format!(
        "gaps state={}/{}>grace setpoint={}/{}>grace max={:.1}ms",
        state.bridged,
        state.over_grace,
        setpoint.bridged,
        setpoint.over_grace,
        state.max_ns.max(setpoint.max_ns) as f64 * 1e-6
    )
}

fn dist_ns(d: Distribution) -> DistNs {
    DistNs {
        count: d.count,
        p50: d.p50,
        p99: d.p99,
        p999: d.p999,
        max: d.max,
    }
}

impl Window {
    /// Starts the next second in the same buffers: allocating five histograms
    /// a second made the daemon's RSS swing by ~0.9 MB as the allocator handed
    /// the pages back and took them again (seen in scripts/soak.sh).
    fn reset(&mut self) {
        for h in [
            &mut self.wake,
            &mut self.period,
            &mut self.compute,
            &mut self.age,
            &mut self.work,
        ] {
            h.reset();
        }
        self.max_abs_e = [0.0; 2];
    }

    fn record(&mut self, r: &TickRecord) {
        self.wake.record(r.lateness_ns.max(0) as u64);
        if r.period_ns > 0 {
            self.period.record(r.period_ns as u64);
        }
        self.compute.record(r.compute_ns);
        self.age.record(r.state_age_ns);
        self.work.record(r.work_ns);
        for j in 0..2 {
            self.max_abs_e[j] = self.max_abs_e[j].max(r.e[j].abs());
        }
    }

    fn stats(&self, s: &State, swaps: u64) -> LoopStats {
        LoopStats {
            tick: s.tick,
            t: s.t,
            controller: LawName::new(&s.law),
            e: s.e,
            max_abs_e: self.max_abs_e,
            wake_lateness: dist_ns(self.wake.summary()),
            period: dist_ns(self.period.summary()),
            compute: dist_ns(self.compute.summary()),
            state_age: dist_ns(self.age.summary()),
            work: dist_ns(self.work.summary()),
            deadline_misses: s.deadline_misses,
            swaps,
            state_gaps: gap_counts(s.state_gaps),
            setpoint_gaps: gap_counts(s.setpoint_gaps),
            dropped_records: s.dropped_records,
            rejected_messages: s.rejected_messages,
            publish_failures: s.publish_failures,
            safe_state: s.safe_code,
            _pad: 0,
        }
    }
}
