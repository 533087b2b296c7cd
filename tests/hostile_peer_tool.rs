//! hostile-peer: joins a namespace the way a *foreign* peer would (a client
//! written against another language's bindings, a broken or malicious process)
//! and writes raw bytes into its services.
//!
//! It does not use our message types to build what it sends: each service is
//! opened with a byte-array type of the exact size and alignment carrying the
//! service's type name, which is all iceoryx2 0.10 compares (name, size,
//! alignment). So it can put *any* bit pattern into shared memory, including
//! ones our Rust types could never hold (an out-of-range enum discriminant).
//!
//! Two commands:
//! - `fuzz`: sends `--count` messages to each chosen service, drawn from a
//!   seeded generator (random bytes; random bytes with a valid structure /
//!   request kind; boundary values: NaN, ±inf, subnormals, u64::MAX sequence
//!   numbers, text_len = u32::MAX...). Prints one JSON line with what it sent
//!   and, for the control service, how the daemon answered.
//! - `request`: sends one raw control request (`--kind 99`, `--law`,
//!   `--text-hex`, `--text-len`) and prints the reply.
//!
//! Every wait is bounded; pub-sub messages are paced on absolute deadlines
//! (sleeping, never spinning). Exit: 0 done, 1 cannot join the services,
//! 2 a request got no reply in time.

use std::collections::{BTreeMap, VecDeque};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use clap::{Parser, Subcommand, ValueEnum};
use iceoryx2::prelude::*;
use ipc_types::*;
use rt_timing::{now_ns, shutdown, sleep_until};

/// A byte-array stand-in for message type `$t`, with `$t`'s type name: what a
/// peer with its own (ctypes, C, ...) definition of the layout looks like.
macro_rules! raw_type {
    ($raw:ident, $t:ty, $name:literal) => {
        #[derive(Debug, Clone, Copy, ZeroCopySend)]
        #[repr(C)]
        #[type_name($name)]
        struct $raw {
            // Zero-sized: gives the 8-byte alignment of the real type (the
            // derive accepts only a plain #[repr(C)]).
            _align: [u64; 0],
            bytes: [u8; core::mem::size_of::<$t>()],
        }
        // iceoryx2 refuses the service unless the size is equal and the
        // alignment not larger than the service's.
        const _: () = assert!(
            core::mem::size_of::<$raw>() == core::mem::size_of::<$t>()
                && core::mem::align_of::<$raw>() <= core::mem::align_of::<$t>()
        );
    };
}
raw_type!(RawState, JointState, "arm::JointState.v1");
raw_type!(RawSetpoint, Setpoint, "arm::Setpoint.v1");
raw_type!(RawTorque, TorqueCommand, "arm::TorqueCommand.v1");
// ControlRequest is 4-aligned: the stand-in must not ask for more.
#[derive(Debug, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("arm::ControlRequest.v3")]
struct RawRequest {
    _align: [u32; 0],
    bytes: [u8; core::mem::size_of::<ControlRequest>()],
}
const _: () = assert!(
    core::mem::size_of::<RawRequest>() == core::mem::size_of::<ControlRequest>()
        && core::mem::align_of::<RawRequest>() <= core::mem::align_of::<ControlRequest>()
);

/// The stand-ins carry their real type's name by hand (the derive takes a
/// literal); a layout bump in `ipc-types` that is not repeated here would make
/// every raw port fail to open with `Incompatible...Type`. Checked at start,
/// so the tool names the stale stand-in instead.
fn check_stand_in_names() -> Result<(), String> {
    // SAFETY: `type_name` only returns a static string (it is `unsafe` in
    // iceoryx2's trait because implementors promise its uniqueness).
    let pairs = unsafe {
        [
            (RawState::type_name(), JointState::type_name()),
            (RawSetpoint::type_name(), Setpoint::type_name()),
            (RawTorque::type_name(), TorqueCommand::type_name()),
            (RawRequest::type_name(), ControlRequest::type_name()),
        ]
    };
    for (raw, real) in pairs {
        if raw != real {
            return Err(format!(
                "hostile-peer: stand-in type name {raw:?} is not the real type's {real:?}"
            ));
        }
    }
    Ok(())
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, ValueEnum)]
enum Service {
    JointState,
    Setpoint,
    Torque,
    Control,
}

