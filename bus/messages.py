"""Every message of the bus: one frozen dataclass per key, encode and decode side by side.

A payload is a msgpack map ``{"_t": <type>, "_v": <version>, <field>: <value>, ...}``.
:func:`decode` checks the type tag, the version and every field's type; anything else
raises :class:`bus.errors.MessageError`, which every receiving loop counts and drops
(see :class:`RejectCounter`): a malformed payload never escapes a loop as an exception.

Every message carries ``seq``, a per-publisher sequence number, so a recorder can tell
messages lost in transport (a gap in ``seq``) from messages it failed to keep.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields
from itertools import chain
from typing import Any, Callable, ClassVar, Mapping

import msgpack

from bus.errors import MessageError

__all__ = [
    "Message",
    "encode_fields",
    "Clock",
    "WorldState",
    "Sense",
    "Link",
    "Uplink",
    "Status",
    "Event",
    "YieldNotice",
    "FormationHeading",
    "BaseReceived",
    "Control",
    "ProcessStats",
    "MESSAGE_TYPES",
    "encode",
    "decode",
    "decode_as",
    "decode_fields",
    "RejectCounter",
]

Check = Callable[[Any, str], Any]


def _fail(name: str, problem: str) -> MessageError:
    return MessageError(f"field '{name}': {problem}")


# Every check has a fast path for what our own encoder produces (exact ``int``,
# ``float``, ``bool``, ``str`` and lists of them), tested with ``type(v) is T`` and no
# per-element call: decoding is on every message's path (a 12-neighbour sense went
# from 67 to about 15 µs). Anything else takes the slow path, which gives the exact
# complaint with the element's index.

def _int(value: Any, name: str) -> int:
    if type(value) is int:
        return value
    if isinstance(value, bool) or not isinstance(value, int):
        raise _fail(name, f"expected an integer, got {type(value).__name__}")
    return value


def _float(value: Any, name: str) -> float:
    if type(value) is float and value == value:  # value != value only for NaN
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(name, f"expected a number, got {type(value).__name__}")
    value = float(value)
    if math.isnan(value):
        raise _fail(name, "is NaN")
    return value


def _str(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise _fail(name, f"expected a string, got {type(value).__name__}")
    return value


def _bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise _fail(name, f"expected a boolean, got {type(value).__name__}")
    return value


def _optional(inner: Check) -> Check:
    def check(value: Any, name: str) -> Any:
        return None if value is None else inner(value, name)

    return check


_FLOAT_ONLY = frozenset({float})
_LIST_ONLY = frozenset({list})


def _all_floats(values: Any) -> bool:
    """Every element an exact, non-NaN ``float`` (the fast path's test).

    Both passes run in C (``map`` over builtins): a sense checks a dozen such lists.
    """
    return set(map(type, values)) <= _FLOAT_ONLY and not any(map(math.isnan, values))


def _all_of(values: Any, kind: type) -> bool:
    return set(map(type, values)) <= {kind}


def _fast_element_test(inner: Check) -> Callable[[Any], bool] | None:
    if inner is _float:
        return _all_floats
    kind = {_int: int, _bool: bool, _str: str}.get(inner)
    return None if kind is None else (lambda values: _all_of(values, kind))


def _list(inner: Check) -> Check:
    fast = _fast_element_test(inner)

    def check(value: Any, name: str) -> tuple:
        if not isinstance(value, (list, tuple)):
            raise _fail(name, f"expected a list, got {type(value).__name__}")
        if fast is not None and fast(value):
            return tuple(value)
        return tuple(inner(v, f"{name}[{i}]") for i, v in enumerate(value))

    return check


def _vector(width: int) -> Check:
    def check(value: Any, name: str) -> tuple[float, ...]:
        if not isinstance(value, (list, tuple)) or len(value) != width:
            raise _fail(name, f"expected a list of {width} numbers")
        if _all_floats(value):
            return tuple(value)
        return tuple(_float(v, f"{name}[{i}]") for i, v in enumerate(value))

    return check


def _rows(width: int) -> Check:
    slow = _list(_vector(width))

    def check(value: Any, name: str) -> tuple:
        if (type(value) is list and set(map(type, value)) <= _LIST_ONLY and set(map(len, value)) <= {width}
                and _all_floats(list(chain.from_iterable(value)))):
            return tuple(map(tuple, value))
        return slow(value, name)

    return check


def _scalars(value: Any, name: str) -> dict:
    if not isinstance(value, dict):
        raise _fail(name, f"expected a map, got {type(value).__name__}")
    out = {}
    for k, v in value.items():
        _str(k, f"{name} key")
        if isinstance(v, (bool, str)) or v is None:
            out[k] = v
        else:
            out[k] = _float(v, f"{name}.{k}")
    return out


@dataclass(frozen=True)
class Message:
    """Base of all messages: ``seq`` is the publisher's sequence number on its key."""

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    SCHEMA: ClassVar[Mapping[str, Check]] = {}
    DOC: ClassVar[str] = ""

    def to_wire(self) -> dict[str, Any]:
        """The payload as a plain map (msgpack packs tuples as arrays: no conversion needed)."""
        out: dict[str, Any] = {"_t": self.TYPE, "_v": self.VERSION}
        for name in _field_names(type(self)):
            out[name] = getattr(self, name)
        return out


_FIELD_NAMES: dict[type, tuple[str, ...]] = {}


def _field_names(cls: type) -> tuple[str, ...]:
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = tuple(f.name for f in fields(cls))
    return names


@dataclass(frozen=True)
class Clock(Message):
    """The GPS-like clock (thesis §4.5.1): every agent plans from the same instant."""

    TYPE: ClassVar[str] = "clock"
    DOC: ClassVar[str] = "tick k and simulated time t [s] of the tick the world is about to integrate"
    seq: int
    k: int
    t: float
    dt: float
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "k": _int, "t": _float, "dt": _float}


