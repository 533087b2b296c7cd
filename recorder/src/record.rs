//! The recording loop: subscribe to every topic of a namespace, write one
//! zstd-compressed MCAP file.
//!
//! Two threads. The receiver drains every subscriber once a millisecond
//! (sleeping in between, never spinning) and hands the samples over an
//! unbounded channel; the writer encodes them (JSON, protobuf) and writes
//! the file. So a lockstep run, which goes as fast as the machine allows, is
//! never limited by the encoding: the receiver only copies, and the writer
//! catches up after the run.
//!
//! Started before tick 0 (the launcher waits for [`Options::ready_file`]), the
//! recorder **creates** the per-tick topics itself, with subscriber buffers
//! of [`REC_BUFFER`] samples (8 s at 1 kHz, eight times the stats cadence)
//! and every other setting as `ipc-types` creates them, so the three
//! processes open them unchanged (iceoryx2 takes an opener's buffer size as a
//! minimum). Attached to a running system (`armctl record`), it gets the
//! buffers the system created (joint state and stats: one sample) and says
//! that it joined late.
//!
//! Nothing is lost silently: every missing sequence number is counted per
//! topic (a skipped controller period, counted by the daemon as a deadline
//! miss, is not a loss) and written into the file's `recorder` metadata
//! record, which the summary section indexes.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::BufWriter;
use std::path::PathBuf;
use std::sync::mpsc;
use std::time::Duration;

use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory;
use iceoryx2::service::port_factory::PortFactory as _;
use ipc_types::{
    topic, ControlEvent, EventSource, IpcNode, JointState, LoopStats, LoopTelemetry, Namespace,
    Setpoint, Sub, TorqueCommand,
};

use crate::json;
use crate::meta::{self, RunMeta};

/// Subscriber buffer of the per-tick topics when the recorder creates them.
pub const REC_BUFFER: usize = 8192;
/// ... and of the stats topic (once a second).
pub const STATS_BUFFER: usize = 16;
/// How often the receiver drains the subscribers.
pub const POLL: Duration = Duration::from_millis(1);

/// Topic names in the file (Foxglove's convention: a leading slash).
pub mod channel {
    pub const JOINT_STATE: &str = "/joint_state";
    pub const SETPOINT: &str = "/setpoint";
    pub const TORQUE: &str = "/torque";
    pub const TELEMETRY: &str = "/telemetry";
    pub const STATS: &str = "/stats";
    pub const EVENTS: &str = "/events";
    /// `foxglove.JointStates` (protobuf), for Foxglove's joint panels.
    pub const JOINT_STATES: &str = "/joint_states";
}

/// Names of the metadata records.
pub mod record_name {
    /// How to run it again, and where it came from (written first).
    pub const RUN: &str = "run";
    /// What the recorder saw: counts, gaps, losses (written last).
    pub const RECORDER: &str = "recorder";
    /// The controller's summary JSON, when the launcher started the recorder.
    pub const CONTROLLER_SUMMARY: &str = "controller_summary";
}

