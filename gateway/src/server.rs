//! The gateway: one thread that owns every iceoryx2 port (they are not
//! `Send`), and a zenoh session whose queries it takes from a channel.
//!
//! Nothing here touches the control loop: the daemon sees one more
//! telemetry subscriber, one more stats subscriber, one more control client
//! and one more subscriber of the events its supervisor publishes, exactly
//! what `armctl record` and `armctl monitor` add.

use std::time::{Duration, Instant};

use ipc_types::{
    ControlEvent, ControlReply, ControlRequest, LoopStats, LoopTelemetry, Namespace, PlantReply,
    PlantRequest,
};
use zenoh::Wait as _;

use crate::auth::GatewayAuth;
use crate::wire::{self, Local, Reply, Request};
use crate::{GatewayError, Reach};

/// How the gateway runs (`armctl gateway --help`).
#[derive(Debug, Clone)]
pub struct Options {
    pub namespace: String,
    pub reach: Reach,
    /// Forward swap/set/reset/plant set; refused otherwise.
    pub allow_control: bool,
    pub auth: Option<GatewayAuth>,
    /// Telemetry samples per second forwarded (the newest at each period).
    pub telemetry_hz: f64,
    /// How long a forwarded request may wait for the daemon or the plant.
    pub request_timeout: Duration,
}

impl Options {
    /// Refuses a gateway that would let changes in without authentication.
    pub fn check(&self) -> Result<(), GatewayError> {
        if !(self.telemetry_hz.is_finite()
            && self.telemetry_hz > 0.0
            && self.telemetry_hz <= 1000.0)
        {
            return Err(GatewayError::Usage(format!(
                "--telemetry-hz {}: must be in (0, 1000]",
                self.telemetry_hz
            )));
        }
        if self.allow_control && self.auth.is_none() {
            return Err(GatewayError::Usage(
                "--allow-control needs --auth FILE: a gateway that accepts changes must \
                 authenticate its peers (docs/remote.md, \"Lock it down\")"
                    .into(),
            ));
        }
        if let (Some(a), Reach::Listen(ep)) = (&self.auth, &self.reach) {
            if a.tls.is_some() && !ep.starts_with("tls/") {
                return Err(GatewayError::Usage(format!(
                    "--listen {ep}: the auth file has [tls], so listen on a tls/ endpoint"
                )));
            }
        }
        Ok(())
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

/// Runs until `stop()` is true.
pub fn run(opts: Options, stop: &dyn Fn() -> bool) -> Result<(), GatewayError> {
    opts.check()?;
    let ns = Namespace::new(&opts.namespace)?;
    let zerr = |e: zenoh::Error| GatewayError::Zenoh(e.to_string());
    let config = crate::gateway_config(&opts.reach, opts.auth.as_ref())?;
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
        .declare_queryable(format!("arm/{}/*", ns.as_str()))
        .wait()
        .map_err(zerr)?;
    let links = session
        .info()
        .link_events_listener()
        .history(false)
        .wait()
        .map_err(zerr)?;
    let node = ipc_types::create_node("gateway")?;
    log(&format!(
        "namespace {} on {:?}, {}; {}",
        ns,
        opts.reach,
        if opts.allow_control {
            "control allowed (swap, set, reset, plant set)"
        } else {
            "read-only (status, list, stats, telemetry, plant get)"
        },
        opts.auth
            .as_ref()
            .map_or("no authentication".to_string(), |a| format!(
                "authentication: {}",
                a.describe()
            ))
    ));

    let period = Duration::from_secs_f64(1.0 / opts.telemetry_hz);
    let mut attached: Option<Attached> = None;
    let mut last_attach_try = Instant::now() - Duration::from_secs(10);
    let mut jobs: Vec<Job> = Vec::new();
    let mut next_pub = Instant::now();
    let mut newest: Option<LoopTelemetry> = None;
    let mut last_sent_tick = None;
    let mut latest_stats: Option<String> = None;
    let mut last_stats_tick = None;

    while !stop() {
        // Block on the queries: a request is handled at once; otherwise wake
        // for the next telemetry period (or soon, while replies are pending).
        let wait = if jobs.is_empty() {
            next_pub
                .saturating_duration_since(Instant::now())
                .max(Duration::from_millis(1))
        } else {
            // the daemon answers a status within its woken round (~0.1 ms)
            Duration::from_micros(100)
        };
        let mut got = queries.recv_timeout(wait).ok().flatten();
        while let Some(q) = got.take() {
            handle(
                &q,
                &opts,
                &ns,
                &session,
                attached.as_ref(),
                latest_stats.as_deref(),
                &node,
                &mut jobs,
            );
            got = queries.try_recv().ok().flatten();
        }
        while let Ok(Some(ev)) = links.try_recv() {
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
                l.auth_identifier().unwrap_or("-")
            ));
        }
        poll_jobs(&mut jobs);

        if attached.is_none() && last_attach_try.elapsed() >= Duration::from_secs(1) {
            last_attach_try = Instant::now();
            attached = attach(&node, &ns);
            if attached.is_some() {
                log(&format!("attached to the daemon of namespace {ns}"));
            }
        }
        let Some(a) = &attached else { continue };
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
            latest_stats = Some(json);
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
                "the daemon of namespace {ns} is gone; waiting for another"
            ));
            attached = None;
            latest_stats = None;
        }
    }
    for j in jobs.drain(..) {
        reply(
            &j.query,
            &Reply::NoAnswer {
                reason: "the gateway is stopping".into(),
            },
        );
    }
    drop(attached);
    let _ = queries.undeclare().wait();
    let _ = session.close().wait();
    log("stopped");
    Ok(())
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

