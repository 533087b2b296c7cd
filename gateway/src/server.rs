//! The gateway: one thread that owns every iceoryx2 port (they are not
//! `Send`), and a zenoh session whose queries it takes from a channel.
//!
//! Nothing here touches the control loop: the daemon sees one more
//! telemetry subscriber, one more stats subscriber, one more control client
//! and one more subscriber of the events its supervisor publishes, exactly
//! what `armctl record` and `armctl monitor` add.
//!
//! What a peer can make it do is bounded (docs/remote.md, "Lock it down"):
//! - only the kinds of [`wire::FORWARDED`] are forwarded, and changes only
//!   with `--allow-control`, only from an operator's own key
//!   ([`crate::acl`]), whose name the transport proved;
//! - a request body is at most [`MAX_REQUEST_BODY`] bytes, checked before it
//!   is parsed; zenoh drops messages over [`crate::MAX_MESSAGE_BYTES`];
//! - each operator, and all unnamed sessions together, get a request rate
//!   ([`RATE_PER_S`], [`ANON_RATE_PER_S`]);
//! - every field a peer wrote is escaped before it is logged.

use std::collections::HashMap;
use std::time::{Duration, Instant};

use ipc_types::{
    ControlEvent, ControlReply, ControlRequest, LoopStats, LoopTelemetry, Namespace, PlantReply,
    PlantRequest,
};
use zenoh::Wait as _;

use crate::acl::{self, Operators};
use crate::auth::GatewayAuth;
use crate::wire::{self, Local, Reply, Request};
use crate::{GatewayError, Reach};

/// The largest request body the gateway parses (a request is a few hundred
/// bytes: a 1 KiB override text at most, as JSON).
pub const MAX_REQUEST_BODY: usize = 8 * 1024;
/// Requests per second an operator may send (a burst of as many is allowed).
pub const RATE_PER_S: f64 = 20.0;
/// Requests per second all unnamed (read-only) sessions may send together.
pub const ANON_RATE_PER_S: f64 = 100.0;

/// How the gateway runs (`armctl gateway --help`).
#[derive(Debug, Clone)]
pub struct Options {
    pub namespace: String,
    pub reach: Reach,
    /// Forward swap/set/reset/plant set; refused otherwise.
    pub allow_control: bool,
    pub auth: Option<GatewayAuth>,
    /// Allow control with user/password over plain `tcp/` (authenticated
    /// but not encrypted), with a warning.
    pub insecure_plaintext: bool,
    /// Telemetry samples per second forwarded (the newest at each period).
    pub telemetry_hz: f64,
    /// How long a forwarded request may wait for the daemon or the plant.
    pub request_timeout: Duration,
}

impl Options {
    /// Refuses a gateway that would let changes in from a peer it cannot name.
    pub fn check(&self) -> Result<(), GatewayError> {
        let usage = |m: String| Err(GatewayError::Usage(m));
        if !(self.telemetry_hz.is_finite()
            && self.telemetry_hz > 0.0
            && self.telemetry_hz <= 1000.0)
        {
            return usage(format!(
                "--telemetry-hz {}: must be in (0, 1000]",
                self.telemetry_hz
            ));
        }
        if let (Some(a), Reach::Listen(ep)) = (&self.auth, &self.reach) {
            if a.tls.is_some() && !ep.starts_with("tls/") {
                return usage(format!(
                    "--listen {ep}: the auth file has [tls], so listen on a tls/ endpoint"
                ));
            }
        }
        if !self.allow_control {
            return Ok(());
        }
        let Some(a) = &self.auth else {
            return usage(
                "--allow-control needs --auth FILE: a gateway that accepts changes must \
                 authenticate its peers (docs/remote.md, \"Lock it down\")"
                    .into(),
            );
        };
        if matches!(self.reach, Reach::Connect(_)) {
            return usage(
                "--allow-control with --connect: behind a router every request comes from the \
                 router's session, so the gateway cannot tell who sent a change; listen for the \
                 operators directly (--listen) to accept changes"
                    .into(),
            );
        }
        if !a.every_session_has_an_identity() {
            return usage(format!(
                "--allow-control: the auth file ({}) lets a session in without proving who it is \
                 (no users_file, and [tls] require_client_cert = false); require client \
                 certificates or user/password",
                a.describe()
            ));
        }
        if operators(a).is_empty() {
            return usage(
                "--allow-control: no operator is named: give users_file, or list the client \
                 certificates' common names allowed to change the system in [tls] operators"
                    .into(),
            );
        }
        if a.tls.is_none() && !self.insecure_plaintext {
            return usage(
                "--allow-control with user/password over plain tcp/: the session is \
                 authenticated but not encrypted (anyone on the path reads the commands and \
                 the replies); add [tls] to the auth file, or give --insecure-plaintext"
                    .into(),
            );
        }
        Ok(())
    }
}

