//! The control service (iceoryx2 request-response): every request a peer
//! sends is decoded and judged here, new laws are built and configured here
//! (parsing, allocation, loading state: off the control thread) and handed to
//! the loop, and the loop's answers (a swap done or refused, a reset, a state
//! saved) become the replies the waiting clients get.
//!
//! [`Control`] is the logic, generic over the handle of a waiting request so
//! that it runs in unit tests without iceoryx2; [`Server`] is the port.
//!
//! Two services: `control` (swap, set, reset, status, list) and
//! `learned_state` (save-state and load-state), whose messages carry the
//! state itself. Nothing a peer sends names a file: the supervisor opens no
//! path on anyone's behalf, so no request can make it read, write or wait on
//! one (docs/remote.md, "What a peer can make the daemon do").

use std::collections::HashMap;

use control_laws::{ConfigError, Controller, LawError};
use crossbeam_channel::Sender;
use iceoryx2::active_request::ActiveRequest;
use iceoryx2::prelude::ipc;
use iceoryx2::service::port_factory::server::ServerCreateError;
use ipc_types::api;
use ipc_types::{
    ControlReply, ControlRequest, ControlService, IpcError, IpcNode, LearnedState,
    LearnedStateError, LearnedStateService, Namespace, RequestError, RequestKind, SafeCause,
    StateReply, StateRequest, StateRequestKind, REQUEST_FLAGS, REQUEST_RESUME,
};
use scenario::ScenarioConfig;
use serde::Serialize;

use super::events::Requested;
use super::protocol::{state_buf, Event, LoopCmd, Report, SwapCmd};
use super::stats::{self, Alarm, Live, Stats, SwapRecord};
use ipc_types::{REQUESTED_LOAD_STATE, REQUESTED_SET, REQUESTED_SWAP};

// The state service's numbers are the laws' preallocated state buffer.
const _: () = assert!(ipc_types::STATE_NUMBERS == control_laws::MAX_STATE);

/// Why a request is refused before anything changes. The reply is
/// `rejected: <this>`, and the refusal is counted by [`Refusal::cause`].
#[derive(Debug, thiserror::Error)]
pub enum Refusal {
    /// The request's bytes do not decode (unknown kind or flags, bad text).
    #[error(transparent)]
    Malformed(#[from] RequestError),
    #[error("unknown law {law:?}; known: {known}")]
    UnknownLaw { law: String, known: String },
    #[error("override {0:?}: want key=value")]
    NotKeyValue(String),
    #[error("law {law} has no parameter {key:?}; its parameters: {known}")]
    NoSuchParameter {
        law: String,
        key: String,
        known: String,
    },
    #[error("{key} = {value}: not a TOML value")]
    NotToml { key: String, value: String },
    /// The law refused its parameters.
    #[error("{0}")]
    Config(ConfigError),
    #[error("--resume: {0} has not run before in this daemon; nothing to resume")]
    NothingToResume(String),
    #[error("--resume {law}: {error}")]
    Resume { law: String, error: LawError },
    /// A state request of a kind this daemon does not know.
    #[error("unknown state request kind {0} (known: 0 save-state, 1 load-state)")]
    StateKind(u32),
    #[error("unknown state request flag bits 0x{0:x} (none is defined)")]
    StateFlags(u32),
    /// The state's bytes do not decode.
    #[error("load-state: {0}")]
    BadState(LearnedStateError),
    #[error("load-state {law}: {error}")]
    LoadState { law: String, error: LoadError },
    /// One swap at a time: the others are told to come back.
    #[error("a swap is already pending; try again when it has taken effect")]
    SwapPending,
    /// The loop's command channel is full.
    #[error("the loop is busy; try again")]
    LoopBusy,
    #[error("the loop is busy with earlier commands; try again")]
    LoopBusyWithSwaps,
}

impl Refusal {
    /// The key in `rejected_requests_by_cause`: the decoder's cause for bytes
    /// that do not decode, `refused` for a well-formed request we said no to.
    pub fn cause(&self) -> &'static str {
        match self {
            Self::Malformed(e) => e.cause(),
            Self::StateKind(_) => "unknown_kind",
            Self::StateFlags(_) => "unknown_flags",
            Self::BadState(e) => e.cause(),
            _ => "refused",
        }
    }
}

/// Why `load-state` could not build the saved law.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    #[error("the parameters are not a TOML table: {0}")]
    Params(String),
    #[error("{0}")]
    Build(ConfigError),
    #[error("{0}")]
    State(LawError),
}

/// Why `save-state` could not send the state.
#[derive(Debug, thiserror::Error)]
pub enum SaveError {
    #[error("the parameters do not encode as TOML: {0}")]
    Params(String),
    #[error(transparent)]
    TooBig(ipc_types::LearnedStateTooBig),
}

/// What came of a request the loop had to act on.
#[derive(Debug)]
pub enum Outcome {
    Swapped {
        tick: u64,
        from: &'static str,
        to: &'static str,
        torque_step: [f64; 2],
    },
    /// The new law refused the running law's state.
    SwapRefused {
        tick: u64,
        error: LawError,
        running: String,
    },
    LeftHold {
        tick: u64,
        cause: SafeCause,
    },
    NothingLatched {
        tick: u64,
    },
    StillHolding {
        tick: u64,
        cause: SafeCause,
    },
    Saved {
        tick: u64,
        n: usize,
        law: &'static str,
        state: Box<LearnedState>,
    },
    SaveFailed {
        tick: u64,
        error: SaveError,
    },
    Stopping {
        tick: u64,
    },
}

impl Outcome {
    fn reply(&self) -> Reply {
        let (ok, tick) = match *self {
            Self::Swapped { tick, .. }
            | Self::LeftHold { tick, .. }
            | Self::NothingLatched { tick }
            | Self::Saved { tick, .. } => (true, tick),
            Self::SwapRefused { tick, .. }
            | Self::StillHolding { tick, .. }
            | Self::SaveFailed { tick, .. }
            | Self::Stopping { tick } => (false, tick),
        };
        let state = match self {
            Self::Saved { state, .. } => Some(state.clone()),
            _ => None,
        };
        Reply {
            ok,
            tick,
            text: self.to_string(),
            state,
        }
    }
}