/// Who sent a request, from the gateway's own links: the claimed zid is
/// looked up, so a name in the log is one zenoh authenticated, not one the
/// peer wrote. `None` when no link of ours has that zid.
fn identify(session: &zenoh::Session, zid: &str) -> Option<String> {
    let links = session.info().links().wait();
    let mine: Vec<String> = links
        .into_iter()
        .filter(|l| l.zid().to_string() == zid)
        .map(|l| {
            format!(
                "zid={} addr={} cert_cn={}",
                l.zid(),
                l.dst(),
                l.auth_identifier().unwrap_or("-")
            )
        })
        .collect();
    (!mine.is_empty()).then(|| mine.join(", "))
}

#[allow(clippy::too_many_arguments)]
fn handle(
    q: &zenoh::query::Query,
    opts: &Options,
    ns: &Namespace,
    session: &zenoh::Session,
    attached: Option<&Attached>,
    latest_stats: Option<&str>,
    node: &ipc_types::IpcNode,
    jobs: &mut Vec<Job>,
) {
    let topic = q
        .key_expr()
        .as_str()
        .rsplit('/')
        .next()
        .unwrap_or_default()
        .to_string();
    match topic.as_str() {
        wire::topic::STATS => {
            match latest_stats {
                Some(s) => {
                    let _ = q.reply(q.key_expr().clone(), s.to_string()).wait();
                }
                None => reply(
                    q,
                    &Reply::NoAnswer {
                        reason: format!(
                            "no stats from namespace {:?} yet (is the daemon running?)",
                            ns.as_str()
                        ),
                    },
                ),
            }
            return;
        }
        wire::topic::CONTROL => {}
        other => {
            let _ = q.reply_err(format!("nothing to query at {other:?}")).wait();
            return;
        }
    }
    let req: Request = match q.payload().map(|p| serde_json::from_slice(&p.to_bytes())) {
        Some(Ok(r)) => r,
        Some(Err(e)) => {
            log(&format!("REFUSED an unreadable request ({e})"));
            return reply(
                q,
                &refusal(&format!("the request is not JSON the gateway reads: {e}")),
            );
        }
        None => return reply(q, &refusal("the request has no payload")),
    };
    let what = describe(&req);
    let verified = identify(session, &req.zid);
    let who = verified.clone().unwrap_or_else(|| {
        format!(
            "unverified peer (claims zid={:?}, not one of our links)",
            req.zid
        )
    });
    if req.changes_the_system() {
        if !opts.allow_control {
            log(&format!("REFUSED {what} from {who}: read-only gateway"));
            return reply(
                q,
                &refusal("this gateway is read-only: start it with --allow-control (and --auth) to accept changes"),
            );
        }
        if verified.is_none() {
            log(&format!("REFUSED {what} from {who}: sender not identified"));
            return reply(
                q,
                &refusal("the sender is not one of the gateway's authenticated sessions"),
            );
        }
    }
    let local = match req.to_local() {
        Ok(l) => l,
        Err(e) => {
            log(&format!("REFUSED {what} from {who}: {e}"));
            return reply(q, &refusal(&e.to_string()));
        }
    };
    let deadline = Instant::now() + opts.request_timeout;
    let flight = match local {
        Local::Control(r) => {
            let Some(a) = attached else {
                log(&format!("NO DAEMON for {what} from {who}"));
                return reply(
                    q,
                    &Reply::NoAnswer {
                        reason: format!(
                            "no controller daemon is running in namespace {:?}",
                            ns.as_str()
                        ),
                    },
                );
            };
            let sent = a.control.send_copy(r);
            if let Some(w) = &a.wake {
                let _ = w.notifier.notify();
            }
            match sent {
                Ok(p) if p.number_of_server_connections() > 0 => InFlight::Control(p),
                Ok(_) => {
                    return reply(
                        q,
                        &Reply::NoAnswer {
                            reason: format!(
                                "the controller daemon of namespace {:?} is not serving",
                                ns.as_str()
                            ),
                        },
                    )
                }
                Err(e) => {
                    return reply(
                        q,
                        &Reply::NoAnswer {
                            reason: format!("cannot send: {e:?}"),
                        },
                    )
                }
            }
        }
        Local::Plant(r) => match plant_send(node, ns, r) {
            Ok(p) => InFlight::Plant(p),
            Err(reason) => return reply(q, &Reply::NoAnswer { reason }),
        },
    };
    log(&format!("FORWARDED {what} from {who}"));
    jobs.push(Job {
        query: q.clone(),
        what,
        who,
        deadline,
        flight,
    });
}

