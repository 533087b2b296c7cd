//! The operator's commands a recording holds, found in its `/events`, and
//! what a closed-loop replay does with each: the daemon re-applies a swap, a
//! set or a reset at the tick it took effect (`--commands-file`), the plant
//! a `plant set` at its tick (an `[[events]]` entry of the replay's
//! scenario), and what cannot be re-applied is named with the reason.
//!
//! A daemon's `swap_requested` event carries the request (kind, overrides,
//! blend, `--resume`); the `swap` event that follows it (`key` =
//! `requested`) carries the tick it took effect at. A `reset` event is the
//! tick the loop answered it at. A plant's `plant_change` from `armctl plant
//! set` is the state from which the change acts.

use std::collections::BTreeMap;

use anyhow::Context;
use ipc_types::{
    EVENT_DETAIL_LEN, REQUESTED_LOAD_STATE, REQUESTED_SET, REQUESTED_SWAP, SWAP_ORIGIN_REQUESTED,
    SWAP_ORIGIN_SCHEDULED,
};
use recorder::read::Recording;
use recorder::record::channel;
use scenario::commands::{OperatorCommand, ScheduledCommand};
use serde_json::Value;

/// What the replay does with one recorded command.
#[derive(Debug, Clone, PartialEq)]
pub enum Action {
    /// The daemon re-applies it at its tick.
    Daemon(OperatorCommand),
    /// The plant re-applies these changes of the true arm at its tick.
    Plant(Vec<(String, f64)>),
    /// Not re-applied, and why.
    Skipped(String),
}

/// One operator command of the recording.
#[derive(Debug, Clone, PartialEq)]
pub struct Found {
    pub tick: u64,
    /// As the operator typed it (`swap adaptive-indirect`, `plant set mp=5`).
    pub what: String,
    pub action: Action,
}

impl Found {
    pub fn skipped(&self) -> Option<&str> {
        match &self.action {
            Action::Skipped(why) => Some(why),
            _ => None,
        }
    }
}

fn s<'a>(e: &'a Value, k: &str) -> &'a str {
    e[k].as_str().unwrap_or("")
}

/// Every operator command in `rec`, in the order they took effect.
/// `recorded_blend`: the run's `--blend-ticks`, for recordings whose
/// requests do not say theirs.
pub fn find(rec: &Recording, recorded_blend: u32) -> anyhow::Result<Vec<Found>> {
    let events: Vec<Value> = rec.json(channel::EVENTS).context("the recorded /events")?;
    let mut daemon: Vec<&Value> = events
        .iter()
        .filter(|e| s(e, "source") == "daemon")
        .collect();
    // The supervisor's order: a restarted daemon starts a new epoch.
    daemon.sort_by_key(|e| (e["epoch"].as_u64(), e["seq"].as_u64()));
    let mut out = Vec::new();
    let mut open: Option<&Value> = None;
    for e in daemon {
        match s(e, "kind") {
            "swap_requested" => open = Some(e),
            "swap" => {
                let requested = match s(e, "key") {
                    SWAP_ORIGIN_REQUESTED => true,
                    SWAP_ORIGIN_SCHEDULED => false,
                    // an older recording: the swap that answers the open request
                    _ => open.is_some_and(|r| s(r, "law") == s(e, "to")),
                };
                if !requested {
                    continue;
                }
                let tick = e["tick"].as_u64().unwrap_or(0);
                let Some(req) = open.take() else {
                    out.push(Found {
                        tick,
                        what: format!("swap {}", s(e, "to")),
                        action: Action::Skipped(
                            "its request is not in the recording (events lost?)".into(),
                        ),
                    });
                    continue;
                };
                out.push(from_request(req, tick, recorded_blend));
            }
            "swap_refused" if s(e, "key") == "loop_refused" => {
                if let Some(req) = open.take() {
                    let mut f = from_request(req, e["tick"].as_u64().unwrap_or(0), recorded_blend);
                    f.action = Action::Skipped(format!(
                        "the loop refused it in the recording ({})",
                        s(e, "detail")
                    ));
                    out.push(f);
                }
            }
            "reset" => out.push(Found {
                tick: e["tick"].as_u64().unwrap_or(0),
                what: format!("reset ({})", s(e, "key")),
                action: Action::Daemon(OperatorCommand::Reset),
            }),
            _ => {}
        }
    }
    // The plant's: one `plant set` may change several parameters at one tick.
    let mut plant: BTreeMap<u64, Vec<(String, f64)>> = BTreeMap::new();
    for e in events.iter().filter(|e| {
        s(e, "source") == "plant"
            && s(e, "kind") == "plant_change"
            && s(e, "detail") == "armctl plant set"
    }) {
        let tick = e["tick"].as_u64().unwrap_or(0);
        let Some(v) = e["new"].as_f64() else {
            continue;
        };
        plant
            .entry(tick)
            .or_default()
            .push((s(e, "param").to_string(), v));
    }
    for (tick, changes) in plant {
        let what = changes
            .iter()
            .map(|(k, v)| format!("{k}={v}"))
            .collect::<Vec<_>>()
            .join(" ");
        out.push(Found {
            tick,
            what: format!("plant set {what}"),
            action: Action::Plant(changes),
        });
    }
    out.sort_by_key(|f| f.tick);
    Ok(out)
}