impl std::fmt::Display for Outcome {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Swapped {
                tick,
                from,
                to,
                torque_step: [a, b],
            } => write!(
                f,
                "accepted at tick {tick}: {from} -> {to}, torque step [{a:.3}, {b:.3}] N m"
            ),
            Self::SwapRefused {
                tick,
                error,
                running,
            } => write!(f, "rejected at tick {tick}: {error}; {running} keeps running"),
            Self::LeftHold { tick, cause } => write!(
                f,
                "accepted at tick {tick}: left hold ({}); re-entering the trajectory from the measured state",
                cause.as_str()
            ),
            Self::NothingLatched { tick } => {
                write!(f, "accepted at tick {tick}: no safe state was latched")
            }
            Self::StillHolding { tick, cause } => write!(
                f,
                "rejected at tick {tick}: the cause {} is still present; still holding",
                cause.as_str()
            ),
            Self::Saved { tick, n, law, .. } => write!(
                f,
                "sent {n} numbers of {law}'s learned state at tick {tick}"
            ),
            Self::SaveFailed { error, .. } => write!(f, "cannot save: {error}"),
            Self::Stopping { .. } => write!(f, "the daemon is stopping"),
        }
    }
}

/// A reply before it is put on the bus.
#[derive(Debug, Clone, PartialEq)]
pub struct Reply {
    pub ok: bool,
    pub tick: u64,
    pub text: String,
    /// A save-state's learned state (state service only).
    pub state: Option<Box<LearnedState>>,
}

impl Reply {
    fn rejected(tick: u64, why: &Refusal) -> Self {
        Self {
            ok: false,
            tick,
            text: format!("rejected: {why}"),
            state: None,
        }
    }

    /// A typed payload as JSON text (`status`, `list`).
    fn json(tick: u64, payload: &impl Serialize) -> Self {
        match serde_json::to_string(payload) {
            Ok(text) => Self {
                ok: true,
                tick,
                text,
                state: None,
            },
            Err(e) => Self {
                ok: false,
                tick,
                text: format!("cannot encode the reply: {e}"),
                state: None,
            },
        }
    }

    pub fn wire(&self) -> ControlReply {
        ControlReply::new(self.ok, self.tick, &self.text)
    }
}

/// The longest blend a request may ask for: a minute of ticks (a longer one
/// would keep a swap pending, and every later swap refused, for that long).
fn max_blend_ticks(cfg: &ScenarioConfig) -> u32 {
    (cfg.timing.rate_hz * 60.0).min(u32::MAX as f64) as u32
}

/// What a waiting request asked the loop for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Asked {
    Control(RequestKind),
    State(StateRequestKind),
}

/// A request the loop has yet to act on, with the handle to answer it by.
struct Waiting<R> {
    req: R,
    asked: Asked,
}

enum Handled {
    Now(Reply),
    /// Sent to the loop as command `id`; answered when its report comes.
    Wait(u64),
}

/// The control service's logic: requests in, commands to the loop and
/// replies out. `R` is how a waiting request is answered later.
pub struct Control<R> {
    cfg: ScenarioConfig,
    /// The daemon's namespace (where `external` finds its law process).
    ns: ipc_types::Namespace,
    cmd_tx: Sender<LoopCmd>,
    /// The next command id (the first ones went to scheduled swaps).
    next_id: u64,
    /// Ids below this one were scheduled at start (`--swap-at`,
    /// `--commands-file`); the others are requests.
    first_request_id: u64,
    default_blend_ticks: u32,
    /// Parameters of the running law, and of the one in flight to the loop
    /// (they become the running law's when it lands).
    law_params: toml::Table,
    params_in_flight: Option<toml::Table>,
    /// Per scheduled id (below `first_request_id`), the parameters its
    /// swap's law was built with: the running law's once it lands.
    pub scheduled_params: Vec<Option<toml::Table>>,
    /// Learned states of the laws swapped out, for `--resume`.
    shelf: HashMap<String, Vec<f64>>,
    waiting: HashMap<u64, Waiting<R>>,
    /// Control events noted here, published by the supervisor's round.
    pub events: super::events::Outbox,
}

impl<R> Control<R> {
    pub fn new(
        cfg: ScenarioConfig,
        ns: ipc_types::Namespace,
        cmd_tx: Sender<LoopCmd>,
        next_id: u64,
        default_blend_ticks: u32,
        law: &str,
    ) -> Self {
        Self {
            law_params: cfg.law_params(law),
            cfg,
            ns,
            cmd_tx,
            next_id,
            first_request_id: next_id,
            default_blend_ticks,
            params_in_flight: None,
            scheduled_params: Vec::new(),
            shelf: HashMap::new(),
            waiting: HashMap::new(),
            events: Default::default(),
        }
    }

    pub fn swap_pending(&self) -> bool {
        self.waiting.values().any(|w| {
            matches!(
                w.asked,
                Asked::Control(RequestKind::Swap | RequestKind::Set)
                    | Asked::State(StateRequestKind::Load)
            )
        })
    }

    /// Serves one request: its reply now, or `None` when it waits for the
    /// loop (then [`Control::on_report`] answers it). Every refusal is counted.
    pub fn request(
        &mut self,
        r: &ControlRequest,
        req: R,
        live: &Live,
        st: &mut Stats,
    ) -> Option<(R, Reply)> {
        let decoded = decode(r, max_blend_ticks(&self.cfg)).map_err(Refusal::from);
        // Which law a swap-like request is about, for its event; with what
        // a replay needs to re-apply it (the kind, the blend used, --resume).
        let blend = |asked: u32| {
            if asked > 0 {
                asked
            } else {
                self.default_blend_ticks
            }
        };
        let asked = decoded
            .as_ref()
            .ok()
            .and_then(|(kind, law, text)| match kind {
                RequestKind::Swap => Some((
                    law.clone(),
                    text.clone(),
                    Requested {
                        kind: REQUESTED_SWAP,
                        blend_ticks: blend(r.blend_ticks),
                        resume: r.flags & REQUEST_RESUME != 0,
                    },
                )),
                RequestKind::Set => Some((
                    live.law.clone(),
                    text.clone(),
                    Requested {
                        kind: REQUESTED_SET,
                        blend_ticks: blend(0),
                        resume: false,
                    },
                )),
                _ => None,
            });
        let handled = decoded.and_then(|(kind, law, text)| {
            self.handle(kind, &law, &text, r, live, st)
                .map(|h| (kind, h))
        });
        match handled {
            Ok((_, Handled::Now(reply))) => Some((req, reply)),
            Ok((kind, Handled::Wait(id))) => {
                if let Some((law, text, how)) = &asked {
                    self.events
                        .swap_requested(live.tick, law, &live.law, text, *how);
                }
                let asked = Asked::Control(kind);
                self.waiting.insert(id, Waiting { req, asked });
                None
            }
            Err(e) => {
                st.count_rejected(e.cause());
                if let Some((law, _, _)) = &asked {
                    self.events
                        .swap_refused(live.tick, law, e.cause(), &e.to_string());
                }
                Some((req, Reply::rejected(live.tick, &e)))
            }
        }
    }