/// Who may control: the users of the users file and the certificate names.
fn operators(a: &GatewayAuth) -> Operators {
    Operators {
        users: a.users.clone(),
        cert_names: a.cert_operators().to_vec(),
    }
}

/// One line per remote command or session, on stderr, with a wall-clock stamp.
fn log(line: &str) {
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap_or_default();
    eprintln!(
        "gateway [{}.{:03}] {line}",
        now.as_secs(),
        now.subsec_millis()
    );
}

/// A peer's text for the log: quoted and escaped, so it cannot forge a line
/// (a newline, an escape sequence) or hide in a long one.
fn esc(s: &str) -> String {
    let cut: String = s.chars().take(200).collect();
    let more = if cut.len() < s.len() { "…" } else { "" };
    format!("{:?}{more}", cut)
}

type Rr<Q, R> = iceoryx2::port::client::Client<iceoryx2::prelude::ipc::Service, Q, (), R, ()>;
type Pending<Q, R> =
    iceoryx2::pending_response::PendingResponse<iceoryx2::prelude::ipc::Service, Q, (), R, ()>;

/// The daemon's services while it runs. Opened only once the daemon has
/// created them, and dropped when its publisher is gone, so the gateway never
/// keeps a stopped system's services alive.
struct Attached {
    telemetry_svc: iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        iceoryx2::prelude::ipc::Service,
        LoopTelemetry,
        (),
    >,
    telemetry: ipc_types::Sub<LoopTelemetry>,
    stats: ipc_types::Sub<LoopStats>,
    /// The namespace's control events (daemon and plant), forwarded as they are.
    events: ipc_types::Sub<ControlEvent>,
    control: Rr<ControlRequest, ControlReply>,
    /// Notified after each request (`ipc_types::control_wake`, best effort).
    wake: Option<ipc_types::Wake>,
}

/// The plant's control service, one client kept while the plant serves (a
/// client per request would use up the service's slots).
struct PlantPort {
    svc: ipc_types::PlantControlService,
    client: Rr<PlantRequest, PlantReply>,
}

enum InFlight {
    Control(Pending<ControlRequest, ControlReply>),
    Plant(Pending<PlantRequest, PlantReply>),
}

struct Job {
    query: zenoh::query::Query,
    what: String,
    who: String,
    deadline: Instant,
    flight: InFlight,
}

/// A token bucket: `rate` requests a second, bursts of as many.
struct Bucket {
    tokens: f64,
    at: Instant,
}

