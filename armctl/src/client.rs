//! Talking to a running daemon: one control request with a bounded wait, and
//! the subscription to its once-a-second stats.

use std::fmt::Debug;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use iceoryx2::prelude::{ipc, ZeroCopySend};
use ipc_types::ControlRequest;

/// Which daemon, and how long to wait for it.
#[derive(Debug, clap::Args)]
pub struct Target {
    /// Namespace of the system to talk to.
    #[arg(long, default_value = "default", value_name = "NS")]
    pub namespace: String,
    /// Give up when the daemon has not answered within this many seconds.
    #[arg(long, default_value_t = 2.0, value_name = "S")]
    pub timeout: f64,
}

/// No daemon answered (none runs, it died, or it stayed silent): exit code 2.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct NoAnswer(pub String);

/// The daemon's reply (or the local refusal when every client slot is taken).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Answer {
    pub ok: bool,
    pub text: String,
    pub tick: u64,
}

/// A request-response service of ours, as iceoryx2 opens it.
type RrFactory<Q, A> =
    iceoryx2::service::port_factory::request_response::PortFactory<ipc::Service, Q, (), A, ()>;

/// True if no live server is left on the service: dead nodes (a SIGKILLed
/// daemon or plant) are cleaned first, so a dead server does not count.
fn server_gone<Q, A>(svc: &RrFactory<Q, A>) -> bool
where
    Q: Debug + ZeroCopySend,
    A: Debug + ZeroCopySend,
{
    use iceoryx2::prelude::PortFactory;
    let mut dead = false;
    let _ = svc.nodes(|state| {
        if matches!(state, iceoryx2::prelude::NodeState::Dead(_)) {
            dead = true;
        }
        iceoryx2::prelude::CallbackProgression::Continue
    });
    if dead {
        ipc_types::cleanup_dead_nodes();
    }
    svc.dynamic_config().number_of_servers() == 0
}

/// Who answers a service, for the messages: "controller daemon", "plant".
struct Peer<'a> {
    who: &'static str,
    service: &'static str,
    namespace: &'a str,
    /// How often to look for the reply.
    poll: Duration,
}