    fn handle(
        &mut self,
        kind: RequestKind,
        law: &str,
        text: &str,
        r: &ControlRequest,
        live: &Live,
        st: &Stats,
    ) -> Result<Handled, Refusal> {
        match kind {
            RequestKind::List => Ok(Handled::Now(Reply::json(live.tick, &list(&self.cfg)))),
            RequestKind::Status => Ok(Handled::Now(Reply::json(live.tick, &self.status(live, st)))),
            RequestKind::Reset => {
                let id = self.next_id;
                self.cmd_tx
                    .try_send(LoopCmd::Reset { id, at_tick: None })
                    .map_err(|_| Refusal::LoopBusy)?;
                self.next_id += 1;
                Ok(Handled::Wait(id))
            }
            RequestKind::Swap | RequestKind::Set if self.swap_pending() => {
                Err(Refusal::SwapPending)
            }
            RequestKind::Swap => {
                let resume = r.flags & REQUEST_RESUME != 0;
                let (built, params) = self.prepare(law, text, resume, live)?;
                self.send_swap(built, params, false, r.blend_ticks)
            }
            RequestKind::Set => {
                let (built, params) = self.prepare(&live.law, text, false, live)?;
                self.send_swap(built, params, true, 0)
            }
        }
    }

    /// Serves one request of the state service, as [`Control::request`]
    /// does one of the control service.
    pub fn state_request(
        &mut self,
        r: &StateRequest,
        req: R,
        live: &Live,
        st: &mut Stats,
    ) -> Option<(R, Reply)> {
        let kind = r.kind().ok();
        let loaded =
            (kind == Some(StateRequestKind::Load)).then(|| r.state.law.as_str().to_string());
        match self.handle_state(r) {
            Ok(Handled::Now(reply)) => Some((req, reply)),
            Ok(Handled::Wait(id)) => {
                if let Some(law) = &loaded {
                    let how = Requested {
                        kind: REQUESTED_LOAD_STATE,
                        blend_ticks: if r.blend_ticks > 0 {
                            r.blend_ticks
                        } else {
                            self.default_blend_ticks
                        },
                        resume: false,
                    };
                    self.events
                        .swap_requested(live.tick, law, &live.law, "(load-state)", how);
                }
                let asked = Asked::State(kind.unwrap_or(StateRequestKind::Save));
                self.waiting.insert(id, Waiting { req, asked });
                None
            }
            Err(e) => {
                st.count_rejected(e.cause());
                if let Some(law) = &loaded {
                    self.events
                        .swap_refused(live.tick, law, e.cause(), &e.to_string());
                }
                Some((req, Reply::rejected(live.tick, &e)))
            }
        }
    }

    fn handle_state(&mut self, r: &StateRequest) -> Result<Handled, Refusal> {
        let kind = r.kind().map_err(Refusal::StateKind)?;
        if r.flags != 0 {
            return Err(Refusal::StateFlags(r.flags));
        }
        let max = max_blend_ticks(&self.cfg);
        if r.blend_ticks > max {
            return Err(RequestError::BlendTooLong {
                got: r.blend_ticks,
                max,
            }
            .into());
        }
        match kind {
            StateRequestKind::Save => {
                let id = self.next_id;
                self.cmd_tx
                    .try_send(LoopCmd::SaveState {
                        id,
                        buf: state_buf(),
                    })
                    .map_err(|_| Refusal::LoopBusy)?;
                self.next_id += 1;
                Ok(Handled::Wait(id))
            }
            StateRequestKind::Load if self.swap_pending() => Err(Refusal::SwapPending),
            StateRequestKind::Load => {
                let (built, params) = self.load(&r.state)?;
                self.send_swap(built, params, false, r.blend_ticks)
            }
        }
    }

    /// Builds `law` with the scenario's parameters (the running ones, if it
    /// is the running law) plus `overrides` (`key=value` per line or
    /// comma-separated), optionally restoring the learned state it had when
    /// it was last swapped out.
    fn prepare(
        &self,
        law: &str,
        overrides: &str,
        resume: bool,
        live: &Live,
    ) -> Result<(Box<dyn Controller>, toml::Table), Refusal> {
        let spec = control_laws::find(law).ok_or_else(|| Refusal::UnknownLaw {
            law: law.to_string(),
            known: scenario::law_names().join(", "),
        })?;
        let mut params = if law == live.law {
            self.law_params.clone()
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
                .ok_or_else(|| Refusal::NotKeyValue(item.to_string()))?;
            let (k, v) = (k.trim(), v.trim());
            // `external` takes any key: the law process's own parameters
            if !defaults.contains_key(k) && law != control_laws::external::NAME {
                let known: Vec<&str> = defaults.keys().map(String::as_str).collect();
                return Err(Refusal::NoSuchParameter {
                    law: law.to_string(),
                    key: k.to_string(),
                    known: if known.is_empty() {
                        "none".to_string()
                    } else {
                        known.join(", ")
                    },
                });
            }
            let value: toml::Table =
                toml::from_str(&format!("v = {v}")).map_err(|_| Refusal::NotToml {
                    key: k.to_string(),
                    value: v.to_string(),
                })?;
            params.insert(k.to_string(), value["v"].clone());
        }
        let mut built = crate::external::build_law(&self.cfg, &self.ns, law, &params)
            .map_err(Refusal::Config)?;
        if resume {
            let saved = self
                .shelf
                .get(law)
                .ok_or_else(|| Refusal::NothingToResume(law.to_string()))?;
            built.read_state(saved).map_err(|error| Refusal::Resume {
                law: law.to_string(),
                error,
            })?;
        }
        Ok((built, params))
    }

    /// Builds the law of a state that came in a message (every field of it
    /// checked first) and restores its learned state.
    fn load(&self, m: &LearnedState) -> Result<(Box<dyn Controller>, toml::Table), Refusal> {
        let (law, params, numbers) = m.parts().map_err(Refusal::BadState)?;
        if control_laws::find(law).is_none() {
            return Err(Refusal::UnknownLaw {
                law: law.to_string(),
                known: scenario::law_names().join(", "),
            });
        }
        let fail = |error| Refusal::LoadState {
            law: law.to_string(),
            error,
        };
        let params: toml::Table =
            toml::from_str(params).map_err(|e| fail(LoadError::Params(e.to_string())))?;
        let mut built = crate::external::build_law(&self.cfg, &self.ns, law, &params)
            .map_err(|e| fail(LoadError::Build(e)))?;
        built
            .read_state(numbers)
            .map_err(|e| fail(LoadError::State(e)))?;
        Ok((built, params))
    }

