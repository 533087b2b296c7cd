//! Talking to a running daemon: one control request with a bounded wait, and
//! the subscription to its once-a-second stats.

use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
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

/// True if no live server is left on the control service: dead nodes (a
/// SIGKILLed daemon) are cleaned first, so a dead server does not count.
fn server_gone(svc: &ipc_types::ControlService) -> bool {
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

/// How often a client looks for its reply.
const REPLY_POLL: Duration = Duration::from_micros(200);

/// Sends one request and waits (bounded) for the reply.
pub fn request(t: &Target, req: ControlRequest) -> Result<Answer, NoAnswer> {
    let fail = |m: String| NoAnswer(m);
    if !(t.timeout.is_finite() && t.timeout > 0.0) {
        return Err(fail(format!("--timeout {}: must be > 0", t.timeout)));
    }
    let ns = ipc_types::Namespace::new(&t.namespace).map_err(|e| fail(e.to_string()))?;
    let node = ipc_types::create_node("armctl").map_err(|e| fail(e.to_string()))?;
    let svc = ipc_types::control_service(&node, &ns).map_err(|e| fail(e.to_string()))?;
    let deadline = Instant::now() + Duration::from_secs_f64(t.timeout);
    // Every client slot taken (other operators' requests in flight): wait for
    // one within the timeout, then say the service is busy. That is a refusal
    // (exit 1), not "no daemon answered" (exit 2).
    let client = loop {
        use iceoryx2::service::port_factory::client::ClientCreateError;
        match svc.client_builder().create() {
            Ok(c) => break c,
            Err(ClientCreateError::ExceedsMaxSupportedClients) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(ClientCreateError::ExceedsMaxSupportedClients) => {
                return Ok(Answer {
                    ok: false,
                    text: format!(
                        "the control service of namespace {:?} is busy: every client slot stayed \
                         taken for --timeout {} s; try again",
                        t.namespace, t.timeout
                    ),
                    tick: 0,
                });
            }
            Err(e) => return Err(fail(format!("cannot create client: {e:?}"))),
        }
    };
    // Best effort: without the wake-up the request waits for the
    // supervisor's next round (at most 5 ms).
    let wake = ipc_types::control_wake(&node, &ns, false).ok();
    // A request sent while no server is connected is never delivered: wait for one.
    loop {
        let pending = client
            .send_copy(req)
            .map_err(|e| fail(format!("cannot send: {e:?}")))?;
        if let Some(w) = &wake {
            let _ = w.notifier.notify();
        }
        if pending.number_of_server_connections() > 0 {
            let mut last_check = Instant::now();
            loop {
                match pending.receive() {
                    Ok(Some(reply)) => {
                        return Ok(Answer {
                            ok: reply.ok == 1,
                            text: reply
                                .text()
                                .map(str::to_string)
                                .unwrap_or_else(|e| format!("(unreadable reply text: {e})")),
                            tick: reply.tick,
                        })
                    }
                    Ok(None) => {}
                    Err(e) => return Err(fail(format!("receiving the reply failed: {e:?}"))),
                }
                // A daemon killed while it holds our request never answers, and
                // while we wait our client keeps the control service alive (so
                // `armctl cleanup` reports it left). Notice the death, remove its
                // resources, and go.
                if last_check.elapsed() >= Duration::from_millis(100) {
                    last_check = Instant::now();
                    if server_gone(&svc) {
                        return Err(fail(format!(
                            "the controller daemon of namespace {:?} went away before answering (killed?); its resources were removed",
                            t.namespace
                        )));
                    }
                }
                if Instant::now() >= deadline {
                    return Err(fail(format!(
                        "no reply from the controller daemon of namespace {:?} within {} s",
                        t.namespace, t.timeout
                    )));
                }
                // A status is answered within the woken round; swaps and
                // sets at the loop's next tick (1 ms at 1 kHz).
                std::thread::sleep(REPLY_POLL);
            }
        }
        if Instant::now() >= deadline {
            return Err(fail(format!(
                "no controller daemon is running in namespace {:?} (waited {} s)",
                t.namespace, t.timeout
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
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

/// True if no live server is left on the plant control service (dead nodes
/// cleaned first, as for the daemon's).
fn plant_gone(svc: &ipc_types::PlantControlService) -> bool {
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

/// Sends one request to the plant's control service and waits (bounded) for
/// the reply; the plant looks at its service every few ms.
pub fn plant_request(t: &Target, req: ipc_types::PlantRequest) -> Result<Answer, NoAnswer> {
    use iceoryx2::service::port_factory::client::ClientCreateError;
    let fail = |m: String| NoAnswer(m);
    if !(t.timeout.is_finite() && t.timeout > 0.0) {
        return Err(fail(format!("--timeout {}: must be > 0", t.timeout)));
    }
    let ns = ipc_types::Namespace::new(&t.namespace).map_err(|e| fail(e.to_string()))?;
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
    let client = loop {
        match svc.client_builder().create() {
            Ok(c) => break c,
            Err(ClientCreateError::ExceedsMaxSupportedClients) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(10));
            }
            Err(ClientCreateError::ExceedsMaxSupportedClients) => {
                return Ok(Answer {
                    ok: false,
                    text: format!(
                        "the plant control service of namespace {:?} is busy: every client slot stayed \
                         taken for --timeout {} s; try again",
                        t.namespace, t.timeout
                    ),
                    tick: 0,
                });
            }
            Err(e) => return Err(fail(format!("cannot create client: {e:?}"))),
        }
    };
    loop {
        let pending = client
            .send_copy(req)
            .map_err(|e| fail(format!("cannot send: {e:?}")))?;
        if pending.number_of_server_connections() > 0 {
            let mut last_check = Instant::now();
            loop {
                match pending.receive() {
                    Ok(Some(reply)) => {
                        return Ok(Answer {
                            ok: reply.ok == 1,
                            text: reply
                                .text()
                                .map(str::to_string)
                                .unwrap_or_else(|e| format!("(unreadable reply text: {e})")),
                            tick: reply.tick,
                        })
                    }
                    Ok(None) => {}
                    Err(e) => return Err(fail(format!("receiving the reply failed: {e:?}"))),
                }
                if last_check.elapsed() >= Duration::from_millis(100) {
                    last_check = Instant::now();
                    if plant_gone(&svc) {
                        return Err(fail(format!(
                            "the plant of namespace {:?} went away before answering (killed or run ended)",
                            t.namespace
                        )));
                    }
                }
                if Instant::now() >= deadline {
                    return Err(fail(format!(
                        "no reply from the plant of namespace {:?} within {} s",
                        t.namespace, t.timeout
                    )));
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        if Instant::now() >= deadline {
            return Err(fail(format!(
                "no plant is serving in namespace {:?} (waited {} s)",
                t.namespace, t.timeout
            )));
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}