#[derive(Debug, Parser)]
#[command(
    name = "hostile-peer",
    about = "Write raw bytes into a namespace's services, as a foreign peer would"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Debug, Subcommand)]
enum Cmd {
    /// Seeded fuzzing of each chosen service.
    Fuzz {
        #[arg(long, value_name = "NS")]
        namespace: String,
        /// Services to fuzz (comma-separated).
        #[arg(
            long,
            value_enum,
            value_delimiter = ',',
            default_value = "joint-state,setpoint,torque,control"
        )]
        services: Vec<Service>,
        /// Messages per service.
        #[arg(long, default_value_t = 2000)]
        count: u64,
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Pub-sub messages per second per service (below the daemon's tick
        /// rate, so that it reads each one from its latest-value queue).
        #[arg(long, default_value_t = 500.0)]
        rate_hz: f64,
        /// Control requests in flight at once (the service allows 4 per client).
        #[arg(long, default_value_t = 4)]
        in_flight: usize,
    },
    /// One raw control request; prints `ok=<0|1> text=<reply>`.
    Request {
        #[arg(long, value_name = "NS")]
        namespace: String,
        /// The kind field, any u32 (99 is no kind at all).
        #[arg(long)]
        kind: u32,
        #[arg(long, default_value = "")]
        law: String,
        /// The text bytes, hex (e.g. `ff6574613d31` for 0xff "eta=1").
        #[arg(long, default_value = "")]
        text_hex: String,
        /// The text_len field (default: the number of text bytes).
        #[arg(long)]
        text_len: Option<u32>,
        #[arg(long, default_value_t = 5.0)]
        timeout: f64,
    },
}

fn main() -> ExitCode {
    shutdown::install();
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let cli = Cli::parse();
    if let Err(e) = check_stand_in_names() {
        eprintln!("{e}");
        return ExitCode::from(2);
    }
    let r = match cli.cmd {
        Cmd::Fuzz {
            namespace,
            services,
            count,
            seed,
            rate_hz,
            in_flight,
        } => fuzz(
            &namespace,
            &services,
            count,
            seed,
            rate_hz,
            in_flight.clamp(1, 4),
        ),
        Cmd::Request {
            namespace,
            kind,
            law,
            text_hex,
            text_len,
            timeout,
        } => one_request(&namespace, kind, &law, &text_hex, text_len, timeout),
    };
    match r {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err((code, e)) => {
            eprintln!("hostile-peer: {e}");
            ExitCode::from(code)
        }
    }
}

type Fail = (u8, String);
fn join_err(e: impl core::fmt::Debug) -> Fail {
    (1, format!("cannot join the service: {e:?}"))
}

/// xorshift64*: seeded, so a failing run can be replayed.
struct Rng(u64);
impl Rng {
    fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1)
    }
    fn next(&mut self) -> u64 {
        let mut x = self.0;
        x ^= x >> 12;
        x ^= x << 25;
        x ^= x >> 27;
        self.0 = x;
        x.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
    fn fill(&mut self, b: &mut [u8]) {
        for x in b {
            *x = self.next() as u8;
        }
    }
    fn boundary_f64(&mut self) -> f64 {
        const V: [f64; 10] = [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MIN_POSITIVE / 2.0, // subnormal
            -f64::MIN_POSITIVE / 4.0,
            f64::MAX,
            f64::MIN,
            -0.0,
            1e300,
            0.1,
        ];
        V[self.below(V.len() as u64) as usize]
    }
    fn boundary_u64(&mut self) -> u64 {
        const V: [u64; 6] = [0, 1, u64::MAX, u64::MAX - 1, 1 << 63, u32::MAX as u64];
        V[self.below(V.len() as u64) as usize]
    }
    fn boundary_u32(&mut self) -> u32 {
        const V: [u32; 6] = [0, 1, u32::MAX, u32::MAX - 1, 99, 1 << 31];
        V[self.below(V.len() as u64) as usize]
    }
    /// A plausible value or a boundary one.
    fn float(&mut self, boundary: bool) -> f64 {
        if boundary {
            self.boundary_f64()
        } else {
            (self.next() as i64 as f64) / (i64::MAX as f64) * 3.0
        }
    }
}