/// A request and the tick it took effect at.
fn from_request(req: &Value, tick: u64, recorded_blend: u32) -> Found {
    let law = s(req, "law");
    let detail = s(req, "detail");
    let kind = match s(req, "key") {
        "" if detail == "(load-state)" => REQUESTED_LOAD_STATE,
        // older recordings: a request for the running law was a set
        "" if law == s(req, "other") => REQUESTED_SET,
        "" => REQUESTED_SWAP,
        k => k,
    };
    let blend = req["blend_ticks"]
        .as_f64()
        .map_or(recorded_blend, |b| b as u32);
    let resume = req["resume"].as_bool().unwrap_or(false);
    let shown = detail.replace('\n', " ");
    let what = match kind {
        REQUESTED_SET => format!("set {shown}"),
        REQUESTED_LOAD_STATE => format!("load-state {law}"),
        _ if resume => format!("swap {law} --resume {shown}"),
        _ => format!("swap {law} {shown}"),
    }
    .trim_end()
    .to_string();
    let action = if detail.len() >= EVENT_DETAIL_LEN {
        Action::Skipped(format!(
            "its overrides may be cut at the {EVENT_DETAIL_LEN} bytes an event holds"
        ))
    } else {
        match kind {
            REQUESTED_LOAD_STATE => {
                Action::Skipped("the recording does not hold the learned state it loaded".into())
            }
            _ if resume => Action::Skipped(
                "--resume restores the state the law had when the daemon swapped it out, \
                 which the recording does not hold"
                    .into(),
            ),
            REQUESTED_SET => Action::Daemon(OperatorCommand::Set {
                overrides: detail.to_string(),
                blend_ticks: blend,
            }),
            REQUESTED_SWAP => Action::Daemon(OperatorCommand::Swap {
                law: law.to_string(),
                overrides: detail.to_string(),
                blend_ticks: blend,
            }),
            other => Action::Skipped(format!("unknown request kind {other:?}")),
        }
    };
    Found { tick, what, action }
}

/// The daemon's share, for `--commands-file`.
pub fn daemon_commands(found: &[Found]) -> Vec<ScheduledCommand> {
    found
        .iter()
        .filter_map(|f| match &f.action {
            Action::Daemon(c) => Some(ScheduledCommand {
                tick: f.tick,
                command: c.clone(),
            }),
            _ => None,
        })
        .collect()
}

/// The recorded scenario's `[[events]]` with the plant's share added at
/// their ticks (`at` = tick / rate, which the plant rounds back to the
/// tick); a scenario event of the same tick stays first, as the plant
/// applied it first.
pub fn with_plant_changes(
    doc: &mut toml::Table,
    found: &[Found],
    rate_hz: f64,
) -> anyhow::Result<bool> {
    let mut added = Vec::new();
    for f in found {
        if let Action::Plant(changes) = &f.action {
            let mut plant = toml::Table::new();
            for (k, v) in changes {
                plant.insert(k.clone(), toml::Value::Float(*v));
            }
            let mut ev = toml::Table::new();
            ev.insert("at".into(), toml::Value::Float(f.tick as f64 / rate_hz));
            ev.insert("plant".into(), toml::Value::Table(plant));
            added.push(toml::Value::Table(ev));
        }
    }
    if added.is_empty() {
        return Ok(false);
    }
    let events = doc
        .entry("events")
        .or_insert_with(|| toml::Value::Array(Vec::new()))
        .as_array_mut()
        .ok_or_else(|| anyhow::anyhow!("the recorded scenario's `events` is not an array"))?;
    events.extend(added);
    let at = |v: &toml::Value| v.get("at").and_then(toml::Value::as_float).unwrap_or(0.0);
    events.sort_by(|a, b| at(a).total_cmp(&at(b)));
    Ok(true)
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn a_request_becomes_the_command_at_the_tick_it_took_effect_and_what_cannot_be_replayed_says_why(
    ) {
        let req = json!({"kind": "swap_requested", "law": "pd", "other": "ct-nominal",
                         "key": "swap", "detail": "kp = [1.0, 2.0]", "blend_ticks": 5.0,
                         "resume": false});
        let f = from_request(&req, 1234, 0);
        assert_eq!(f.tick, 1234);
        assert_eq!(
            f.action,
            Action::Daemon(OperatorCommand::Swap {
                law: "pd".into(),
                overrides: "kp = [1.0, 2.0]".into(),
                blend_ticks: 5
            })
        );
        let mut resume = req.clone();
        resume["resume"] = json!(true);
        assert!(from_request(&resume, 1, 0)
            .skipped()
            .is_some_and(|w| w.contains("--resume")));
        let load = json!({"law": "pd", "other": "pd", "key": "load_state",
                          "detail": "(load-state)"});
        assert!(from_request(&load, 1, 0)
            .skipped()
            .is_some_and(|w| w.contains("does not hold the learned state")));
        // An older recording: no kind, no blend.
        let old = json!({"law": "pd", "other": "pd", "key": "", "detail": "kp = 1"});
        assert_eq!(
            from_request(&old, 7, 3).action,
            Action::Daemon(OperatorCommand::Set {
                overrides: "kp = 1".into(),
                blend_ticks: 3
            })
        );
    }

    #[test]
    fn a_plant_set_joins_the_scenario_events_in_time_order() {
        let mut doc: toml::Table =
            toml::from_str("[[events]]\nat = 2.0\nplant = { mp = 1.0 }\n").unwrap();
        let found = [Found {
            tick: 1500,
            what: "plant set mp=5".into(),
            action: Action::Plant(vec![("mp".into(), 5.0)]),
        }];
        assert!(with_plant_changes(&mut doc, &found, 1000.0).unwrap());
        let ev = doc["events"].as_array().unwrap();
        assert_eq!(ev[0]["at"].as_float(), Some(1.5));
        assert_eq!(ev[0]["plant"]["mp"].as_float(), Some(5.0));
        assert_eq!(ev[1]["at"].as_float(), Some(2.0));
    }
}
