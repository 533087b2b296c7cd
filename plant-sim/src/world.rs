//! The changes of the true arm the plant applies (scheduled `[[events]]` and
//! the operator's `armctl plant set`), and the plant control service. The
//! sensor and actuator models are `scenario::{Sensor, Actuator}` (pure, so
//! the in-process runner can use the same ones).
//!
//! The event log is allocated once at start; an applied change is logged
//! once (a rare event, like a safe state) and listed in the summary.

use arm_model::ArmParams;
use iceoryx2::prelude::ipc;
use ipc_types::{
    ControlEvent, EventKind, EventSource, IpcError, IpcNode, Namespace, PlantReply, PlantRequest,
    PlantRequestKind,
};
use scenario::{PlantChange, ScenarioConfig, WorldBounds};
use serde_json::json;

/// Where a change of the true arm came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Source {
    /// An `[[events]]` entry of the scenario (its index).
    Scenario(usize),
    /// `armctl plant set` (the request's text).
    Operator,
}

/// One change applied to the true arm.
#[derive(Debug, Clone)]
pub struct Applied {
    pub tick: u64,
    pub t: f64,
    pub source: Source,
    pub change: PlantChange,
    pub after: ArmParams,
}

/// Most operator changes waiting for their tick, and most changes listed.
const PENDING_MAX: usize = 16;
const APPLIED_MAX: usize = 1024;

/// The scheduled and the operator's changes of the true arm.
pub struct Changes {
    /// `[[events]]` as (tick, change, index), in time order.
    scheduled: Vec<(u64, PlantChange, usize)>,
    next: usize,
    pending: Vec<PlantChange>,
    pub applied: Vec<Applied>,
    /// Changes beyond the list's capacity (applied, not listed).
    pub unlisted: u64,
    /// Requests refused, by cause.
    pub refused: std::collections::BTreeMap<&'static str, u64>,
    /// What the plant can simulate and hold (the scenario's rate, substeps,
    /// drives): every change is checked against it, whatever its source.
    pub bounds: WorldBounds,
}

impl Changes {
    pub fn new(cfg: &ScenarioConfig) -> Self {
        Self {
            scheduled: cfg
                .events
                .iter()
                .enumerate()
                .map(|(i, e)| (cfg.event_tick(e.at), e.plant, i))
                .collect(),
            next: 0,
            pending: Vec::with_capacity(PENDING_MAX),
            applied: Vec::with_capacity(cfg.events.len().min(APPLIED_MAX) + PENDING_MAX),
            unlisted: 0,
            refused: Default::default(),
            bounds: WorldBounds::of(cfg),
        }
    }

    /// Applies every change due at or before tick `k` to `p`; true if any
    /// did (the state of tick `k` is flagged).
    pub fn apply_due(&mut self, k: u64, dt: f64, p: &mut ArmParams) -> bool {
        let mut any = false;
        while let Some(&(tick, change, i)) = self.scheduled.get(self.next) {
            if tick > k {
                break;
            }
            self.next += 1;
            any |= self.apply(k, dt, p, change, Source::Scenario(i));
        }
        let pending = core::mem::take(&mut self.pending);
        for change in &pending {
            any |= self.apply(k, dt, p, *change, Source::Operator);
        }
        self.pending = pending;
        self.pending.clear();
        any
    }