impl Bucket {
    fn take(&mut self, rate: f64) -> bool {
        let now = Instant::now();
        self.tokens = (self.tokens + now.duration_since(self.at).as_secs_f64() * rate).min(rate);
        self.at = now;
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

/// Everything the gateway's one thread keeps between two queries.
struct Gateway {
    opts: Options,
    ns: Namespace,
    operators: Operators,
    node: ipc_types::IpcNode,
    attached: Option<Attached>,
    plant: Option<PlantPort>,
    jobs: Vec<Job>,
    latest_stats: Option<String>,
    /// One bucket per operator name; `None` is every unnamed session.
    buckets: HashMap<Option<String>, Bucket>,
}

/// Runs until `stop()` is true.
pub fn run(opts: Options, stop: &dyn Fn() -> bool) -> Result<(), GatewayError> {
    opts.check()?;
    let ns = Namespace::new(&opts.namespace)?;
    let zerr = |e: zenoh::Error| GatewayError::Zenoh(e.to_string());
    let ops = opts
        .auth
        .as_ref()
        .filter(|_| opts.allow_control)
        .map(operators)
        .unwrap_or_default();
    let config = crate::gateway_config(
        &opts.reach,
        opts.auth.as_ref(),
        &acl::config(ns.as_str(), &ops),
    )?;
    let session = zenoh::open(config).wait().map_err(zerr)?;
    let k = |t| wire::key(ns.as_str(), t);
    let telemetry_pub = session
        .declare_publisher(k(wire::topic::TELEMETRY))
        .express(true)
        .wait()
        .map_err(zerr)?;
    let stats_pub = session
        .declare_publisher(k(wire::topic::STATS))
        .express(true)
        .wait()
        .map_err(zerr)?;
    let events_pub = session
        .declare_publisher(k(wire::topic::EVENTS))
        .wait()
        .map_err(zerr)?;
    let queries = session
        .declare_queryable(format!("arm/{}/**", ns.as_str()))
        .wait()
        .map_err(zerr)?;
    let links = session
        .info()
        .link_events_listener()
        .history(false)
        .wait()
        .map_err(zerr)?;
    let node = ipc_types::create_node("gateway")?;
    log_start(&opts, &ns, &ops);
    let mut g = Gateway {
        opts,
        ns,
        operators: ops,
        node,
        attached: None,
        plant: None,
        jobs: Vec::new(),
        latest_stats: None,
        buckets: HashMap::new(),
    };
    let period = Duration::from_secs_f64(1.0 / g.opts.telemetry_hz);
    let mut last_attach_try = Instant::now() - Duration::from_secs(10);
    let mut next_pub = Instant::now();
    let mut newest: Option<LoopTelemetry> = None;
    let mut last_sent_tick = None;
    let mut last_stats_tick = None;

    while !stop() {
        // Block on the queries: a request is handled at once; otherwise wake
        // for the next telemetry period (or soon, while replies are pending).
        let wait = if g.jobs.is_empty() {
            next_pub
                .saturating_duration_since(Instant::now())
                .max(Duration::from_millis(1))
        } else {
            // the daemon answers a status within its woken round (~0.1 ms)
            Duration::from_micros(100)
        };
        let mut got = queries.recv_timeout(wait).ok().flatten();
        while let Some(q) = got.take() {
            g.handle(&q);
            got = queries.try_recv().ok().flatten();
        }
        while let Ok(Some(ev)) = links.try_recv() {
            log_link(&ev);
        }
        poll_jobs(&mut g.jobs);

        if g.attached.is_none() && last_attach_try.elapsed() >= Duration::from_secs(1) {
            last_attach_try = Instant::now();
            g.attached = attach(&g.node, &g.ns);
            if g.attached.is_some() {
                log(&format!("attached to the daemon of namespace {}", g.ns));
            }
        }
        let Some(a) = &g.attached else { continue };
        while let Ok(Some(s)) = a.telemetry.receive() {
            newest = Some(*s);
        }
        // Every event, not decimated: the same JSON as a recording's /events
        // channel and `armctl events` (t unknown here: null; tick and
        // stamp_ns place it).
        while let Ok(Some(e)) = a.events.receive() {
            let _ = events_pub.put(recorder::json::event(&e, f64::NAN)).wait();
        }
        let mut st = None;
        while let Ok(Some(s)) = a.stats.receive() {
            st = Some(*s);
        }
        if let Some(s) = st.filter(|s| last_stats_tick != Some(s.tick)) {
            last_stats_tick = Some(s.tick);
            let json =
                serde_json::to_string(&ipc_types::api::StatsSnapshot::from(&s)).unwrap_or_default();
            let _ = stats_pub.put(json.clone()).wait();
            g.latest_stats = Some(json);
        }
        if Instant::now() >= next_pub {
            next_pub += period;
            // a stall (or a burst of queries) must not turn into a burst of samples
            if next_pub < Instant::now() {
                next_pub = Instant::now() + period;
            }
            if let Some(t) = newest.filter(|t| last_sent_tick != Some(t.tick)) {
                last_sent_tick = Some(t.tick);
                let w = wire::Telemetry::from_loop(&t, rt_timing::now_ns());
                let _ = telemetry_pub
                    .put(serde_json::to_vec(&w).unwrap_or_default())
                    .wait();
            }
        }
        use iceoryx2::prelude::PortFactory as _;
        if a.telemetry_svc.dynamic_config().number_of_publishers() == 0 {
            log(&format!(
                "the daemon of namespace {} is gone; waiting for another",
                g.ns
            ));
            g.attached = None;
            g.latest_stats = None;
        }
    }
    for j in g.jobs.drain(..) {
        reply(
            &j.query,
            &Reply::NoAnswer {
                reason: "the gateway is stopping".into(),
            },
        );
    }
    drop(g);
    let _ = queries.undeclare().wait();
    let _ = session.close().wait();
    log("stopped");
    Ok(())
}

fn log_start(opts: &Options, ns: &Namespace, ops: &Operators) {
    log(&format!(
        "namespace {} on {:?}, {}; {}",
        ns,
        opts.reach,
        if opts.allow_control {
            format!(
                "control allowed (swap, set, reset, plant set) for {}",
                ops.users
                    .iter()
                    .map(|u| format!("user {u}"))
                    .chain(ops.cert_names.iter().map(|c| format!("certificate {c}")))
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        } else {
            "read-only (status, list, stats, telemetry, events, plant get)".into()
        },
        opts.auth
            .as_ref()
            .map_or("no authentication".to_string(), |a| format!(
                "authentication: {}",
                a.describe()
            ))
    ));
    if opts.allow_control && opts.auth.as_ref().is_some_and(|a| a.tls.is_none()) {
        log(
            "WARNING: --insecure-plaintext: commands and replies cross the network unencrypted \
             (the password itself is not sent); use [tls] across networks",
        );
    }
}

/// One line per session opened or closed: what zenoh's handshake
/// established (zid, address, certificate name).
fn log_link(ev: &zenoh::session::LinkEvent) {
    let l = ev.link();
    log(&format!(
        "session {} zid={} addr={} cert_cn={}",
        if ev.kind() == zenoh::sample::SampleKind::Put {
            "opened"
        } else {
            "closed"
        },
        l.zid(),
        l.dst(),
        esc(l.auth_identifier().unwrap_or("-"))
    ));
}

fn attach(node: &ipc_types::IpcNode, ns: &Namespace) -> Option<Attached> {
    let left = ipc_types::services_left(ns);
    let has = |t| left.contains(&ns.service(t));
    if !(has(ipc_types::topic::TELEMETRY)
        && has(ipc_types::topic::STATS)
        && has(ipc_types::topic::CONTROL))
    {
        return None;
    }
    let try_ =
        || -> Result<Attached, ipc_types::IpcError> {
            let telemetry_svc = ipc_types::telemetry_service(node, ns)?;
            // a poll per telemetry period at 1 kHz finds at most a few dozen
            let telemetry = ipc_types::subscriber(&telemetry_svc, "telemetry", 256)?;
            let stats_svc = ipc_types::stats_service(node, ns)?;
            let stats = ipc_types::subscriber(&stats_svc, "stats", 1)?;
            let events_svc = ipc_types::events_service(node, ns)?;
            let events = ipc_types::subscriber(&events_svc, "events", ipc_types::EVENTS_BUFFER)?;
            let control_svc = ipc_types::control_service(node, ns)?;
            let control = control_svc.client_builder().create().map_err(|e| {
                ipc_types::IpcError::Iceoryx {
                    what: "create client".into(),
                    service: ns.service(ipc_types::topic::CONTROL),
                    detail: format!("{e:?}"),
                }
            })?;
            Ok(Attached {
                wake: ipc_types::control_wake(node, ns, false).ok(),
                telemetry_svc,
                telemetry,
                stats,
                events,
                control,
            })
        };
    match try_() {
        Ok(a) => Some(a),
        Err(e) => {
            log(&format!("cannot attach to namespace {ns} yet: {e}"));
            None
        }
    }
}

fn reply(q: &zenoh::query::Query, r: &Reply) {
    let json = serde_json::to_vec(r).unwrap_or_default();
    if let Err(e) = q.reply(q.key_expr().clone(), json).wait() {
        log(&format!("could not send a reply: {e}"));
    }
}

/// Why a request was not forwarded (told to the sender, logged).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
enum Refused {
    #[error("{0} is not forwarded by this gateway (it forwards only: {kinds})", kinds = wire::forwarded_kinds())]
    NotForwarded(String),
    #[error(
        "this gateway is read-only: start it with --allow-control (and --auth) to accept changes"
    )]
    ReadOnly,
    #[error(
        "a change needs an operator identity: send it on {key} as the user or certificate \
         you authenticated with (`armctl --remote-auth FILE`)"
    )]
    NoOperator { key: String },
    #[error("{0} is not an operator of this gateway")]
    NotAnOperator(String),
}

