use core::fmt;

use iceoryx2::config::Config;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::{EventOpenError, EventOpenOrCreateError};
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use iceoryx2::service::builder::request_response::{
    RequestResponseOpenError, RequestResponseOpenOrCreateError,
};
use iceoryx2::service::port_factory::server::ServerCreateError;

use crate::{
    ControlEvent, ControlReply, ControlRequest, ExternalInput, ExternalOutput, JointState,
    LoopStats, LoopTelemetry, PlantReply, PlantRequest, Setpoint, StateReply, StateRequest,
    TorqueCommand,
};

/// Publisher/subscriber/notifier/listener of the inter-process (`ipc`) flavour.
pub type Pub<T> = Publisher<ipc::Service, T, ()>;
pub type Sub<T> = Subscriber<ipc::Service, T, ()>;
pub type Notif = Notifier<ipc::Service>;
pub type Listen = Listener<ipc::Service>;
pub type IpcNode = Node<ipc::Service>;
/// A publish-subscribe service of `T` (its ports are made from it).
pub type PubSubFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
/// A request-response service of `Req` and `Rep`.
pub type ReqResFactory<Req, Rep> =
    iceoryx2::service::port_factory::request_response::PortFactory<ipc::Service, Req, (), Rep, ()>;

/// Most setpoints a subscriber can hold: the trajectory's lead must stay below.
pub const SETPOINT_BUFFER: usize = 1024;
/// Telemetry a recording subscriber can hold between two drains.
pub const TELEMETRY_BUFFER: usize = 4096;

/// Why a process could not join its peers.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum IpcError {
    /// The namespace is not usable in a service name.
    #[error("namespace {namespace:?}: {reason}")]
    BadNamespace {
        namespace: String,
        reason: &'static str,
    },
    /// A peer created the service with a different message layout (another
    /// `ipc-types` version): refuse rather than misread its bytes.
    #[error(
        "service {service:?} exists with an incompatible message layout (we use {ours}, ipc-types layout v{}); \
         a peer was built from another ipc-types version: rebuild all processes from one tree",
        crate::LAYOUT_VERSION
    )]
    IncompatibleLayout { service: String, ours: String },
    /// The service exists with the right message types but settings that do
    /// not fit ours (iceoryx2's open error, by variant).
    #[error("service {service:?} exists {mismatch}; it was created by another build or tool: stop the processes that use it (or run `armctl cleanup` if they are dead)")]
    Mismatch { service: String, mismatch: Mismatch },
    /// The service is open by as many nodes as it admits.
    #[error("service {service:?} is already opened by as many nodes as it admits: too many processes in this namespace")]
    ServiceFull { service: String },
    /// Another live process already holds this role in the namespace (a
    /// second plant, trajectory generator or controller).
    #[error("another {role} already runs in namespace {namespace:?} ({}); one {role} per namespace: refusing to start", who(pids))]
    AlreadyRunning {
        role: String,
        namespace: String,
        pids: Vec<u32>,
    },
    /// iceoryx2's root for this user is not safe to use.
    #[error(transparent)]
    Root(#[from] crate::root::RootError),
    /// Anything else iceoryx2 refused, with its own error text.
    #[error("{what} {service:?}: {detail}")]
    Iceoryx {
        what: String,
        service: String,
        detail: String,
    },
}

fn who(pids: &[u32]) -> String {
    if pids.is_empty() {
        "another process".to_string()
    } else {
        let p: Vec<String> = pids.iter().map(|p| p.to_string()).collect();
        format!("the live process with pid {}", p.join(", "))
    }
}

/// How an existing service differs from the one we open, other than in its
/// message types: one per family of iceoryx2 0.10 open-error variants.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Mismatch {
    /// `IncompatibleAttributes`: it carries other attributes than we require.
    Attributes,
    /// `IncompatibleMessagingPattern`: the name is taken by another pattern.
    MessagingPattern,
    /// `IncompatibleOverflowBehavior*`, `IncompatibleBehaviorForFireAndForgetRequests`:
    /// it overwrites (or blocks) where we do the opposite.
    OverflowBehavior,
    /// `IncompatibleDeadline`, `IncompatibleNotifier*Event`: an event service
    /// with other notification settings.
    EventSettings,
    /// `DoesNotSupportRequested*`: it was created with a smaller limit than we need.
    TooFew(Limit),
    /// `VersionMismatch`: created by another iceoryx2 version.
    IceoryxVersion,
}

