//! The daemon's side of the control-event topic (`ipc_types::events`).
//!
//! The control service ([`super::service::Control`]) notes what happened in
//! an [`Outbox`] as it handles requests and the loop's reports; the
//! supervisor's round publishes the outbox through [`Topic`]. Both on this
//! thread: the loop already reports every core event here, so the control
//! thread publishes nothing more and sets up no new connection.

use ipc_types::{
    ControlEvent, EventKind, EventSource, IpcNode, Namespace, Pub, SafeCause, EVENTS_BUFFER,
};

/// Events noted since the last publish, in the order they happened.
#[derive(Debug, Default)]
pub struct Outbox {
    pending: Vec<ControlEvent>,
}

/// How a swap-like request asked (what a replay needs to re-apply it).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Requested {
    /// `ipc_types::REQUESTED_*`.
    pub kind: &'static str,
    /// The blend the swap is handed to the loop with.
    pub blend_ticks: u32,
    /// `armctl swap --resume`.
    pub resume: bool,
}

fn ev(kind: EventKind, tick: u64) -> ControlEvent {
    ControlEvent::new(EventSource::Daemon, kind, tick, rt_timing::now_ns())
}

/// A TOML parameter value as a number to plot (NaN if it is none).
fn number(v: Option<&toml::Value>) -> f64 {
    match v {
        Some(toml::Value::Float(x)) => *x,
        Some(toml::Value::Integer(i)) => *i as f64,
        _ => f64::NAN,
    }
}

impl Outbox {
    pub fn take(&mut self) -> Vec<ControlEvent> {
        std::mem::take(&mut self.pending)
    }
    fn push(&mut self, e: ControlEvent) {
        self.pending.push(e);
    }

    pub fn swap_requested(
        &mut self,
        tick: u64,
        law: &str,
        running: &str,
        detail: &str,
        how: Requested,
    ) {
        self.push(
            ev(EventKind::SwapRequested, tick)
                .law(law)
                .other(running)
                .key(how.kind)
                .values([how.blend_ticks as f64, if how.resume { 1.0 } else { 0.0 }])
                .detail(detail),
        );
    }
    pub fn swap_refused(&mut self, tick: u64, law: &str, cause: &str, why: &str) {
        self.push(
            ev(EventKind::SwapRefused, tick)
                .law(law)
                .key(cause)
                .detail(why),
        );
    }
    pub fn swap_applied(
        &mut self,
        tick: u64,
        from: &str,
        to: &str,
        torque_step: [f64; 2],
        origin: &str,
    ) {
        self.push(
            ev(EventKind::SwapApplied, tick)
                .law(to)
                .other(from)
                .key(origin)
                .values(torque_step),
        );
    }
    /// One event per parameter of `law` whose value differs between `old`
    /// and `new` (a key missing from `old` had the law's default).
    pub fn param_changes(&mut self, tick: u64, law: &str, old: &toml::Table, new: &toml::Table) {
        let defaults = control_laws::find(law)
            .map(|s| (s.defaults)())
            .unwrap_or_default();
        for (k, v) in new {
            let before = old.get(k).or_else(|| defaults.get(k));
            if before == Some(v) {
                continue;
            }
            let shown = before.map_or("(unset)".to_string(), |b| b.to_string());
            self.push(
                ev(EventKind::ParamChanged, tick)
                    .law(law)
                    .key(k)
                    .change(number(before), number(Some(v)))
                    .detail(&format!("{k}: {shown} -> {v}")),
            );
        }
    }
    pub fn safe_state(&mut self, tick: u64, cause: SafeCause) {
        self.push(ev(EventKind::SafeStateEntered, tick).key(cause.as_str()));
    }
    pub fn left_safe_state(&mut self, tick: u64, cause: SafeCause) {
        self.push(ev(EventKind::SafeStateExited, tick).key(cause.as_str()));
    }
    pub fn law_fault(&mut self, tick: u64, law: &str, fallback: &str, fault: &str) {
        self.push(
            ev(EventKind::LawFault, tick)
                .law(law)
                .other(fallback)
                .detail(fault),
        );
    }
    pub fn reset(&mut self, tick: u64, outcome: &str, cause: Option<SafeCause>) {
        self.push(
            ev(EventKind::Reset, tick)
                .key(outcome)
                .detail(cause.map_or("", |c| c.as_str())),
        );
    }
    pub fn takeover(&mut self, tick: u64, input: &str, from: u128, to: u128) {
        self.push(
            ev(EventKind::Takeover, tick)
                .key(input)
                .detail(&format!("{from:032x} -> {to:032x}")),
        );
    }
}

/// The publisher, numbering the events.
pub struct Topic {
    publisher: Pub<ControlEvent>,
    epoch: u64,
    seq: u64,
    /// Events that could not be sent (logged; a reader sees the `seq` gap).
    pub failed: u64,
}

impl Topic {
    /// The daemon still controls without it (a warning says why).
    pub fn open(node: &IpcNode, ns: &Namespace) -> Option<Self> {
        let name = ns.service(ipc_types::topic::EVENTS);
        let opened =
            ipc_types::events_service(node, ns).and_then(|f| ipc_types::publisher(&f, &name));
        match opened {
            Ok(publisher) => Some(Self {
                publisher,
                epoch: rt_timing::now_ns(),
                seq: 0,
                failed: 0,
            }),
            Err(e) => {
                tracing::warn!("events topic unavailable (no control events published): {e}");
                None
            }
        }
    }

    /// Publishes everything noted, in order. A subscriber's queue holds
    /// [`EVENTS_BUFFER`]; more than that in one round would overwrite its
    /// oldest, so a round sends at most that many and keeps the rest.
    pub fn publish(&mut self, outbox: &mut Outbox) {
        let mut all = outbox.take();
        let rest = all.split_off(all.len().min(EVENTS_BUFFER));
        for mut e in all {
            self.seq += 1;
            e.seq = self.seq;
            e.epoch = self.epoch;
            if !ipc_types::send(&self.publisher, e) {
                self.failed += 1;
                tracing::warn!(
                    "event {} ({}) at tick {} not published",
                    e.seq,
                    e.kind_name(),
                    e.tick
                );
            }
        }
        outbox.pending = rest;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_set_gives_one_event_per_changed_parameter_with_old_and_new_values() {
        let mut o = Outbox::default();
        let old: toml::Table = toml::from_str("kp = 100.0\nkv = 20.0").unwrap();
        let new: toml::Table = toml::from_str("kp = 150.0\nkv = 20.0").unwrap();
        o.param_changes(42, "pd", &old, &new);
        let evs = o.take();
        assert_eq!(evs.len(), 1, "{evs:?}");
        let e = &evs[0];
        assert_eq!(
            (e.kind(), e.tick, e.key_str(), e.old, e.new),
            (Some(EventKind::ParamChanged), 42, Some("kp"), 100.0, 150.0)
        );
        assert_eq!(e.detail_str(), Some("kp: 100.0 -> 150.0"));
    }
}