/// The bytes of a message value. Only for our padding-free message types
/// (every byte is a field; checked per type by `no_padding`).
fn bytes_of<T: AnyBitPattern, const N: usize>(v: &T) -> [u8; N] {
    assert_eq!(core::mem::size_of::<T>(), N);
    let mut out = [0u8; N];
    // SAFETY: T is N bytes of fields without padding (no uninitialised bytes).
    unsafe { core::ptr::copy_nonoverlapping((v as *const T).cast::<u8>(), out.as_mut_ptr(), N) };
    out
}

/// The generator classes, in turn: what each message of a service is made of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Class {
    RandomBytes,
    Structured,
    Boundary,
}
impl Class {
    fn of(i: u64) -> Self {
        match i % 3 {
            0 => Self::RandomBytes,
            1 => Self::Structured,
            _ => Self::Boundary,
        }
    }
    fn name(self) -> &'static str {
        match self {
            Self::RandomBytes => "random_bytes",
            Self::Structured => "structured",
            Self::Boundary => "boundary",
        }
    }
}

fn gen_state(r: &mut Rng, c: Class) -> [u8; core::mem::size_of::<JointState>()] {
    let mut out = [0u8; core::mem::size_of::<JointState>()];
    if c == Class::RandomBytes {
        r.fill(&mut out);
        return out;
    }
    let b = c == Class::Boundary;
    let st = JointState {
        seq: if b { r.boundary_u64() } else { r.next() },
        stamp_ns: if b { r.boundary_u64() } else { now_ns() },
        t: r.float(b),
        q: [r.float(b), r.float(b)],
        qd: [r.float(b), r.float(b)],
        qdd: [r.float(b), r.float(b)],
        flags: if b { r.boundary_u32() } else { r.next() as u32 },
        epoch: r.next() as u32,
    };
    bytes_of(&st)
}

fn gen_setpoint(r: &mut Rng, c: Class) -> [u8; core::mem::size_of::<Setpoint>()] {
    let mut out = [0u8; core::mem::size_of::<Setpoint>()];
    if c == Class::RandomBytes {
        r.fill(&mut out);
        return out;
    }
    let b = c == Class::Boundary;
    let sp = Setpoint {
        seq: if b {
            r.boundary_u64()
        } else {
            r.below(1 << 20)
        },
        t: r.float(b),
        q_d: [r.float(b), r.float(b)],
        qd_d: [r.float(b), r.float(b)],
        qdd_d: [r.float(b), r.float(b)],
        flags: if b { r.boundary_u32() } else { 0 },
        _pad: r.next() as u32,
    };
    bytes_of(&sp)
}

fn gen_torque(r: &mut Rng, c: Class) -> [u8; core::mem::size_of::<TorqueCommand>()] {
    let mut out = [0u8; core::mem::size_of::<TorqueCommand>()];
    if c == Class::RandomBytes {
        r.fill(&mut out);
        return out;
    }
    let b = c == Class::Boundary;
    let mut name = LawName::default();
    r.fill(&mut name.bytes);
    let tc = TorqueCommand {
        seq: if b { r.boundary_u64() } else { r.next() },
        state_seq: if b {
            r.boundary_u64()
        } else {
            r.below(1 << 20)
        },
        stamp_ns: if b { r.boundary_u64() } else { now_ns() },
        tau: [r.float(b) * 100.0, r.float(b) * 100.0],
        controller: name,
        flags: if b {
            r.boundary_u32()
        } else {
            r.below(4) as u32
        },
        _pad: r.next() as u32,
    };
    bytes_of(&tc)
}

/// Law names the structured requests carry: plausible, but none is a law, so
/// a fuzzed swap never changes what controls the arm (the test asserts the
/// tracking bound of the running law).
const LAWS: [&str; 4] = ["nn-feedforwardx", "PD", "ct_exact", "no-such-law"];

