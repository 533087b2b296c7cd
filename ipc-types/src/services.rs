use core::fmt;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::{
    ControlReply, ControlRequest, JointState, LoopStats, LoopTelemetry, Setpoint, TorqueCommand,
};

/// Publisher/subscriber/notifier/listener of the inter-process (`ipc`) flavour.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;
pub type Notif = Notifier<ipc::Service>;
pub type Listen = Listener<ipc::Service>;
pub type IpcNode = Node<ipc::Service>;

/// Most setpoints a subscriber can hold: the trajectory's lead must stay below.
pub const SETPOINT_BUFFER: usize = 256;
/// Telemetry a recording subscriber can hold between two drains.
pub const TELEMETRY_BUFFER: usize = 4096;

/// Why a process could not join its peers.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IpcError {
    /// The namespace is not usable in a service name.
    BadNamespace {
        namespace: String,
        reason: &'static str,
    },
    /// A peer created the service with a different message layout (another
    /// `ipc-types` version): refuse rather than misread its bytes.
    IncompatibleLayout { service: String, ours: String },
    /// Another live process already holds this role in the namespace (a
    /// second plant, trajectory generator or controller).
    AlreadyRunning {
        role: String,
        namespace: String,
        pids: Vec<u32>,
    },
    /// Anything else iceoryx2 refused, with its own error text.
    Iceoryx {
        what: String,
        service: String,
        detail: String,
    },
}

impl fmt::Display for IpcError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::BadNamespace { namespace, reason } => write!(f, "namespace {namespace:?}: {reason}"),
            Self::IncompatibleLayout { service, ours } => write!(
                f,
                "service {service:?} exists with an incompatible message layout (we use {ours}, ipc-types layout v{}); \
                 a peer was built from another ipc-types version: rebuild all processes from one tree",
                crate::LAYOUT_VERSION
            ),
            Self::AlreadyRunning { role, namespace, pids } => {
                let who = if pids.is_empty() {
                    "another process".to_string()
                } else {
                    let p: Vec<String> = pids.iter().map(|p| p.to_string()).collect();
                    format!("the live process with pid {}", p.join(", "))
                };
                write!(
                    f,
                    "another {role} already runs in namespace {namespace:?} ({who}); one {role} per namespace: refusing to start"
                )
            }
            Self::Iceoryx { what, service, detail } => write!(f, "{what} {service:?}: {detail}"),
        }
    }
}
impl std::error::Error for IpcError {}

/// The iceoryx2 configuration every process of ours uses. Passing it explicitly
/// keeps iceoryx2 from searching for config files (and warning when none is found).
pub fn iox_config() -> Config {
    Config::default()
}

/// A validated service-name prefix: several systems and parallel tests each get
/// their own and never see each other's services.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Namespace(String);

impl Namespace {
    pub fn new(s: &str) -> Result<Self, IpcError> {
        let bad = |reason| {
            Err(IpcError::BadNamespace {
                namespace: s.to_string(),
                reason,
            })
        };
        if s.is_empty() || s.len() > 64 {
            return bad("must be 1 to 64 characters");
        }
        if !s
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'))
        {
            return bad("only ASCII letters, digits, '-', '_' and '.' are allowed");
        }
        Ok(Self(s.to_string()))
    }
    pub fn as_str(&self) -> &str {
        &self.0
    }
    /// `<namespace>/<topic>`.
    pub fn service(&self, topic: &str) -> String {
        format!("arm/{}/{}", self.0, topic)
    }
}