@dataclass(frozen=True)
class WorldState(Message):
    """All bodies at tick k, and the world's own safety counts so far."""

    TYPE: ClassVar[str] = "world_state"
    DOC: ClassVar[str] = (
        "ids; poses (x [m], y [m], theta [rad]); velocities (vx, vy [m/s], omega [rad/s]); "
        "alive (token present); cumulative contact counts; smallest surface gap this tick [m]; "
        "cumulative missed commands; wall-clock timing of the previous tick [ms] (publish, wait, physics); "
        "bytes each agent offered the radio during the previous tick (relayed from its status); "
        "each dynamic car's wheel speed [m/s] (its speed state, signed along the heading)"
    )
    seq: int
    k: int
    t: float
    ids: tuple[int, ...]
    poses: tuple[tuple[float, float, float], ...]
    velocities: tuple[tuple[float, float, float], ...]
    alive: tuple[bool, ...]
    contacts_agent_agent: int
    contacts_agent_obstacle: int
    min_gap_m: float
    deadline_misses: int
    timing: dict = field(default_factory=dict)
    offered_bytes: tuple[int, ...] = ()
    wheel_speeds: tuple[float, ...] = ()
    SCHEMA: ClassVar[Mapping[str, Check]] = {
        "seq": _int,
        "k": _int,
        "t": _float,
        "ids": _list(_int),
        "poses": _rows(3),
        "velocities": _rows(3),
        "alive": _list(_bool),
        "contacts_agent_agent": _int,
        "contacts_agent_obstacle": _int,
        "min_gap_m": _float,
        "deadline_misses": _int,
        "timing": _scalars,
        "offered_bytes": _list(_int),
        "wheel_speeds": _list(_float),
    }