    fn apply(
        &mut self,
        k: u64,
        dt: f64,
        p: &mut ArmParams,
        change: PlantChange,
        source: Source,
    ) -> bool {
        // checked at load (events) or when accepted (operator) against the
        // arm as it then was; a later change may still take it out of range
        let after = match change.check_within(p, &self.bounds) {
            Ok(a) => a,
            Err(e) => {
                tracing::warn!(
                    "plant-sim: tick {k}: change {} not applied: {e}",
                    change.to_text()
                );
                *self.refused.entry("out_of_range_at_tick").or_default() += 1;
                return false;
            }
        };
        *p = after;
        let t = k as f64 * dt;
        let from = match source {
            Source::Scenario(i) => format!("events[{i}]"),
            Source::Operator => "armctl plant set".to_string(),
        };
        tracing::info!(
            "plant-sim: tick {k} (t = {t} s): {} ({from}); the true arm now has mp = {}, m20 = {}, v = [{}, {}], C = [{}, {}]",
            change.to_text(),
            after.mp,
            after.m20,
            after.v1,
            after.v2,
            after.c1,
            after.c2
        );
        if self.applied.len() < APPLIED_MAX {
            self.applied.push(Applied {
                tick: k,
                t,
                source,
                change,
                after,
            });
        } else {
            self.unlisted += 1;
        }
        true
    }

    /// Takes an operator change, to be applied at the next tick; false if
    /// too many wait already.
    pub fn submit(&mut self, change: PlantChange) -> bool {
        if self.pending.len() >= PENDING_MAX {
            return false;
        }
        self.pending.push(change);
        true
    }

    pub fn summary(&self) -> serde_json::Value {
        let list: Vec<_> = self
            .applied
            .iter()
            .map(|a| {
                let change: serde_json::Map<String, serde_json::Value> = a
                    .change
                    .entries()
                    .into_iter()
                    .map(|(k, v)| (k.to_string(), json!(v)))
                    .collect();
                json!({
                    "tick": a.tick,
                    "t": a.t,
                    "source": match a.source {
                        Source::Scenario(i) => format!("events[{i}]"),
                        Source::Operator => "armctl".to_string(),
                    },
                    "change": change,
                    "mp": a.after.mp,
                    "m20": a.after.m20,
                    "v": [a.after.v1, a.after.v2],
                    "c": [a.after.c1, a.after.c2],
                })
            })
            .collect();
        json!(list)
    }
}

pub type Server = iceoryx2::port::server::Server<ipc::Service, PlantRequest, (), PlantReply, ()>;

/// The plant's control service: polled off the step, at most every
/// [`POLL_NS`], never blocking.
pub struct Control {
    _svc: ipc_types::PlantControlService,
    port: Server,
    last_poll_ns: u64,
}

/// How often the plant looks at its control service, ns.
pub const POLL_NS: u64 = 5_000_000;

impl Control {
    pub fn open(node: &IpcNode, ns: &Namespace) -> Result<Self, IpcError> {
        let svc = ipc_types::plant_control_service(node, ns)?;
        let port = svc
            .server_builder()
            .create()
            .map_err(|e| IpcError::Iceoryx {
                what: "plant control server".into(),
                service: ns.service(ipc_types::topic::PLANT_CONTROL),
                detail: format!("{e:?}"),
            })?;
        Ok(Self {
            _svc: svc,
            port,
            last_poll_ns: 0,
        })
    }

    /// Serves the requests that came in, if the last look is `POLL_NS` ago.
    /// `next_tick`: the tick from which an accepted change acts; `p`: the
    /// arm as it is now.
    pub fn poll(&mut self, now_ns: u64, next_tick: u64, p: &ArmParams, changes: &mut Changes) {
        if now_ns.saturating_sub(self.last_poll_ns) < POLL_NS {
            return;
        }
        self.last_poll_ns = now_ns;
        while let Ok(Some(req)) = self.port.receive() {
            // plain integers and bytes: any bit pattern is a value; decode judges it
            let r = *req;
            let reply = match r.decode() {
                Err(e) => {
                    *changes.refused.entry(e.cause()).or_default() += 1;
                    PlantReply::new(false, 0, &format!("plant-sim: refused: {e}"))
                }
                Ok((PlantRequestKind::Get, _)) => PlantReply::new(
                    true,
                    next_tick,
                    &json!({
                        "tick": next_tick,
                        "mp": p.mp, "m20": p.m20, "v": [p.v1, p.v2], "c": [p.c1, p.c2],
                        "applied": changes.summary(),
                    })
                    .to_string(),
                ),
                Ok((PlantRequestKind::Set, text)) => set(text, next_tick, p, changes),
            };
            let _ = req.send_copy(reply);
        }
    }
}