/// Why a forwarded request reached no local server.
#[derive(Debug, thiserror::Error)]
enum SendError {
    #[error("no controller daemon is running in namespace {0:?}")]
    NoDaemon(String),
    #[error("the controller daemon of namespace {0:?} is not serving")]
    DaemonNotServing(String),
    #[error("no plant is running in namespace {namespace:?} (no {service} service)")]
    NoPlant { namespace: String, service: String },
    #[error("no plant is serving in namespace {0:?}")]
    PlantNotServing(String),
    #[error(transparent)]
    Open(#[from] ipc_types::IpcError),
    #[error("cannot create client: {0}")]
    Client(String),
    #[error("cannot send: {0}")]
    Send(String),
}

/// Where under `arm/<ns>/` a query asks, and as whom.
#[derive(Debug, PartialEq, Eq)]
enum Asked {
    Stats,
    /// `control`: nobody in particular (read-only requests only).
    Control,
    /// `control/op/NAME`: zenoh's access control let only NAME's session in.
    Operator(String),
    Other(String),
}

fn asked(ns: &Namespace, key: &str) -> Asked {
    let rest = key
        .strip_prefix(&format!("arm/{}/", ns.as_str()))
        .unwrap_or(key);
    match rest {
        wire::topic::STATS => Asked::Stats,
        wire::topic::CONTROL => Asked::Control,
        _ => match rest.strip_prefix(&format!("{}/", acl::OP_TOPIC)) {
            Some(name) if !name.contains('/') => Asked::Operator(name.to_string()),
            _ => Asked::Other(rest.to_string()),
        },
    }
}

impl Gateway {
    fn handle(&mut self, q: &zenoh::query::Query) {
        let op = match asked(&self.ns, q.key_expr().as_str()) {
            Asked::Stats => return self.answer_stats(q),
            Asked::Control => None,
            Asked::Operator(name) => Some(name),
            Asked::Other(what) => {
                let _ = q
                    .reply_err(format!("nothing to query at {}", esc(&what)))
                    .wait();
                return;
            }
        };
        let who = match &op {
            Some(n) => format!("operator {}", esc(n)),
            None => "an unnamed session".to_string(),
        };
        let rate = if op.is_some() {
            RATE_PER_S
        } else {
            ANON_RATE_PER_S
        };
        let bucket = self.buckets.entry(op.clone()).or_insert(Bucket {
            tokens: rate,
            at: Instant::now(),
        });
        if !bucket.take(rate) {
            log(&format!(
                "REFUSED a request from {who}: over {rate} requests per second"
            ));
            return reply(
                q,
                &refusal(&format!(
                    "too many requests: at most {rate} per second from {who}"
                )),
            );
        }
        let req = match self.parse(q, &who) {
            Ok(r) => r,
            Err(r) => return reply(q, &r),
        };
        let what = describe(&req);
        let who = format!("{who} (claims zid {})", esc(&req.zid));
        if let Err(why) = self.admit(&req, op.as_deref()) {
            log(&format!("REFUSED {what} from {who}: {why}"));
            return reply(q, &refusal(&why.to_string()));
        }
        let local = match req.to_local() {
            Ok(l) => l,
            Err(e) => {
                log(&format!("REFUSED {what} from {who}: {e}"));
                return reply(q, &refusal(&e.to_string()));
            }
        };
        let flight = match self.send(local) {
            Ok(f) => f,
            Err(reason) => {
                log(&format!("NO ANSWER for {what} from {who}: {reason}"));
                let reason = reason.to_string();
                return reply(q, &Reply::NoAnswer { reason });
            }
        };
        log(&format!("FORWARDED {what} from {who}"));
        self.jobs.push(Job {
            query: q.clone(),
            what,
            who,
            deadline: Instant::now() + self.opts.request_timeout,
            flight,
        });
    }