/// A limit fixed by a service's creator (see [`Mismatch::TooFew`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Limit {
    Publishers,
    Subscribers,
    Nodes,
    SubscriberBuffer,
    History,
    SubscriberBorrowedSamples,
    Servers,
    Clients,
    ActiveRequestsPerClient,
    ClientRequestLoans,
    ResponseBuffer,
    BorrowedResponses,
    Notifiers,
    Listeners,
    EventId,
}

impl Limit {
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Publishers => "publishers",
            Self::Subscribers => "subscribers",
            Self::Nodes => "nodes",
            Self::SubscriberBuffer => "subscriber buffer size",
            Self::History => "history size",
            Self::SubscriberBorrowedSamples => "borrowed samples per subscriber",
            Self::Servers => "servers",
            Self::Clients => "clients",
            Self::ActiveRequestsPerClient => "active requests per client",
            Self::ClientRequestLoans => "loaned requests per client",
            Self::ResponseBuffer => "response buffer size",
            Self::BorrowedResponses => "borrowed responses per pending response",
            Self::Notifiers => "notifiers",
            Self::Listeners => "listeners",
            Self::EventId => "largest event id",
        }
    }
}

impl fmt::Display for Mismatch {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Attributes => f.write_str("with other attributes than we require"),
            Self::MessagingPattern => {
                f.write_str("with another messaging pattern than the one we open it with")
            }
            Self::OverflowBehavior => {
                f.write_str("with another overflow behaviour (safe overflow) than ours")
            }
            Self::EventSettings => {
                f.write_str("with other event settings (deadline, notifier events) than ours")
            }
            Self::TooFew(l) => write!(f, "with a smaller limit of {} than we need", l.as_str()),
            Self::IceoryxVersion => f.write_str("created by another iceoryx2 version"),
        }
    }
}

/// What an iceoryx2 open error means for us, by variant (never by its text).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
enum OpenFailure {
    /// The message types differ.
    Layout,
    Mismatch(Mismatch),
    Full,
    /// Anything else: reported with iceoryx2's own text.
    Other,
}

fn classify_pubsub(e: &PublishSubscribeOpenOrCreateError) -> OpenFailure {
    use Limit as L;
    use PublishSubscribeOpenError as E;
    let PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e) = e else {
        return OpenFailure::Other;
    };
    let m = OpenFailure::Mismatch;
    match e {
        E::IncompatibleTypes => OpenFailure::Layout,
        E::IncompatibleAttributes => m(Mismatch::Attributes),
        E::IncompatibleMessagingPattern => m(Mismatch::MessagingPattern),
        E::IncompatibleOverflowBehavior => m(Mismatch::OverflowBehavior),
        E::DoesNotSupportRequestedMinBufferSize => m(Mismatch::TooFew(L::SubscriberBuffer)),
        E::DoesNotSupportRequestedMinHistorySize => m(Mismatch::TooFew(L::History)),
        E::DoesNotSupportRequestedMinSubscriberBorrowedSamples => {
            m(Mismatch::TooFew(L::SubscriberBorrowedSamples))
        }
        E::DoesNotSupportRequestedAmountOfPublishers => m(Mismatch::TooFew(L::Publishers)),
        E::DoesNotSupportRequestedAmountOfSubscribers => m(Mismatch::TooFew(L::Subscribers)),
        E::DoesNotSupportRequestedAmountOfNodes => m(Mismatch::TooFew(L::Nodes)),
        E::VersionMismatch => m(Mismatch::IceoryxVersion),
        E::ExceedsMaxNumberOfNodes => OpenFailure::Full,
        _ => OpenFailure::Other,
    }
}