fn gen_request(r: &mut Rng, c: Class) -> [u8; core::mem::size_of::<ControlRequest>()] {
    let req = match c {
        Class::RandomBytes => {
            let mut out = [0u8; core::mem::size_of::<ControlRequest>()];
            r.fill(&mut out);
            ipc_types::bits::from_bytes::<ControlRequest>(&out)
        }
        Class::Structured => {
            // A valid kind and flags, so the request reaches the later checks
            // (law name, text, blend window).
            let mut q = ControlRequest::new(RequestKind::Status, "", "");
            q.kind = RequestKind::ALL[r.below(RequestKind::ALL.len() as u64) as usize] as u32;
            q.flags = r.below(2) as u32;
            q.blend_ticks = r.below(100) as u32;
            if r.below(2) == 0 {
                q.law = LawName::new(LAWS[r.below(LAWS.len() as u64) as usize]);
            } else {
                r.fill(&mut q.law.bytes);
            }
            if r.below(2) == 0 {
                r.fill(&mut q.text);
                q.text_len = r.below(REQUEST_TEXT as u64 + 1) as u32;
            } else {
                // Printable ASCII garbage: valid text, so the request gets past
                // decoding to the law lookup and the override parser.
                q.text_len = r.below(65) as u32;
                for b in &mut q.text[..q.text_len as usize] {
                    *b = b' ' + r.below(95) as u8;
                }
            }
            q
        }
        Class::Boundary => {
            let mut q = ControlRequest::new(RequestKind::Swap, "nn-feedforward", "");
            q.kind = match r.below(3) {
                0 => r.boundary_u32(),
                _ => RequestKind::ALL[r.below(RequestKind::ALL.len() as u64) as usize] as u32,
            };
            q.flags = r.boundary_u32();
            q.blend_ticks = r.boundary_u32();
            // Never a valid text: with a real law name a boundary swap must
            // still be refused (for its flags, blend, or text), never run.
            q.text_len = match r.below(5) {
                0 => u32::MAX,
                1 => REQUEST_TEXT as u32 + 1,
                2 => REQUEST_TEXT as u32,
                3 => 1_000_000_000,
                _ => 4,
            };
            // Invalid UTF-8 overrides in place: must be refused, not read as none.
            q.text[..4].copy_from_slice(&[0xff, b'e', b't', b'a']);
            if r.below(2) == 0 {
                q.law.bytes = [b'x'; LAW_NAME_LEN]; // no NUL at all
            }
            q
        }
    };
    bytes_of(&req)
}

#[derive(Default)]
struct Counts {
    sent: u64,
    send_failed: u64,
    by_class: BTreeMap<&'static str, u64>,
}

fn pubsub_fuzz<Raw: ZeroCopySend + core::fmt::Debug + Copy + 'static>(
    node: &IpcNode,
    ns: &Namespace,
    topic_name: &str,
    count: u64,
    rng: &mut Rng,
    period_ns: u64,
    gen: impl Fn(&mut Rng, Class) -> Raw,
) -> Result<Counts, Fail> {
    let name = ns.service(topic_name);
    let svc = node
        .service_builder(&ServiceName::new(&name).map_err(join_err)?)
        .publish_subscribe::<Raw>()
        .open()
        .map_err(join_err)?;
    let publisher = svc.publisher_builder().create().map_err(join_err)?;
    let ev = topic_event(node, ns, topic_name, false).map_err(join_err)?;
    let mut c = Counts::default();
    let t0 = now_ns();
    for i in 0..count {
        if shutdown::requested() {
            break;
        }
        sleep_until(t0 + i * period_ns);
        let class = Class::of(i);
        let raw = gen(rng, class);
        match publisher.loan_uninit() {
            Ok(s) => {
                if s.write_payload(raw).send().is_ok() {
                    c.sent += 1;
                    *c.by_class.entry(class.name()).or_default() += 1;
                } else {
                    c.send_failed += 1;
                }
            }
            Err(_) => c.send_failed += 1,
        }
        let _ = ev.notifier.notify();
    }
    Ok(c)
}

type RawClient = iceoryx2::port::client::Client<ipc::Service, RawRequest, (), ControlReply, ()>;

fn control_client(node: &IpcNode, ns: &Namespace) -> Result<RawClient, Fail> {
    let name = ns.service(topic::CONTROL);
    let svc = node
        .service_builder(&ServiceName::new(&name).map_err(join_err)?)
        .request_response::<RawRequest, ControlReply>()
        .open()
        .map_err(join_err)?;
    // The port factory may go: the client keeps the service open.
    svc.client_builder().create().map_err(join_err)
}

#[derive(Default)]
struct ControlCounts {
    sent: u64,
    accepted: u64,
    rejected: u64,
    no_reply: u64,
    /// Rejection replies by their first words ("rejected: unknown request kind").
    reasons: BTreeMap<String, u64>,
}