impl fmt::Display for Namespace {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

/// Topics of the system, each with its settings.
pub mod topic {
    pub const JOINT_STATE: &str = "joint_state";
    pub const SETPOINT: &str = "setpoint";
    pub const TORQUE: &str = "torque";
    pub const TELEMETRY: &str = "telemetry";
    pub const CONTROL: &str = "control";
    pub const STATS: &str = "stats";
}

/// Every service name of a namespace (for cleanup checks and `armctl`).
pub fn all_services(ns: &Namespace) -> Vec<(String, MessagingPattern)> {
    use topic::*;
    let mut v: Vec<(String, MessagingPattern)> = [JOINT_STATE, SETPOINT, TORQUE, TELEMETRY, STATS]
        .iter()
        .map(|t| (ns.service(t), MessagingPattern::PublishSubscribe))
        .collect();
    for t in [JOINT_STATE, SETPOINT, TORQUE] {
        v.push((ns.service(&format!("{t}/ev")), MessagingPattern::Event));
    }
    v.push((ns.service(CONTROL), MessagingPattern::RequestResponse));
    for role in [ROLE_PLANT, ROLE_TRAJECTORY] {
        v.push((
            instance_service_name(ns, role),
            MessagingPattern::RequestResponse,
        ));
    }
    v
}

/// Roles of which a namespace has exactly one live process.
pub const ROLE_PLANT: &str = "plant-sim";
pub const ROLE_TRAJECTORY: &str = "trajectory-gen";

fn instance_service_name(ns: &Namespace, role: &str) -> String {
    ns.service(&format!("instance/{role}"))
}

/// Proof that this process is the one `role` of its namespace; the claim ends
/// when it is dropped (or the process dies: iceoryx2's dead-node cleanup,
/// which runs when the next claimant opens the service, removes the server).
pub struct InstanceClaim {
    _svc: iceoryx2::service::port_factory::request_response::PortFactory<
        ipc::Service,
        u64,
        (),
        u64,
        (),
    >,
    _server: iceoryx2::port::server::Server<ipc::Service, u64, (), u64, ()>,
}

/// Claims the single `role` of namespace `ns`, the way the controller daemon
/// owns its namespace: a request-response service that admits one server.
/// When a live process already holds it, the error names the namespace and
/// that process's pid.
pub fn claim_single_instance(
    node: &IpcNode,
    ns: &Namespace,
    role: &str,
) -> Result<InstanceClaim, IpcError> {
    let name = instance_service_name(ns, role);
    let svc = node
        .service_builder(&service_name(&name)?)
        .request_response::<u64, u64>()
        .max_servers(1)
        .max_clients(1)
        .max_nodes(64)
        .open_or_create()
        .map_err(|e| err("open service", &name, e))?;
    match svc.server_builder().create() {
        Ok(server) => Ok(InstanceClaim {
            _svc: svc,
            _server: server,
        }),
        Err(e) if format!("{e:?}").contains("ExceedsMaxSupportedServers") => {
            Err(IpcError::AlreadyRunning {
                role: role.to_string(),
                namespace: ns.as_str().to_string(),
                pids: live_pids_of(&svc, node),
            })
        }
        Err(e) => Err(err("create server on", &name, e)),
    }
}

/// Pids of the live nodes attached to a service, other than `ours`.
fn live_pids_of(svc: &impl PortFactory<Service = ipc::Service>, ours: &IpcNode) -> Vec<u32> {
    use iceoryx2::node::NodeView;
    let mut pids = Vec::new();
    let _ = svc.nodes(|state| {
        if let NodeState::Alive(v) = &state {
            if v.id() != ours.id() {
                if let Some(d) = v.details() {
                    pids.push(d.process_id().value() as u32);
                }
            }
        }
        CallbackProgression::Continue
    });
    pids.sort_unstable();
    pids.dedup();
    pids
}

/// Node with our config and our own signal handling (the processes install a
/// handler themselves, so iceoryx2's lazy one never races it).
pub fn create_node(name: &str) -> Result<IpcNode, IpcError> {
    let node_name = NodeName::new(name).map_err(|e| err("node name", name, e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&iox_config())
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| err("create node", name, e))
}

fn err(what: &str, service: &str, e: impl fmt::Debug) -> IpcError {
    IpcError::Iceoryx {
        what: what.to_string(),
        service: service.to_string(),
        detail: format!("{e:?}"),
    }
}

fn service_name(name: &str) -> Result<ServiceName, IpcError> {
    ServiceName::new(name).map_err(|e| err("service name", name, e))
}

// Every message that goes through these builders must be valid for any bit
// pattern (`T: AnyBitPattern`, see `crate::bits`): a new message type that is
// not checked by `any_bit_pattern!` cannot be published or subscribed to.

/// Settings of a latest-value or buffered pub-sub service.
struct Qos {
    buffer: usize,
    history: usize,
    max_publishers: usize,
    max_subscribers: usize,
}

fn pubsub<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(
    node: &IpcNode,
    name: &str,
    qos: Qos,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    IpcError,
> {
    node.service_builder(&service_name(name)?)
        .publish_subscribe::<T>()
        .subscriber_max_buffer_size(qos.buffer)
        .history_size(qos.history)
        .enable_safe_overflow(true)
        .max_publishers(qos.max_publishers)
        .max_subscribers(qos.max_subscribers)
        .max_nodes(64)
        .open_or_create()
        .map_err(|e| {
            let detail = format!("{e:?}");
            if detail.contains("IncompatibleTypes") {
                IpcError::IncompatibleLayout {
                    service: name.to_string(),
                    ours: format!(
                        "{} ({} bytes)",
                        core::any::type_name::<T>(),
                        core::mem::size_of::<T>()
                    ),
                }
            } else {
                IpcError::Iceoryx {
                    what: "open service".into(),
                    service: name.to_string(),
                    detail,
                }
            }
        })
}

fn event(
    node: &IpcNode,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&service_name(name)?)
        .event()
        .max_notifiers(16)
        .max_listeners(16)
        .max_nodes(64)
        .open_or_create()
        .map_err(|e| err("open event service", name, e))
}

type StateFactory =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, JointState, ()>;

/// Joint states: latest value only (buffer 1, safe overflow), so a slow reader
/// never blocks the plant; two publishers so a restarted plant can overlap its
/// dead predecessor until that one is cleaned up.
pub fn state_service(node: &IpcNode, ns: &Namespace) -> Result<StateFactory, IpcError> {
    pubsub::<JointState>(
        node,
        &ns.service(topic::JOINT_STATE),
        Qos {
            buffer: 1,
            history: 1,
            max_publishers: 2,
            max_subscribers: 16,
        },
    )
}

/// Setpoints: buffered, because the generator publishes ahead of need.
pub fn setpoint_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, Setpoint, ()>,
    IpcError,
> {
    pubsub::<Setpoint>(
        node,
        &ns.service(topic::SETPOINT),
        Qos {
            buffer: SETPOINT_BUFFER,
            history: SETPOINT_BUFFER,
            max_publishers: 2,
            max_subscribers: 8,
        },
    )
}

/// Most torque commands a recording subscriber (a test, a logger) may queue;
/// the plant subscribes with a buffer of 1 and sees only the newest.
pub const TORQUE_RECORD_BUFFER: usize = 1024;

/// Torques: latest value only for the plant (buffer 1, safe overflow).
pub fn torque_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        TorqueCommand,
        (),
    >,
    IpcError,
> {
    pubsub::<TorqueCommand>(
        node,
        &ns.service(topic::TORQUE),
        Qos {
            buffer: TORQUE_RECORD_BUFFER,
            history: 1,
            max_publishers: 2,
            max_subscribers: 8,
        },
    )
}

/// Per-tick telemetry: a recorder may buffer up to [`TELEMETRY_BUFFER`]; a monitor
/// asks for a buffer of 1 and sees the newest.
pub fn telemetry_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<
        ipc::Service,
        LoopTelemetry,
        (),
    >,
    IpcError,
> {
    pubsub::<LoopTelemetry>(
        node,
        &ns.service(topic::TELEMETRY),
        Qos {
            buffer: TELEMETRY_BUFFER,
            history: 1,
            max_publishers: 1,
            max_subscribers: 4,
        },
    )
}

/// Endpoints of one event service ("new data on topic X").
pub struct Wake {
    pub notifier: Notif,
    pub listener: Option<Listen>,
}

/// The event paired with a data topic: publishers notify after sending, and a
/// process that waits for the topic blocks on the listener instead of polling.
pub fn topic_event(
    node: &IpcNode,
    ns: &Namespace,
    topic: &str,
    listen: bool,
) -> Result<Wake, IpcError> {
    let name = ns.service(&format!("{topic}/ev"));
    let svc = event(node, &name)?;
    let notifier = svc
        .notifier_builder()
        .create()
        .map_err(|e| err("create notifier", &name, e))?;
    let listener = if listen {
        Some(
            svc.listener_builder()
                .create()
                .map_err(|e| err("create listener", &name, e))?,
        )
    } else {
        None
    };
    Ok(Wake { notifier, listener })
}

/// Creates a publisher, naming the service on failure.
pub fn publisher<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(
    f: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    name: &str,
) -> Result<Pub<T>, IpcError> {
    f.publisher_builder()
        .create()
        .map_err(|e| err("create publisher on", name, e))
}

/// Creates a subscriber with the given queue length.
pub fn subscriber<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(
    f: &iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
    name: &str,
    buffer: usize,
) -> Result<Sub<T>, IpcError> {
    f.subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| err("create subscriber on", name, e))
}

