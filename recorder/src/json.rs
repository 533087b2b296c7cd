//! Our messages as JSON, with a JSON Schema per topic: Foxglove plots any
//! field of a `json` channel by its message path (`/telemetry.e[0]`) without
//! a plugin. Floats go through serde_json's round-trip formatting, so a value
//! read back is the same f64, bit for bit (`inspect` relies on it).

use ipc_types::{JointState, LoopStats, LoopTelemetry, Setpoint, TorqueCommand};
use serde_json::{json, Value};

/// The kind of one field, for its schema.
#[derive(Debug, Clone, Copy)]
enum Kind {
    Int,
    Num,
    /// `[f64; 2]`
    Pair,
    Str,
    Bool,
    Object,
}

fn schema(title: &str, description: &str, fields: &[(&str, Kind, &str)]) -> Vec<u8> {
    let mut props = serde_json::Map::new();
    for (name, kind, doc) in fields {
        let p = match kind {
            Kind::Int => json!({"type": "integer", "description": doc}),
            Kind::Num => json!({"type": "number", "description": doc}),
            Kind::Pair => json!({"type": "array", "items": {"type": "number"},
                                  "minItems": 2, "maxItems": 2, "description": doc}),
            Kind::Str => json!({"type": "string", "description": doc}),
            Kind::Bool => json!({"type": "boolean", "description": doc}),
            Kind::Object => json!({"type": "object", "description": doc}),
        };
        props.insert((*name).to_string(), p);
    }
    serde_json::to_vec(&json!({
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": title,
        "description": description,
        "type": "object",
        "properties": props,
    }))
    .expect("a JSON value serialises")
}

use Kind::*;

pub fn joint_state_schema() -> Vec<u8> {
    schema(
        "arm.JointState",
        "The plant's joint state after integrating up to t (ipc-types arm::JointState.v1)",
        &[
            ("seq", Int, "tick index k"),
            ("stamp_ns", Int, "CLOCK_MONOTONIC publish time, ns"),
            ("t", Num, "simulated time, s"),
            ("q", Pair, "joint angles, rad"),
            ("qd", Pair, "joint velocities, rad/s"),
            ("qdd", Pair, "joint accelerations, rad/s^2"),
            ("flags", Int, "1: end of run"),
            ("epoch", Int, "random per plant start"),
        ],
    )
}

pub fn joint_state(m: &JointState) -> Value {
    json!({"seq": m.seq, "stamp_ns": m.stamp_ns, "t": m.t, "q": m.q, "qd": m.qd,
           "qdd": m.qdd, "flags": m.flags, "epoch": m.epoch})
}

pub fn setpoint_schema() -> Vec<u8> {
    schema(
        "arm.Setpoint",
        "The desired motion for tick seq (ipc-types arm::Setpoint.v1)",
        &[
            ("seq", Int, "the tick it is for"),
            ("t", Num, "its time, s"),
            ("q_d", Pair, "desired angles, rad"),
            ("qd_d", Pair, "desired velocities, rad/s"),
            ("qdd_d", Pair, "desired accelerations, rad/s^2"),
            ("flags", Int, "flags"),
        ],
    )
}

pub fn setpoint(m: &Setpoint) -> Value {
    json!({"seq": m.seq, "t": m.t, "q_d": m.q_d, "qd_d": m.qd_d, "qdd_d": m.qdd_d,
           "flags": m.flags})
}

pub fn torque_schema() -> Vec<u8> {
    schema(
        "arm.TorqueCommand",
        "The torque the controller answers a joint state with (ipc-types arm::TorqueCommand.v1)",
        &[
            ("seq", Int, "controller tick"),
            ("state_seq", Int, "seq of the joint state it answers"),
            ("stamp_ns", Int, "CLOCK_MONOTONIC publish time, ns"),
            ("tau", Pair, "torque, N m"),
            ("controller", Str, "the law that computed it"),
            ("flags", Int, "2: final command"),
        ],
    )
}

pub fn torque(m: &TorqueCommand) -> Value {
    json!({"seq": m.seq, "state_seq": m.state_seq, "stamp_ns": m.stamp_ns, "tau": m.tau,
           "controller": m.controller.as_str(), "flags": m.flags})
}

