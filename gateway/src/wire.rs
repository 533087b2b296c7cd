//! What crosses zenoh: key expressions and JSON payloads.
//!
//! The replies carry the daemon's own text unchanged: a `status` reply's text
//! is an [`ipc_types::api::Status`] as JSON, exactly as the local control
//! service gives it, so a remote `armctl` parses and prints it with the same
//! code as a local one. Stats are [`ipc_types::api::StatsSnapshot`]. The
//! request and the telemetry sample have no serde form in `ipc-types` (on the
//! bus they are `repr(C)` structs), so their JSON form is defined here.

use ipc_types::{ControlRequest, LoopTelemetry, PlantRequest, PlantRequestKind, RequestKind};
use serde::{Deserialize, Serialize};

/// `arm/<namespace>/<topic>`: the same names as the iceoryx2 services.
pub fn key(namespace: &str, topic: &str) -> String {
    format!("arm/{namespace}/{topic}")
}

/// Topics under `arm/<namespace>/`.
pub mod topic {
    /// Queryable: [`super::Request`] in, [`super::Reply`] out.
    pub const CONTROL: &str = "control";
    /// Publication, [`super::Telemetry`], decimated.
    pub const TELEMETRY: &str = "telemetry";
    /// Publication and queryable (latest), `api::StatsSnapshot`.
    pub const STATS: &str = "stats";
    /// Publication: every control event of the namespace (daemon and
    /// plant), the JSON of `recorder::json::event`, one sample per event.
    pub const EVENTS: &str = "events";
}

/// Which local service a request is for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Service {
    /// The controller daemon's control service.
    Control,
    /// The plant's (`armctl plant set|get`).
    Plant,
}

/// One control request, as `armctl` would put it on the local bus.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Request {
    pub service: Service,
    /// `RequestKind::as_str` (`status`, `swap`, ...) or, for the plant, `set`/`get`.
    pub kind: String,
    #[serde(default)]
    pub law: String,
    #[serde(default)]
    pub text: String,
    #[serde(default)]
    pub flags: u32,
    #[serde(default)]
    pub blend_ticks: u32,
    /// The asking session's zenoh id: the gateway looks it up among its own
    /// authenticated links to name the peer (address, certificate name).
    #[serde(default)]
    pub zid: String,
}

/// Every request kind the gateway forwards, by service. Learned-state
/// transfers (`save-state`, `load-state`) are not among them: they move a
/// law's whole state and stay on the controller host.
/// (`stats` is not a request: the gateway answers it from the daemon's
/// stats topic on its own key.)
pub const FORWARDED: [(Service, &str); 7] = [
    (Service::Control, "status"),
    (Service::Control, "list"),
    (Service::Control, "swap"),
    (Service::Control, "set"),
    (Service::Control, "reset"),
    (Service::Plant, "get"),
    (Service::Plant, "set"),
];