@dataclass(frozen=True)
class Sense(Message):
    """What agent ``id`` senses at tick k: its own pose (GPS) and bodies within r_max."""

    TYPE: ClassVar[str] = "sense"
    DOC: ClassVar[str] = (
        "own pose (x, y [m], theta [rad]) and velocity; ids, positions [m] and radii [m] "
        "of the bodies within r_max, whether each is yielding (its yield notice of an "
        "earlier tick covers this one), their headings [rad] (a car's extent is seen) and "
        "whether each is silent: its robot's liveliness token was gone when the tick was "
        "published (dead, or frozen past the lease), so its body will not move; a dynamic "
        "car's own wheel speed [m/s] (odometry: the ground's drift is not in it)"
    )
    seq: int
    k: int
    t: float
    id: int
    pose: tuple[float, float, float]
    velocity: tuple[float, float, float]
    neighbor_ids: tuple[int, ...]
    neighbor_positions: tuple[tuple[float, float], ...]
    neighbor_radii: tuple[float, ...]
    neighbor_yielding: tuple[bool, ...] = ()
    neighbor_headings: tuple[float, ...] = ()
    neighbor_silent: tuple[bool, ...] = ()
    wheel_speed: float | None = None
    SCHEMA: ClassVar[Mapping[str, Check]] = {
        "seq": _int,
        "k": _int,
        "t": _float,
        "id": _int,
        "pose": _vector(3),
        "velocity": _vector(3),
        "neighbor_ids": _list(_int),
        "neighbor_positions": _rows(2),
        "neighbor_radii": _list(_float),
        "neighbor_yielding": _list(_bool),
        "neighbor_headings": _list(_float),
        "neighbor_silent": _list(_bool),
        "wheel_speed": _optional(_float),
    }


@dataclass(frozen=True)
class Link(Message):
    """The radio's view of agent ``id``'s link at tick k (only what it could measure)."""

    TYPE: ClassVar[str] = "link"
    DOC: ClassVar[str] = (
        "measured RSSI [dBm, whole dB] (None: no link), SNR [dB], PRR, capacity [bit/s], "
        "bytes delivered to the base station in the last tick"
    )
    seq: int
    k: int
    t: float
    id: int
    rssi_dbm: int | None
    snr_db: float
    prr: float
    capacity_bps: float
    delivered_bytes: int
    SCHEMA: ClassVar[Mapping[str, Check]] = {
        "seq": _int,
        "k": _int,
        "t": _float,
        "id": _int,
        "rssi_dbm": _optional(_int),
        "snr_db": _float,
        "prr": _float,
        "capacity_bps": _float,
        "delivered_bytes": _int,
    }


@dataclass(frozen=True)
class Uplink(Message):
    """Bytes agent ``id`` offers from its buffer at tick k."""

    TYPE: ClassVar[str] = "uplink"
    DOC: ClassVar[str] = "bytes offered from the agent's buffer this tick"
    seq: int
    k: int
    id: int
    offered_bytes: int
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "k": _int, "id": _int, "offered_bytes": _int}


CMD_KINDS = ("velocity", "unicycle", "car", "accel")


def _cmd_kind(value: Any, name: str) -> str:
    value = _str(value, name)
    if value not in CMD_KINDS:
        raise _fail(name, f"must be one of {CMD_KINDS}")
    return value