fn reason_of(text: &str) -> String {
    let t = text.trim_start_matches("rejected: ");
    const KNOWN: [(&str, &str); 11] = [
        ("unknown request kind", "unknown request kind"),
        ("unknown request flag", "unknown request flags"),
        ("law name", "bad law name"),
        ("text: text_len", "text_len beyond the buffer"),
        ("text: text is not valid UTF-8", "text not UTF-8"),
        ("blend_ticks", "blend too long"),
        ("unknown law", "unknown law"),
        ("override", "override not key=value"),
        ("--resume", "nothing to resume"),
        ("a swap is already pending", "swap pending"),
        ("the loop is busy", "loop busy"),
    ];
    if let Some((_, r)) = KNOWN.iter().find(|(p, _)| t.starts_with(p)) {
        return r.to_string();
    }
    if t.starts_with("law ") && t.contains(" has no parameter") {
        return "no such parameter".into();
    }
    t.split_whitespace().take(3).collect::<Vec<_>>().join(" ")
}

fn control_fuzz(
    node: &IpcNode,
    ns: &Namespace,
    count: u64,
    rng: &mut Rng,
    in_flight: usize,
) -> Result<ControlCounts, Fail> {
    let client = control_client(node, ns)?;
    let mut c = ControlCounts::default();
    let mut pending = VecDeque::new();
    let timeout = Duration::from_secs(5);
    let mut i = 0u64;
    while (i < count || !pending.is_empty()) && !shutdown::requested() {
        while i < count && pending.len() < in_flight {
            let raw = RawRequest {
                _align: [],
                bytes: gen_request(rng, Class::of(i)),
            };
            let p = client
                .send_copy(raw)
                .map_err(|e| (1, format!("cannot send: {e:?}")))?;
            if p.number_of_server_connections() == 0 {
                return Err((1, "no controller daemon serves this namespace".into()));
            }
            pending.push_back((p, Instant::now()));
            c.sent += 1;
            i += 1;
        }
        // Answers come in order of the daemon's polling; check the oldest.
        let mut progressed = false;
        if let Some((p, at)) = pending.front() {
            match p.receive() {
                Ok(Some(reply)) => {
                    if reply.ok == 1 {
                        c.accepted += 1;
                    } else {
                        c.rejected += 1;
                        let text = reply.text().unwrap_or("(reply text not UTF-8)");
                        *c.reasons.entry(reason_of(text)).or_default() += 1;
                    }
                    pending.pop_front();
                    progressed = true;
                }
                Ok(None) if at.elapsed() > timeout => {
                    c.no_reply += 1;
                    pending.pop_front();
                    progressed = true;
                }
                Ok(None) => {}
                Err(_) => {
                    c.no_reply += 1;
                    pending.pop_front();
                    progressed = true;
                }
            }
        }
        if !progressed {
            std::thread::sleep(Duration::from_millis(1));
        }
    }
    Ok(c)
}