fn set(text: &str, next_tick: u64, p: &ArmParams, changes: &mut Changes) -> PlantReply {
    let change = match PlantChange::parse(text) {
        Ok(c) => c,
        Err(e) => {
            *changes.refused.entry("bad_change").or_default() += 1;
            return PlantReply::new(false, 0, &format!("plant-sim: refused: {e}"));
        }
    };
    // the same ranges as [plant] and [[events]] at load (scenario::WorldBounds)
    if let Err(e) = change.check_within(p, &changes.bounds) {
        let cause = match e {
            scenario::ChangeError::Param(_) => "bad_change",
            scenario::ChangeError::Bound(_) => "out_of_range",
        };
        *changes.refused.entry(cause).or_default() += 1;
        return PlantReply::new(false, 0, &format!("plant-sim: refused: {e}"));
    }
    if !changes.submit(change) {
        *changes.refused.entry("busy").or_default() += 1;
        return PlantReply::new(
            false,
            0,
            "plant-sim: refused: too many changes waiting for the next tick; try again",
        );
    }
    PlantReply::new(
        true,
        next_tick,
        &format!("plant-sim: {} from tick {next_tick}", change.to_text()),
    )
}

/// The plant's side of the control-event topic: one `plant_change` event
/// per parameter of each change applied (`ipc_types::EventKind::PlantChange`),
/// sent right after the state from which it acts. A change is rare, like a
/// safe state; nothing is sent on the other ticks.
pub struct EventsOut {
    publisher: Option<ipc_types::Pub<ControlEvent>>,
    epoch: u64,
    seq: u64,
    /// Entries of `Changes::applied` already published.
    sent: usize,
    /// The arm before the next change to publish (its `old` values).
    last: ArmParams,
}

fn param(p: &ArmParams, key: &str) -> f64 {
    match key {
        "mp" => p.mp,
        "m20" => p.m20,
        "v1" => p.v1,
        "v2" => p.v2,
        "c1" => p.c1,
        "c2" => p.c2,
        _ => f64::NAN,
    }
}

impl EventsOut {
    /// The plant runs without it (a warning says why).
    pub fn open(node: &IpcNode, ns: &Namespace, initial: ArmParams) -> Self {
        let name = ns.service(ipc_types::topic::EVENTS);
        let publisher = ipc_types::events_service(node, ns)
            .and_then(|f| ipc_types::publisher(&f, &name))
            .map_err(|e| tracing::warn!("plant-sim: no plant events published: {e}"))
            .ok();
        Self {
            publisher,
            epoch: rt_timing::now_ns(),
            seq: 0,
            sent: 0,
            last: initial,
        }
    }

    /// Publishes the changes applied since the last call; `stamp_ns`: the
    /// stamp of the state they act from.
    pub fn publish_new(&mut self, changes: &Changes, stamp_ns: u64) {
        for a in changes.applied.iter().skip(self.sent) {
            let from = match a.source {
                Source::Scenario(i) => format!("events[{i}]"),
                Source::Operator => "armctl plant set".to_string(),
            };
            for (k, v) in a.change.entries() {
                self.seq += 1;
                let mut e =
                    ControlEvent::new(EventSource::Plant, EventKind::PlantChange, a.tick, stamp_ns)
                        .key(k)
                        .change(param(&self.last, k), v)
                        .detail(&from);
                e.seq = self.seq;
                e.epoch = self.epoch;
                if let Some(p) = &self.publisher {
                    if !ipc_types::send(p, e) {
                        tracing::warn!("plant-sim: plant event {} ({k}) not published", e.seq);
                    }
                }
            }
            self.last = a.after;
        }
        self.sent = changes.applied.len();
    }
}