fn classify_rr(e: &RequestResponseOpenOrCreateError) -> OpenFailure {
    use Limit as L;
    use RequestResponseOpenError as E;
    let RequestResponseOpenOrCreateError::RequestResponseOpenError(e) = e else {
        return OpenFailure::Other;
    };
    let m = OpenFailure::Mismatch;
    match e {
        E::IncompatibleRequestOrResponseType => OpenFailure::Layout,
        E::IncompatibleAttributes => m(Mismatch::Attributes),
        E::IncompatibleMessagingPattern => m(Mismatch::MessagingPattern),
        E::IncompatibleOverflowBehaviorForRequests
        | E::IncompatibleOverflowBehaviorForResponses
        | E::IncompatibleBehaviorForFireAndForgetRequests => m(Mismatch::OverflowBehavior),
        E::DoesNotSupportRequestedAmountOfClientRequestLoans => {
            m(Mismatch::TooFew(L::ClientRequestLoans))
        }
        E::DoesNotSupportRequestedAmountOfActiveRequestsPerClient => {
            m(Mismatch::TooFew(L::ActiveRequestsPerClient))
        }
        E::DoesNotSupportRequestedResponseBufferSize => m(Mismatch::TooFew(L::ResponseBuffer)),
        E::DoesNotSupportRequestedAmountOfServers => m(Mismatch::TooFew(L::Servers)),
        E::DoesNotSupportRequestedAmountOfClients => m(Mismatch::TooFew(L::Clients)),
        E::DoesNotSupportRequestedAmountOfNodes => m(Mismatch::TooFew(L::Nodes)),
        E::DoesNotSupportRequestedAmountOfBorrowedResponsesPerPendingResponse => {
            m(Mismatch::TooFew(L::BorrowedResponses))
        }
        E::VersionMismatch => m(Mismatch::IceoryxVersion),
        E::ExceedsMaxNumberOfNodes => OpenFailure::Full,
        _ => OpenFailure::Other,
    }
}

fn classify_event(e: &EventOpenOrCreateError) -> OpenFailure {
    use EventOpenError as E;
    use Limit as L;
    let EventOpenOrCreateError::EventOpenError(e) = e else {
        return OpenFailure::Other;
    };
    let m = OpenFailure::Mismatch;
    match e {
        E::IncompatibleAttributes => m(Mismatch::Attributes),
        E::IncompatibleMessagingPattern => m(Mismatch::MessagingPattern),
        E::IncompatibleDeadline
        | E::IncompatibleNotifierCreatedEvent
        | E::IncompatibleNotifierDroppedEvent
        | E::IncompatibleNotifierDeadEvent => m(Mismatch::EventSettings),
        E::DoesNotSupportRequestedAmountOfNotifiers => m(Mismatch::TooFew(L::Notifiers)),
        E::DoesNotSupportRequestedAmountOfListeners => m(Mismatch::TooFew(L::Listeners)),
        E::DoesNotSupportRequestedMaxEventId => m(Mismatch::TooFew(L::EventId)),
        E::DoesNotSupportRequestedAmountOfNodes => m(Mismatch::TooFew(L::Nodes)),
        E::VersionMismatch => m(Mismatch::IceoryxVersion),
        E::ExceedsMaxNumberOfNodes => OpenFailure::Full,
        _ => OpenFailure::Other,
    }
}

/// The error of opening service `name`; `ours` describes our message types
/// (only asked for when the layouts differ).
fn open_failed(
    name: &str,
    failure: OpenFailure,
    ours: impl FnOnce() -> String,
    e: impl fmt::Debug,
) -> IpcError {
    let service = name.to_string();
    match failure {
        OpenFailure::Layout => IpcError::IncompatibleLayout {
            service,
            ours: ours(),
        },
        OpenFailure::Mismatch(mismatch) => IpcError::Mismatch { service, mismatch },
        OpenFailure::Full => IpcError::ServiceFull { service },
        OpenFailure::Other => err("open service", name, e),
    }
}