/// Recording failed; each variant names what and where.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    #[error(transparent)]
    Ipc(#[from] ipc_types::IpcError),
    #[error("service name {name}: {why}")]
    ServiceName { name: String, why: String },
    #[error("subscribe to {name}: {why}")]
    Subscribe { name: String, why: String },
    #[error("{what} {}: {source}", path.display())]
    File {
        what: &'static str,
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("the recorded scenario: {0}")]
    Scenario(String),
    #[error("the writer thread: {0}")]
    Thread(std::io::Error),
    #[error("the writer thread panicked")]
    WriterPanicked,
    #[error("the MCAP file: {0}")]
    Mcap(#[from] mcap::McapError),
    #[error("JSON: {0}")]
    Json(#[from] serde_json::Error),
    #[error("foxglove.JointStates has no schema")]
    NoJointSchema,
    #[error("encode foxglove.JointStates: {0}")]
    Encode(String),
}

fn file_error(
    what: &'static str,
    path: &std::path::Path,
) -> impl FnOnce(std::io::Error) -> RecordError {
    let path = path.to_path_buf();
    move |source| RecordError::File { what, path, source }
}

#[derive(Debug, Clone, Default)]
pub struct Options {
    pub namespace: String,
    pub output: PathBuf,
    /// The launcher's run description (None: attached to a running system).
    pub run: Option<RunMeta>,
    /// Created once every subscriber exists (the launcher waits for it).
    pub ready_file: Option<PathBuf>,
    /// End when the three processes are gone (after having seen them).
    pub until_idle: bool,
}

/// What one recording saw.
#[derive(Debug, Clone, Default, serde::Serialize, serde::Deserialize)]
pub struct Report {
    pub path: String,
    /// Samples received per topic.
    pub received: BTreeMap<String, u64>,
    /// Missing sequence numbers per topic (every gap).
    pub gaps: BTreeMap<String, u64>,
    /// Of those, the ones that are messages lost (not skipped controller periods).
    pub lost: BTreeMap<String, u64>,
    /// The recorder attached to a system that was already running.
    pub joined_late: bool,
    pub first_tick: Option<u64>,
    pub last_tick: Option<u64>,
    /// Why it ended: a signal's name, "idle" or "error".
    pub stop: String,
}

impl Report {
    pub fn total_lost(&self) -> u64 {
        self.lost.values().sum()
    }
}

enum Msg {
    State(JointState, u64),
    Setpoint(Setpoint, u64),
    Torque(TorqueCommand, u64),
    Telemetry(LoopTelemetry, u64),
    /// Boxed: once a second, and the largest by far.
    Stats(Box<LoopStats>, u64),
    Event(Box<ControlEvent>, u64),
}

type Factory<T> = PortFactory<ipc::Service, T, ()>;

/// The service settings `ipc-types` creates the topic with (buffer, history,
/// publishers, subscribers); the recorder raises only the buffer.
struct Qos {
    buffer: usize,
    history: usize,
    max_publishers: usize,
    max_subscribers: usize,
}

fn open<T>(
    node: &IpcNode,
    name: &str,
    qos: Qos,
    fallback: impl FnOnce() -> Result<Factory<T>, ipc_types::IpcError>,
) -> Result<Factory<T>, RecordError>
where
    T: ZeroCopySend + ipc_types::AnyBitPattern + core::fmt::Debug + 'static,
{
    let sn = ServiceName::new(name).map_err(|e| RecordError::ServiceName {
        name: name.to_string(),
        why: format!("{e:?}"),
    })?;
    let created = node
        .service_builder(&sn)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        .enable_safe_overflow(true)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(64)
        .create();
    match created {
        Ok(f) => Ok(f),
        // It exists (a running system, or a race with a starting process):
        // open it as everybody does.
        Err(_) => Ok(fallback()?),
    }
}

struct Port<T: ZeroCopySend + core::fmt::Debug + 'static> {
    sub: Sub<T>,
    buffer: usize,
}

impl<T: ZeroCopySend + ipc_types::AnyBitPattern + core::fmt::Debug + Copy + 'static> Port<T> {
    fn new(factory: &Factory<T>, name: &str, want: usize) -> Result<Self, RecordError> {
        let buffer = want.min(factory.static_config().subscriber_max_buffer_size());
        let sub = factory
            .subscriber_builder()
            .buffer_size(buffer)
            .create()
            .map_err(|e| RecordError::Subscribe {
                name: name.to_string(),
                why: format!("{e:?}"),
            })?;
        Ok(Self { sub, buffer })
    }
    /// Hands everything queued to `f`; returns how many.
    fn drain(&self, now: u64, tx: &mpsc::Sender<Msg>, wrap: fn(T, u64) -> Msg) -> usize {
        let mut n = 0;
        while let Ok(Some(s)) = self.sub.receive() {
            let _ = tx.send(wrap(*s, now));
            n += 1;
        }
        n
    }
}

