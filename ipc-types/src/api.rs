//! The control service's reply payloads and the stats snapshot, typed once
//! (serde) for the daemon that writes them and `armctl` that reads them.
//!
//! On the bus a reply stays a [`ControlReply`](crate::ControlReply): `ok`,
//! `tick` and UTF-8 text. The text of a `status` reply is a [`Status`] as JSON,
//! of a `list` reply a [`List`] as JSON. Every other reply (a swap, set, reset
//! or save-state accepted, and every refusal) is one line meant for a person,
//! `rejected: <reason>` for a refusal: foreign peers (the hostile-peer tool)
//! read those lines as they are, so they are not wrapped in JSON.
//! [`StatsSnapshot`] is the JSON form of the stats topic's
//! [`LoopStats`](crate::LoopStats) (`armctl stats --json`).
//!
//! Field names are the JSON keys that scripts and tests already read; rename
//! one only together with them.

use std::collections::BTreeMap;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::messages::{DistNs, GapCounts, LoopStats, SafeCause};
use crate::state::{LearnedState, LearnedStateError, LearnedStateTooBig};

/// A learned state as `armctl save-state` writes it to a file and
/// `armctl load-state` reads it back (JSON). On the bus it is a
/// [`LearnedState`]: the parameters as TOML text, the numbers as they are.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SavedState {
    pub law: String,
    pub tick: u64,
    pub params: toml::Table,
    pub state: Vec<f64>,
}

/// Why a [`LearnedState`] from the bus is not a [`SavedState`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SavedStateError {
    #[error(transparent)]
    Message(#[from] LearnedStateError),
    #[error("the parameters are not a TOML table: {0}")]
    Params(String),
}

impl SavedState {
    /// The message's state, each field checked.
    pub fn from_message(m: &LearnedState) -> Result<Self, SavedStateError> {
        let (law, params, state) = m.parts()?;
        let params: toml::Table =
            toml::from_str(params).map_err(|e| SavedStateError::Params(e.to_string()))?;
        Ok(Self {
            law: law.to_string(),
            tick: m.tick,
            params,
            state: state.to_vec(),
        })
    }

    /// Into a message (refused, never cut, if it does not fit).
    pub fn to_message(&self, out: &mut LearnedState) -> Result<(), LearnedStateTooBig> {
        let params = toml::to_string(&self.params).unwrap_or_default();
        out.fill(&self.law, self.tick, &params, &self.state)
    }
}

/// A latched hold, by its cause's name on the wire (`"stale_state"`).
///
/// A cause code this build does not know (a newer daemon's) keeps its number
/// (`"unknown_9"`) instead of being shown as "running".
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SafeState {
    Hold(SafeCause),
    Unknown(u32),
}

impl SafeState {
    /// The state a telemetry or stats code stands for: 0 is running (`None`).
    pub fn from_code(code: u32) -> Option<Self> {
        match (code, SafeCause::from_code(code)) {
            (0, _) => None,
            (_, Some(c)) => Some(Self::Hold(c)),
            (n, None) => Some(Self::Unknown(n)),
        }
    }

    /// The wire name: the cause's `as_str()`, or `unknown_<code>`.
    pub fn name(self) -> String {
        match self {
            Self::Hold(c) => c.as_str().to_string(),
            Self::Unknown(n) => format!("unknown_{n}"),
        }
    }

    fn from_name(s: &str) -> Option<Self> {
        if let Some(n) = s.strip_prefix("unknown_") {
            return n.parse().ok().map(Self::Unknown);
        }
        (1..=u8::MAX as u32)
            .map_while(SafeCause::from_code)
            .find(|c| c.as_str() == s)
            .map(Self::Hold)
    }

    /// How a person reads an optional safe state: `none`, `hold (stale_state)`.
    pub fn describe(s: Option<Self>) -> String {
        match s {
            None => "none".into(),
            Some(Self::Hold(c)) => format!("hold ({})", c.as_str()),
            Some(Self::Unknown(n)) => format!("hold (unknown cause code {n})"),
        }
    }
}