/// The iceoryx2 configuration every process of ours uses. Passing it explicitly
/// keeps iceoryx2 from searching for config files (and warning when none is found).
pub fn iox_config() -> Config {
    let mut c = Config::default();
    // iceoryx2's static files (service and node descriptions) go to tmpfs,
    // next to the shared memory itself, instead of /tmp on disk: iceoryx2
    // fsyncs each one it writes (~80 per lockstep run of the three
    // processes), and on a disk that is most of a short run's start-up.
    // One root and one prefix per user (`crate::root`).
    if let Ok(root) = Path::new(crate::iox_root().as_bytes()) {
        c.global.set_root_path(&root);
    }
    if let Ok(prefix) = FileName::new(crate::iox_prefix().as_bytes()) {
        c.global.prefix = prefix;
    }
    c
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
    /// Control events (`ControlEvent`): the daemon's supervisor and plant-sim.
    pub const EVENTS: &str = "events";
    /// The plant's control service (`armctl plant set`).
    pub const PLANT_CONTROL: &str = "plant_control";
    /// The daemon's learned-state service (`armctl save-state|load-state`).
    pub const LEARNED_STATE: &str = "learned_state";
    /// The external law's input, daemon to law process (`ExternalInput`).
    pub const EXTERNAL_INPUT: &str = "external/input";
    /// The external law's answer, law process to daemon (`ExternalOutput`).
    pub const EXTERNAL_OUTPUT: &str = "external/output";
}

/// Every service name of a namespace (for cleanup checks and `armctl`).
pub fn all_services(ns: &Namespace) -> Vec<(String, MessagingPattern)> {
    use topic::*;
    let mut v: Vec<(String, MessagingPattern)> = [
        JOINT_STATE,
        SETPOINT,
        TORQUE,
        TELEMETRY,
        STATS,
        EVENTS,
        EXTERNAL_INPUT,
        EXTERNAL_OUTPUT,
    ]
    .iter()
    .map(|t| (ns.service(t), MessagingPattern::PublishSubscribe))
    .collect();
    for t in [
        JOINT_STATE,
        SETPOINT,
        TORQUE,
        CONTROL,
        EXTERNAL_INPUT,
        EXTERNAL_OUTPUT,
    ] {
        v.push((ns.service(&format!("{t}/ev")), MessagingPattern::Event));
    }
    v.push((ns.service(CONTROL), MessagingPattern::RequestResponse));
    v.push((ns.service(PLANT_CONTROL), MessagingPattern::RequestResponse));
    v.push((ns.service(LEARNED_STATE), MessagingPattern::RequestResponse));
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
        .map_err(|e| open_failed(&name, classify_rr(&e), || "u64/u64".into(), e))?;
    match svc.server_builder().create() {
        Ok(server) => Ok(InstanceClaim {
            _svc: svc,
            _server: server,
        }),
        Err(ServerCreateError::ExceedsMaxSupportedServers) => Err(IpcError::AlreadyRunning {
            role: role.to_string(),
            namespace: ns.as_str().to_string(),
            pids: live_pids_of(&svc, node),
        }),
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
    crate::ensure_root().map_err(IpcError::Root)?;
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
) -> Result<PubSubFactory<T>, IpcError> {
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
            let ours = || {
                format!(
                    "{} ({} bytes)",
                    core::any::type_name::<T>(),
                    core::mem::size_of::<T>()
                )
            };
            open_failed(name, classify_pubsub(&e), ours, e)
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
        .map_err(|e| match classify_event(&e) {
            OpenFailure::Other => err("open event service", name, e),
            f => open_failed(name, f, String::new, e),
        })
}

type StateFactory = PubSubFactory<JointState>;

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
) -> Result<PubSubFactory<Setpoint>, IpcError> {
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
) -> Result<PubSubFactory<TorqueCommand>, IpcError> {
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
) -> Result<PubSubFactory<LoopTelemetry>, IpcError> {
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

/// The external law's input (daemon to law process): latest value only, so
/// a law process that fell behind answers the newest tick, never a queue of
/// old ones. Two publishers: an `external` being replaced by a new one (a
/// `set`) overlaps it for a tick; two subscribers, so that a second law
/// process can open it and be refused by name at the output instead.
pub fn external_input_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<PubSubFactory<ExternalInput>, IpcError> {
    pubsub::<ExternalInput>(
        node,
        &ns.service(topic::EXTERNAL_INPUT),
        Qos {
            buffer: 1,
            history: 0,
            max_publishers: 2,
            max_subscribers: 2,
        },
    )
}

/// The external law's answers (law process to daemon): one publisher, which
/// is what makes a namespace's law process the only one (a second one cannot
/// create its publisher); a few answers queued, so that a late answer to an
/// old tick never hides the one to the current tick.
pub fn external_output_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<PubSubFactory<ExternalOutput>, IpcError> {
    pubsub::<ExternalOutput>(
        node,
        &ns.service(topic::EXTERNAL_OUTPUT),
        Qos {
            buffer: EXTERNAL_OUTPUT_BUFFER,
            history: 0,
            max_publishers: 1,
            max_subscribers: 2,
        },
    )
}

/// Answers the daemon's subscriber queues on the external law's output.
pub const EXTERNAL_OUTPUT_BUFFER: usize = 4;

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

/// The control service's wake-up: a client notifies it after sending a
/// request, so the daemon's supervisor, which blocks on it between its
/// rounds (at most 5 ms), serves the request at once instead of at its next
/// round. Best effort on the client's side: without it (e.g. every notifier
/// slot taken) the request is still served at the next round.
pub fn control_wake(node: &IpcNode, ns: &Namespace, listen: bool) -> Result<Wake, IpcError> {
    topic_event(node, ns, topic::CONTROL, listen)
}

/// Creates a publisher, naming the service on failure.
pub fn publisher<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(
    f: &PubSubFactory<T>,
    name: &str,
) -> Result<Pub<T>, IpcError> {
    f.publisher_builder()
        .create()
        .map_err(|e| err("create publisher on", name, e))
}

/// Creates a subscriber with the given queue length.
pub fn subscriber<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug>(
    f: &PubSubFactory<T>,
    name: &str,
    buffer: usize,
) -> Result<Sub<T>, IpcError> {
    f.subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| err("create subscriber on", name, e))
}