    fn answer_stats(&self, q: &zenoh::query::Query) {
        match &self.latest_stats {
            Some(s) => {
                let _ = q.reply(q.key_expr().clone(), s.clone()).wait();
            }
            None => reply(
                q,
                &Reply::NoAnswer {
                    reason: format!(
                        "no stats from namespace {:?} yet (is the daemon running?)",
                        self.ns.as_str()
                    ),
                },
            ),
        }
    }

    /// The request, if its body is small enough and parses.
    fn parse(&self, q: &zenoh::query::Query, who: &str) -> Result<Request, Reply> {
        let Some(body) = q.payload() else {
            return Err(refusal("the request has no payload"));
        };
        if body.len() > MAX_REQUEST_BODY {
            log(&format!(
                "REFUSED a request of {} bytes from {who}: over the {MAX_REQUEST_BODY}-byte limit (not parsed)",
                body.len()
            ));
            return Err(refusal(&format!(
                "the request is {} bytes, over the gateway's limit of {MAX_REQUEST_BODY} bytes",
                body.len()
            )));
        }
        serde_json::from_slice(&body.to_bytes()).map_err(|e| {
            log(&format!("REFUSED an unreadable request from {who} ({e})"));
            refusal(&format!("the request is not JSON the gateway reads: {e}"))
        })
    }