/// Sends one value by copy into a loaned sample (no allocation).
#[inline]
pub fn send<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(p: &Pub<T>, value: T) -> bool {
    match p.loan_uninit() {
        Ok(s) => s.write_payload(value).send().is_ok(),
        Err(_) => false,
    }
}

/// True if any service of this namespace still exists (used by shutdown checks).
pub fn services_left(ns: &Namespace) -> Vec<String> {
    let cfg = iox_config();
    all_services(ns)
        .into_iter()
        .filter(|(name, pat)| {
            ServiceName::new(name)
                .ok()
                .and_then(|n| ipc::Service::does_exist(&n, &cfg, *pat).ok())
                .unwrap_or(false)
        })
        .map(|(n, _)| n)
        .collect()
}

/// Removes the resources of every dead node of our iceoryx2 domain (a process
/// that was killed before it could clean up). Returns (removed, failed).
pub fn cleanup_dead_nodes() -> (usize, usize) {
    let cfg = iox_config();
    let mut dead = Vec::new();
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Dead(view) = state {
            dead.push(view);
        }
        CallbackProgression::Continue
    });
    let mut removed = 0;
    let mut failed = 0;
    for view in dead {
        match view.try_remove_stale_resources() {
            Ok(()) => removed += 1,
            Err(_) => failed += 1,
        }
    }
    (removed, failed)
}

