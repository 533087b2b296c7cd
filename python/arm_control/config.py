"""The iceoryx2 configuration our processes use, and openers for their services.

Our processes do not use iceoryx2's default root and prefix
(docs/architecture.md, "Talking to the system from another language"): they
use ``/dev/shm/iceoryx2-<uid>/`` and ``iox2_<uid>_`` (``<uid>``: the
effective user id), or ``/dev/shm/iceoryx2-<uid>-NAME/`` and
``iox2_<uid>_NAME_`` with ``ARM_IOX_DOMAIN=NAME`` in the environment. This
module computes them exactly as ``ipc-types/src/root.rs`` does.

The openers only *open*: whichever process creates a service fixes its
settings (iceoryx2 lets the creator decide), so a client must never be the
one to create one, or a daemon started after it would inherit the client's
settings. Each opener asks for the same limits as the Rust builder in
``ipc-types/src/services.rs``; iceoryx2 refuses an opener that asks for
more than the service has, so a service made by another build or tool is
refused by name instead of half-working.
"""

from __future__ import annotations

import os
import re
import stat
import time
from dataclasses import dataclass
from typing import Optional, Type

import iceoryx2 as iox2

from . import messages as m

#: The environment variable naming a separate domain (ipc_types::DOMAIN_ENV).
DOMAIN_ENV = "ARM_IOX_DOMAIN"
_DOMAIN_MAX = 32
_DOMAIN_RE = re.compile(r"[A-Za-z0-9_-]+")
_NAMESPACE_RE = re.compile(r"[A-Za-z0-9_.-]+")


class ArmError(Exception):
    """Anything this package refuses or fails at, with a message naming the value."""


class NoSystem(ArmError):
    """No process answered: the service does not exist, has no server, or
    stayed silent (armctl's exit code 2)."""


class RootError(ArmError):
    """iceoryx2's root for this user cannot be used (as ipc_types::RootError)."""


class OpenError(ArmError):
    """iceoryx2 refused to open a service; ``reason`` is its error variant."""

    def __init__(self, message: str, reason: str):
        super().__init__(message)
        self.reason = reason


def domain() -> Optional[str]:
    """The domain named by ARM_IOX_DOMAIN: None when unset or empty; RootError
    naming the value when it is not 1 to 32 ASCII letters, digits, '-' or '_'."""
    v = os.environ.get(DOMAIN_ENV)
    if not v:
        return None
    if len(v.encode("utf-8")) > _DOMAIN_MAX or not (v.isascii() and _DOMAIN_RE.fullmatch(v)):
        raise RootError(
            f"{DOMAIN_ENV}={v!r}: a domain name is 1 to {_DOMAIN_MAX} ASCII letters, digits, '-' or '_'"
        )
    return v


def _domain_or_none() -> Optional[str]:
    # As iox_root()/iox_prefix(): a bad domain leaves the default here;
    # ensure_root() refuses it before a node is made.
    try:
        return domain()
    except RootError:
        return None


def iox_root() -> str:
    """``/dev/shm/iceoryx2-<uid>/`` or ``/dev/shm/iceoryx2-<uid>-<domain>/``."""
    d = _domain_or_none()
    uid = os.geteuid()
    return f"/dev/shm/iceoryx2-{uid}-{d}/" if d else f"/dev/shm/iceoryx2-{uid}/"


def iox_prefix() -> str:
    """``iox2_<uid>_`` or ``iox2_<uid>_<domain>_``."""
    d = _domain_or_none()
    uid = os.geteuid()
    return f"iox2_{uid}_{d}_" if d else f"iox2_{uid}_"


def ensure_root() -> None:
    """The root must be a directory of this user that no one else may write
    to; it is created 0700 when missing (as ipc_types::ensure_root): files
    another user planted there would be read as our services."""
    domain()
    path = iox_root()
    me = os.geteuid()
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError as e:
        raise RootError(f"iceoryx2 root {path}: {e}") from None
    try:
        st = os.lstat(path)  # not followed: a symlink is not our directory
    except OSError as e:
        raise RootError(f"iceoryx2 root {path}: {e}") from None
    if not stat.S_ISDIR(st.st_mode):
        raise RootError(f"iceoryx2 root {path} is not a directory")
    if st.st_uid != me:
        raise RootError(
            f"iceoryx2 root {path} belongs to uid {st.st_uid}, not to this user (uid {me}): "
            "another user made it; refusing to use it (remove it, as root or as its owner)"
        )
    mode = st.st_mode & 0o7777
    if mode & 0o022:
        raise RootError(
            f"iceoryx2 root {path} has mode {mode:o}: others may write to it; refusing to use it "
            f"(chmod 700 {path})"
        )


def iox_config() -> "iox2.config.Config":
    """iceoryx2's default configuration with our root path and prefix."""
    c = iox2.config.default()
    c.global_cfg.root_path = iox2.Path.new(iox_root())
    c.global_cfg.prefix = iox2.FileName.new(iox_prefix())
    return c