/// Records until SIGINT/SIGTERM (installed by the caller,
/// `rt_timing::shutdown::install`) or, with `until_idle`, until the system
/// is gone. The file is finalised (summary section) in every case but an
/// error opening it.
pub fn record(opts: &Options) -> Result<Report, RecordError> {
    let ns = Namespace::new(&opts.namespace)?;
    let file = File::create(&opts.output).map_err(file_error("create", &opts.output))?;
    let node = ipc_types::create_node("recorder")?;
    let s = |t: &str| ns.service(t);
    let q = |buffer, history, max_publishers, max_subscribers| Qos {
        buffer,
        history,
        max_publishers,
        max_subscribers,
    };
    let st = open(
        &node,
        &s(topic::JOINT_STATE),
        q(REC_BUFFER, 1, 2, 16),
        || ipc_types::state_service(&node, &ns),
    )?;
    let sp = open(
        &node,
        &s(topic::SETPOINT),
        q(REC_BUFFER, ipc_types::SETPOINT_BUFFER, 2, 8),
        || ipc_types::setpoint_service(&node, &ns),
    )?;
    let tq = open(&node, &s(topic::TORQUE), q(REC_BUFFER, 1, 2, 8), || {
        ipc_types::torque_service(&node, &ns)
    })?;
    let tm = open(&node, &s(topic::TELEMETRY), q(REC_BUFFER, 1, 1, 4), || {
        ipc_types::telemetry_service(&node, &ns)
    })?;
    let ss = open(&node, &s(topic::STATS), q(STATS_BUFFER, 1, 1, 8), || {
        ipc_types::stats_service(&node, &ns)
    })?;
    let ev = open(
        &node,
        &s(topic::EVENTS),
        q(ipc_types::EVENTS_BUFFER, ipc_types::EVENTS_HISTORY, 4, 8),
        || ipc_types::events_service(&node, &ns),
    )?;
    let st_pubs = || st.dynamic_config().number_of_publishers();
    let tm_pubs = || tm.dynamic_config().number_of_publishers();
    let stp = Port::new(&st, topic::JOINT_STATE, REC_BUFFER)?;
    // The setpoint subscriber waits for the controller's: in lockstep,
    // trajectory-gen takes the first subscriber on its topic for the
    // controller (and its leaving for the end of the run). The setpoints sent
    // before we subscribe reach us as the topic's history (256 > the lead).
    let sp_factory = sp;
    let mut sp: Option<Port<Setpoint>> = None;
    let mut sp_done = false;
    let tq = Port::new(&tq, topic::TORQUE, REC_BUFFER)?;
    let tmp = Port::new(&tm, topic::TELEMETRY, REC_BUFFER)?;
    let ss = Port::new(&ss, topic::STATS, STATS_BUFFER)?;
    let ev = Port::new(&ev, topic::EVENTS, ipc_types::EVENTS_BUFFER)?;
    let sp_publishers = || sp_factory.dynamic_config().number_of_publishers();
    let publishers = || [st_pubs(), sp_publishers(), tm_pubs()];
    let joined_late = publishers().iter().any(|&n| n > 0);
    let buffers: BTreeMap<String, u64> = [
        (channel::JOINT_STATE, stp.buffer),
        (
            channel::SETPOINT,
            REC_BUFFER.min(sp_factory.static_config().subscriber_max_buffer_size()),
        ),
        (channel::TORQUE, tq.buffer),
        (channel::TELEMETRY, tmp.buffer),
        (channel::STATS, ss.buffer),
        (channel::EVENTS, ev.buffer),
    ]
    .into_iter()
    .map(|(k, v)| (k.to_string(), v as u64))
    .collect();
    if let Some(p) = &opts.ready_file {
        std::fs::write(p, b"ready\n").map_err(file_error("write", p))?;
    }

    let (tx, rx) = mpsc::channel();
    let header = Header::new(opts, &ns, joined_late, buffers)?;
    let writer = std::thread::Builder::new()
        .name("mcap-writer".into())
        .spawn(move || write_all(BufWriter::new(file), header, rx))
        .map_err(RecordError::Thread)?;

    let mut seen = false;
    let mut controller_seen = false;
    let stop = loop {
        let now = rt_timing::now_ns();
        if sp.is_none() && !sp_done && sp_factory.dynamic_config().number_of_subscribers() > 0 {
            sp = Some(Port::new(&sp_factory, topic::SETPOINT, REC_BUFFER)?);
        }
        stp.drain(now, &tx, Msg::State);
        if let Some(p) = &sp {
            p.drain(now, &tx, Msg::Setpoint);
        }
        tq.drain(now, &tx, Msg::Torque);
        tmp.drain(now, &tx, Msg::Telemetry);
        ss.drain(now, &tx, |s, t| Msg::Stats(Box::new(s), t));
        ev.drain(now, &tx, |e, t| Msg::Event(Box::new(e), t));
        if rt_timing::shutdown::requested() {
            break rt_timing::shutdown::signal_name()
                .unwrap_or("signal")
                .to_string();
        }
        // The controller gone: leave the setpoints too, so that trajectory-gen
        // sees its last subscriber leave.
        let ctrl = tm_pubs() > 0;
        controller_seen |= ctrl;
        if controller_seen && !ctrl && sp.is_some() {
            if let Some(p) = sp.take() {
                p.drain(rt_timing::now_ns(), &tx, Msg::Setpoint);
            }
            sp_done = true;
        }
        let alive = publishers().iter().any(|&n| n > 0);
        seen |= alive;
        if opts.until_idle && seen && !alive {
            break "idle".to_string();
        }
        std::thread::sleep(POLL);
    };
    // Whatever arrived while we decided to stop.
    let now = rt_timing::now_ns();
    stp.drain(now, &tx, Msg::State);
    if let Some(p) = &sp {
        p.drain(now, &tx, Msg::Setpoint);
    }
    tq.drain(now, &tx, Msg::Torque);
    tmp.drain(now, &tx, Msg::Telemetry);
    ss.drain(now, &tx, |s, t| Msg::Stats(Box::new(s), t));
    ev.drain(now, &tx, |e, t| Msg::Event(Box::new(e), t));
    drop(tx);
    let mut report = writer.join().map_err(|_| RecordError::WriterPanicked)??;
    report.stop = stop;
    report.path = opts.output.display().to_string();
    Ok(report)
}