    fn send_swap(
        &mut self,
        law: Box<dyn Controller>,
        params: toml::Table,
        transfer: bool,
        blend: u32,
    ) -> Result<Handled, Refusal> {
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
        // A refused command (and its law) is dropped here, off the control thread.
        self.cmd_tx
            .try_send(LoopCmd::Swap(Box::new(cmd)))
            .map_err(|_| Refusal::LoopBusyWithSwaps)?;
        self.next_id += 1;
        self.params_in_flight = Some(params);
        Ok(Handled::Wait(id))
    }

    /// Takes in one report of the loop (all but `Tick` and `Done`, which the
    /// supervisor's round handles); a waiting request it settles comes back
    /// with its reply. Laws that come back end here, off the control thread.
    pub fn on_report(&mut self, r: Report, live: &mut Live, st: &mut Stats) -> Option<(R, Reply)> {
        match r {
            Report::Tick(_) | Report::LoopUp | Report::Done => None,
            Report::Event(Event::Returned { old, mut buf }) => {
                // Its learned state stays on the shelf for a `--resume`.
                let n = old.write_state(&mut buf[..]);
                self.shelf.insert(old.name().to_string(), buf[..n].to_vec());
                drop(old);
                None
            }
            Report::Event(Event::SwapDone {
                id,
                tick,
                from,
                to,
                torque_step,
            }) => {
                st.swaps.push(SwapRecord {
                    tick,
                    from: from.into(),
                    to: to.into(),
                    torque_step,
                });
                live.law = to.to_string();
                live.last_swap_tick = Some(tick);
                let origin = if id < self.first_request_id {
                    ipc_types::SWAP_ORIGIN_SCHEDULED
                } else {
                    ipc_types::SWAP_ORIGIN_REQUESTED
                };
                self.events
                    .swap_applied(tick, from, to, torque_step, origin);
                // A scheduled swap lands with its own parameters; a
                // request's are the ones in flight.
                let params = if id < self.first_request_id {
                    self.scheduled_params
                        .get_mut(id as usize)
                        .and_then(Option::take)
                } else {
                    self.params_in_flight.take()
                };
                if let Some(params) = params {
                    if from == to {
                        self.events
                            .param_changes(tick, to, &self.law_params, &params);
                    }
                    self.law_params = params;
                }
                self.settle(
                    id,
                    Outcome::Swapped {
                        tick,
                        from,
                        to,
                        torque_step,
                    },
                )
            }
            Report::Event(Event::SwapFailed {
                id,
                tick,
                error,
                new,
            }) => {
                self.events
                    .swap_refused(tick, new.name(), "loop_refused", &error.to_string());
                drop(new);
                st.count_rejected("refused");
                self.params_in_flight = None;
                let running = live.law.clone();
                self.settle(
                    id,
                    Outcome::SwapRefused {
                        tick,
                        error,
                        running,
                    },
                )
            }
            Report::Event(Event::SafeState { tick, cause }) => {
                if cause == SafeCause::Shutdown {
                    tracing::info!("tick {tick}: stopping: hold, then a final zero torque");
                } else {
                    tracing::warn!(
                        "safe state at tick {tick}: hold ({}); `armctl reset` to leave it",
                        cause.as_str()
                    );
                }
                live.safe = Some(cause);
                st.safe_states.push((tick, cause.as_str()));
                self.events.safe_state(tick, cause);
                if cause == SafeCause::StaleState {
                    // A dead plant leaves its resources; clean them here,
                    // off the control thread.
                    let (removed, _) = ipc_types::cleanup_dead_nodes();
                    if removed > 0 {
                        tracing::info!("removed the resources of {removed} dead node(s)");
                    }
                }
                None
            }
            Report::Event(Event::Faulted {
                tick,
                law,
                fault,
                fallback,
            }) => {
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
                live.alarm = Some(format!("{}: {fault}", law.name()));
                self.events
                    .law_fault(tick, law.name(), fallback, &fault.to_string());
                live.law = fallback.to_string();
                // A later `set` changes the fallback's parameters, not the failed law's.
                self.law_params = self.cfg.law_params(fallback);
                drop(law);
                // Arm the next fallback.
                if self.cfg.safety.fallback != "hold" {
                    if let Ok(fb) = self.cfg.build_law(&self.cfg.safety.fallback) {
                        let _ = self.cmd_tx.try_send(LoopCmd::Fallback(fb));
                    }
                }
                None
            }
            Report::Event(Event::FaultNoFallback { tick, law, fault }) => {
                tracing::error!("law {law} failed at tick {tick} ({fault}); no fallback: holding");
                self.events.law_fault(tick, law, "hold", &fault.to_string());
                st.alarms.push(Alarm {
                    tick,
                    law: law.into(),
                    fault: fault.to_string(),
                    fallback: "hold".into(),
                });
                live.alarm = Some(format!("{law}: {fault}"));
                None
            }
            Report::Event(Event::ResetDone { id, tick, result }) => {
                let outcome = match result {
                    Ok(Some(cause)) => {
                        live.safe = None;
                        tracing::info!("reset at tick {tick}: left hold ({})", cause.as_str());
                        Outcome::LeftHold { tick, cause }
                    }
                    Ok(None) => Outcome::NothingLatched { tick },
                    Err(cause) => Outcome::StillHolding { tick, cause },
                };
                match &outcome {
                    Outcome::LeftHold { cause, .. } => {
                        self.events.reset(tick, "left_hold", Some(*cause));
                        self.events.left_safe_state(tick, *cause);
                    }
                    Outcome::StillHolding { cause, .. } => {
                        self.events.reset(tick, "still_holding", Some(*cause))
                    }
                    _ => self.events.reset(tick, "nothing_latched", None),
                }
                if matches!(
                    outcome,
                    Outcome::LeftHold { .. } | Outcome::NothingLatched { .. }
                ) {
                    live.alarm = None;
                }
                self.settle(id, outcome)
            }
            Report::Event(Event::Dropped { law }) => {
                drop(law);
                None
            }
            Report::Event(Event::StateSaved {
                id,
                tick,
                law,
                n,
                buf,
            }) => {
                let w = self.waiting.remove(&id)?;
                let mut state = Box::new(LearnedState::empty());
                let packed = toml::to_string(&self.law_params)
                    .map_err(|e| SaveError::Params(e.to_string()))
                    .and_then(|params| {
                        state
                            .fill(law, tick, &params, &buf[..n])
                            .map_err(SaveError::TooBig)
                    });
                let outcome = match packed {
                    Ok(()) => Outcome::Saved {
                        tick,
                        n,
                        law,
                        state,
                    },
                    Err(error) => Outcome::SaveFailed { tick, error },
                };
                Some((w.req, outcome.reply()))
            }
            Report::Takeover {
                tick,
                input,
                from,
                to,
            } => {
                tracing::warn!(
                    "tick {tick}: input {input} taken over by publisher {to:032x} \
                     (the followed one, {from:032x}, was silent for its latch time)"
                );
                self.events.takeover(tick, input, from, to);
                st.takeovers.push(scenario::TakeoverEntry {
                    tick,
                    input: input.into(),
                    from: format!("{from:032x}"),
                    to: format!("{to:032x}"),
                });
                None
            }
        }
    }

