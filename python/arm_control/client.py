"""A client of one namespace's running system: what ``armctl`` does, as a library.

    from arm_control import ArmClient
    with ArmClient("default") as arm:
        print(arm.status()["controller"])
        arm.swap("pd", {"kp": 120.0})
        rec = arm.telemetry().latest()

Each request is sent as ``armctl`` sends it (armctl/src/client.rs): a client
port of the daemon's control service, the request, a notify of the
``control/ev`` wake-up so that the supervisor serves it at once, then a
bounded wait for the reply. A request sent while no server is connected is
never delivered, so it is sent again (every 20 ms) until a server is there
or the timeout is up. While waiting for a reply, a dead daemon is noticed
(every 100 ms) and its resources removed. Every wait ends at its deadline;
waits sleep, they do not spin.
"""

from __future__ import annotations

import ctypes
import json
import math
import time
from dataclasses import dataclass
from typing import Any, Callable, Dict, Iterator, Mapping, Optional, Type

import iceoryx2 as iox2

from . import config as cfg
from . import messages as m
from .config import ArmError, NoSystem

# How often a client looks for the daemon's reply (armctl REPLY_POLL): a
# status is answered within the woken round, swaps and sets at the loop's
# next tick (1 ms at 1 kHz).
_REPLY_POLL = 200e-6
# The plant looks at its service every few ms.
_PLANT_POLL = 2e-3
# Resend while no server is connected; look for a dead server while waiting.
_RESEND = 0.02
_DEAD_CHECK = 0.1
# Telemetry (1 kHz) and events (rare) have no wake-up event: readers sleep
# this long between looks.
_TELEMETRY_POLL = 2e-3
_EVENTS_POLL = 5e-3
_STATS_POLL = 0.05


class Rejected(ArmError):
    """The daemon (or plant) refused the request; ``answer`` is its reply."""

    def __init__(self, answer: "Answer"):
        super().__init__(answer.text)
        self.answer = answer


@dataclass(frozen=True)
class Answer:
    """A reply: accepted or not, its text, the tick it took effect at."""

    ok: bool
    text: str
    tick: int


def _copy(ptr: int, typ: Type[ctypes.Structure]) -> ctypes.Structure:
    """The payload at ``ptr`` copied out of shared memory, so the sample can
    be released at once (a held sample blocks the publisher's slot)."""
    out = typ()
    ctypes.memmove(ctypes.addressof(out), ptr, ctypes.sizeof(typ))
    return out


def _release(x: Any) -> None:
    """Releases a port, sample or pending response at once (their delete()).
    Services and nodes have none: they go with their last reference."""
    delete = getattr(x, "delete", None)
    if delete is not None:
        try:
            delete()
        except Exception:
            pass