/// A publisher whose next sample is already loaned.
///
/// In iceoryx2 0.10 a loan takes the publisher's shared-state lock, allocates
/// a chunk from the data segment and the sample's shared state (`Rc::new`);
/// at one message per period all of that runs on cold caches. An `Outbox`
/// loans the next sample right after a send, so the path from a fresh input
/// to the published output only writes the payload and delivers it. Same
/// count of allocations (one per message), none on the critical path.
pub struct Outbox<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug + 'static> {
    // Declared first, so dropped before the publisher it was loaned from.
    held: Option<
        iceoryx2::sample_mut_uninit::SampleMutUninit<ipc::Service, core::mem::MaybeUninit<T>, ()>,
    >,
    publisher: Pub<T>,
}

impl<T: ZeroCopySend + crate::AnyBitPattern + fmt::Debug + 'static> Outbox<T> {
    /// Wraps `publisher` and loans its first sample.
    pub fn new(publisher: Pub<T>) -> Self {
        let mut o = Self {
            held: None,
            publisher,
        };
        o.prepare();
        o
    }

    /// Sends `value` in the prepared sample (or a fresh loan if none is
    /// held). Does not prepare the next one: call [`Outbox::prepare`] once
    /// the output's consumer has been told.
    #[inline]
    pub fn send(&mut self, value: T) -> bool {
        let sample = match self.held.take() {
            Some(s) => s,
            None => match self.publisher.loan_uninit() {
                Ok(s) => s,
                Err(_) => return false,
            },
        };
        sample.write_payload(value).send().is_ok()
    }

    /// Loans the next sample, if none is held (a failed loan is retried on
    /// the next send).
    #[inline]
    pub fn prepare(&mut self) {
        if self.held.is_none() {
            self.held = self.publisher.loan_uninit().ok();
        }
    }

    /// Whether a sample is loaned and waiting.
    pub fn is_prepared(&self) -> bool {
        self.held.is_some()
    }

    /// Connects subscribers that arrived since the last send, and keeps the
    /// publisher's bookkeeping in cache: meant for a busy-wait, so the next
    /// send neither finds it cold nor does a newcomer's connection work.
    /// Does not allocate unless the subscriber list changed.
    #[inline]
    pub fn refresh(&self) {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _ = self.publisher.update_connections();
    }

    pub fn publisher(&self) -> &Pub<T> {
        &self.publisher
    }
}

