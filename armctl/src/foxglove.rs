//! `armctl foxglove --namespace NS [--port 8765] [--host 127.0.0.1]`: the
//! live topics of a namespace over the Foxglove WebSocket protocol (the
//! `foxglove` crate's server), so that Foxglove (app or browser, "Open
//! connection", `ws://HOST:PORT`) plots the arm's errors and torques live.
//!
//! The channels are the recorder's, with the same names, schemas and JSON
//! (`recorder::json`), so one layout (docs/foxglove-layout.json) serves a
//! recording and a live system: `/joint_state`, `/setpoint`, `/torque`,
//! `/telemetry`, `/stats`, `/events` (JSON Schema + JSON) and
//! `/joint_states` (`foxglove.JointStates`, protobuf).
//!
//! An ordinary subscriber, on its own threads, never on the control
//! thread: it drains its queues every [`POLL`] and sleeps in between. A
//! message is encoded only while a client subscribes to its channel. The
//! per-tick topics can be thinned with `--every N` (1 in N); events and
//! stats never are. The joint-state topic keeps the latest sample only
//! (the plant's service), so `/joint_state` arrives at the drain rate.
//! Attached mid-run, it makes each publisher set up the new connection on
//! its next send (docs/recording.md says why the recorder starts first).

use std::process::ExitCode;
use std::sync::Arc;
use std::time::Duration;

use anyhow::Context as _;
use foxglove::{ChannelBuilder, PartialMetadata, RawChannel, Schema, WebSocketServer};
use ipc_types::{topic, Namespace, Sub};
use recorder::json;
use recorder::record::channel;

/// How often the queues are drained.
pub const POLL: Duration = Duration::from_millis(5);
/// Queue per per-tick topic: 5 ms at 1 kHz, with room for a late round.
const QUEUE: usize = 64;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The namespace of the system to serve.
    #[arg(long, value_name = "NS")]
    pub namespace: String,
    /// TCP port (0: any free one; the line `listening on ws://HOST:PORT` says which).
    #[arg(long, default_value_t = 8765)]
    pub port: u16,
    #[arg(long, default_value = "127.0.0.1")]
    pub host: String,
    /// Send 1 in N of the per-tick messages (joint state, setpoint, torque,
    /// telemetry); events and stats are all sent.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..))]
    pub every: u32,
}

/// One JSON channel: its Foxglove channel and a counter for `--every`.
struct Out {
    ch: Arc<RawChannel>,
    n: u64,
}

impl Out {
    fn new(
        ctx: &Arc<foxglove::Context>,
        topic: &str,
        name: &str,
        schema: Vec<u8>,
    ) -> anyhow::Result<Self> {
        let ch = ChannelBuilder::new(topic)
            .context(ctx)
            .message_encoding("json")
            .schema(Schema::new(name, "jsonschema", schema))
            .build_raw()
            .with_context(|| format!("channel {topic}"))?;
        Ok(Self { ch, n: 0 })
    }
    /// True if this message is to be sent (a client listens, and 1 in `every`).
    fn wants(&mut self, every: u32) -> bool {
        self.n += 1;
        self.ch.has_sinks() && (self.n - 1).is_multiple_of(u64::from(every))
    }
    fn send(&self, v: &serde_json::Value, log_time: u64) {
        if let Ok(d) = serde_json::to_vec(v) {
            self.send_bytes(&d, log_time);
        }
    }
    fn send_bytes(&self, d: &[u8], log_time: u64) {
        self.ch
            .log_with_meta(d, PartialMetadata::with_log_time(log_time));
    }
}

fn sub<T>(
    f: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        T,
        (),
    >,
    name: &str,
    want: usize,
) -> anyhow::Result<Sub<T>>
where
    T: iceoryx2::prelude::ZeroCopySend + ipc_types::AnyBitPattern + core::fmt::Debug + 'static,
{
    use iceoryx2::service::port_factory::PortFactory as _;
    let n = want.min(f.static_config().subscriber_max_buffer_size());
    Ok(ipc_types::subscriber(f, name, n)?)
}

pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    rt_timing::shutdown::install();
    let ns = Namespace::new(&a.namespace)?;
    let node = ipc_types::create_node("armctl-foxglove")?;
    let s = |t: &str| ns.service(t);
    let st = sub(
        &ipc_types::state_service(&node, &ns)?,
        &s(topic::JOINT_STATE),
        1,
    )?;
    let sp = sub(
        &ipc_types::setpoint_service(&node, &ns)?,
        &s(topic::SETPOINT),
        QUEUE,
    )?;
    let tq = sub(
        &ipc_types::torque_service(&node, &ns)?,
        &s(topic::TORQUE),
        QUEUE,
    )?;
    let tm = sub(
        &ipc_types::telemetry_service(&node, &ns)?,
        &s(topic::TELEMETRY),
        QUEUE,
    )?;
    let ss = sub(&ipc_types::stats_service(&node, &ns)?, &s(topic::STATS), 1)?;
    let ev = sub(
        &ipc_types::events_service(&node, &ns)?,
        &s(topic::EVENTS),
        ipc_types::EVENTS_BUFFER,
    )?;

    let ctx = foxglove::Context::new();
    let mut o_state = Out::new(
        &ctx,
        channel::JOINT_STATE,
        "arm.JointState",
        json::joint_state_schema(),
    )?;
    let mut o_sp = Out::new(
        &ctx,
        channel::SETPOINT,
        "arm.Setpoint",
        json::setpoint_schema(),
    )?;
    let mut o_tq = Out::new(
        &ctx,
        channel::TORQUE,
        "arm.TorqueCommand",
        json::torque_schema(),
    )?;
    let mut o_tm = Out::new(
        &ctx,
        channel::TELEMETRY,
        "arm.LoopTelemetry",
        json::telemetry_schema(),
    )?;
    let mut o_ss = Out::new(&ctx, channel::STATS, "arm.LoopStats", json::stats_schema())?;
    let mut o_ev = Out::new(
        &ctx,
        channel::EVENTS,
        "arm.ControlEvent",
        json::event_schema(),
    )?;
    let joints = ChannelBuilder::new(channel::JOINT_STATES)
        .context(&ctx)
        .build::<foxglove::messages::JointStates>();

    let server = WebSocketServer::new()
        .name(format!("arm-control {}", a.namespace))
        .context(&ctx)
        .bind(a.host.clone(), a.port)
        .start_blocking()
        .with_context(|| {
            format!(
                "start the Foxglove WebSocket server on {}:{}",
                a.host, a.port
            )
        })?;
    println!(
        "armctl foxglove: namespace {}: listening on ws://{}:{} (Foxglove: Open connection, Foxglove WebSocket); Ctrl-C stops",
        a.namespace,
        a.host,
        server.port()
    );

    // Our stamps are CLOCK_MONOTONIC; Foxglove wants Unix time.
    let unix_now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64);
    let offset = unix_now.saturating_sub(rt_timing::now_ns());
    let unix = |mono: u64| mono.saturating_add(offset);
    let now = || unix(rt_timing::now_ns());
    // Setpoints and stats carry simulated time only: t on the origin of the
    // first joint state (its stamp minus its t).
    let mut origin: Option<u64> = None;
    let t_ns = |t: f64| (t.max(0.0) * 1e9).round() as u64;
    let every = a.every;
    while !rt_timing::shutdown::requested() {
        while let Ok(Some(m)) = st.receive() {
            let m = *m;
            if origin.is_none() {
                origin = Some(unix(m.stamp_ns).saturating_sub(t_ns(m.t)));
            }
            if o_state.wants(every) {
                o_state.send(&json::joint_state(&m), unix(m.stamp_ns));
            }
            if joints.has_sinks() {
                let names = ["joint1", "joint2"];
                let msg = foxglove::messages::JointStates {
                    timestamp: Some(foxglove::messages::Timestamp::new(
                        (unix(m.stamp_ns) / 1_000_000_000) as u32,
                        (unix(m.stamp_ns) % 1_000_000_000) as u32,
                    )),
                    joints: (0..2)
                        .map(|j| foxglove::messages::JointState {
                            name: names[j].into(),
                            position: Some(m.q[j]),
                            velocity: Some(m.qd[j]),
                            acceleration: Some(m.qdd[j]),
                            effort: None,
                        })
                        .collect(),
                };
                joints.log_with_meta(&msg, PartialMetadata::with_log_time(unix(m.stamp_ns)));
            }
        }
        while let Ok(Some(m)) = sp.receive() {
            if o_sp.wants(every) {
                let lt = origin.map_or_else(now, |o| o + t_ns(m.t));
                o_sp.send(&json::setpoint(&m), lt);
            }
        }
        while let Ok(Some(m)) = tq.receive() {
            if o_tq.wants(every) {
                o_tq.send(&json::torque(&m), unix(m.stamp_ns));
            }
        }
        while let Ok(Some(m)) = tm.receive() {
            if o_tm.wants(every) {
                o_tm.send(&json::telemetry(&m), unix(m.wake_ns));
            }
        }
        while let Ok(Some(m)) = ss.receive() {
            if o_ss.wants(1) {
                let lt = origin.map_or_else(now, |o| o + t_ns(m.t));
                o_ss.send(&json::stats(&m), lt);
            }
        }
        while let Ok(Some(m)) = ev.receive() {
            if o_ev.wants(1) {
                o_ev.send_bytes(&json::event(&m, f64::NAN), unix(m.stamp_ns));
            }
        }
        std::thread::sleep(POLL);
    }
    server.stop().wait_blocking();
    println!(
        "armctl foxglove: stopped by {}",
        rt_timing::shutdown::signal_name().unwrap_or("signal")
    );
    Ok(ExitCode::SUCCESS)
}