fn bump(m: &mut BTreeMap<String, u64>, k: &str) {
    *m.entry(k.to_string()).or_insert(0) += 1;
}

/// What the writer knows before the first message.
struct Header {
    run: BTreeMap<String, String>,
    period_ns: u64,
    joined_late: bool,
    summary_path: Option<PathBuf>,
    buffers: BTreeMap<String, u64>,
}

impl Header {
    fn new(
        opts: &Options,
        ns: &Namespace,
        joined_late: bool,
        buffers: BTreeMap<String, u64>,
    ) -> Result<Self, RecordError> {
        let run = opts.run.clone().unwrap_or_else(|| RunMeta {
            namespace: ns.as_str().to_string(),
            ..Default::default()
        });
        let toml_text = match run.config() {
            Some(p) => std::fs::read_to_string(&p)
                .map_err(file_error("read scenario", std::path::Path::new(&p)))?,
            None => scenario::CANONICAL_TOML.to_string(),
        };
        let cfg = scenario::ScenarioConfig::parse("recorded scenario", &toml_text)
            .map_err(|e| RecordError::Scenario(e.message()))?;
        let rate: f64 = run
            .rate()
            .and_then(|r| r.parse().ok())
            .unwrap_or(cfg.timing.rate_hz);
        let law = run
            .controller
            .clone()
            .or_else(|| run.controller_arg("--controller"))
            .unwrap_or_else(|| cfg.controller.law.clone());
        let mut m = BTreeMap::new();
        m.insert("namespace".into(), ns.as_str().to_string());
        m.insert("mode".into(), run.mode.clone());
        m.insert("controller".into(), law.clone());
        m.insert("duration_s".into(), run.duration_s.to_string());
        m.insert("rate_hz".into(), rate.to_string());
        m.insert("swaps".into(), serde_json::to_string(&run.all_swaps())?);
        m.insert("blend_ticks".into(), run.blend().to_string());
        m.insert("scenario_toml".into(), toml_text);
        // The law's defaults with the scenario's [laws.<law>] on top: every
        // parameter it ran with.
        let mut params = control_laws::REGISTRY
            .iter()
            .find(|l| l.name == law)
            .map(|l| (l.defaults)())
            .unwrap_or_default();
        params.extend(cfg.law_params(&law));
        m.insert("law_params".into(), serde_json::to_string(&params)?);
        m.insert("run_json".into(), serde_json::to_string(&run)?);
        m.insert("version".into(), meta::VERSION.to_string());
        m.insert("machine".into(), serde_json::to_string(&meta::machine())?);
        m.insert("joined_late".into(), joined_late.to_string());
        m.insert("recorder_pid".into(), std::process::id().to_string());
        Ok(Self {
            run: m,
            period_ns: (1e9 / rate).round() as u64,
            joined_late,
            summary_path: run.controller_summary_path.clone().map(PathBuf::from),
            buffers,
        })
    }
}