@dataclass(frozen=True)
class Status(Message):
    """What agent ``id`` decided at tick k: the command, and the behavior state behind it.

    One message per agent and tick carries both (version 2; until then a separate
    ``cmd`` message carried the command): a single put per tick, and the command and the
    state that explains it can never arrive apart. The world acts on the command fields;
    ``cmd_kind`` says how ``u`` reads: ``velocity`` (vx, vy [m/s]), ``unicycle``
    (v [m/s], omega [rad/s]), ``car`` (v [m/s], steering [rad]), ``accel``
    (a [m/s^2], steering [rad]).
    """

    TYPE: ClassVar[str] = "status"
    VERSION: ClassVar[int] = 2
    DOC: ClassVar[str] = (
        "the command of tick k: cmd_kind (velocity|unicycle|car|accel) and its two inputs u; "
        "yield_until: the last tick the agent stands still yielding (§4.3.3), -1 if it does not yield; "
        "offered_bytes: what it offers the radio from its buffer during the tick (also on uplink). "
        "Then the behavior state behind it: behavior name, mode, waypoint [m] (None when not "
        "planning), safe region (polygon vertices [m]), buffer [bytes], lag [m], and "
        "behavior-specific scalars"
    )
    seq: int
    k: int
    t: float
    id: int
    cmd_kind: str
    u: tuple[float, float]
    yield_until: int
    offered_bytes: int
    behavior: str
    mode: str
    waypoint: tuple[float, float] | None
    safe_region: tuple[tuple[float, float], ...]
    buffer_bytes: int
    lag_m: float
    extra: dict = field(default_factory=dict)
    SCHEMA: ClassVar[Mapping[str, Check]] = {
        "seq": _int,
        "k": _int,
        "t": _float,
        "id": _int,
        "cmd_kind": _cmd_kind,
        "u": _vector(2),
        "yield_until": _int,
        "offered_bytes": _int,
        "behavior": _str,
        "mode": _str,
        "waypoint": _optional(_vector(2)),
        "safe_region": _rows(2),
        "buffer_bytes": _int,
        "lag_m": _float,
        "extra": _scalars,
    }


@dataclass(frozen=True)
class Event(Message):
    """Something the orchestrator did or saw: launch, death, kill, restart, end."""

    TYPE: ClassVar[str] = "event"
    DOC: ClassVar[str] = "wall time [s since run start], last tick seen, kind, target, details"
    seq: int
    wall_s: float
    k: int
    kind: str
    target: str
    detail: dict = field(default_factory=dict)
    SCHEMA: ClassVar[Mapping[str, Check]] = {
        "seq": _int,
        "wall_s": _float,
        "k": _int,
        "kind": _str,
        "target": _str,
        "detail": _scalars,
    }


@dataclass(frozen=True)
class YieldNotice(Message):
    """Deadlock yielding (thesis §4.3.3): agent ``id`` stands still through tick ``until_k``."""

    TYPE: ClassVar[str] = "yield"
    DOC: ClassVar[str] = "the yielding agent and the last tick it stands still"
    seq: int
    k: int
    id: int
    until_k: int
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "k": _int, "id": _int, "until_k": _int}


@dataclass(frozen=True)
class FormationHeading(Message):
    """Operator steering of the linear weight (4.14): heading alpha [rad]."""

    TYPE: ClassVar[str] = "formation_heading"
    DOC: ClassVar[str] = "heading alpha [rad] of the formation's linear weight"
    seq: int
    alpha: float
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "alpha": _float}


@dataclass(frozen=True)
class BaseReceived(Message):
    """The base station's received byte totals per agent at tick k."""

    TYPE: ClassVar[str] = "base_received"
    DOC: ClassVar[str] = "agent ids and total bytes received from each"
    seq: int
    k: int
    ids: tuple[int, ...]
    total_bytes: tuple[int, ...]
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "k": _int, "ids": _list(_int), "total_bytes": _list(_int)}


@dataclass(frozen=True)
class Control(Message):
    """Orchestrator -> every process: ``stop`` ends the run."""

    TYPE: ClassVar[str] = "control"
    DOC: ClassVar[str] = "command (stop)"
    seq: int
    command: str
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "command": _str}