/// The plant's control service, opened per request (only a plant creates it).
fn plant_send(
    node: &ipc_types::IpcNode,
    ns: &Namespace,
    r: PlantRequest,
) -> Result<Pending<PlantRequest, PlantReply>, String> {
    let name = ns.service(ipc_types::topic::PLANT_CONTROL);
    if !ipc_types::services_left(ns).contains(&name) {
        return Err(format!(
            "no plant is running in namespace {:?} (no {name} service)",
            ns.as_str()
        ));
    }
    let svc = ipc_types::plant_control_service(node, ns).map_err(|e| e.to_string())?;
    let client = svc
        .client_builder()
        .create()
        .map_err(|e| format!("cannot create client: {e:?}"))?;
    let p = client
        .send_copy(r)
        .map_err(|e| format!("cannot send: {e:?}"))?;
    if p.number_of_server_connections() == 0 {
        return Err(format!(
            "no plant is serving in namespace {:?}",
            ns.as_str()
        ));
    }
    Ok(p)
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
                    } => format!("REFUSED by the system ({text})"),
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

/// `swap ct-nominal [kp=1]` for the log: what was asked, never a secret.
fn describe(r: &Request) -> String {
    let svc = match r.service {
        wire::Service::Control => "",
        wire::Service::Plant => "plant ",
    };
    let mut s = format!("{svc}{}", r.kind);
    if !r.law.is_empty() {
        s.push(' ');
        s.push_str(&r.law);
    }
    if !r.text.is_empty() {
        s.push_str(&format!(" [{}]", r.text.replace('\n', " ")));
    }
    s
}