/// Sends one value by copy into a freshly loaned sample (iceoryx2 0.10
/// allocates the sample's shared state in the loan; see [`Outbox`]).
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
    if crate::ensure_root().is_err() {
        return (0, 0);
    }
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

pub type ControlService = ReqResFactory<ControlRequest, ControlReply>;

/// A request-response service with one server (its owner: a daemon, a
/// plant) and at most `max_clients` operator clients, each with at most
/// `max_active` requests in flight.
fn reqres<Req, Rep>(
    node: &IpcNode,
    name: &str,
    max_clients: usize,
    max_active: usize,
) -> Result<ReqResFactory<Req, Rep>, IpcError>
where
    Req: ZeroCopySend + fmt::Debug + 'static,
    Rep: ZeroCopySend + fmt::Debug + 'static,
{
    node.service_builder(&service_name(name)?)
        .request_response::<Req, Rep>()
        // One server: the single active commander of a namespace.
        .max_servers(1)
        .max_clients(max_clients)
        .max_nodes(64)
        .max_active_requests_per_client(max_active)
        .open_or_create()
        .map_err(|e| {
            let ours = || {
                let (req, rep) = (core::any::type_name::<Req>(), core::any::type_name::<Rep>());
                let short = |t: &'static str| t.rsplit("::").next().unwrap_or(t);
                format!(
                    "{}/{} ({}/{} bytes)",
                    short(req),
                    short(rep),
                    core::mem::size_of::<Req>(),
                    core::mem::size_of::<Rep>()
                )
            };
            open_failed(name, classify_rr(&e), ours, e)
        })
}

/// The daemon's control service (request-response): exactly one server (the
/// daemon; a second daemon in the namespace cannot become one and refuses to
/// start), a few operator clients.
pub fn control_service(node: &IpcNode, ns: &Namespace) -> Result<ControlService, IpcError> {
    reqres::<ControlRequest, ControlReply>(node, &ns.service(topic::CONTROL), 16, 4)
}

pub type LearnedStateService = ReqResFactory<StateRequest, StateReply>;

/// The daemon's learned-state service (request-response): one server (the
/// daemon's supervisor), a few operator clients, one request in flight per
/// client (a state is ~37 KiB; a client saves or loads one at a time).
pub fn learned_state_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<LearnedStateService, IpcError> {
    reqres::<StateRequest, StateReply>(node, &ns.service(topic::LEARNED_STATE), 8, 1)
}

pub type PlantControlService = ReqResFactory<PlantRequest, PlantReply>;

