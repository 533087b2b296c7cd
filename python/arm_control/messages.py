"""The bus messages of ``ipc-types``, re-declared in ctypes.

Each class has the fields of its Rust ``#[repr(C)]`` struct, with the same
names, in the same order, and ``type_name()`` returns the Rust
``#[type_name(...)]``: that is the name the iceoryx2 Python bindings give a
payload type, and iceoryx2 opens a service only when name, size and
alignment match the creator's. ``python/tests/test_layout.py`` compares
every class, field by field, with ``armctl layouts --json``.

Every message is plain integers, floats and bytes: whatever a peer wrote is
a value here too. Text fields are validated when read (as in Rust), never
silently replaced.
"""

from __future__ import annotations

import ctypes
import enum
from typing import Any, Dict

# ipc_types::LAYOUT_VERSION: each type name carries its own .vN.
LAYOUT_VERSION = 3

# Field capacities (ipc-types messages.rs, events.rs, state.rs, external.rs).
LAW_NAME_LEN = 32
REQUEST_TEXT = 1024
REPLY_TEXT = 16384
PLANT_REQUEST_TEXT = 256
PLANT_REPLY_TEXT = 1024
EVENT_KEY_LEN = 32
EVENT_DETAIL_LEN = 160
STATE_NUMBERS = 4096  # vocab::MAX_STATE
STATE_PARAMS_TEXT = 4096
STATE_REPLY_TEXT = 1024
EXTERNAL_PARAMS_TEXT = 1024
NOMINAL_NUMBERS = 14

# JointState / TorqueCommand flags.
FLAG_END_OF_RUN = 1
FLAG_FINAL_COMMAND = 2
FLAG_PLANT_EVENT = 4
FLAG_PLANT_FAULT = 8

# LoopTelemetry flags.
TELEMETRY_SWAP = 1
TELEMETRY_TAKEOVER = 2
TELEMETRY_STATE_BRIDGED = 4
TELEMETRY_SETPOINT_BRIDGED = 8
TELEMETRY_OVER_GRACE = 16
TELEMETRY_STAND_IN = 32

# ControlRequest flags: any other bit is refused by the daemon.
REQUEST_RESUME = 1
REQUEST_FLAGS = REQUEST_RESUME

# ExternalInput flags and ExternalOutput status.
EXTERNAL_ACTIVATE = 1
EXTERNAL_CONFIGURE = 2
EXTERNAL_FLAGS = EXTERNAL_ACTIVATE | EXTERNAL_CONFIGURE
EXTERNAL_OK = 0
EXTERNAL_LAW_ERROR = 1


class RequestKind(enum.IntEnum):
    """ControlRequest.kind (4 and 5 were save/load-state, now the state service)."""

    LIST = 0
    SWAP = 1
    SET = 2
    STATUS = 3
    RESET = 6


class PlantRequestKind(enum.IntEnum):
    SET = 0
    GET = 1


class StateRequestKind(enum.IntEnum):
    SAVE = 0
    LOAD = 1


class SafeCause(enum.IntEnum):
    """LoopTelemetry.safe_state / LoopStats.safe_state codes (vocab::SafeCause); 0 is running."""

    STALE_STATE = 1
    SETPOINT_TIMEOUT = 2
    NON_FINITE_INPUT = 3
    JOINT_LIMIT = 4
    TRACKING_ERROR = 5
    SHUTDOWN = 6
    LAW_FAULT = 7
    PLANT_FAULT = 8

    @property
    def label(self) -> str:
        """The name the Rust side prints (``stale_state``)."""
        return self.name.lower()


def safe_state_name(code: int) -> str:
    """``running`` for 0, the cause's name, or ``unknown(<code>)`` from another build."""
    if code == 0:
        return "running"
    try:
        return SafeCause(code).label
    except ValueError:
        return f"unknown({code})"


class EventSource(enum.IntEnum):
    DAEMON = 1
    PLANT = 2


class EventKind(enum.IntEnum):
    """ControlEvent.kind; ``label`` is the name in recordings (``armctl events``)."""

    SWAP_REQUESTED = 1
    SWAP_APPLIED = 2
    SWAP_REFUSED = 3
    PARAM_CHANGED = 4
    SAFE_STATE_ENTERED = 5
    SAFE_STATE_EXITED = 6
    LAW_FAULT = 7
    RESET = 8
    TAKEOVER = 9
    PLANT_CHANGE = 10

    @property
    def label(self) -> str:
        return "swap" if self is EventKind.SWAP_APPLIED else self.name.lower()


class TextError(ValueError):
    """The bytes of a text field are not acceptable (as ipc_types::TextError)."""