/// A stream's sequence numbers: counts the missing ones.
#[derive(Default)]
struct Seq {
    last: Option<u64>,
    gaps: u64,
}

impl Seq {
    /// Returns the gap before `seq` (0 if none).
    fn see(&mut self, seq: u64) -> u64 {
        let gap = match self.last {
            Some(l) if seq > l + 1 => seq - l - 1,
            _ => 0,
        };
        if self.last.is_none_or(|l| seq > l) {
            self.last = Some(seq);
        }
        self.gaps += gap;
        gap
    }
}

/// The file's channel ids.
struct Ids {
    state: u16,
    setpoint: u16,
    torque: u16,
    telemetry: u16,
    stats: u16,
    events: u16,
    joints: u16,
}

type Mcap = mcap::Writer<BufWriter<File>>;

fn add(
    w: &mut Mcap,
    topic: &str,
    name: &str,
    encoding: &str,
    schema: &[u8],
    msg_encoding: &str,
) -> Result<u16, mcap::McapError> {
    let sid = w.add_schema(name, encoding, schema)?;
    w.add_channel(sid, topic, msg_encoding, &BTreeMap::new())
}

impl Ids {
    /// One JSON channel (with its JSON Schema) per topic, and Foxglove's
    /// protobuf joint states.
    fn add_all(w: &mut Mcap) -> Result<Self, RecordError> {
        use foxglove::Encode;
        let mut js = |topic: &str, name: &str, schema: Vec<u8>| {
            add(w, topic, name, "jsonschema", &schema, "json")
        };
        let state = js(
            channel::JOINT_STATE,
            "arm.JointState",
            json::joint_state_schema(),
        )?;
        let setpoint = js(channel::SETPOINT, "arm.Setpoint", json::setpoint_schema())?;
        let torque = js(channel::TORQUE, "arm.TorqueCommand", json::torque_schema())?;
        let telemetry = js(
            channel::TELEMETRY,
            "arm.LoopTelemetry",
            json::telemetry_schema(),
        )?;
        let stats = js(channel::STATS, "arm.LoopStats", json::stats_schema())?;
        let events = js(channel::EVENTS, "arm.ControlEvent", json::event_schema())?;
        let s = foxglove::messages::JointStates::get_schema().ok_or(RecordError::NoJointSchema)?;
        let joints = add(
            w,
            channel::JOINT_STATES,
            &s.name,
            &s.encoding,
            &s.data,
            &foxglove::messages::JointStates::get_message_encoding(),
        )?;
        Ok(Self {
            state,
            setpoint,
            torque,
            telemetry,
            stats,
            events,
            joints,
        })
    }
}

/// `foxglove.JointStates` of one joint state (protobuf).
fn joint_states(s: &JointState) -> Result<Vec<u8>, RecordError> {
    use foxglove::Encode;
    let names = ["joint1", "joint2"];
    let msg = foxglove::messages::JointStates {
        timestamp: Some(foxglove::messages::Timestamp::new(
            (s.stamp_ns / 1_000_000_000) as u32,
            (s.stamp_ns % 1_000_000_000) as u32,
        )),
        joints: (0..2)
            .map(|j| foxglove::messages::JointState {
                name: names[j].into(),
                position: Some(s.q[j]),
                velocity: Some(s.qd[j]),
                acceleration: Some(s.qdd[j]),
                effort: None,
            })
            .collect(),
    };
    let mut buf = Vec::with_capacity(128);
    msg.encode(&mut buf)
        .map_err(|e| RecordError::Encode(e.to_string()))?;
    Ok(buf)
}

/// The writer thread's state: the file, its channels, and what it counts.
struct Writer {
    w: Mcap,
    ids: Ids,
    h: Header,
    seqs: BTreeMap<u16, u32>,
    r: Report,
    s_state: Seq,
    s_sp: Seq,
    s_tq: Seq,
    s_tm: Seq,
    state_epoch: Option<u32>,
    tm_lost: u64,
    tm_skipped: u64,
    last_misses: Option<u64>,
    ev_log: EventLog,
    /// Setpoints and stats carry simulated time only: their log time is t on
    /// the run's origin, known from the first joint state; until then they wait.
    origin: Option<u64>,
    pending: Vec<(u16, f64, Vec<u8>, u64)>,
}