pub fn telemetry_schema() -> Vec<u8> {
    schema(
        "arm.LoopTelemetry",
        "One record per controller tick (ipc-types arm::LoopTelemetry.v2)",
        &[
            ("tick", Int, "controller tick"),
            ("wake_ns", Int, "CLOCK_MONOTONIC wake time, ns"),
            ("state_seq", Int, "seq of the joint state used"),
            ("t", Num, "tick time, s"),
            ("wake_lateness_ns", Int, "wake minus deadline, ns"),
            ("period_ns", Int, "time since the previous wake, ns"),
            ("compute_ns", Int, "the law's update, ns"),
            ("state_age_ns", Int, "wake minus the state's stamp, ns"),
            ("e", Pair, "tracking error q_d - q, rad"),
            ("tau", Pair, "torque after the limiter, N m"),
            ("controller", Str, "the law that answered"),
            (
                "safe_state",
                Int,
                "0 running, else the safe-state cause code",
            ),
            ("safe_state_name", Str, "the cause's name, or \"\""),
            (
                "flags",
                Int,
                "1 swap, 2 takeover, 4 state bridged, 8 setpoint bridged, 16 over grace",
            ),
            ("deadline_misses", Int, "over the run"),
            ("missing_setpoints", Int, "over the run"),
            ("work_ns", Int, "wake to torque published, ns"),
            ("torque_step", Pair, "on a swap tick: the torque step, N m"),
        ],
    )
}

pub fn telemetry(m: &LoopTelemetry) -> Value {
    json!({"tick": m.tick, "wake_ns": m.wake_ns, "state_seq": m.state_seq, "t": m.t,
           "wake_lateness_ns": m.wake_lateness_ns, "period_ns": m.period_ns,
           "compute_ns": m.compute_ns, "state_age_ns": m.state_age_ns, "e": m.e, "tau": m.tau,
           "controller": m.controller.as_str(), "safe_state": m.safe_state,
           "safe_state_name": safe_name(m.safe_state), "flags": m.flags,
           "deadline_misses": m.deadline_misses, "missing_setpoints": m.missing_setpoints,
           "work_ns": m.work_ns, "torque_step": m.torque_step})
}

/// The name of a safe-state code ("" for 0).
pub fn safe_name(code: u32) -> String {
    if code == 0 {
        return String::new();
    }
    ipc_types::SafeCause::from_code(code)
        .map(|c| c.as_str().to_string())
        .unwrap_or_else(|| format!("code {code}"))
}

pub fn stats_schema() -> Vec<u8> {
    schema(
        "arm.LoopStats",
        "The daemon's rolling summary, once a second (ipc-types arm::LoopStats.v2); \
         distributions cover the last second, counters the run",
        &[
            ("tick", Int, "controller tick"),
            ("t", Num, "simulated time, s"),
            ("controller", Str, "running law"),
            ("e", Pair, "tracking error, rad"),
            ("max_abs_e", Pair, "max |e| over the last second"),
            ("wake_lateness", Object, "ns percentiles"),
            ("period", Object, "ns percentiles"),
            ("compute", Object, "ns percentiles"),
            ("state_age", Object, "ns percentiles"),
            ("work", Object, "ns percentiles"),
            ("deadline_misses", Int, "over the run"),
            ("swaps", Int, "over the run"),
            ("state_gaps", Object, "joint-state gaps"),
            ("setpoint_gaps", Object, "setpoint gaps"),
            ("dropped_records", Int, "over the run"),
            ("rejected_messages", Int, "over the run"),
            ("publish_failures", Int, "over the run"),
            ("safe_state", Int, "0 running, else the cause code"),
        ],
    )
}

fn dist(d: &ipc_types::DistNs) -> Value {
    json!({"count": d.count, "p50": d.p50, "p99": d.p99, "p999": d.p999, "max": d.max})
}

fn gaps(g: &ipc_types::GapCounts) -> Value {
    json!({"bridged": g.bridged, "over_grace": g.over_grace, "max_ns": g.max_ns,
           "latched": g.latched})
}