    /// Whether this gateway forwards this request from this sender.
    fn admit(&self, req: &Request, op: Option<&str>) -> Result<(), Refused> {
        if !req.on_allow_list() {
            return Err(Refused::NotForwarded(esc(&req.kind)));
        }
        if !req.changes_the_system() {
            return Ok(());
        }
        if !self.opts.allow_control {
            return Err(Refused::ReadOnly);
        }
        match op {
            None => Err(Refused::NoOperator {
                key: acl::op_key(self.ns.as_str(), "<name>"),
            }),
            // zenoh's access control already kept everyone else off this key
            Some(n) if !self.operators.contains(n) => Err(Refused::NotAnOperator(esc(n))),
            Some(_) => Ok(()),
        }
    }

    fn send(&mut self, local: Local) -> Result<InFlight, SendError> {
        match local {
            Local::Control(r) => {
                let Some(a) = &self.attached else {
                    return Err(SendError::NoDaemon(self.ns.as_str().to_string()));
                };
                let sent = a.control.send_copy(r);
                if let Some(w) = &a.wake {
                    let _ = w.notifier.notify();
                }
                match sent {
                    Ok(p) if p.number_of_server_connections() > 0 => Ok(InFlight::Control(p)),
                    Ok(_) => Err(SendError::DaemonNotServing(self.ns.as_str().to_string())),
                    Err(e) => Err(SendError::Send(format!("{e:?}"))),
                }
            }
            Local::Plant(r) => self.plant_send(r).map(InFlight::Plant),
        }
    }