fn t_ns(t: f64) -> u64 {
    (t.max(0.0) * 1e9).round() as u64
}

impl Writer {
    fn new(out: BufWriter<File>, h: Header) -> Result<Self, RecordError> {
        let mut w = mcap::WriteOptions::new()
            .compression(Some(mcap::Compression::Zstd))
            .profile("")
            .library(format!("arm-control recorder {}", meta::VERSION))
            .create(out)?;
        let ids = Ids::add_all(&mut w)?;
        w.write_metadata(&mcap::records::Metadata {
            name: record_name::RUN.into(),
            metadata: h.run.clone(),
        })?;
        let r = Report {
            joined_late: h.joined_late,
            ..Default::default()
        };
        Ok(Self {
            w,
            ids,
            h,
            seqs: BTreeMap::new(),
            r,
            s_state: Seq::default(),
            s_sp: Seq::default(),
            s_tq: Seq::default(),
            s_tm: Seq::default(),
            state_epoch: None,
            tm_lost: 0,
            tm_skipped: 0,
            last_misses: None,
            ev_log: EventLog::default(),
            origin: None,
            pending: Vec::new(),
        })
    }

    fn put(
        &mut self,
        ch: u16,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) -> Result<(), RecordError> {
        let s = self.seqs.entry(ch).or_insert(0);
        *s = s.wrapping_add(1);
        self.w.write_to_known_channel(
            &mcap::records::MessageHeader {
                channel_id: ch,
                sequence: *s,
                log_time,
                publish_time,
            },
            data,
        )?;
        Ok(())
    }

    /// A message that carries simulated time only: on the origin once known.
    fn put_sim(&mut self, ch: u16, t: f64, now: u64, d: Vec<u8>) -> Result<(), RecordError> {
        match self.origin {
            Some(o) => self.put(ch, o + t_ns(t), now, &d),
            None => {
                self.pending.push((ch, t, d, now));
                Ok(())
            }
        }
    }

    fn flush_pending(&mut self, o: u64) -> Result<(), RecordError> {
        for (ch, t, d, pt) in core::mem::take(&mut self.pending) {
            self.put(ch, o + t_ns(t), pt, &d)?;
        }
        Ok(())
    }

    fn write(&mut self, m: Msg) -> Result<(), RecordError> {
        match m {
            Msg::State(s, now) => self.state(&s, now),
            Msg::Setpoint(s, now) => {
                bump(&mut self.r.received, channel::SETPOINT);
                self.s_sp.see(s.seq);
                let d = serde_json::to_vec(&json::setpoint(&s))?;
                self.put_sim(self.ids.setpoint, s.t, now, d)
            }
            Msg::Torque(s, now) => {
                bump(&mut self.r.received, channel::TORQUE);
                self.s_tq.see(s.seq);
                let d = serde_json::to_vec(&json::torque(&s))?;
                self.put(self.ids.torque, s.stamp_ns, now, &d)
            }
            Msg::Telemetry(s, now) => self.telemetry(&s, now),
            Msg::Event(e, now) => {
                bump(&mut self.r.received, channel::EVENTS);
                match self.ev_log.event(&e, now, self.h.period_ns) {
                    Some((lt, d)) => self.put(self.ids.events, lt, now, &d),
                    None => Ok(()),
                }
            }
            Msg::Stats(s, now) => {
                bump(&mut self.r.received, channel::STATS);
                let d = serde_json::to_vec(&json::stats(&s))?;
                self.put_sim(self.ids.stats, s.t, now, d)
            }
        }
    }

    fn state(&mut self, s: &JointState, now: u64) -> Result<(), RecordError> {
        bump(&mut self.r.received, channel::JOINT_STATE);
        if self.state_epoch != Some(s.epoch) {
            self.state_epoch = Some(s.epoch);
            self.s_state.last = None;
        }
        self.s_state.see(s.seq);
        if self.origin.is_none() {
            let o = s
                .stamp_ns
                .saturating_sub(s.seq.saturating_mul(self.h.period_ns));
            self.origin = Some(o);
            self.flush_pending(o)?;
        }
        let d = serde_json::to_vec(&json::joint_state(s))?;
        self.put(self.ids.state, s.stamp_ns, now, &d)?;
        let j = joint_states(s)?;
        self.put(self.ids.joints, s.stamp_ns, now, &j)
    }