pub fn stats(m: &LoopStats) -> Value {
    json!({"tick": m.tick, "t": m.t, "controller": m.controller.as_str(), "e": m.e,
           "max_abs_e": m.max_abs_e, "wake_lateness": dist(&m.wake_lateness),
           "period": dist(&m.period), "compute": dist(&m.compute),
           "state_age": dist(&m.state_age), "work": dist(&m.work),
           "deadline_misses": m.deadline_misses, "swaps": m.swaps,
           "state_gaps": gaps(&m.state_gaps), "setpoint_gaps": gaps(&m.setpoint_gaps),
           "dropped_records": m.dropped_records, "rejected_messages": m.rejected_messages,
           "publish_failures": m.publish_failures, "safe_state": m.safe_state})
}

pub fn event_schema() -> Vec<u8> {
    schema(
        "arm.ControlEvent",
        "A control event from the events topic (ipc-types arm::ControlEvent.v1): published by \
         the daemon's supervisor (swaps requested, applied, refused; parameter changes; safe \
         states entered and left; law faults and fallbacks; resets; takeovers) and by plant-sim \
         (changes of the true arm)",
        &[
            (
                "kind",
                Str,
                "swap_requested | swap | swap_refused | param_changed | safe_state_entered | \
                 safe_state_exited | law_fault | reset | takeover | plant_change",
            ),
            ("source", Str, "daemon | plant"),
            ("seq", Int, "per publisher, from 1"),
            (
                "tick",
                Int,
                "the controller tick (plant: the joint state's seq)",
            ),
            ("t", Num, "the tick's simulated time, s (null if unknown)"),
            (
                "stamp_ns",
                Int,
                "CLOCK_MONOTONIC when the publisher learned of it, ns",
            ),
            (
                "law",
                Str,
                "the law concerned (swap: the new one; fault: the failed one)",
            ),
            (
                "other",
                Str,
                "swap: the law before; fault: the fallback; request: the running law",
            ),
            ("from", Str, "swap: the law before"),
            ("to", Str, "swap: the law after"),
            ("torque_step", Pair, "swap: the torque step, N m"),
            (
                "blend_ticks",
                Num,
                "swap_requested: the blend the swap was handed to the loop with, ticks",
            ),
            ("resume", Bool, "swap_requested: armctl swap --resume"),
            ("cause", Str, "safe state: its cause"),
            (
                "key",
                Str,
                "a parameter, a cause, an input, a reset outcome; swap_requested: swap | set | \
                 load_state; swap: scheduled | requested",
            ),
            ("param", Str, "param_changed, plant_change: the parameter"),
            (
                "old",
                Num,
                "param_changed, plant_change: the value before (null if not a number)",
            ),
            ("new", Num, "param_changed, plant_change: the value after"),
            (
                "detail",
                Str,
                "overrides, the refusal, the fault, where a plant change came from",
            ),
        ],
    )
}

/// One control event as JSON; `t`: its tick's simulated time (NaN: unknown).
pub fn event(e: &ipc_types::ControlEvent, t: f64) -> Vec<u8> {
    use ipc_types::EventKind as K;
    let key = e.key_str().unwrap_or("<invalid>");
    let num = |x: f64| if x.is_finite() { json!(x) } else { Value::Null };
    let mut v = json!({
        "kind": e.kind_name(),
        "source": e.source().map_or("unknown", |s| s.as_str()),
        "seq": e.seq,
        "tick": e.tick,
        "t": num(t),
        "stamp_ns": e.stamp_ns,
        "law": e.law.as_str(),
        "other": e.other.as_str(),
        "key": key,
        "detail": e.detail_str().unwrap_or("<invalid>"),
    });
    let m = v.as_object_mut().expect("an object");
    match e.kind() {
        Some(K::SwapApplied) => {
            m.insert("from".into(), json!(e.other.as_str()));
            m.insert("to".into(), json!(e.law.as_str()));
            m.insert("torque_step".into(), json!(e.values));
        }
        Some(K::SwapRequested) => {
            // What a replay needs to re-apply it (`key` is the request's kind).
            m.insert("blend_ticks".into(), json!(e.values[0]));
            m.insert("resume".into(), json!(e.values[1] != 0.0));
        }
        Some(K::SafeStateEntered | K::SafeStateExited) => {
            m.insert("cause".into(), json!(key));
        }
        Some(K::ParamChanged | K::PlantChange) => {
            m.insert("param".into(), json!(key));
            m.insert("old".into(), num(e.old));
            m.insert("new".into(), num(e.new));
        }
        _ => {}
    }
    serde_json::to_vec(&v).expect("a JSON value serialises")
}