    /// The reply for the request waiting on command `id` (none: it was not
    /// ours, e.g. a scheduled swap).
    fn settle(&mut self, id: u64, outcome: Outcome) -> Option<(R, Reply)> {
        self.waiting.remove(&id).map(|w| (w.req, outcome.reply()))
    }

    /// Every request still waiting, told that the daemon stops.
    pub fn stopping(&mut self, tick: u64) -> Vec<(R, Reply)> {
        self.waiting
            .drain()
            .map(|(_, w)| (w.req, Outcome::Stopping { tick }.reply()))
            .collect()
    }

    pub fn status(&self, s: &Live, st: &Stats) -> api::Status {
        api::Status {
            controller: s.law.clone(),
            tick: s.tick,
            t: s.t,
            since_last_swap_s: s
                .last_swap_tick
                .map(|k| s.tick.saturating_sub(k) as f64 * self.cfg.dt()),
            safe_state: s.safe.map(api::SafeState::from),
            alarm: s.alarm.clone(),
            alarms: st.alarms.clone(),
            swap_pending: self.swap_pending(),
            e: s.e,
            swaps: st.swaps.clone(),
            deadline_misses: s.deadline_misses,
            state_gaps: stats::gaps(s.state_gaps),
            setpoint_gaps: stats::gaps(s.setpoint_gaps),
            dropped_records: s.dropped_records,
            rejected_messages: s.rejected_messages,
            publish_failures: s.publish_failures,
            rejected_requests: st.rejected_requests,
            rejected_requests_by_cause: st
                .rejected_requests_by_cause
                .iter()
                .map(|(k, v)| (k.to_string(), *v))
                .collect(),
            takeovers: st
                .takeovers
                .iter()
                .map(|t| api::Takeover {
                    tick: t.tick,
                    input: t.input.clone(),
                    from: t.from.clone(),
                    to: t.to.clone(),
                })
                .collect(),
            timing: st.timing(),
        }
    }
}

/// Checks every field a peer controls before anything acts on it: the kind,
/// the flags, the law name, the text and the blend window.
fn decode(
    r: &ControlRequest,
    max_blend: u32,
) -> Result<(RequestKind, String, String), RequestError> {
    let kind = r.kind()?;
    if r.flags & !REQUEST_FLAGS != 0 {
        return Err(RequestError::UnknownFlags(r.flags & !REQUEST_FLAGS));
    }
    let law = r.law.parse().map_err(RequestError::LawName)?;
    let text = r.text().map_err(RequestError::Text)?;
    if r.blend_ticks > max_blend {
        return Err(RequestError::BlendTooLong {
            got: r.blend_ticks,
            max: max_blend,
        });
    }
    Ok((kind, law.to_string(), text.to_string()))
}

/// Every law with its parameters (scenario over default) and docs.
pub fn list(cfg: &ScenarioConfig) -> api::List {
    api::List::new(
        cfg.describe_laws(),
        api::Gains {
            kp: cfg.gains.kp,
            kv: cfg.gains.kv,
        },
    )
}

/// Why the control service cannot be served: the daemon does not start.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    #[error("cannot create the supervisor's iceoryx2 node")]
    NoNode,
    #[error("cannot open the control service: {0}")]
    Open(IpcError),
    #[error("another controller-daemon already commands namespace {0:?} (one active commander per namespace)")]
    AnotherCommander(String),
    #[error("cannot serve the control service: {0:?}")]
    Serve(ServerCreateError),
}

/// A request held until the loop has acted on it, of either service.
pub enum Active {
    Control(ActiveRequest<ipc::Service, ControlRequest, (), ControlReply, ()>),
    State(ActiveRequest<ipc::Service, StateRequest, (), StateReply, ()>),
}

type ServerPort<Q, A> = iceoryx2::port::server::Server<ipc::Service, Q, (), A, ()>;

/// The daemon's server ports: the control service and the learned-state
/// service (the namespace has one server of each: its daemon).
pub struct Server {
    _service: ControlService,
    port: ServerPort<ControlRequest, ControlReply>,
    _state_service: LearnedStateService,
    state_port: ServerPort<StateRequest, StateReply>,
}

impl Server {
    pub fn open(node: Option<&IpcNode>, ns: &Namespace) -> Result<Self, ServeError> {
        let node = node.ok_or(ServeError::NoNode)?;
        let service = ipc_types::control_service(node, ns).map_err(ServeError::Open)?;
        let port = match service.server_builder().create() {
            Ok(p) => p,
            Err(ServerCreateError::ExceedsMaxSupportedServers) => {
                return Err(ServeError::AnotherCommander(ns.as_str().to_string()))
            }
            Err(e) => return Err(ServeError::Serve(e)),
        };
        let state_service = ipc_types::learned_state_service(node, ns).map_err(ServeError::Open)?;
        let state_port = match state_service.server_builder().create() {
            Ok(p) => p,
            Err(ServerCreateError::ExceedsMaxSupportedServers) => {
                return Err(ServeError::AnotherCommander(ns.as_str().to_string()))
            }
            Err(e) => return Err(ServeError::Serve(e)),
        };
        Ok(Self {
            _service: service,
            port,
            _state_service: state_service,
            state_port,
        })
    }