_u8, _u32, _u64, _i64, _f64 = (
    ctypes.c_uint8,
    ctypes.c_uint32,
    ctypes.c_uint64,
    ctypes.c_int64,
    ctypes.c_double,
)
_F2 = _f64 * 2


def _text(obj: ctypes.Structure, field: str, length: int) -> str:
    buf = getattr(obj, field)
    cap = len(buf)
    if length > cap:
        raise TextError(f"{field}_len {length} is beyond the {cap}-byte {field} field")
    raw = bytes(memoryview(buf)[:length])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as e:
        raise TextError(
            f"{field} is not valid UTF-8 (first bad byte at offset {e.start})"
        ) from None


def _set_text(obj: ctypes.Structure, field: str, text: str, *, cut: bool) -> int:
    """Writes ``text`` into a byte field, zero-filled after it; returns its length.
    ``cut``: a text too long is cut at a character boundary (as the Rust
    replies do) instead of refused."""
    buf = getattr(obj, field)
    cap = len(buf)
    data = text.encode("utf-8")
    if len(data) > cap:
        if not cut:
            raise TextError(f"{field}: {len(data)} bytes of text; the field holds {cap}")
        data = data[:cap].decode("utf-8", "ignore").encode("utf-8")
    ctypes.memset(ctypes.addressof(buf), 0, cap)
    ctypes.memmove(ctypes.addressof(buf), data, len(data))
    return len(data)


def read_text(msg: ctypes.Structure, field: str) -> str:
    """The text of a byte field cut at its length field (``text`` at
    ``text_len``, ``params`` at ``params_len``, ``detail`` at
    ``detail_len``); TextError when the length is beyond the field or the
    bytes are not UTF-8."""
    return _text(msg, field, getattr(msg, f"{field}_len"))


def write_text(msg: ctypes.Structure, field: str, text: str, cut: bool = False) -> None:
    """Writes ``text`` into a byte field (zero-filled after it) and sets its
    length field; a text too long is TextError, or with ``cut`` cut at a
    character boundary (as the Rust replies cut theirs)."""
    setattr(msg, f"{field}_len", _set_text(msg, field, text, cut=cut))


class LawName(ctypes.Structure):
    """A law's name: printable ASCII, NUL-padded to 32 bytes."""

    _fields_ = [("bytes", _u8 * LAW_NAME_LEN)]

    @staticmethod
    def type_name() -> str:
        return "arm::LawName.v1"

    @classmethod
    def of(cls, name: str) -> "LawName":
        """The name as a field; refuses what the daemon would refuse (not
        printable ASCII, longer than 32 bytes) rather than cut it."""
        data = name.encode("utf-8")
        bad = next((i for i, b in enumerate(data) if not 0x21 <= b <= 0x7E), None)
        if bad is not None:
            raise TextError(
                f"law name {name!r}: byte {bad} is 0x{data[bad]:02x}; a law name is printable ASCII"
            )
        if len(data) > LAW_NAME_LEN:
            raise TextError(f"law name {name!r} is {len(data)} bytes; at most {LAW_NAME_LEN}")
        n = cls()
        ctypes.memmove(ctypes.addressof(n.bytes), data, len(data))
        return n

    def parse(self) -> str:
        """The name, or TextError naming the bad byte (as LawName::parse)."""
        raw = bytes(self.bytes)
        n = raw.find(b"\0")
        n = LAW_NAME_LEN if n < 0 else n
        for i, b in enumerate(raw[:n]):
            if not 0x21 <= b <= 0x7E:
                raise TextError(f"law name byte {i} is 0x{b:02x}: a law name is printable ASCII")
        for i, b in enumerate(raw[n:], n):
            if b:
                raise TextError(
                    f"law name has byte 0x{b:02x} at {i} after its NUL terminator: "
                    "the padding must be all NUL"
                )
        return raw[:n].decode("ascii")

    def __str__(self) -> str:
        """The name, or ``<invalid>`` (as LawName::as_str)."""
        try:
            return self.parse()
        except TextError:
            return "<invalid>"