def create_node(name: str = "arm-control-py") -> "iox2.Node":
    """A node with our configuration. iceoryx2's signal handling is off (as in
    our processes): it would otherwise take SIGINT/SIGTERM from the Python
    program that uses this package (a notebook's interrupt)."""
    ensure_root()
    try:
        return (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(iox_config())
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
    except Exception as e:  # iceoryx2's errors carry their variant only
        raise ArmError(f"create node {name!r}: {_reason(e)}") from None


def check_namespace(namespace: str) -> str:
    """The namespace, if usable in a service name (as ipc_types::Namespace::new)."""
    if not isinstance(namespace, str) or not 1 <= len(namespace) <= 64:
        raise ArmError(f"namespace {namespace!r}: must be 1 to 64 characters")
    if not (namespace.isascii() and _NAMESPACE_RE.fullmatch(namespace)):
        raise ArmError(
            f"namespace {namespace!r}: only ASCII letters, digits, '-', '_' and '.' are allowed"
        )
    return namespace


def service_name(namespace: str, topic: str) -> str:
    """``arm/<namespace>/<topic>`` (ipc_types::Namespace::service)."""
    return f"arm/{check_namespace(namespace)}/{topic}"


# Topics (ipc_types::topic).
JOINT_STATE = "joint_state"
SETPOINT = "setpoint"
TORQUE = "torque"
TELEMETRY = "telemetry"
CONTROL = "control"
STATS = "stats"
EVENTS = "events"
PLANT_CONTROL = "plant_control"
LEARNED_STATE = "learned_state"
EXTERNAL_INPUT = "external/input"
EXTERNAL_OUTPUT = "external/output"

# Queue lengths (ipc_types::services).
SETPOINT_BUFFER = 1024
TELEMETRY_BUFFER = 4096
TORQUE_RECORD_BUFFER = 1024
EVENTS_BUFFER = 1024
EVENTS_HISTORY = 64
EXTERNAL_OUTPUT_BUFFER = 4
_MAX_NODES = 64


@dataclass(frozen=True)
class PubSubQos:
    """The settings of one of our pub-sub services (services.rs ``Qos``)."""

    payload: Type
    buffer: int
    history: int
    max_publishers: int
    max_subscribers: int


@dataclass(frozen=True)
class ReqResQos:
    """The settings of one of our request-response services (services.rs ``reqres``)."""

    request: Type
    response: Type
    max_clients: int
    max_active_requests: int
    max_servers: int = 1


#: Every pub-sub topic with the settings its Rust builder creates it with.
PUBSUB = {
    JOINT_STATE: PubSubQos(m.JointState, 1, 1, 2, 16),
    SETPOINT: PubSubQos(m.Setpoint, SETPOINT_BUFFER, SETPOINT_BUFFER, 2, 8),
    TORQUE: PubSubQos(m.TorqueCommand, TORQUE_RECORD_BUFFER, 1, 2, 8),
    TELEMETRY: PubSubQos(m.LoopTelemetry, TELEMETRY_BUFFER, 1, 1, 4),
    STATS: PubSubQos(m.LoopStats, 1, 1, 1, 8),
    EVENTS: PubSubQos(m.ControlEvent, EVENTS_BUFFER, EVENTS_HISTORY, 4, 8),
    # The external law's topics: the daemon publishes the input (latest
    # value only), the one law process publishes the answers.
    EXTERNAL_INPUT: PubSubQos(m.ExternalInput, 1, 0, 2, 2),
    EXTERNAL_OUTPUT: PubSubQos(m.ExternalOutput, EXTERNAL_OUTPUT_BUFFER, 0, 1, 2),
}

#: Every request-response service with its Rust builder's settings.
REQRES = {
    CONTROL: ReqResQos(m.ControlRequest, m.ControlReply, 16, 4),
    LEARNED_STATE: ReqResQos(m.StateRequest, m.StateReply, 8, 1),
    PLANT_CONTROL: ReqResQos(m.PlantRequest, m.PlantReply, 16, 4),
}

#: Who creates each service, for the messages when it does not exist.
OWNER = {
    JOINT_STATE: "plant",
    SETPOINT: "trajectory generator",
    TORQUE: "controller daemon",
    TELEMETRY: "controller daemon",
    STATS: "controller daemon",
    EVENTS: "controller daemon",
    CONTROL: "controller daemon",
    LEARNED_STATE: "controller daemon",
    PLANT_CONTROL: "plant",
    EXTERNAL_INPUT: "controller daemon running the external law",
    EXTERNAL_OUTPUT: "controller daemon running the external law",
}

# The event services' settings (services.rs ``event``).
_EVENT_NOTIFIERS = 16
_EVENT_LISTENERS = 16


def _reason(e: BaseException) -> str:
    return str(e.args[0]) if e.args else type(e).__name__


def _explain(reason: str, namespace: str, name: str, topic: str) -> str:
    owner = OWNER.get(topic[: -len("/ev")] if topic.endswith("/ev") else topic, "process")
    if reason == "DoesNotExist":
        return f"no {owner} in namespace {namespace}: service {name} does not exist"
    if reason in ("IncompatibleTypes", "IncompatibleRequestOrResponseType"):
        return (
            f"service {name} exists with an incompatible message layout (we use ipc-types "
            f"layout v{m.LAYOUT_VERSION}): its creator was built from another ipc-types version"
        )
    if reason.startswith("DoesNotSupportRequested") or reason.startswith("Incompatible"):
        return (
            f"service {name} exists with other settings than ours ({reason}): it was created "
            "by another build or tool"
        )
    if reason == "ExceedsMaxNumberOfNodes":
        return f"service {name} is already opened by as many nodes as it admits"
    return f"open service {name}: {reason}"


def _open(build, namespace: str, topic: str, wait: float):
    """Opens with ``build(name)``, retrying a service that does not exist yet
    (a system just starting) until ``wait`` seconds are up; any other
    refusal at once."""
    name = service_name(namespace, topic)
    deadline = time.monotonic() + max(wait, 0.0)
    while True:
        try:
            return build(iox2.ServiceName.new(name))
        except Exception as e:
            reason = _reason(e)
            if reason == "DoesNotExist" and time.monotonic() < deadline:
                time.sleep(0.02)
                continue
            err = _explain(reason, namespace, name, topic)
            if reason == "DoesNotExist":
                raise NoSystem(err) from None
            raise OpenError(err, reason) from None


def _open_or_create(builder, create: bool):
    return builder.open_or_create() if create else builder.open()


def open_pubsub(node: "iox2.Node", namespace: str, topic: str, wait: float = 0.0, create: bool = False):
    """Opens the pub-sub service ``arm/<namespace>/<topic>`` (a key of PUBSUB).
    ``create``: or creates it, with the Rust builder's settings (only the
    external law's topics, which a law process may be first to need)."""
    q = PUBSUB[topic]
    return _open(
        lambda n: _open_or_create(
            node.service_builder(n)
            .publish_subscribe(q.payload)
            .subscriber_max_buffer_size(q.buffer)
            .history_size(q.history)
            .enable_safe_overflow(True)
            .max_publishers(q.max_publishers)
            .max_subscribers(q.max_subscribers)
            .max_nodes(_MAX_NODES),
            create,
        ),
        namespace,
        topic,
        wait,
    )


def open_reqres(node: "iox2.Node", namespace: str, topic: str, wait: float = 0.0):
    """Opens the request-response service ``arm/<namespace>/<topic>`` (a key of REQRES)."""
    q = REQRES[topic]
    return _open(
        lambda n: node.service_builder(n)
        .request_response(q.request, q.response)
        .max_servers(q.max_servers)
        .max_clients(q.max_clients)
        .max_nodes(_MAX_NODES)
        .max_active_requests_per_client(q.max_active_requests)
        .open(),
        namespace,
        topic,
        wait,
    )


def open_event(node: "iox2.Node", namespace: str, topic: str, wait: float = 0.0, create: bool = False):
    """Opens (``create``: or creates) the event service paired with a data
    topic, ``arm/<ns>/<topic>/ev`` (publishers notify it after sending;
    services.rs ``topic_event``)."""
    return _open(
        lambda n: _open_or_create(
            node.service_builder(n)
            .event()
            .max_notifiers(_EVENT_NOTIFIERS)
            .max_listeners(_EVENT_LISTENERS)
            .max_nodes(_MAX_NODES),
            create,
        ),
        namespace,
        f"{topic}/ev",
        wait,
    )


def open_control(node, namespace: str, wait: float = 0.0):
    return open_reqres(node, namespace, CONTROL, wait)


def open_plant_control(node, namespace: str, wait: float = 0.0):
    return open_reqres(node, namespace, PLANT_CONTROL, wait)


def open_learned_state(node, namespace: str, wait: float = 0.0):
    return open_reqres(node, namespace, LEARNED_STATE, wait)


def open_telemetry(node, namespace: str, wait: float = 0.0):
    return open_pubsub(node, namespace, TELEMETRY, wait)


def open_stats(node, namespace: str, wait: float = 0.0):
    return open_pubsub(node, namespace, STATS, wait)


def open_events(node, namespace: str, wait: float = 0.0):
    return open_pubsub(node, namespace, EVENTS, wait)


def open_control_wake(node, namespace: str, wait: float = 0.0):
    """The control service's wake-up event (services.rs ``control_wake``)."""
    return open_event(node, namespace, CONTROL, wait)


def cleanup_dead_nodes(node: "iox2.Node") -> None:
    """Removes the resources of dead nodes of our domain (a SIGKILLed daemon),
    so that a dead server does not count as one."""
    try:
        node.try_cleanup_dead_nodes()
    except Exception:
        pass  # best effort, as ipc_types::cleanup_dead_nodes