/// The plant's control service (request-response): one server (the
/// namespace's plant, which polls it off its step every few ms), a few
/// operator clients.
pub fn plant_control_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<PlantControlService, IpcError> {
    reqres::<PlantRequest, PlantReply>(node, &ns.service(topic::PLANT_CONTROL), 16, 4)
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
        let now = rt_timing::now_ns();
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
pub fn stats_service(node: &IpcNode, ns: &Namespace) -> Result<PubSubFactory<LoopStats>, IpcError> {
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

/// Events a subscriber can queue between two drains: far more than a burst
/// (a `set` of every parameter, a fault with its safe state), so a reader
/// that drains every few ms loses none; a loss shows as a `seq` gap.
pub const EVENTS_BUFFER: usize = 1024;
/// Events a late subscriber gets (`armctl record`, `armctl foxglove`) once a
/// publisher next sends.
pub const EVENTS_HISTORY: usize = 64;

/// Control events: buffered (every one counts), publishers: the daemon's
/// supervisor and plant-sim (with room for a restarted plant's overlap).
pub fn events_service(
    node: &IpcNode,
    ns: &Namespace,
) -> Result<PubSubFactory<ControlEvent>, IpcError> {
    pubsub::<ControlEvent>(
        node,
        &ns.service(topic::EVENTS),
        Qos {
            buffer: EVENTS_BUFFER,
            history: EVENTS_HISTORY,
            max_publishers: 4,
            max_subscribers: 8,
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use iceoryx2::service::builder::publish_subscribe::PublishSubscribeCreateError;

    fn ns(tag: &str) -> Namespace {
        Namespace::new(&format!("ipc-unit-{}-{tag}", std::process::id())).unwrap()
    }

    fn svc_name(s: &str) -> ServiceName {
        ServiceName::new(s).unwrap()
    }

    /// Each family of iceoryx2 open errors maps to its own kind; only a
    /// difference in the message types is an incompatible layout (the Debug
    /// text of IncompatibleAttributes or IncompatibleOverflowBehavior... also
    /// contains "Incompatible").
    #[test]
    fn open_errors_map_by_variant_and_only_types_are_a_layout_mismatch() {
        use PublishSubscribeOpenError as P;
        use RequestResponseOpenError as R;
        let ps =
            |e| classify_pubsub(&PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(e));
        let rr = |e| {
            classify_rr(&RequestResponseOpenOrCreateError::RequestResponseOpenError(
                e,
            ))
        };
        let ev = |e| classify_event(&EventOpenOrCreateError::EventOpenError(e));
        let m = OpenFailure::Mismatch;
        let cases = [
            (ps(P::IncompatibleTypes), OpenFailure::Layout),
            (ps(P::IncompatibleAttributes), m(Mismatch::Attributes)),
            (
                ps(P::IncompatibleMessagingPattern),
                m(Mismatch::MessagingPattern),
            ),
            (
                ps(P::IncompatibleOverflowBehavior),
                m(Mismatch::OverflowBehavior),
            ),
            (
                ps(P::DoesNotSupportRequestedAmountOfSubscribers),
                m(Mismatch::TooFew(Limit::Subscribers)),
            ),
            (
                ps(P::DoesNotSupportRequestedMinHistorySize),
                m(Mismatch::TooFew(Limit::History)),
            ),
            (ps(P::VersionMismatch), m(Mismatch::IceoryxVersion)),
            (ps(P::ExceedsMaxNumberOfNodes), OpenFailure::Full),
            (ps(P::InsufficientPermissions), OpenFailure::Other),
            (
                classify_pubsub(
                    &PublishSubscribeOpenOrCreateError::PublishSubscribeCreateError(
                        PublishSubscribeCreateError::AlreadyExists,
                    ),
                ),
                OpenFailure::Other,
            ),
            (
                rr(R::IncompatibleRequestOrResponseType),
                OpenFailure::Layout,
            ),
            (rr(R::IncompatibleAttributes), m(Mismatch::Attributes)),
            (
                rr(R::IncompatibleOverflowBehaviorForRequests),
                m(Mismatch::OverflowBehavior),
            ),
            (
                rr(R::DoesNotSupportRequestedAmountOfClients),
                m(Mismatch::TooFew(Limit::Clients)),
            ),
            (rr(R::ExceedsMaxNumberOfNodes), OpenFailure::Full),
            (
                ev(EventOpenError::IncompatibleDeadline),
                m(Mismatch::EventSettings),
            ),
            (
                ev(EventOpenError::DoesNotSupportRequestedAmountOfListeners),
                m(Mismatch::TooFew(Limit::Listeners)),
            ),
        ];
        for (i, (got, want)) in cases.iter().enumerate() {
            assert_eq!(got, want, "case {i}");
        }
        // every kind reads differently, and only the layout says "layout"
        let texts: Vec<String> = cases
            .iter()
            .map(|(f, _)| {
                open_failed("arm/x/joint_state", *f, || "JointState".into(), "detail").to_string()
            })
            .collect();
        for (t, (f, _)) in texts.iter().zip(&cases) {
            assert_eq!(
                t.contains("incompatible message layout"),
                *f == OpenFailure::Layout,
                "{t}"
            );
            assert!(t.contains("\"arm/x/joint_state\""), "{t}");
        }
        let distinct: std::collections::HashSet<&String> = texts.iter().collect();
        let kinds: std::collections::HashSet<&OpenFailure> = cases.iter().map(|(f, _)| f).collect();
        assert_eq!(distinct.len(), kinds.len(), "{texts:#?}");
    }

    #[test]
    fn a_joint_state_service_of_another_type_is_an_incompatible_layout() {
        let ns = ns("types");
        let node = create_node("ipc-unit-types").unwrap();
        let _foreign = node
            .service_builder(&svc_name(&ns.service(topic::JOINT_STATE)))
            .publish_subscribe::<u64>()
            .create()
            .unwrap();
        let e = state_service(&node, &ns).expect_err("opened a u64 service as JointState");
        assert!(
            matches!(&e, IpcError::IncompatibleLayout { service, .. } if *service == ns.service(topic::JOINT_STATE)),
            "{e}"
        );
    }

    #[test]
    fn a_joint_state_service_without_safe_overflow_is_an_overflow_mismatch_not_a_layout() {
        let ns = ns("overflow");
        let node = create_node("ipc-unit-overflow").unwrap();
        let _foreign = node
            .service_builder(&svc_name(&ns.service(topic::JOINT_STATE)))
            .publish_subscribe::<JointState>()
            .subscriber_max_buffer_size(1)
            .history_size(1)
            .enable_safe_overflow(false)
            .max_publishers(2)
            .max_subscribers(16)
            .max_nodes(64)
            .create()
            .unwrap();
        let e = state_service(&node, &ns).expect_err("accepted another overflow behaviour");
        assert!(
            matches!(
                e,
                IpcError::Mismatch {
                    mismatch: Mismatch::OverflowBehavior,
                    ..
                }
            ),
            "{e}"
        );
        assert!(!e.to_string().contains("layout"), "{e}");
    }

    #[test]
    fn services_created_with_smaller_limits_name_the_limit() {
        let ns = ns("limits");
        let node = create_node("ipc-unit-limits").unwrap();
        let _state = node
            .service_builder(&svc_name(&ns.service(topic::JOINT_STATE)))
            .publish_subscribe::<JointState>()
            .max_subscribers(1)
            .create()
            .unwrap();
        let e = state_service(&node, &ns).expect_err("accepted 1 subscriber for 16");
        assert!(
            matches!(
                e,
                IpcError::Mismatch {
                    mismatch: Mismatch::TooFew(Limit::Subscribers),
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("subscribers"), "{e}");
        let _control = node
            .service_builder(&svc_name(&ns.service(topic::CONTROL)))
            .request_response::<ControlRequest, ControlReply>()
            .max_clients(2)
            .create()
            .unwrap();
        let e = control_service(&node, &ns).expect_err("accepted 2 clients for 16");
        assert!(
            matches!(
                e,
                IpcError::Mismatch {
                    mismatch: Mismatch::TooFew(Limit::Clients),
                    ..
                }
            ),
            "{e}"
        );
    }

    #[test]
    fn a_control_service_of_other_types_is_an_incompatible_layout() {
        let ns = ns("ctltypes");
        let node = create_node("ipc-unit-ctltypes").unwrap();
        let _foreign = node
            .service_builder(&svc_name(&ns.service(topic::CONTROL)))
            .request_response::<u64, u64>()
            .create()
            .unwrap();
        let e = control_service(&node, &ns).expect_err("opened u64/u64 as the control service");
        assert!(matches!(e, IpcError::IncompatibleLayout { .. }), "{e}");
        assert!(e.to_string().contains("incompatible message layout"), "{e}");
    }

    #[test]
    fn a_second_claim_of_a_role_is_already_running_with_the_holder_s_pid() {
        let ns = ns("claim");
        let first = create_node("ipc-unit-claim-1").unwrap();
        let second = create_node("ipc-unit-claim-2").unwrap();
        let _held = claim_single_instance(&first, &ns, ROLE_PLANT).unwrap();
        let e = claim_single_instance(&second, &ns, ROLE_PLANT)
            .err()
            .expect("two claims of one role");
        match &e {
            IpcError::AlreadyRunning { role, pids, .. } => {
                assert_eq!(role, ROLE_PLANT);
                assert_eq!(pids, &[std::process::id()]);
            }
            other => panic!("{other}"),
        }
        assert!(e.to_string().contains("one plant-sim per namespace"), "{e}");
    }
}