class JointState(ctypes.Structure):
    _fields_ = [
        ("seq", _u64),
        ("stamp_ns", _u64),
        ("t", _f64),
        ("q", _F2),
        ("qd", _F2),
        ("qdd", _F2),
        ("flags", _u32),
        ("epoch", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::JointState.v1"


class Setpoint(ctypes.Structure):
    _fields_ = [
        ("seq", _u64),
        ("t", _f64),
        ("q_d", _F2),
        ("qd_d", _F2),
        ("qdd_d", _F2),
        ("flags", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::Setpoint.v1"


class TorqueCommand(ctypes.Structure):
    _fields_ = [
        ("seq", _u64),
        ("state_seq", _u64),
        ("stamp_ns", _u64),
        ("tau", _F2),
        ("controller", LawName),
        ("flags", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::TorqueCommand.v1"


class ControlRequest(ctypes.Structure):
    _fields_ = [
        ("kind", _u32),
        ("flags", _u32),
        ("blend_ticks", _u32),
        ("law", LawName),
        ("text_len", _u32),
        ("text", _u8 * REQUEST_TEXT),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::ControlRequest.v3"

    @classmethod
    def new(cls, kind: RequestKind, law: str = "", text: str = "") -> "ControlRequest":
        """As ControlRequest::new, except that a text beyond the field is an
        error here (a cut override list is another request)."""
        r = cls()
        r.kind = int(kind)
        if law:
            r.law = LawName.of(law)
        r.text_len = _set_text(r, "text", text, cut=False)
        return r

    def get_text(self) -> str:
        return _text(self, "text", self.text_len)


class ControlReply(ctypes.Structure):
    _fields_ = [
        ("ok", _u32),
        ("text_len", _u32),
        ("tick", _u64),
        ("text", _u8 * REPLY_TEXT),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::ControlReply.v3"

    def get_text(self) -> str:
        return _text(self, "text", self.text_len)


class PlantRequest(ctypes.Structure):
    _fields_ = [
        ("kind", _u32),
        ("flags", _u32),
        ("text_len", _u32),
        ("text", _u8 * PLANT_REQUEST_TEXT),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::PlantRequest.v1"

    @classmethod
    def new(cls, kind: PlantRequestKind, text: str = "") -> "PlantRequest":
        r = cls()
        r.kind = int(kind)
        r.text_len = _set_text(r, "text", text, cut=False)
        return r

    def get_text(self) -> str:
        return _text(self, "text", self.text_len)


class PlantReply(ctypes.Structure):
    _fields_ = [
        ("ok", _u32),
        ("text_len", _u32),
        ("tick", _u64),
        ("text", _u8 * PLANT_REPLY_TEXT),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::PlantReply.v1"

    def get_text(self) -> str:
        return _text(self, "text", self.text_len)


class LearnedState(ctypes.Structure):
    _fields_ = [
        ("law", LawName),
        ("tick", _u64),
        ("n", _u32),
        ("params_len", _u32),
        ("params", _u8 * STATE_PARAMS_TEXT),
        ("state", _f64 * STATE_NUMBERS),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::LearnedState.v1"

    def get_params(self) -> str:
        return _text(self, "params", self.params_len)

    def numbers(self) -> list:
        if self.n > STATE_NUMBERS:
            raise TextError(f"n = {self.n} numbers is beyond the {STATE_NUMBERS}-number state field")
        return list(self.state[: self.n])


class StateRequest(ctypes.Structure):
    _fields_ = [
        ("kind", _u32),
        ("flags", _u32),
        ("blend_ticks", _u32),
        ("_pad", _u32),
        ("state", LearnedState),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::StateRequest.v1"


class StateReply(ctypes.Structure):
    _fields_ = [
        ("ok", _u32),
        ("text_len", _u32),
        ("tick", _u64),
        ("text", _u8 * STATE_REPLY_TEXT),
        ("state", LearnedState),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::StateReply.v1"

    def get_text(self) -> str:
        return _text(self, "text", self.text_len)


class DistNs(ctypes.Structure):
    _fields_ = [
        ("count", _u64),
        ("p50", _u64),
        ("p99", _u64),
        ("p999", _u64),
        ("max", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::DistNs.v1"


class GapCounts(ctypes.Structure):
    _fields_ = [
        ("bridged", _u64),
        ("over_grace", _u64),
        ("max_ns", _u64),
        ("latched", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::GapCounts.v1"


class LoopTelemetry(ctypes.Structure):
    _fields_ = [
        ("tick", _u64),
        ("wake_ns", _u64),
        ("state_seq", _u64),
        ("t", _f64),
        ("wake_lateness_ns", _i64),
        ("period_ns", _i64),
        ("compute_ns", _u64),
        ("state_age_ns", _u64),
        ("e", _F2),
        ("tau", _F2),
        ("controller", LawName),
        ("safe_state", _u32),
        ("flags", _u32),
        ("deadline_misses", _u64),
        ("missing_setpoints", _u64),
        ("work_ns", _u64),
        ("torque_step", _F2),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::LoopTelemetry.v2"


class LoopStats(ctypes.Structure):
    _fields_ = [
        ("tick", _u64),
        ("t", _f64),
        ("controller", LawName),
        ("e", _F2),
        ("max_abs_e", _F2),
        ("wake_lateness", DistNs),
        ("period", DistNs),
        ("compute", DistNs),
        ("state_age", DistNs),
        ("work", DistNs),
        ("deadline_misses", _u64),
        ("swaps", _u64),
        ("state_gaps", GapCounts),
        ("setpoint_gaps", GapCounts),
        ("dropped_records", _u64),
        ("rejected_messages", _u64),
        ("publish_failures", _u64),
        ("safe_state", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::LoopStats.v2"


class ControlEvent(ctypes.Structure):
    _fields_ = [
        ("seq", _u64),
        ("epoch", _u64),
        ("tick", _u64),
        ("stamp_ns", _u64),
        ("source", _u32),
        ("kind", _u32),
        ("law", LawName),
        ("other", LawName),
        ("key", _u8 * EVENT_KEY_LEN),
        ("old", _f64),
        ("new", _f64),
        ("values", _F2),
        ("detail_len", _u32),
        ("_pad", _u32),
        ("detail", _u8 * EVENT_DETAIL_LEN),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::ControlEvent.v1"

    def kind_name(self) -> str:
        """The kind's name (``swap``, ``param_changed``...), or ``unknown(<code>)``."""
        try:
            return EventKind(self.kind).label
        except ValueError:
            return f"unknown({self.kind})"

    def source_name(self) -> str:
        try:
            return EventSource(self.source).name.lower()
        except ValueError:
            return f"unknown({self.source})"

    def key_str(self):
        """The key up to its first NUL; None if it is not UTF-8 (as key_str)."""
        raw = bytes(self.key).split(b"\0", 1)[0]
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError:
            return None

    def detail_str(self):
        """The detail text; None if its length is out of range or not UTF-8."""
        try:
            return _text(self, "detail", self.detail_len)
        except TextError:
            return None


class ExternalInput(ctypes.Structure):
    """One tick's input to the external law (ipc-types external.rs)."""

    _fields_ = [
        ("tick", _u64),
        ("seq", _u64),
        ("flags", _u32),
        ("params_len", _u32),
        ("t", _f64),
        ("dt", _f64),
        ("q", _F2),
        ("qd", _F2),
        ("qdd", _F2),
        ("q_d", _F2),
        ("qd_d", _F2),
        ("qdd_d", _F2),
        ("kp", _F2),
        ("kv", _F2),
        ("nominal", _f64 * NOMINAL_NUMBERS),
        ("params", _u8 * EXTERNAL_PARAMS_TEXT),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::ExternalInput.v1"

    def get_params(self) -> str:
        return _text(self, "params", self.params_len)


class ExternalOutput(ctypes.Structure):
    """The law process's answer to one ExternalInput."""

    _fields_ = [
        ("tick", _u64),
        ("tau", _F2),
        ("status", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        return "arm::ExternalOutput.v1"


#: Every message class, in the order of ``ipc_types::layout::all()``.
ALL = (
    LawName,
    JointState,
    Setpoint,
    TorqueCommand,
    ControlRequest,
    ControlReply,
    PlantRequest,
    PlantReply,
    LearnedState,
    StateRequest,
    StateReply,
    DistNs,
    GapCounts,
    LoopTelemetry,
    LoopStats,
    ControlEvent,
    ExternalInput,
    ExternalOutput,
)

# Byte fields holding text, with the field that holds their length: read as
# str by as_dict.
_TEXT_LEN = {"text": "text_len", "params": "params_len", "detail": "detail_len"}


def as_dict(msg: ctypes.Structure) -> Dict[str, Any]:
    """A message as plain Python values (for a notebook or JSON): number
    arrays as lists, law names and texts as str (``<invalid>`` / None when
    a peer's bytes are not valid), nested messages as dicts; padding left out.
    A LearnedState's numbers are cut at ``n``."""
    out: Dict[str, Any] = {}
    for name, typ in msg._fields_:
        if name == "_pad":
            continue
        v = getattr(msg, name)
        if isinstance(v, LawName):
            out[name] = str(v)
        elif isinstance(v, ctypes.Structure):
            out[name] = as_dict(v)
        elif isinstance(v, ctypes.Array):
            if name in _TEXT_LEN and hasattr(msg, _TEXT_LEN[name]):
                try:
                    out[name] = _text(msg, name, getattr(msg, _TEXT_LEN[name]))
                except TextError:
                    out[name] = None
            elif name == "key" and isinstance(msg, ControlEvent):
                out[name] = msg.key_str()
            elif name == "state" and isinstance(msg, LearnedState):
                out[name] = list(v[: min(msg.n, STATE_NUMBERS)])
            else:
                out[name] = list(v)
        else:
            out[name] = v
    if isinstance(msg, ControlEvent):
        out["kind_name"] = msg.kind_name()
        out["source_name"] = msg.source_name()
    if isinstance(msg, (LoopTelemetry, LoopStats)):
        out["safe_state_name"] = safe_state_name(msg.safe_state)
    return out