fn fuzz(
    ns: &str,
    services: &[Service],
    count: u64,
    seed: u64,
    rate_hz: f64,
    in_flight: usize,
) -> Result<String, Fail> {
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 100_000.0) {
        return Err((1, format!("--rate-hz {rate_hz}: must be in (0, 100000]")));
    }
    let ns = Namespace::new(ns).map_err(|e| (1, e.to_string()))?;
    let period = (1e9 / rate_hz) as u64;
    let mut services = services.to_vec();
    services.sort();
    services.dedup();
    // One thread per service, each with its own node and generator stream, so
    // that all of them hit the live system at once.
    let handles: Vec<_> = services
        .iter()
        .map(|&svc| {
            let ns = ns.clone();
            std::thread::spawn(move || -> Result<(Service, serde_json::Value), Fail> {
                let node = create_node("hostile-peer").map_err(|e| (1, e.to_string()))?;
                let mut rng = Rng::new(seed ^ ((svc as u64 + 1) << 32));
                let v = match svc {
                    Service::JointState => {
                        let c = pubsub_fuzz(
                            &node,
                            &ns,
                            topic::JOINT_STATE,
                            count,
                            &mut rng,
                            period,
                            |r, c| RawState {
                                _align: [],
                                bytes: gen_state(r, c),
                            },
                        )?;
                        pubsub_json(&c)
                    }
                    Service::Setpoint => {
                        let c = pubsub_fuzz(
                            &node,
                            &ns,
                            topic::SETPOINT,
                            count,
                            &mut rng,
                            period,
                            |r, c| RawSetpoint {
                                _align: [],
                                bytes: gen_setpoint(r, c),
                            },
                        )?;
                        pubsub_json(&c)
                    }
                    Service::Torque => {
                        let c = pubsub_fuzz(
                            &node,
                            &ns,
                            topic::TORQUE,
                            count,
                            &mut rng,
                            period,
                            |r, c| RawTorque {
                                _align: [],
                                bytes: gen_torque(r, c),
                            },
                        )?;
                        pubsub_json(&c)
                    }
                    Service::Control => {
                        let c = control_fuzz(&node, &ns, count, &mut rng, in_flight)?;
                        serde_json::json!({
                            "sent": c.sent, "accepted": c.accepted, "rejected": c.rejected,
                            "no_reply": c.no_reply, "reasons": c.reasons,
                        })
                    }
                };
                Ok((svc, v))
            })
        })
        .collect();
    let mut out = serde_json::Map::new();
    for h in handles {
        let (svc, v) = h
            .join()
            .map_err(|_| (1, "a fuzz thread panicked".to_string()))??;
        out.insert(format!("{svc:?}"), v);
    }
    out.insert("seed".into(), seed.into());
    Ok(serde_json::Value::Object(out).to_string())
}

fn pubsub_json(c: &Counts) -> serde_json::Value {
    serde_json::json!({"sent": c.sent, "send_failed": c.send_failed, "by_class": c.by_class})
}

fn one_request(
    ns: &str,
    kind: u32,
    law: &str,
    text_hex: &str,
    text_len: Option<u32>,
    timeout: f64,
) -> Result<String, Fail> {
    let ns = Namespace::new(ns).map_err(|e| (1, e.to_string()))?;
    let text: Vec<u8> = (0..text_hex.len() / 2)
        .map(|i| u8::from_str_radix(&text_hex[2 * i..2 * i + 2], 16))
        .collect::<Result<_, _>>()
        .map_err(|e| (1, format!("--text-hex {text_hex:?}: {e}")))?;
    if text.len() > REQUEST_TEXT {
        return Err((1, format!("--text-hex: at most {REQUEST_TEXT} bytes")));
    }
    // Built byte by byte, as a foreign client lays out the struct: kind at 0,
    // flags at 4, blend_ticks at 8, law at 12..44, text_len at 44, text at 48.
    const _: () = assert!(
        core::mem::offset_of!(ControlRequest, kind) == 0
            && core::mem::offset_of!(ControlRequest, law) == 12
            && core::mem::offset_of!(ControlRequest, text_len) == 44
            && core::mem::offset_of!(ControlRequest, text) == 48
    );
    let mut bytes = [0u8; core::mem::size_of::<ControlRequest>()];
    bytes[0..4].copy_from_slice(&kind.to_ne_bytes());
    let l = law.as_bytes();
    bytes[12..12 + l.len().min(LAW_NAME_LEN)].copy_from_slice(&l[..l.len().min(LAW_NAME_LEN)]);
    let tl = text_len.unwrap_or(text.len() as u32);
    bytes[44..48].copy_from_slice(&tl.to_ne_bytes());
    bytes[48..48 + text.len()].copy_from_slice(&text);
    let node = create_node("hostile-peer").map_err(|e| (1, e.to_string()))?;
    let client = control_client(&node, &ns)?;
    let deadline = Instant::now() + Duration::from_secs_f64(timeout.clamp(0.1, 60.0));
    let p = client
        .send_copy(RawRequest { _align: [], bytes })
        .map_err(|e| (1, format!("cannot send: {e:?}")))?;
    if p.number_of_server_connections() == 0 {
        return Err((2, "no controller daemon serves this namespace".into()));
    }
    loop {
        match p.receive() {
            Ok(Some(r)) => {
                return Ok(format!(
                    "ok={} text={}",
                    r.ok,
                    r.text().unwrap_or("(reply text not UTF-8)")
                ))
            }
            Ok(None) => {}
            Err(e) => return Err((2, format!("receiving the reply failed: {e:?}"))),
        }
        if Instant::now() >= deadline {
            return Err((2, "no reply within the timeout".into()));
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}