    fn telemetry(&mut self, s: &LoopTelemetry, now: u64) -> Result<(), RecordError> {
        bump(&mut self.r.received, channel::TELEMETRY);
        if self.r.first_tick.is_none() {
            self.r.first_tick = Some(s.tick);
        }
        self.r.last_tick = Some(s.tick);
        let gap = self.s_tm.see(s.tick);
        // A skipped controller period is a deadline miss, not a loss.
        let missed = self
            .last_misses
            .map_or(0, |l| s.deadline_misses.saturating_sub(l));
        self.last_misses = Some(s.deadline_misses);
        let skipped = gap.min(missed);
        self.tm_skipped += skipped;
        self.tm_lost += gap - skipped;
        let d = serde_json::to_vec(&json::telemetry(s))?;
        self.put(self.ids.telemetry, s.wake_ns, now, &d)?;
        for (lt, e, pt) in self.ev_log.tick(s.tick, s.wake_ns, s.t) {
            self.put(self.ids.events, lt, pt, &e)?;
        }
        Ok(())
    }

    /// What is still waiting, the recorder's own record, the controller's
    /// summary; then the summary section.
    fn finish(mut self) -> Result<Report, RecordError> {
        let o = self.origin.unwrap_or(0);
        self.flush_pending(o)?;
        for (lt, e, pt) in self.ev_log.finish() {
            self.put(self.ids.events, lt, pt, &e)?;
        }
        let r = &mut self.r;
        for (k, g) in [
            (channel::JOINT_STATE, self.s_state.gaps),
            (channel::SETPOINT, self.s_sp.gaps),
            (channel::TORQUE, self.s_tq.gaps),
            (channel::TELEMETRY, self.s_tm.gaps),
        ] {
            r.gaps.insert(k.into(), g);
        }
        r.lost
            .insert(channel::JOINT_STATE.into(), self.s_state.gaps);
        r.lost.insert(channel::SETPOINT.into(), self.s_sp.gaps);
        // The torque stream skips the controller's skipped periods too.
        r.lost.insert(
            channel::TORQUE.into(),
            self.s_tq.gaps.saturating_sub(self.tm_skipped),
        );
        r.lost.insert(channel::TELEMETRY.into(), self.tm_lost);
        r.lost.insert(channel::STATS.into(), 0);
        r.gaps.insert(channel::EVENTS.into(), self.ev_log.gaps());
        r.lost.insert(channel::EVENTS.into(), self.ev_log.gaps());
        let m = self.recorder_record()?;
        self.w.write_metadata(&mcap::records::Metadata {
            name: record_name::RECORDER.into(),
            metadata: m,
        })?;
        if let Some(p) = &self.h.summary_path {
            if let Ok(text) = std::fs::read_to_string(p) {
                let mut m = BTreeMap::new();
                m.insert("json".into(), text);
                self.w.write_metadata(&mcap::records::Metadata {
                    name: record_name::CONTROLLER_SUMMARY.into(),
                    metadata: m,
                })?;
            }
        }
        self.w.finish()?;
        Ok(self.r)
    }

    /// The `recorder` metadata record: counts, gaps, losses.
    fn recorder_record(&self) -> Result<BTreeMap<String, String>, RecordError> {
        let r = &self.r;
        let mut m = BTreeMap::new();
        m.insert("received".into(), serde_json::to_string(&r.received)?);
        m.insert("gaps".into(), serde_json::to_string(&r.gaps)?);
        m.insert("lost".into(), serde_json::to_string(&r.lost)?);
        m.insert("lost_total".into(), r.total_lost().to_string());
        m.insert("skipped_periods".into(), self.tm_skipped.to_string());
        m.insert(
            "subscriber_buffers".into(),
            serde_json::to_string(&self.h.buffers)?,
        );
        m.insert("joined_late".into(), r.joined_late.to_string());
        let tick = |t: Option<u64>| t.map(|t| t.to_string()).unwrap_or_default();
        m.insert("first_tick".into(), tick(r.first_tick));
        m.insert("last_tick".into(), tick(r.last_tick));
        Ok(m)
    }
}