impl From<SafeCause> for SafeState {
    fn from(c: SafeCause) -> Self {
        Self::Hold(c)
    }
}

impl Serialize for SafeState {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.name())
    }
}

impl<'de> Deserialize<'de> for SafeState {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        Self::from_name(&s)
            .ok_or_else(|| serde::de::Error::custom(format!("unknown safe state {s:?}")))
    }
}

/// Percentiles of one timing distribution, ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Dist {
    pub count: u64,
    pub p50: u64,
    pub p99: u64,
    pub p999: u64,
    pub max: u64,
}

impl From<DistNs> for Dist {
    fn from(d: DistNs) -> Self {
        Self {
            count: d.count,
            p50: d.p50,
            p99: d.p99,
            p999: d.p999,
            max: d.max,
        }
    }
}

/// One input stream's gaps (README, "Watchdogs").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Gaps {
    pub bridged: u64,
    pub over_grace: u64,
    /// Checks run on a kept sample: in `status`, not on the stats topic.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bridged_checks: Option<u64>,
    pub max_ns: u64,
    pub latched: u64,
}

impl From<GapCounts> for Gaps {
    fn from(g: GapCounts) -> Self {
        Self {
            bridged: g.bridged,
            over_grace: g.over_grace,
            bridged_checks: None,
            max_ns: g.max_ns,
            latched: g.latched,
        }
    }
}

/// A law that failed and what replaced it.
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

/// Another publisher took over an input of the daemon.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Takeover {
    pub tick: u64,
    /// `joint_state` or `setpoint`.
    pub input: String,
    /// iceoryx2 publisher ids (hex) of the old and the new stream.
    pub from: String,
    pub to: String,
}

/// The run's timing distributions, ns (whole run).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LoopTiming {
    pub wake_lateness_ns: Dist,
    pub period_ns: Dist,
    pub compute_ns: Dist,
    pub state_age_ns: Dist,
    pub tick_work_ns: Dist,
    pub swap_tick_work_ns: Dist,
}

/// The reply to `status` (`armctl status --json` prints it as it came).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    pub controller: String,
    pub tick: u64,
    pub t: f64,
    /// Simulated seconds since the last swap took effect (`None`: no swap yet).
    pub since_last_swap_s: Option<f64>,
    /// The latched safe state (`None`: running normally).
    pub safe_state: Option<SafeState>,
    /// The latest alarm, `law: fault`, until a reset clears it.
    pub alarm: Option<String>,
    pub alarms: Vec<Alarm>,
    pub swap_pending: bool,
    pub e: [f64; 2],
    pub swaps: Vec<SwapRecord>,
    pub deadline_misses: u64,
    pub state_gaps: Gaps,
    pub setpoint_gaps: Gaps,
    pub dropped_records: u64,
    pub rejected_messages: u64,
    pub publish_failures: u64,
    pub rejected_requests: u64,
    /// By cause: `unknown_kind`, `text_not_utf8`, ..., `refused`.
    pub rejected_requests_by_cause: BTreeMap<String, u64>,
    pub takeovers: Vec<Takeover>,
    #[serde(rename = "loop")]
    pub timing: LoopTiming,
}

/// A law parameter as `list` shows it.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Param {
    /// The value the daemon would use (scenario over default), as TOML text.
    pub value: Option<String>,
    pub doc: String,
}

/// A law in the registry.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Law {
    pub name: String,
    pub summary: String,
    /// A JSON object on the wire, kept in the registry's documentation order
    /// (which is not alphabetical).
    #[serde(with = "ordered_map")]
    pub params: Vec<(String, Param)>,
}

/// A `Vec<(String, T)>` as a JSON object whose keys keep their order both ways.
mod ordered_map {
    use serde::de::{MapAccess, Visitor};
    use serde::ser::SerializeMap;
    use serde::{Deserialize, Deserializer, Serialize, Serializer};

    pub fn serialize<T: Serialize, S: Serializer>(
        v: &[(String, T)],
        s: S,
    ) -> Result<S::Ok, S::Error> {
        let mut m = s.serialize_map(Some(v.len()))?;
        for (k, x) in v {
            m.serialize_entry(k, x)?;
        }
        m.end()
    }