/// `status, list, ..., plant get, plant set`: for messages.
pub fn forwarded_kinds() -> String {
    FORWARDED
        .iter()
        .map(|(svc, k)| match svc {
            Service::Control => k.to_string(),
            Service::Plant => format!("plant {k}"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// Why a [`Request`] cannot be put on the local bus.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RequestDecodeError {
    #[error("unknown request kind {0:?} for the {1:?} service")]
    UnknownKind(String, Service),
    #[error("{what} is {len} bytes, beyond the {max}-byte field")]
    TooLong {
        what: &'static str,
        len: usize,
        max: usize,
    },
}

/// A request decoded for one of the two local services (both are sent by
/// copy into a loaned sample, so the size difference is not worth a box).
#[derive(Debug, Clone, Copy)]
#[allow(clippy::large_enum_variant)]
pub enum Local {
    Control(ControlRequest),
    Plant(PlantRequest),
}

impl Request {
    pub fn control(req: &ControlRequest, zid: &str) -> Self {
        let kind = req.kind().map(|k| k.as_str()).unwrap_or("unknown");
        Self {
            service: Service::Control,
            kind: kind.to_string(),
            law: req.law.as_str().to_string(),
            text: req.text().unwrap_or_default().to_string(),
            flags: req.flags,
            blend_ticks: req.blend_ticks,
            zid: zid.to_string(),
        }
    }

    pub fn plant(kind: PlantRequestKind, text: &str, zid: &str) -> Self {
        Self {
            service: Service::Plant,
            kind: kind.as_str().to_string(),
            law: String::new(),
            text: text.to_string(),
            flags: 0,
            blend_ticks: 0,
            zid: zid.to_string(),
        }
    }

    /// Is it one of the kinds the gateway forwards ([`FORWARDED`])? Anything
    /// else is refused at the gateway, whatever the daemon would say.
    pub fn on_allow_list(&self) -> bool {
        FORWARDED
            .iter()
            .any(|(svc, kind)| *svc == self.service && *kind == self.kind)
    }

    /// Would this request change the system (a swap, set, reset, plant set)?
    /// Anything not known to be read-only counts as a change.
    pub fn changes_the_system(&self) -> bool {
        !matches!(
            (self.service, self.kind.as_str()),
            (Service::Control, "status" | "list") | (Service::Plant, "get")
        )
    }

    /// The bus form. Text that does not fit is refused, not cut: a cut
    /// override list would be a different request.
    pub fn to_local(&self) -> Result<Local, RequestDecodeError> {
        match self.service {
            Service::Control => {
                let kind = RequestKind::ALL
                    .into_iter()
                    .find(|k| k.as_str() == self.kind)
                    .ok_or_else(|| {
                        RequestDecodeError::UnknownKind(self.kind.clone(), self.service)
                    })?;
                check_len("text", &self.text, ipc_types::messages::REQUEST_TEXT)?;
                check_len("law", &self.law, ipc_types::messages::LAW_NAME_LEN - 1)?;
                let mut r = ControlRequest::new(kind, &self.law, &self.text);
                r.flags = self.flags;
                r.blend_ticks = self.blend_ticks;
                Ok(Local::Control(r))
            }
            Service::Plant => {
                let kind = PlantRequestKind::ALL
                    .into_iter()
                    .find(|k| k.as_str() == self.kind)
                    .ok_or_else(|| {
                        RequestDecodeError::UnknownKind(self.kind.clone(), self.service)
                    })?;
                check_len("text", &self.text, ipc_types::messages::PLANT_REQUEST_TEXT)?;
                Ok(Local::Plant(PlantRequest::new(kind, &self.text)))
            }
        }
    }
}

fn check_len(what: &'static str, s: &str, max: usize) -> Result<(), RequestDecodeError> {
    if s.len() > max {
        return Err(RequestDecodeError::TooLong {
            what,
            len: s.len(),
            max,
        });
    }
    Ok(())
}

/// The gateway's answer to a [`Request`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "outcome", rename_all = "snake_case")]
pub enum Reply {
    /// The local service answered (accepted or refused), or the gateway refused
    /// the request itself (`ok: false`, text `rejected: ...`).
    Answer { ok: bool, tick: u64, text: String },
    /// Nothing answered on the controller host (no daemon, no plant): the
    /// remote `armctl` exits 2, as a local one does.
    NoAnswer { reason: String },
}

/// One telemetry sample as forwarded (the fields a remote viewer plots).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Telemetry {
    pub tick: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub tau: [f64; 2],
    pub controller: String,
    /// 0 running, else the safe-state cause code.
    pub safe_state: u32,
    pub flags: u32,
    pub deadline_misses: u64,
    pub compute_ns: u64,
    pub work_ns: u64,
    /// The daemon's wake for this tick, CLOCK_MONOTONIC ns on the controller host.
    pub wake_ns: u64,
    /// When the gateway handed it to zenoh, CLOCK_MONOTONIC ns on the
    /// controller host (publish→receive latency, when both ends share a clock).
    pub sent_ns: u64,
}

impl Telemetry {
    pub fn from_loop(t: &LoopTelemetry, sent_ns: u64) -> Self {
        Self {
            tick: t.tick,
            t: t.t,
            e: t.e,
            tau: t.tau,
            controller: t.controller.as_str().to_string(),
            safe_state: t.safe_state,
            flags: t.flags,
            deadline_misses: t.deadline_misses,
            compute_ns: t.compute_ns,
            work_ns: t.work_ns,
            wake_ns: t.wake_ns,
            sent_ns,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_allow_list_is_explicit_and_state_transfers_are_not_on_it() {
        let mut r = Request::plant(PlantRequestKind::Get, "", "");
        assert!(r.on_allow_list());
        for kind in ["save-state", "load-state", "launch-missiles", "STATUS", ""] {
            r.service = Service::Control;
            r.kind = kind.into();
            assert!(!r.on_allow_list(), "{kind:?}");
        }
        for k in RequestKind::ALL {
            let r = Request::control(&ControlRequest::new(k, "", ""), "");
            assert!(r.on_allow_list(), "{k:?}");
        }
    }

    #[test]
    fn only_status_list_and_plant_get_are_read_only() {
        for k in RequestKind::ALL {
            let r = Request::control(&ControlRequest::new(k, "", ""), "");
            let ro = matches!(k, RequestKind::Status | RequestKind::List);
            assert_eq!(r.changes_the_system(), !ro, "{k:?}");
        }
        assert!(Request::plant(PlantRequestKind::Set, "mp=1", "").changes_the_system());
        assert!(!Request::plant(PlantRequestKind::Get, "", "").changes_the_system());
        let mut odd = Request::plant(PlantRequestKind::Get, "", "");
        odd.kind = "something-new".into();
        assert!(odd.changes_the_system());
    }

    #[test]
    fn a_request_round_trips_to_the_bus_and_overlong_text_is_refused_not_cut() {
        let mut c = ControlRequest::new(RequestKind::Swap, "ct-nominal", "kp=1\nkv=2");
        c.blend_ticks = 7;
        c.flags = ipc_types::REQUEST_RESUME;
        let json = serde_json::to_string(&Request::control(&c, "z")).unwrap();
        let back: Request = serde_json::from_str(&json).unwrap();
        match back.to_local().unwrap() {
            Local::Control(r) => assert_eq!(r, c),
            Local::Plant(_) => panic!("plant"),
        }
        let mut long = back.clone();
        long.text = "x".repeat(ipc_types::messages::REQUEST_TEXT + 1);
        assert!(matches!(
            long.to_local(),
            Err(RequestDecodeError::TooLong { what: "text", .. })
        ));
        let mut bad = back;
        bad.kind = "launch-missiles".into();
        assert!(bad
            .to_local()
            .unwrap_err()
            .to_string()
            .contains("launch-missiles"));
    }
}