/// The writer thread: every message into the file, in arrival order, then
/// the records that close it.
fn write_all(
    out: BufWriter<File>,
    h: Header,
    rx: mpsc::Receiver<Msg>,
) -> Result<Report, RecordError> {
    let mut w = Writer::new(out, h)?;
    for m in rx {
        w.write(m)?;
    }
    w.finish()
}

/// The control events on their way into the file. A daemon event's log
/// time is the wake of its tick (from the telemetry), so it sits with the
/// signals in Foxglove; one that arrives before its tick's telemetry waits
/// for it. A plant event's log time is the stamp of the state it acts from.
#[derive(Default)]
struct EventLog {
    /// The recent ticks' (tick, wake_ns, t), in tick order.
    ticks: std::collections::VecDeque<(u64, u64, f64)>,
    /// Daemon events whose tick has not been seen yet: (event, receive time).
    held: Vec<(ControlEvent, u64)>,
    /// Per publisher (source, epoch): its sequence numbers.
    seqs: BTreeMap<(u32, u64), Seq>,
}

/// Ticks kept for the look-up: a minute at 1 kHz (an event comes within a
/// supervisor round or two of its tick).
const EVENT_TICKS: usize = 1 << 16;

impl EventLog {
    fn gaps(&self) -> u64 {
        self.seqs.values().map(|s| s.gaps).sum()
    }
    fn wake_of(&self, tick: u64) -> Option<(u64, f64)> {
        let i = self.ticks.binary_search_by_key(&tick, |x| x.0).ok()?;
        let (_, w, t) = self.ticks[i];
        Some((w, t))
    }
    /// (log time, JSON) if it can be written now.
    fn event(&mut self, e: &ControlEvent, now: u64, period_ns: u64) -> Option<(u64, Vec<u8>)> {
        self.seqs.entry((e.source, e.epoch)).or_default().see(e.seq);
        if e.source() == Some(EventSource::Plant) {
            let t = e.tick as f64 * period_ns as f64 * 1e-9;
            return Some((e.stamp_ns, json::event(e, t)));
        }
        match self.wake_of(e.tick) {
            Some((wake, t)) => Some((wake, json::event(e, t))),
            None if self.ticks.back().is_some_and(|b| b.0 > e.tick) => {
                // Older than the look-up: its own stamp.
                Some((e.stamp_ns, json::event(e, f64::NAN)))
            }
            None => {
                self.held.push((*e, now));
                None
            }
        }
    }
    /// A tick's telemetry: the held events of this or an earlier tick, ready.
    fn tick(&mut self, tick: u64, wake_ns: u64, t: f64) -> Vec<(u64, Vec<u8>, u64)> {
        if self.ticks.len() == EVENT_TICKS {
            self.ticks.pop_front();
        }
        self.ticks.push_back((tick, wake_ns, t));
        if self.held.is_empty() {
            return Vec::new();
        }
        let (ready, keep): (Vec<_>, Vec<_>) =
            self.held.drain(..).partition(|(e, _)| e.tick <= tick);
        self.held = keep;
        ready
            .into_iter()
            .map(|(e, pt)| match self.wake_of(e.tick) {
                Some((w, t)) => (w, json::event(&e, t), pt),
                None => (e.stamp_ns, json::event(&e, f64::NAN), pt),
            })
            .collect()
    }
    /// The events whose tick never came (the run's last ones): their own stamp.
    fn finish(&mut self) -> Vec<(u64, Vec<u8>, u64)> {
        self.held
            .drain(..)
            .map(|(e, pt)| (e.stamp_ns, json::event(&e, f64::NAN), pt))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::Seq;

    #[test]
    fn every_missing_sequence_number_is_counted_once() {
        let mut s = Seq::default();
        assert_eq!(s.see(5), 0, "the first one is no gap");
        assert_eq!(s.see(6), 0);
        assert_eq!(s.see(9), 2);
        assert_eq!(s.see(8), 0, "late, not a new gap");
        assert_eq!(s.see(10), 0);
        assert_eq!(s.gaps, 2);
    }
}