    /// Serves every request that came in since the last round.
    pub fn serve(&self, control: &mut Control<Active>, live: &Live, st: &mut Stats) {
        while let Ok(Some(req)) = self.port.receive() {
            // A copy of plain integers and bytes: any bit pattern a peer
            // wrote is a valid ControlRequest; `decode` judges it.
            let r = *req;
            if let Some((req, reply)) = control.request(&r, Active::Control(req), live, st) {
                answer(req, &reply);
            }
        }
        while let Ok(Some(req)) = self.state_port.receive() {
            // ~37 KiB of plain integers, floats and bytes; `handle_state` judges it.
            let r: &StateRequest = &req;
            let r = Box::new(*r);
            if let Some((req, reply)) = control.state_request(&r, Active::State(req), live, st) {
                answer(req, &reply);
            }
        }
    }
}

/// A client that went away meanwhile just misses its reply.
pub fn answer(req: Active, reply: &Reply) {
    match req {
        Active::Control(req) => {
            let _ = req.send_copy(reply.wire());
        }
        Active::State(req) => {
            if let Ok(sample) = req.loan_uninit() {
                let mut sample =
                    sample.write_payload(StateReply::new(reply.ok, reply.tick, &reply.text));
                if let Some(state) = &reply.state {
                    sample.state = **state;
                }
                let _ = sample.send();
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crossbeam_channel::Receiver;

    fn control(capacity: usize) -> (Control<u32>, Receiver<LoopCmd>) {
        let cfg = ScenarioConfig::load(None).unwrap();
        let (tx, rx) = crossbeam_channel::bounded(capacity);
        (
            Control::new(
                cfg,
                ipc_types::Namespace::new("unit").unwrap(),
                tx,
                0,
                0,
                "ct-nominal",
            ),
            rx,
        )
    }

    fn ask(
        c: &mut Control<u32>,
        r: ControlRequest,
        live: &Live,
        st: &mut Stats,
    ) -> Option<(u32, Reply)> {
        c.request(&r, 7, live, st)
    }

    fn rejected(reply: Option<(u32, Reply)>) -> String {
        let (handle, r) = reply.expect("an immediate reply");
        assert_eq!(handle, 7, "the reply goes to the request that asked");
        assert!(!r.ok, "{r:?}");
        assert!(r.text.starts_with("rejected: "), "{r:?}");
        r.text
    }

    #[test]
    fn a_request_of_unknown_kind_or_bad_bytes_gets_a_rejection_counted_by_its_cause() {
        let (mut c, rx) = control(4);
        let (live, mut st) = (Live::new("ct-nominal"), Stats::default());
        let mut r = ControlRequest::new(RequestKind::Status, "", "");
        r.kind = 99;
        assert!(rejected(ask(&mut c, r, &live, &mut st)).contains("unknown request kind 99"));
        let mut r = ControlRequest::new(RequestKind::Swap, "pd", "");
        r.text_len = 1_000_000_000;
        assert!(rejected(ask(&mut c, r, &live, &mut st)).contains("text_len 1000000000"));
        let mut r = ControlRequest::new(RequestKind::Swap, "pd", "");
        r.flags = 0x8;
        assert!(rejected(ask(&mut c, r, &live, &mut st)).contains("flag bits 0x8"));
        let mut r = ControlRequest::new(RequestKind::Swap, "pd", "");
        r.blend_ticks = u32::MAX;
        assert!(rejected(ask(&mut c, r, &live, &mut st)).contains("blend_ticks"));
        let by = &st.rejected_requests_by_cause;
        assert_eq!(
            (
                by["unknown_kind"],
                by["text_too_long"],
                by["unknown_flags"],
                by["blend_too_long"]
            ),
            (1, 1, 1, 1)
        );
        assert!(rx.is_empty(), "a malformed request reached the loop");
    }

    #[test]
    fn unknown_laws_parameters_and_values_are_refused_naming_them_and_nothing_reaches_the_loop() {
        let (mut c, rx) = control(4);
        let (live, mut st) = (Live::new("ct-nominal"), Stats::default());
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Swap, "no-such-law", ""),
            &live,
            &mut st,
        ));
        assert!(
            t.contains("unknown law \"no-such-law\"; known: ") && t.contains("pd"),
            "{t}"
        );
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Swap, "pd", "bogus=1"),
            &live,
            &mut st,
        ));
        assert!(t.contains("law pd has no parameter \"bogus\""), "{t}");
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Set, "", "no-equals-sign"),
            &live,
            &mut st,
        ));
        assert!(
            t.contains("override \"no-equals-sign\": want key=value"),
            "{t}"
        );
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Swap, "adaptive-direct", "--resume"),
            &live,
            &mut st,
        ));
        assert!(t.contains("override"), "{t}");
        let mut r = ControlRequest::new(RequestKind::Swap, "adaptive-direct", "");
        r.flags = REQUEST_RESUME;
        let t = rejected(ask(&mut c, r, &live, &mut st));
        assert!(t.contains("has not run before"), "{t}");
        assert_eq!(st.rejected_requests_by_cause["refused"], 5);
        assert!(rx.is_empty());
    }

    #[test]
    fn a_swap_waits_for_the_loop_a_second_one_is_told_it_is_pending_and_the_first_is_answered_with_its_tick(
    ) {
        let (mut c, rx) = control(4);
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        assert!(ask(
            &mut c,
            ControlRequest::new(RequestKind::Swap, "pd", ""),
            &live,
            &mut st
        )
        .is_none());
        assert!(c.swap_pending());
        let Ok(LoopCmd::Swap(cmd)) = rx.try_recv() else {
            panic!("no swap command sent to the loop")
        };
        assert_eq!((cmd.id, cmd.law.name(), cmd.transfer), (0, "pd", false));
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Set, "", "kp=1"),
            &live,
            &mut st,
        ));
        assert!(t.contains("a swap is already pending"), "{t}");
        // The status says so too.
        assert!(c.status(&live, &st).swap_pending);

        let (handle, reply) = c
            .on_report(
                Report::Event(Event::SwapDone {
                    id: 0,
                    tick: 1234,
                    from: "ct-nominal",
                    to: "pd",
                    torque_step: [0.5, 0.0625],
                }),
                &mut live,
                &mut st,
            )
            .expect("the waiting swap is answered");
        assert_eq!(handle, 7);
        assert_eq!(
            reply,
            Reply {
                ok: true,
                tick: 1234,
                text: "accepted at tick 1234: ct-nominal -> pd, torque step [0.500, 0.062] N m"
                    .into(),
                state: None,
            }
        );
        assert_eq!(live.law, "pd");
        assert_eq!(st.swaps.len(), 1);
        assert!(!c.swap_pending());
        // A swap scheduled from the command line (no request waiting) is recorded, not answered.
        assert!(c
            .on_report(
                Report::Event(Event::SwapDone {
                    id: 99,
                    tick: 2000,
                    from: "pd",
                    to: "ct-nominal",
                    torque_step: [0.0; 2],
                }),
                &mut live,
                &mut st,
            )
            .is_none());
        assert_eq!(st.swaps.len(), 2);
    }

    #[test]
    fn a_full_loop_channel_is_a_busy_refusal_not_a_wait_and_stopping_answers_every_waiting_request()
    {
        let (mut c, _rx) = control(1);
        let (live, mut st) = (Live::new("ct-nominal"), Stats::default());
        assert!(ask(
            &mut c,
            ControlRequest::new(RequestKind::Reset, "", ""),
            &live,
            &mut st
        )
        .is_none());
        let t = rejected(ask(
            &mut c,
            ControlRequest::new(RequestKind::Reset, "", ""),
            &live,
            &mut st,
        ));
        assert!(t.contains("the loop is busy"), "{t}");
        let stopped = c.stopping(55);
        assert_eq!(stopped.len(), 1);
        assert_eq!(
            stopped[0].1,
            Reply {
                ok: false,
                tick: 55,
                text: "the daemon is stopping".into(),
                state: None,
            }
        );
        assert!(c.stopping(56).is_empty());
    }

    #[test]
    fn a_reset_that_leaves_hold_clears_the_safe_state_and_one_whose_cause_persists_does_not() {
        let (mut c, _rx) = control(4);
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        c.on_report(
            Report::Event(Event::SafeState {
                tick: 10,
                cause: SafeCause::SetpointTimeout,
            }),
            &mut live,
            &mut st,
        );
        assert_eq!(live.safe, Some(SafeCause::SetpointTimeout));
        assert_eq!(st.safe_states, vec![(10, "setpoint_timeout")]);
        let reset = ControlRequest::new(RequestKind::Reset, "", "");
        assert!(ask(&mut c, reset, &live, &mut st).is_none());
        let (_, r) = c
            .on_report(
                Report::Event(Event::ResetDone {
                    id: 0,
                    tick: 20,
                    result: Err(SafeCause::SetpointTimeout),
                }),
                &mut live,
                &mut st,
            )
            .unwrap();
        assert!(
            !r.ok && r.text.contains("setpoint_timeout is still present"),
            "{r:?}"
        );
        assert!(live.safe.is_some());
        assert!(ask(&mut c, reset, &live, &mut st).is_none());
        let (_, r) = c
            .on_report(
                Report::Event(Event::ResetDone {
                    id: 1,
                    tick: 30,
                    result: Ok(Some(SafeCause::SetpointTimeout)),
                }),
                &mut live,
                &mut st,
            )
            .unwrap();
        assert!(
            r.ok && r.text.contains("left hold (setpoint_timeout)"),
            "{r:?}"
        );
        assert_eq!(live.safe, None);
    }

    #[test]
    fn status_and_list_replies_are_typed_json_that_the_armctl_side_reads_back() {
        let (mut c, _rx) = control(4);
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        live.tick = 500;
        live.safe = Some(SafeCause::StaleState);
        st.count_rejected("unknown_kind");
        let (_, r) = ask(
            &mut c,
            ControlRequest::new(RequestKind::Status, "", ""),
            &live,
            &mut st,
        )
        .unwrap();
        assert!(r.ok);
        let s: api::Status = serde_json::from_str(&r.text).unwrap();
        assert_eq!(s.controller, "ct-nominal");
        assert_eq!(s.tick, 500);
        assert_eq!(s.safe_state, Some(SafeCause::StaleState.into()));
        assert_eq!(s.rejected_requests_by_cause["unknown_kind"], 1);
        let v: serde_json::Value = serde_json::from_str(&r.text).unwrap();
        assert_eq!(v["safe_state"], "stale_state", "{v}");

        let (_, r) = ask(
            &mut c,
            ControlRequest::new(RequestKind::List, "", ""),
            &live,
            &mut st,
        )
        .unwrap();
        let l: api::List = serde_json::from_str(&r.text).unwrap();
        assert_eq!(l.laws.len(), control_laws::REGISTRY.len());
        let pd = l.laws.iter().find(|x| x.name == "pd").expect("pd listed");
        let spec = control_laws::find("pd").unwrap();
        let names: Vec<&str> = pd.params.iter().map(|(k, _)| k.as_str()).collect();
        let docs: Vec<&str> = spec.param_docs.iter().map(|(k, _)| *k).collect();
        assert_eq!(names, docs, "params out of the registry's order");
    }

    #[test]
    fn a_fallback_after_a_fault_is_the_running_law_and_a_later_set_configures_it() {
        let (mut c, rx) = control(4);
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        let swap = ControlRequest::new(RequestKind::Swap, "fault-injector", "mode=\"nan\"");
        assert!(ask(&mut c, swap, &live, &mut st).is_none(), "swap refused");
        let Ok(LoopCmd::Swap(cmd)) = rx.try_recv() else {
            panic!("no swap sent")
        };
        c.on_report(
            Report::Event(Event::SwapDone {
                id: cmd.id,
                tick: 50,
                from: "ct-nominal",
                to: "fault-injector",
                torque_step: [0.0; 2],
            }),
            &mut live,
            &mut st,
        );
        c.on_report(
            Report::Event(Event::Faulted {
                tick: 100,
                law: cmd.law,
                fault: control_laws::control_core::LawFault::Panicked,
                fallback: "pd",
            }),
            &mut live,
            &mut st,
        );
        assert_eq!(live.law, "pd");
        assert_eq!(st.alarms[0].fallback, "pd");
        assert_eq!(
            live.alarm.as_deref(),
            Some("fault-injector: panicked inside update()")
        );
        // The next fallback was armed (the canonical fallback is pd).
        assert!(matches!(rx.try_recv(), Ok(LoopCmd::Fallback(_))));
        // `set` now builds pd from pd's parameters, not fault-injector's `mode`.
        let set = ControlRequest::new(RequestKind::Set, "", "");
        let r = ask(&mut c, set, &live, &mut st);
        assert!(r.is_none(), "set refused: {r:?}");
        assert!(
            matches!(rx.try_recv(), Ok(LoopCmd::Swap(cmd)) if cmd.law.name() == "pd" && cmd.transfer)
        );
    }

    /// A scheduled swap (`--swap-at`, a replay's command) lands with the
    /// parameters its law was built with: a later `set` starts from those,
    /// not from the law it replaced.
    #[test]
    fn a_scheduled_swap_makes_its_parameters_the_running_law_s() {
        let cfg = ScenarioConfig::load(None).unwrap();
        let (tx, rx) = crossbeam_channel::bounded(4);
        let mut c: Control<u32> = Control::new(
            cfg.clone(),
            ipc_types::Namespace::new("unit").unwrap(),
            tx,
            1,
            0,
            "ct-nominal",
        );
        let mut built_with = cfg.law_params("adaptive-indirect");
        built_with.insert("omega_f".into(), toml::Value::Float(15.0));
        c.scheduled_params = vec![Some(built_with.clone())];
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        c.on_report(
            Report::Event(Event::SwapDone {
                id: 0,
                tick: 2000,
                from: "ct-nominal",
                to: "adaptive-indirect",
                torque_step: [0.0; 2],
            }),
            &mut live,
            &mut st,
        );
        assert_eq!(live.law, "adaptive-indirect");
        assert_eq!(c.law_params, built_with);
        let set = ControlRequest::new(RequestKind::Set, "", "gamma_min = 0.5");
        let r = ask(&mut c, set, &live, &mut st);
        if let Some((_, reply)) = &r {
            panic!("set refused: {reply:?}");
        }
        let Ok(LoopCmd::Swap(cmd)) = rx.try_recv() else {
            panic!("no set sent")
        };
        assert!(cmd.law.name() == "adaptive-indirect" && cmd.transfer);
        assert_eq!(
            c.params_in_flight.as_ref().and_then(|p| p.get("omega_f")),
            Some(&toml::Value::Float(15.0)),
            "the set starts from the scheduled swap's parameters"
        );
    }

    fn ask_state(
        c: &mut Control<u32>,
        r: &StateRequest,
        live: &Live,
        st: &mut Stats,
    ) -> Option<(u32, Reply)> {
        c.state_request(r, 7, live, st)
    }

    /// What `armctl load-state` sends for a state of `law`.
    fn load_of(law: &str, params: &str, numbers: &[f64]) -> Box<StateRequest> {
        let mut r = Box::new(StateRequest::save());
        r.kind = StateRequestKind::Load as u32;
        r.state.fill(law, 0, params, numbers).unwrap();
        r
    }

    #[test]
    fn save_state_sends_the_running_law_s_state_and_parameters_in_the_reply() {
        let (mut c, rx) = control(4);
        let (mut live, mut st) = (Live::new("ct-nominal"), Stats::default());
        assert!(ask_state(&mut c, &StateRequest::save(), &live, &mut st).is_none());
        let Ok(LoopCmd::SaveState { id, mut buf }) = rx.try_recv() else {
            panic!("no save command sent to the loop")
        };
        buf[..3].copy_from_slice(&[1.5, -2.0, 3.25]);
        let (handle, reply) = c
            .on_report(
                Report::Event(Event::StateSaved {
                    id,
                    tick: 900,
                    law: "ct-nominal",
                    n: 3,
                    buf,
                }),
                &mut live,
                &mut st,
            )
            .expect("the save is answered");
        assert_eq!(handle, 7);
        assert!(reply.ok, "{reply:?}");
        let saved =
            ipc_types::api::SavedState::from_message(reply.state.as_ref().expect("a state"))
                .unwrap();
        assert_eq!(saved.law, "ct-nominal");
        assert_eq!(saved.tick, 900);
        assert_eq!(saved.state, vec![1.5, -2.0, 3.25]);
        assert_eq!(saved.params, c.cfg.law_params("ct-nominal"));
    }

    #[test]
    fn load_state_builds_the_law_from_the_message_and_refuses_bad_states_by_cause() {
        let (mut c, rx) = control(4);
        let (live, mut st) = (Live::new("ct-nominal"), Stats::default());
        // adaptive-indirect's own state, as a save would give it
        let spec = control_laws::find("adaptive-indirect").unwrap();
        let law = control_laws::build(
            "adaptive-indirect",
            &(spec.defaults)(),
            &c.cfg.law_context(),
        )
        .unwrap();
        let mut buf = vec![0.0; control_laws::MAX_STATE];
        let n = law.write_state(&mut buf);
        let params = toml::to_string(&(spec.defaults)()).unwrap();
        let good = load_of("adaptive-indirect", &params, &buf[..n]);
        assert!(ask_state(&mut c, &good, &live, &mut st).is_none());
        assert!(
            matches!(rx.try_recv(), Ok(LoopCmd::Swap(cmd)) if cmd.law.name() == "adaptive-indirect")
        );
        assert!(c.swap_pending());
        let t = rejected(ask_state(&mut c, &good, &live, &mut st));
        assert!(t.contains("a swap is already pending"), "{t}");

        let (mut c, rx) = control(4);
        let mut nan = load_of("adaptive-indirect", &params, &buf[..n]);
        nan.state.state[2] = f64::NAN;
        let t = rejected(ask_state(&mut c, &nan, &live, &mut st));
        assert!(t.contains("number 2 of the state is not finite"), "{t}");
        let short = load_of("adaptive-indirect", &params, &buf[..n - 1]);
        let t = rejected(ask_state(&mut c, &short, &live, &mut st));
        assert!(t.contains("load-state adaptive-indirect"), "{t}");
        let t = rejected(ask_state(
            &mut c,
            &load_of("no-such", "", &[]),
            &live,
            &mut st,
        ));
        assert!(t.contains("unknown law \"no-such\""), "{t}");
        let t = rejected(ask_state(
            &mut c,
            &load_of("pd", "kp = [", &[]),
            &live,
            &mut st,
        ));
        assert!(t.contains("not a TOML table"), "{t}");
        let mut odd = load_of("pd", "", &[]);
        odd.kind = 7;
        let t = rejected(ask_state(&mut c, &odd, &live, &mut st));
        assert!(t.contains("unknown state request kind 7"), "{t}");
        let mut odd = load_of("pd", "", &[]);
        odd.flags = 2;
        let t = rejected(ask_state(&mut c, &odd, &live, &mut st));
        assert!(t.contains("flag bits 0x2"), "{t}");
        let mut odd = load_of("pd", "", &[]);
        odd.state.n = u32::MAX;
        let t = rejected(ask_state(&mut c, &odd, &live, &mut st));
        assert!(t.contains("beyond the 4096-number state field"), "{t}");
        let by = &st.rejected_requests_by_cause;
        assert_eq!(
            (
                by["non_finite"],
                by["refused"],
                by["unknown_kind"],
                by["unknown_flags"],
                by["state_too_long"]
            ),
            (1, 3 + 1, 1, 1, 1),
            "{by:?}"
        );
        assert!(rx.is_empty(), "a refused state reached the loop");
    }
}