    pub fn deserialize<'de, T: Deserialize<'de>, D: Deserializer<'de>>(
        d: D,
    ) -> Result<Vec<(String, T)>, D::Error> {
        struct V<T>(std::marker::PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Vec<(String, T)>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a map")
            }
            fn visit_map<A: MapAccess<'de>>(self, mut a: A) -> Result<Self::Value, A::Error> {
                let mut v = Vec::new();
                while let Some(e) = a.next_entry()? {
                    v.push(e);
                }
                Ok(v)
            }
        }
        d.deserialize_map(V(std::marker::PhantomData))
    }
}

/// The gains every law shares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Gains {
    pub kp: [f64; 2],
    pub kv: [f64; 2],
}

/// The reply to `list`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct List {
    pub laws: Vec<Law>,
    pub gains: Gains,
}

impl List {
    /// The reply to `list`: every law as the law registry describes it
    /// (`control_laws::describe`, with the scenario's parameters over the
    /// law's defaults). What the daemon answers, and what `armctl list`
    /// prints without one.
    pub fn new(laws: Vec<vocab::LawDescription>, gains: Gains) -> Self {
        let laws = laws
            .into_iter()
            .map(|l| Law {
                name: l.name.to_string(),
                summary: l.summary.to_string(),
                params: l
                    .params
                    .into_iter()
                    .map(|p| {
                        let param = Param {
                            value: p.value,
                            doc: p.doc.to_string(),
                        };
                        (p.key.to_string(), param)
                    })
                    .collect(),
            })
            .collect();
        Self { laws, gains }
    }
}

/// The last second's distributions of a [`StatsSnapshot`], ns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LastSecond {
    pub wake_lateness_ns: Dist,
    pub period_ns: Dist,
    pub compute_ns: Dist,
    pub state_age_ns: Dist,
    pub tick_work_ns: Dist,
}

/// The daemon's rolling summary (the stats topic), as `armctl stats --json`
/// prints it. Distributions cover the last second; counters the run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatsSnapshot {
    pub controller: String,
    pub tick: u64,
    pub t: f64,
    pub e: [f64; 2],
    pub max_abs_e: [f64; 2],
    pub deadline_misses: u64,
    pub swaps: u64,
    pub safe_state: Option<SafeState>,
    pub dropped_records: u64,
    pub rejected_messages: u64,
    pub publish_failures: u64,
    pub state_gaps: Gaps,
    pub setpoint_gaps: Gaps,
    pub last_second: LastSecond,
}