def _toml_value(key: str, v: Any) -> str:
    """A parameter value as the TOML the daemon parses (``v = <value>``)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a JSON string is a TOML basic string
    raise ArmError(
        f"parameter {key}={v!r}: a value is a bool, int, float or str "
        "(the control service splits overrides at ',' and newlines, so no arrays)"
    )


def overrides_text(params: Optional[Mapping[str, Any]]) -> str:
    """``key=value`` lines, as ``armctl swap --set`` joins them."""
    if not params:
        return ""
    lines = []
    for k, v in params.items():
        if not isinstance(k, str) or not k or any(c in k for c in "=,\n"):
            raise ArmError(f"parameter name {k!r}: want a non-empty name without '=', ',' or newline")
        lines.append(f"{k}={_toml_value(k, v)}")
    return "\n".join(lines)


class ArmClient:
    """The system of one namespace: requests to its daemon and plant, and
    readers of its telemetry, stats and events.

    ``timeout`` (s) bounds every request: the wait for the daemon's service
    to exist, for a server and for the reply (armctl's ``--timeout``). The
    client holds one iceoryx2 node; ``close()`` (or ``with``) releases it.
    """

    def __init__(self, namespace: str = "default", timeout: float = 2.0, node_name: str = "arm-control-py"):
        if not (isinstance(timeout, (int, float)) and math.isfinite(timeout) and timeout > 0):
            raise ArmError(f"timeout {timeout!r}: must be > 0")
        self.namespace = cfg.check_namespace(namespace)
        self.timeout = float(timeout)
        self.node = cfg.create_node(node_name)
        self._services: Dict[str, Any] = {}
        self._wake = None
        self._readers: list = []

    # -- lifecycle

    def close(self) -> None:
        """Releases every port, service and the node (idempotent)."""
        for r in self._readers:
            r.close()
        self._readers.clear()
        if self._wake is not None:
            _release(self._wake)
            self._wake = None
        # the services, then the node, go with these references
        self._services.clear()
        self.node = None

    def __enter__(self) -> "ArmClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    # -- services

    def _service(self, topic: str, wait: float):
        if self.node is None:
            raise ArmError("this ArmClient is closed")
        svc = self._services.get(topic)
        if svc is None:
            if topic in cfg.REQRES:
                svc = cfg.open_reqres(self.node, self.namespace, topic, wait)
            else:
                svc = cfg.open_pubsub(self.node, self.namespace, topic, wait)
            self._services[topic] = svc
        return svc

    def _wake_notifier(self):
        """The control wake-up's notifier, best effort: without it a request
        waits for the supervisor's next round (at most 5 ms)."""
        if self._wake is None:
            try:
                ev = cfg.open_control_wake(self.node, self.namespace)
                self._wake = ev.notifier_builder().create()
            except Exception:
                return None
        return self._wake

    def _server_gone(self, svc) -> bool:
        """True if no live server is left: dead nodes (a SIGKILLed daemon) are
        removed first, so a dead server does not count."""
        try:
            dead = any(isinstance(s, iox2.NodeState.Dead) for s in svc.nodes)
        except Exception:
            dead = False
        if dead:
            cfg.cleanup_dead_nodes(self.node)
        return svc.dynamic_config.number_of_servers == 0

    def _exchange(self, topic: str, req: ctypes.Structure, reply_type, who: str, poll: float, wake: bool):
        """Sends one request and waits (bounded) for the reply, as armctl's
        ``exchange``; returns the reply copied out of shared memory, or an
        Answer(ok=False) when every client slot stayed taken."""
        deadline = time.monotonic() + self.timeout
        svc = self._service(topic, self.timeout)
        client = None
        while client is None:
            try:
                client = svc.client_builder().create()
            except Exception as e:
                if cfg._reason(e) != "ExceedsMaxSupportedClients":
                    raise ArmError(f"cannot create a client of {cfg.service_name(self.namespace, topic)}: {cfg._reason(e)}") from None
                if time.monotonic() >= deadline:
                    return Answer(
                        False,
                        f"the {topic} service of namespace {self.namespace!r} is busy: every client "
                        f"slot stayed taken for timeout {self.timeout} s; try again",
                        0,
                    )
                time.sleep(0.01)
        notifier = self._wake_notifier() if wake else None
        try:
            while True:
                try:
                    pending = client.send_copy(req)
                except Exception as e:
                    raise NoSystem(f"cannot send to {cfg.service_name(self.namespace, topic)}: {cfg._reason(e)}") from None
                if notifier is not None:
                    try:
                        notifier.notify()
                    except Exception:
                        pass
                try:
                    if pending.number_of_server_connections > 0:
                        return self._await_reply(svc, pending, reply_type, who, poll, deadline)
                finally:
                    _release(pending)
                if time.monotonic() >= deadline:
                    raise NoSystem(
                        f"no {who} is running in namespace {self.namespace!r} (waited {self.timeout} s)"
                    )
                time.sleep(_RESEND)
        finally:
            _release(client)

    def _await_reply(self, svc, pending, reply_type, who, poll, deadline):
        last_check = time.monotonic()
        while True:
            try:
                resp = pending.receive()
            except Exception as e:
                raise NoSystem(f"receiving the reply failed: {cfg._reason(e)}") from None
            if resp is not None:
                try:
                    return _copy(resp.payload_ptr, reply_type)
                finally:
                    _release(resp)
            now = time.monotonic()
            if now - last_check >= _DEAD_CHECK:
                last_check = now
                if self._server_gone(svc):
                    raise NoSystem(
                        f"the {who} of namespace {self.namespace!r} went away before answering "
                        "(killed or run ended); its resources were removed"
                    )
            if now >= deadline:
                raise NoSystem(
                    f"no reply from the {who} of namespace {self.namespace!r} within {self.timeout} s"
                )
            time.sleep(poll)

    @staticmethod
    def _answer(r) -> Answer:
        if isinstance(r, Answer):
            return r
        try:
            text = r.get_text()
        except m.TextError as e:
            text = f"(unreadable reply text: {e})"
        return Answer(r.ok == 1, text, int(r.tick))

    def request(self, req: m.ControlRequest) -> Answer:
        """Sends one control request, returns the daemon's answer (refusals too)."""
        r = self._exchange(cfg.CONTROL, req, m.ControlReply, "controller daemon", _REPLY_POLL, wake=True)
        return self._answer(r)

    def _checked(self, req: m.ControlRequest, check: bool) -> Answer:
        a = self.request(req)
        if check and not a.ok:
            raise Rejected(a)
        return a

    def _json(self, kind: m.RequestKind, what: str) -> Dict[str, Any]:
        a = self.request(m.ControlRequest.new(kind))
        if not a.ok:
            raise Rejected(a)
        try:
            return json.loads(a.text)
        except ValueError as e:
            raise ArmError(f"the daemon's {what} reply does not parse ({e}); as it came: {a.text}") from None

    # -- armctl's commands

    def status(self) -> Dict[str, Any]:
        """``armctl status --json``: law, tick, safe state, swaps, loop timing."""
        return self._json(m.RequestKind.STATUS, "status")

    def list(self) -> Dict[str, Any]:
        """``armctl list --namespace NS --json``: the laws, their parameters and values."""
        return self._json(m.RequestKind.LIST, "list")

    def swap(
        self,
        law: str,
        params: Optional[Mapping[str, Any]] = None,
        blend_ticks: int = 0,
        resume: bool = False,
        check: bool = True,
    ) -> Answer:
        """``armctl swap LAW [--set k=v]... [--blend-ticks N] [--resume]``: swaps at
        the next tick boundary. ``check``: raise Rejected when refused (else
        the refusal is returned)."""
        if not (isinstance(blend_ticks, int) and 0 <= blend_ticks < 2**32):
            raise ArmError(f"blend_ticks {blend_ticks!r}: want an integer in [0, 2^32)")
        r = m.ControlRequest.new(m.RequestKind.SWAP, law, overrides_text(params))
        if resume:
            r.flags |= m.REQUEST_RESUME
        r.blend_ticks = blend_ticks
        return self._checked(r, check)

    def set(self, params: Mapping[str, Any], check: bool = True) -> Answer:
        """``armctl set k=v...``: changes parameters of the running law, keeping its learned state."""
        if not params:
            raise ArmError("set: no parameters given")
        return self._checked(m.ControlRequest.new(m.RequestKind.SET, "", overrides_text(params)), check)

    def reset(self, check: bool = True) -> Answer:
        """``armctl reset``: leaves a latched safe state."""
        return self._checked(m.ControlRequest.new(m.RequestKind.RESET), check)

    def plant_get(self) -> Dict[str, Any]:
        """``armctl plant get``: the true arm's parameters and the changes applied (JSON)."""
        r = self._exchange(cfg.PLANT_CONTROL, m.PlantRequest.new(m.PlantRequestKind.GET), m.PlantReply, "plant", _PLANT_POLL, wake=False)
        a = self._answer(r)
        if not a.ok:
            raise Rejected(a)
        return json.loads(a.text)

    def plant_set(self, params: Mapping[str, float], check: bool = True) -> Answer:
        """``armctl plant set k=v...`` (mp, m20, v1, v2, c1, c2), from the plant's next tick."""
        if not params:
            raise ArmError("plant_set: no parameters given")
        text = " ".join(f"{k}={_toml_value(k, v)}" for k, v in params.items())
        r = self._exchange(cfg.PLANT_CONTROL, m.PlantRequest.new(m.PlantRequestKind.SET, text), m.PlantReply, "plant", _PLANT_POLL, wake=False)
        a = self._answer(r)
        if check and not a.ok:
            raise Rejected(a)
        return a

    # -- readers

    def telemetry(self, buffer: int = 1) -> "Reader":
        """A reader of the per-tick LoopTelemetry. ``buffer=1`` (a monitor)
        keeps only the newest record; up to 4096 to collect every tick
        between two reads (the service admits 4 subscribers)."""
        return self._reader(cfg.TELEMETRY, m.LoopTelemetry, buffer, _TELEMETRY_POLL)

    def stats(self) -> "Reader":
        """A reader of the daemon's once-per-second LoopStats."""
        return self._reader(cfg.STATS, m.LoopStats, 1, _STATS_POLL)

    def events(self) -> "Reader":
        """A reader of the namespace's ControlEvents (swaps, parameter changes,
        safe states, faults, resets, plant changes), every one queued (up to
        1024 between two reads); a new reader also gets the last 64 sent."""
        return self._reader(cfg.EVENTS, m.ControlEvent, cfg.EVENTS_BUFFER, _EVENTS_POLL)

    def _reader(self, topic: str, typ, buffer: int, poll: float) -> "Reader":
        q = cfg.PUBSUB[topic]
        if not (isinstance(buffer, int) and 1 <= buffer <= q.buffer):
            raise ArmError(f"buffer {buffer!r}: the {topic} service admits 1 to {q.buffer}")
        svc = self._service(topic, self.timeout)
        try:
            sub = svc.subscriber_builder().buffer_size(buffer).create()
        except Exception as e:
            raise ArmError(
                f"cannot subscribe to {cfg.service_name(self.namespace, topic)}: {cfg._reason(e)}"
                + (" (every subscriber slot is taken)" if "Exceeds" in cfg._reason(e) else "")
            ) from None
        r = Reader(sub, typ, poll, f"{topic} of namespace {self.namespace!r}")
        self._readers.append(r)
        return r


class Reader:
    """Received messages of one topic, copied out of shared memory. Waits
    sleep ``poll`` between looks and end at their deadline."""

    def __init__(self, sub, typ, poll: float, what: str):
        self._sub = sub
        self._typ = typ
        self._poll = poll
        self.what = what

    def close(self) -> None:
        if self._sub is not None:
            _release(self._sub)
            self._sub = None

    def __enter__(self) -> "Reader":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def try_receive(self):
        """The next queued message, or None (does not wait)."""
        if self._sub is None:
            raise ArmError(f"the reader of {self.what} is closed")
        s = self._sub.receive()
        if s is None:
            return None
        try:
            return _copy(s.payload_ptr, self._typ)
        finally:
            _release(s)

    def drain(self) -> list:
        """Every queued message, oldest first (does not wait)."""
        out = []
        while (x := self.try_receive()) is not None:
            out.append(x)
        return out

    def next(self, timeout: float):
        """The next message, waiting at most ``timeout`` s; None if none came."""
        deadline = time.monotonic() + timeout
        while True:
            x = self.try_receive()
            if x is not None:
                return x
            if time.monotonic() >= deadline:
                return None
            time.sleep(self._poll)

    def latest(self, timeout: float = 2.0):
        """The newest message: everything queued is read and the last kept;
        when nothing is queued, the first to come within ``timeout`` s. None
        if none came."""
        q = self.drain()
        if q:
            return q[-1]
        x = self.next(timeout)
        if x is None:
            return None
        return (self.drain() or [x])[-1]

    def iter(self, idle_timeout: float = 2.0, duration: Optional[float] = None) -> Iterator:
        """Messages as they come; stops when none came for ``idle_timeout`` s,
        or after ``duration`` s if given."""
        end = None if duration is None else time.monotonic() + duration
        while True:
            wait = idle_timeout
            if end is not None:
                left = end - time.monotonic()
                if left <= 0:
                    return
                wait = min(wait, left)
            x = self.next(wait)
            if x is None:  # idle for idle_timeout, or the duration is up
                return
            yield x

    __iter__ = iter

    def wait_for(self, pred: Callable[[Any], bool], timeout: float):
        """The first message for which ``pred`` is true within ``timeout`` s, or None."""
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            x = self.next(left)
            if x is None:
                return None
            if pred(x):
                return x