/// Alive nodes of ours, as (name, pid): for "is anything left running" checks.
pub fn alive_nodes() -> Vec<(String, u32)> {
    use iceoryx2::node::NodeView;
    let cfg = iox_config();
    let mut v = Vec::new();
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Alive(view) = &state {
            if let Some(d) = view.details() {
                v.push((d.name().to_string(), d.process_id().value() as u32));
            }
        }
        CallbackProgression::Continue
    });
    v
}

pub type ControlService = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    ControlRequest,
    (),
    ControlReply,
    (),
>;

/// The daemon's control service (request-response): exactly one server (the
/// daemon; a second daemon in the namespace cannot become one and refuses to
/// start), a few operator clients.
pub fn control_service(node: &IpcNode, ns: &Namespace) -> Result<ControlService, IpcError> {
    let name = ns.service(topic::CONTROL);
    node.service_builder(&service_name(&name)?)
        .request_response::<ControlRequest, ControlReply>()
        // One server: the single active commander of a namespace.
        .max_servers(1)
        .max_clients(16)
        .max_nodes(64)
        .max_active_requests_per_client(4)
        .open_or_create()
        .map_err(|e| {
            let detail = format!("{e:?}");
            if detail.contains("Incompatible") {
                IpcError::IncompatibleLayout {
                    service: name.clone(),
                    ours: format!(
                        "ControlRequest/ControlReply ({}/{} bytes)",
                        core::mem::size_of::<ControlRequest>(),
                        core::mem::size_of::<ControlReply>()
                    ),
                }
            } else {
                IpcError::Iceoryx {
                    what: "open service".into(),
                    service: name.clone(),
                    detail,
                }
            }
        })
}

/// CLOCK_MONOTONIC now, ns (the clock every process shares).
fn mono_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

impl Wake {
    /// Blocks until this event is notified or until `deadline_ns`
    /// (CLOCK_MONOTONIC), whichever is first, then consumes the notifications.
    /// Returns true if notified.
    ///
    /// `Listener::timed_wait` is not used for this: it sets `SO_RCVTIMEO` on every
    /// call (two extra syscalls) and its timeout overshoots by hundreds of µs on
    /// this kernel, which let a realtime plant slip a third of a period behind
    /// its deadlines. `ppoll` on the listener's descriptor has ns resolution.
    pub fn wait_until(&self, deadline_ns: u64) -> bool {
        use iceoryx2::prelude::FileDescriptorBased;
        let Some(l) = &self.listener else {
            return false;
        };
        // SAFETY: the descriptor belongs to the listener, which outlives this call.
        let fd = unsafe { l.file_descriptor().native_handle() };
        let mut pfd = libc::pollfd {
            fd,
            events: libc::POLLIN,
            revents: 0,
        };
        let now = mono_ns();
        if deadline_ns > now {
            let left = deadline_ns - now;
            let ts = libc::timespec {
                tv_sec: (left / 1_000_000_000) as libc::time_t,
                tv_nsec: (left % 1_000_000_000) as libc::c_long,
            };
            // SAFETY: one valid pollfd, a valid timeout, no signal mask change.
            unsafe { libc::ppoll(&mut pfd, 1, &ts, core::ptr::null()) };
        }
        let mut notified = false;
        let _ = l.try_wait(|_| notified = true);
        notified
    }
}

/// The daemon's once-per-second rolling summary: latest value only.
pub fn stats_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, LoopStats, ()>,
    IpcError,
> {
    pubsub::<LoopStats>(
        node,
        &ns.service(topic::STATS),
        Qos {
            buffer: 1,
            history: 1,
            max_publishers: 1,
            max_subscribers: 8,
        },
    )
}