impl From<&LoopStats> for StatsSnapshot {
    fn from(s: &LoopStats) -> Self {
        Self {
            controller: s.controller.as_str().to_string(),
            tick: s.tick,
            t: s.t,
            e: s.e,
            max_abs_e: s.max_abs_e,
            deadline_misses: s.deadline_misses,
            swaps: s.swaps,
            safe_state: SafeState::from_code(s.safe_state),
            dropped_records: s.dropped_records,
            rejected_messages: s.rejected_messages,
            publish_failures: s.publish_failures,
            state_gaps: s.state_gaps.into(),
            setpoint_gaps: s.setpoint_gaps.into(),
            last_second: LastSecond {
                wake_lateness_ns: s.wake_lateness.into(),
                period_ns: s.period.into(),
                compute_ns: s.compute.into(),
                state_age_ns: s.state_age.into(),
                tick_work_ns: s.work.into(),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::messages::LawName;

    #[test]
    fn a_safe_state_travels_by_its_cause_name_and_comes_back() {
        for code in 1..=7 {
            let s = SafeState::from_code(code).unwrap();
            let text = serde_json::to_string(&s).unwrap();
            assert_eq!(
                text,
                format!("\"{}\"", SafeCause::from_code(code).unwrap().as_str())
            );
            assert_eq!(serde_json::from_str::<SafeState>(&text).unwrap(), s);
        }
        assert_eq!(SafeState::from_code(0), None);
        assert_eq!(
            serde_json::to_string(&SafeState::from_code(99)).unwrap(),
            "\"unknown_99\""
        );
        assert_eq!(
            serde_json::from_str::<SafeState>("\"unknown_99\"").unwrap(),
            SafeState::Unknown(99)
        );
        assert!(serde_json::from_str::<SafeState>("\"sleepy\"").is_err());
        assert_eq!(
            SafeState::describe(Some(SafeCause::StaleState.into())),
            "hold (stale_state)"
        );
        assert_eq!(SafeState::describe(None), "none");
    }

    #[test]
    fn the_stats_snapshot_names_the_safe_state_and_keeps_the_json_keys_scripts_read() {
        let ls = LoopStats {
            tick: 42,
            controller: LawName::new("pd"),
            safe_state: SafeCause::SetpointTimeout as u32,
            dropped_records: 3,
            state_gaps: GapCounts {
                bridged: 5,
                over_grace: 1,
                max_ns: 7,
                latched: 0,
            },
            ..Default::default()
        };
        let v: serde_json::Value = serde_json::to_value(StatsSnapshot::from(&ls)).unwrap();
        assert_eq!(v["safe_state"], "setpoint_timeout");
        assert_eq!(v["controller"], "pd");
        assert_eq!(v["dropped_records"], 3);
        assert_eq!(v["state_gaps"]["bridged"], 5);
        // The stats topic has no bridged_checks: the key is left out, not 0.
        assert!(v["state_gaps"].get("bridged_checks").is_none(), "{v}");
        assert!(v["last_second"]["tick_work_ns"]["p99"].is_u64());
        let running = StatsSnapshot::from(&LoopStats::default());
        assert!(serde_json::to_value(running).unwrap()["safe_state"].is_null());
    }

    #[test]
    fn a_status_round_trips_and_its_timing_sits_under_loop() {
        let s = Status {
            controller: "ct-nominal".into(),
            tick: 10,
            t: 0.01,
            since_last_swap_s: None,
            safe_state: Some(SafeCause::StaleState.into()),
            alarm: None,
            alarms: vec![],
            swap_pending: false,
            e: [0.0; 2],
            swaps: vec![SwapRecord {
                tick: 3,
                from: "pd".into(),
                to: "ct-nominal".into(),
                torque_step: [0.5, 0.25],
            }],
            deadline_misses: 0,
            state_gaps: Gaps {
                bridged_checks: Some(4),
                ..Default::default()
            },
            setpoint_gaps: Gaps::default(),
            dropped_records: 0,
            rejected_messages: 0,
            publish_failures: 0,
            rejected_requests: 1,
            rejected_requests_by_cause: [("unknown_kind".to_string(), 1)].into(),
            takeovers: vec![],
            timing: LoopTiming::default(),
        };
        let text = serde_json::to_string(&s).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["safe_state"], "stale_state");
        assert_eq!(v["state_gaps"]["bridged_checks"], 4);
        assert!(v["loop"]["swap_tick_work_ns"]["max"].is_u64(), "{v}");
        assert_eq!(v["rejected_requests_by_cause"]["unknown_kind"], 1);
        assert_eq!(serde_json::from_str::<Status>(&text).unwrap(), s);
    }

    #[test]
    fn list_params_are_a_json_object_that_keeps_the_registry_order() {
        let param = |v: &str| Param {
            value: Some(v.into()),
            doc: "d".into(),
        };
        let l = List {
            laws: vec![Law {
                name: "pd".into(),
                summary: "s".into(),
                params: vec![("zeta".into(), param("1")), ("alpha".into(), param("2"))],
            }],
            gains: Gains {
                kp: [1.0, 2.0],
                kv: [3.0, 4.0],
            },
        };
        let text = serde_json::to_string(&l).unwrap();
        let v: serde_json::Value = serde_json::from_str(&text).unwrap();
        assert_eq!(v["laws"][0]["params"]["alpha"]["value"], "2", "{v}");
        assert!(
            text.find("zeta").unwrap() < text.find("alpha").unwrap(),
            "{text}"
        );
        assert_eq!(serde_json::from_str::<List>(&text).unwrap(), l);
    }
}