@dataclass(frozen=True)
class ProcessStats(Message):
    """What a process counted, sent once as it stops."""

    TYPE: ClassVar[str] = "process_stats"
    DOC: ClassVar[str] = ("role, id, payloads rejected (did not decode or validate) by reason, "
                          "the CPU time the process used [s] (all its threads, zenoh's included), and "
                          "the part of it since its first tick [s] (0 if it never ticked): start-up excluded")
    seq: int
    role: str
    ident: str
    rejected: int
    by_reason: dict = field(default_factory=dict)
    cpu_s: float = 0.0
    cpu_ticking_s: float = 0.0
    SCHEMA: ClassVar[Mapping[str, Check]] = {"seq": _int, "role": _str, "ident": _str, "rejected": _int,
                                             "by_reason": _scalars, "cpu_s": _float, "cpu_ticking_s": _float}


MESSAGE_TYPES: dict[str, type[Message]] = {
    cls.TYPE: cls
    for cls in (
        Clock,
        WorldState,
        Sense,
        Link,
        Uplink,
        Status,
        Event,
        YieldNotice,
        FormationHeading,
        BaseReceived,
        Control,
        ProcessStats,
    )
}

_packer = msgpack.Packer(use_bin_type=True)


def encode(message: Message) -> bytes:
    """msgpack bytes of ``message``."""
    return _packer.pack(message.to_wire())


_REQUIRED = object()  # a field without default
_WIRE_FIELDS: dict[type, tuple[tuple[str, Any, Callable[[], Any] | None], ...]] = {}


def _wire_fields(cls: type[Message]) -> tuple[tuple[str, Any, Callable[[], Any] | None], ...]:
    """(name, default or _REQUIRED, default factory or None) of each field, in order."""
    table = _WIRE_FIELDS.get(cls)
    if table is None:
        from dataclasses import MISSING

        table = _WIRE_FIELDS[cls] = tuple(
            (f.name, _REQUIRED if f.default is MISSING else f.default,
             None if f.default_factory is MISSING else f.default_factory)
            for f in fields(cls))
    return table


def encode_fields(cls: type[Message], **values: Any) -> bytes:
    """The bytes of ``encode(cls(**values))``, without building the message object.

    For the world's and the radio's publishers, which send a hundred messages a tick: the
    frozen dataclass and its ``to_wire`` were a fifth of the world's publishing. Fields left
    out take their defaults; an unknown or missing field raises TypeError as ``cls`` would.
    """
    out: dict[str, Any] = {"_t": cls.TYPE, "_v": cls.VERSION}
    given = 0
    for name, default, factory in _wire_fields(cls):
        if name in values:
            out[name] = values[name]
            given += 1
        elif factory is not None:
            out[name] = factory()
        elif default is not _REQUIRED:
            out[name] = default
        else:
            raise TypeError(f"{cls.__name__}: missing field {name!r}")
    if given != len(values):
        unknown = sorted(set(values) - {name for name, _, _ in _wire_fields(cls)})
        raise TypeError(f"{cls.__name__}: unknown fields {unknown}")
    return _packer.pack(out)


_DEFAULTS: dict[type, frozenset[str]] = {}


def _defaults(cls: type[Message]) -> frozenset[str]:
    """Fields of ``cls`` that have a default (and so may be missing from a payload)."""
    names = _DEFAULTS.get(cls)
    if names is None:
        from dataclasses import MISSING

        names = frozenset(f.name for f in fields(cls)
                          if f.default is not MISSING or f.default_factory is not MISSING)
        _DEFAULTS[cls] = names
    return names


def decode(payload: bytes) -> Message:
    """Decode and validate a payload; raise :class:`MessageError` on anything wrong."""
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"not msgpack: {exc.__class__.__name__}") from None
    if not isinstance(raw, dict):
        raise MessageError(f"expected a map, got {type(raw).__name__}")
    kind = raw.get("_t")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise MessageError(f"unknown message type {kind!r}")
    if raw.get("_v") != cls.VERSION:
        raise MessageError(f"{kind}: unsupported version {raw.get('_v')!r} (expected {cls.VERSION})")
    values = {}
    optional = _defaults(cls)
    for name, check in cls.SCHEMA.items():
        if name not in raw:
            if name in optional:  # added later with a default: older payloads lack it
                continue
            raise MessageError(f"{kind}: missing field '{name}'")
        try:
            values[name] = check(raw[name], name)
        except MessageError as exc:
            raise MessageError(f"{kind}: {exc}") from None
    return cls(**values)