/// Sends one request and waits (bounded) for its reply, which `read` turns
/// into what the caller wants. `Ok(Err(answer))`: every client slot stayed
/// taken (a refusal, exit 1), not "nobody answered" (exit 2).
fn exchange<Q, A, T>(
    t: &Target,
    peer: &Peer,
    svc: &RrFactory<Q, A>,
    wake: Option<&ipc_types::Wake>,
    req: &Q,
    read: impl Fn(&A) -> T,
) -> Result<Result<T, Answer>, NoAnswer>
where
    Q: Debug + ZeroCopySend + Copy,
    A: Debug + ZeroCopySend,
{
    use iceoryx2::service::port_factory::client::ClientCreateError;
    let fail = |m: String| NoAnswer(m);
    let deadline = Instant::now() + Duration::from_secs_f64(t.timeout);
    let client = loop {
        match svc.client_builder().create() {
            Ok(c) => break c,
            Err(ClientCreateError::ExceedsMaxSupportedClients) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(ClientCreateError::ExceedsMaxSupportedClients) => {
                return Ok(Err(Answer {
                    ok: false,
                    text: format!(
                        "the {} service of namespace {:?} is busy: every client slot stayed \
                         taken for --timeout {} s; try again",
                        peer.service, peer.namespace, t.timeout
                    ),
                    tick: 0,
                }));
            }
            Err(e) => return Err(fail(format!("cannot create client: {e:?}"))),
        }
    };
    // A request sent while no server is connected is never delivered: wait for one.
    loop {
        let pending = client
            .send_copy(*req)
            .map_err(|e| fail(format!("cannot send: {e:?}")))?;
        if let Some(w) = wake {
            let _ = w.notifier.notify();
        }
        if pending.number_of_server_connections() > 0 {
            let mut last_check = Instant::now();
            loop {
                match pending.receive() {
                    Ok(Some(reply)) => return Ok(Ok(read(&reply))),
                    Ok(None) => {}
                    Err(e) => return Err(fail(format!("receiving the reply failed: {e:?}"))),
                }
                // A server killed while it holds our request never answers, and
                // while we wait our client keeps the service alive (so `armctl
                // cleanup` reports it left). Notice the death, remove its
                // resources, and go.
                if last_check.elapsed() >= Duration::from_millis(100) {
                    last_check = Instant::now();
                    if server_gone(svc) {
                        return Err(fail(format!(
                            "the {} of namespace {:?} went away before answering (killed or run ended); its resources were removed",
                            peer.who, peer.namespace
                        )));
                    }
                }
                if Instant::now() >= deadline {
                    return Err(fail(format!(
                        "no reply from the {} of namespace {:?} within {} s",
                        peer.who, peer.namespace, t.timeout
                    )));
                }
                std::thread::sleep(peer.poll);
            }
        }
        if Instant::now() >= deadline {
            return Err(fail(format!(
                "no {} is running in namespace {:?} (waited {} s)",
                peer.who, peer.namespace, t.timeout
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The text of a reply, or why its bytes are refused.
fn reply_text(text: Result<&str, ipc_types::TextError>) -> String {
    text.map(str::to_string)
        .unwrap_or_else(|e| format!("(unreadable reply text: {e})"))
}

/// How often a client looks for the daemon's reply.
const REPLY_POLL: Duration = Duration::from_micros(200);

fn check_timeout(t: &Target) -> Result<ipc_types::Namespace, NoAnswer> {
    if !(t.timeout.is_finite() && t.timeout > 0.0) {
        return Err(NoAnswer(format!("--timeout {}: must be > 0", t.timeout)));
    }
    ipc_types::Namespace::new(&t.namespace).map_err(|e| NoAnswer(e.to_string()))
}

fn daemon<'a>(t: &'a Target, service: &'static str) -> Peer<'a> {
    Peer {
        who: "controller daemon",
        service,
        namespace: &t.namespace,
        // A status is answered within the woken round; swaps and sets at
        // the loop's next tick (1 ms at 1 kHz).
        poll: REPLY_POLL,
    }
}

/// Sends one control request and waits (bounded) for the reply.
pub fn request(t: &Target, req: ControlRequest) -> Result<Answer, NoAnswer> {
    let ns = check_timeout(t)?;
    let fail = |m: String| NoAnswer(m);
    let node = ipc_types::create_node("armctl").map_err(|e| fail(e.to_string()))?;
    let svc = ipc_types::control_service(&node, &ns).map_err(|e| fail(e.to_string()))?;
    // Best effort: without the wake-up the request waits for the
    // supervisor's next round (at most 5 ms).
    let wake = ipc_types::control_wake(&node, &ns, false).ok();
    let got = exchange(t, &daemon(t, "control"), &svc, wake.as_ref(), &req, |r| {
        Answer {
            ok: r.ok == 1,
            text: reply_text(r.text()),
            tick: r.tick,
        }
    })?;
    Ok(got.unwrap_or_else(|busy| busy))
}

/// Sends one request to the daemon's learned-state service; a save's reply
/// carries the state.
pub fn state_request(
    t: &Target,
    req: &ipc_types::StateRequest,
) -> Result<(Answer, Option<Box<ipc_types::LearnedState>>), NoAnswer> {
    let ns = check_timeout(t)?;
    let fail = |m: String| NoAnswer(m);
    let node = ipc_types::create_node("armctl").map_err(|e| fail(e.to_string()))?;
    let svc = ipc_types::learned_state_service(&node, &ns).map_err(|e| fail(e.to_string()))?;
    let wake = ipc_types::control_wake(&node, &ns, false).ok();
    let got = exchange(
        t,
        &daemon(t, "learned_state"),
        &svc,
        wake.as_ref(),
        req,
        |r| {
            let answer = Answer {
                ok: r.ok == 1,
                text: reply_text(r.text()),
                tick: r.tick,
            };
            let state = (r.ok == 1).then(|| Box::new(r.state));
            (answer, state)
        },
    )?;
    Ok(got.unwrap_or_else(|busy| (busy, None)))
}

/// A subscriber to the daemon's rolling stats.
pub struct StatsSub {
    _node: ipc_types::IpcNode,
    sub: ipc_types::Sub<ipc_types::LoopStats>,
    last_tick: Option<u64>,
}

impl StatsSub {
    pub fn new(t: &Target) -> anyhow::Result<Self> {
        let ns = ipc_types::Namespace::new(&t.namespace)?;
        // Only a daemon creates its stats topic: an observer that created it
        // would keep a stopped system's service alive, and wait for nothing.
        let name = ns.service(ipc_types::topic::STATS);
        if !ipc_types::services_left(&ns).contains(&name) {
            bail!(
                "no controller daemon is running in namespace {:?} (no {name} service)",
                t.namespace
            );
        }
        let node = ipc_types::create_node("armctl")?;
        let f = ipc_types::stats_service(&node, &ns)?;
        let sub = ipc_types::subscriber(&f, "stats", 1).context("the stats topic")?;
        Ok(Self {
            _node: node,
            sub,
            last_tick: None,
        })
    }

    /// The next summary newer than the last one seen, waiting at most the
    /// timeout (plus the one-second publishing period); `None` when none came
    /// or Ctrl-C was pressed.
    pub fn next(&mut self, t: &Target) -> Option<ipc_types::LoopStats> {
        let deadline = Instant::now() + Duration::from_secs_f64(t.timeout + 1.0);
        while Instant::now() < deadline {
            if rt_timing::shutdown::requested() {
                return None;
            }
            let mut newest = None;
            while let Ok(Some(s)) = self.sub.receive() {
                newest = Some(*s);
            }
            if let Some(s) = newest {
                if self.last_tick != Some(s.tick) {
                    self.last_tick = Some(s.tick);
                    return Some(s);
                }
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        None
    }
}

/// Sends one request to the plant's control service and waits (bounded) for
/// the reply; the plant looks at its service every few ms.
pub fn plant_request(t: &Target, req: ipc_types::PlantRequest) -> Result<Answer, NoAnswer> {
    let ns = check_timeout(t)?;
    let fail = |m: String| NoAnswer(m);
    // Only a plant creates its control service: an operator that created it
    // would keep a stopped system's service alive and wait for nobody.
    let name = ns.service(ipc_types::topic::PLANT_CONTROL);
    let deadline = Instant::now() + Duration::from_secs_f64(t.timeout);
    // a plant just starting may not have created it yet: wait, bounded
    while !ipc_types::services_left(&ns).contains(&name) {
        if Instant::now() >= deadline {
            return Err(fail(format!(
                "no plant is running in namespace {:?} (no {name} service within {} s)",
                t.namespace, t.timeout
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let node = ipc_types::create_node("armctl").map_err(|e| fail(e.to_string()))?;
    let svc = ipc_types::plant_control_service(&node, &ns).map_err(|e| fail(e.to_string()))?;
    let peer = Peer {
        who: "plant",
        service: "plant control",
        namespace: &t.namespace,
        poll: Duration::from_millis(2),
    };
    let got = exchange(t, &peer, &svc, None, &req, |r| Answer {
        ok: r.ok == 1,
        text: reply_text(r.text()),
        tick: r.tick,
    })?;
    Ok(got.unwrap_or_else(|busy| busy))
}