    fn plant_send(
        &mut self,
        r: PlantRequest,
    ) -> Result<Pending<PlantRequest, PlantReply>, SendError> {
        use iceoryx2::prelude::PortFactory as _;
        let ns = &self.ns;
        if self
            .plant
            .as_ref()
            .is_some_and(|p| p.svc.dynamic_config().number_of_servers() == 0)
        {
            self.plant = None;
        }
        if self.plant.is_none() {
            let name = ns.service(ipc_types::topic::PLANT_CONTROL);
            // only a plant creates its service: opening it here would keep a
            // stopped plant's service alive
            if !ipc_types::services_left(ns).contains(&name) {
                return Err(SendError::NoPlant {
                    namespace: ns.as_str().to_string(),
                    service: name,
                });
            }
            let svc = ipc_types::plant_control_service(&self.node, ns)?;
            let client = svc
                .client_builder()
                .create()
                .map_err(|e| SendError::Client(format!("{e:?}")))?;
            self.plant = Some(PlantPort { svc, client });
        }
        let p = self.plant.as_ref().expect("opened above");
        let pending = p
            .client
            .send_copy(r)
            .map_err(|e| SendError::Send(format!("{e:?}")))?;
        if pending.number_of_server_connections() == 0 {
            self.plant = None;
            return Err(SendError::PlantNotServing(ns.as_str().to_string()));
        }
        Ok(pending)
    }
}

fn poll_jobs(jobs: &mut Vec<Job>) {
    let mut i = 0;
    while i < jobs.len() {
        let got = match &jobs[i].flight {
            InFlight::Control(p) => match p.receive() {
                Ok(Some(r)) => Some(answer(r.ok == 1, r.tick, r.text().map(str::to_string))),
                Ok(None) => None,
                Err(e) => Some(Reply::NoAnswer {
                    reason: format!("receiving the reply failed: {e:?}"),
                }),
            },
            InFlight::Plant(p) => match p.receive() {
                Ok(Some(r)) => Some(answer(r.ok == 1, r.tick, r.text().map(str::to_string))),
                Ok(None) => None,
                Err(e) => Some(Reply::NoAnswer {
                    reason: format!("receiving the reply failed: {e:?}"),
                }),
            },
        };
        let got = got.or_else(|| {
            (Instant::now() >= jobs[i].deadline).then(|| Reply::NoAnswer {
                reason: "no reply on the controller host within the gateway's timeout".into(),
            })
        });
        match got {
            Some(r) => {
                let j = jobs.swap_remove(i);
                let verdict = match &r {
                    Reply::Answer { ok: true, .. } => "ACCEPTED".to_string(),
                    Reply::Answer {
                        ok: false, text, ..
                    } => format!("REFUSED by the system ({})", esc(text)),
                    Reply::NoAnswer { reason } => format!("NO ANSWER ({reason})"),
                };
                log(&format!("{verdict} {} from {}", j.what, j.who));
                reply(&j.query, &r);
            }
            None => i += 1,
        }
    }
}

fn answer(ok: bool, tick: u64, text: Result<String, ipc_types::TextError>) -> Reply {
    Reply::Answer {
        ok,
        tick,
        text: text.unwrap_or_else(|e| format!("(unreadable reply text: {e})")),
    }
}

fn refusal(why: &str) -> Reply {
    Reply::Answer {
        ok: false,
        tick: 0,
        text: format!("rejected: {why}"),
    }
}

/// `swap "ct-nominal" ["kp=1"]` for the log: what was asked (escaped),
/// never a secret.
fn describe(r: &Request) -> String {
    let svc = match r.service {
        wire::Service::Control => "",
        wire::Service::Plant => "plant ",
    };
    let mut s = format!("{svc}{}", esc(&r.kind));
    if !r.law.is_empty() {
        s.push(' ');
        s.push_str(&esc(&r.law));
    }
    if !r.text.is_empty() {
        s.push_str(&format!(" [{}]", esc(&r.text)));
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_peer_s_text_cannot_forge_a_log_line() {
        let e = esc("swap\ngateway [0.000] ACCEPTED swap pd from operator alice");
        assert!(!e.contains('\n'), "{e}");
        assert!(e.starts_with('"'), "{e}");
        assert!(esc(&"x".repeat(1000)).len() < 220);
        assert_eq!(esc("\u{1b}[2J"), "\"\\u{1b}[2J\"");
    }

    #[test]
    fn only_the_operator_key_names_an_operator() {
        let ns = Namespace::new("lab").unwrap();
        assert_eq!(asked(&ns, "arm/lab/control"), Asked::Control);
        assert_eq!(asked(&ns, "arm/lab/stats"), Asked::Stats);
        assert_eq!(
            asked(&ns, "arm/lab/control/op/alice"),
            Asked::Operator("alice".into())
        );
        assert!(matches!(
            asked(&ns, "arm/lab/control/op/alice/x"),
            Asked::Other(_)
        ));
        assert!(matches!(asked(&ns, "arm/lab/telemetry"), Asked::Other(_)));
    }

    #[test]
    fn a_bucket_admits_its_rate_and_then_refuses() {
        let mut b = Bucket {
            tokens: 5.0,
            at: Instant::now(),
        };
        let admitted = (0..50).filter(|_| b.take(5.0)).count();
        assert!((5..=6).contains(&admitted), "{admitted}");
    }
}