def decode_as(payload: bytes, cls: type[Message]) -> Message:
    """Decode and require the message to be of type ``cls``."""
    message = decode(payload)
    if not isinstance(message, cls):
        raise MessageError(f"expected {cls.TYPE}, got {message.TYPE}")
    return message


def decode_fields(payload: bytes, cls: type[Message], names: tuple[str, ...]) -> tuple:
    """The checked values of the fields ``names`` of a ``cls`` payload, in that order.

    For a reader that acts on a few fields of a long message (the world reads the command
    of each ``status``, not its safe region): type, version and the named fields are
    checked as :func:`decode` checks them, the rest is left to the log's readers. Raises
    :class:`MessageError` as :func:`decode` does; no message object is built.
    """
    try:
        raw = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types on garbage
        raise MessageError(f"not msgpack: {exc.__class__.__name__}") from None
    if not isinstance(raw, dict):
        raise MessageError(f"expected a map, got {type(raw).__name__}")
    if raw.get("_t") != cls.TYPE:
        raise MessageError(f"expected {cls.TYPE}, got {raw.get('_t')!r}")
    if raw.get("_v") != cls.VERSION:
        raise MessageError(f"{cls.TYPE}: unsupported version {raw.get('_v')!r} (expected {cls.VERSION})")
    schema = cls.SCHEMA
    values = []
    for name in names:
        if name not in raw:
            raise MessageError(f"{cls.TYPE}: missing field '{name}'")
        try:
            values.append(schema[name](raw[name], name))
        except MessageError as exc:
            raise MessageError(f"{cls.TYPE}: {exc}") from None
    return tuple(values)


class RejectCounter:
    """Counts payloads a loop dropped, by reason (the first words of the error).

    Counting happens on zenoh's callback threads, so the counter takes a lock.
    """

    def __init__(self) -> None:
        import threading

        self.total = 0
        self.by_reason: dict[str, int] = {}
        self._lock = threading.Lock()
        self._cpu_at_first_tick: float | None = None

    def reject(self, error: Exception) -> None:
        reason = str(error).split(":")[0][:40]
        with self._lock:
            self.total += 1
            self.by_reason[reason] = self.by_reason.get(reason, 0) + 1

    def mark_first_tick(self) -> None:
        """Note the process's CPU time at its first tick (later calls do nothing).

        What a process spends after it is the cost of running (``cpu_ticking_s``); before,
        start-up: imports already paid by the launcher, loading the navigation function,
        opening the session. A short run's total would otherwise mix the two.
        """
        if self._cpu_at_first_tick is None:
            self._cpu_at_first_tick = time.process_time()

    def report(self, role: str, ident: int | str) -> "ProcessStats":
        """The counts as a :class:`ProcessStats` message."""
        now = time.process_time()
        first = self._cpu_at_first_tick
        with self._lock:
            return ProcessStats(seq=0, role=role, ident=str(ident), rejected=self.total,
                                by_reason=dict(self.by_reason), cpu_s=now,
                                cpu_ticking_s=0.0 if first is None else now - first)

    def decode(self, payload: bytes, cls: type[Message]) -> Message | None:
        """Decode as ``cls``, or count the rejection and return None."""
        try:
            return decode_as(payload, cls)
        except MessageError as exc:
            self.reject(exc)
            return None

    def decode_fields(self, payload: bytes, cls: type[Message], names: tuple[str, ...]) -> tuple | None:
        """:func:`decode_fields`, or count the rejection and return None."""
        try:
            return decode_fields(payload, cls, names)
        except MessageError as exc:
            self.reject(exc)
            return None
