"""Every message of the bus: one frozen ``msgspec.Struct`` per key, encode and decode side by side.

A payload is a msgpack map ``{"_t": <type>, "_v": <version>, "seq": ..., <field>: <value>, ...}``.
:func:`decode` checks the type tag, the version and every field's type; anything else
raises :class:`commflock.bus.errors.MessageError`, which every receiving loop counts and drops
(see :class:`RejectCounter`): a malformed payload never escapes a loop as an exception.

Decoding and checking run in C (msgspec validates while it parses): every process
decodes every message it receives, and the pure-Python checks of the first versions were
the larger part of a robot's CPU per tick (a sense: 17 µs to parse, 60 more to check, on
a quiet machine; msgspec does both in 3). The payload bytes are the same as before.

Every message carries ``seq``, a per-publisher sequence number, so a recorder can tell
messages lost in transport (a gap in ``seq``) from messages it failed to keep; the
publishers number them through :class:`commflock.bus.publish.SequencedPublishers`.

Each control action of the orchestrator (``Stop``, ``StopRecorder``, ``Resume``) and each
request of the operator (``FaultRequest``, ``FormationHeading``) is a type of its own on a
key of its own (:mod:`commflock.bus.keys`): a receiver subscribes to what it acts on and
decodes that one type; no command string is parsed anywhere.
"""

from __future__ import annotations

import os
import re
import sys
import time
from typing import Annotated, Any, ClassVar, Literal, Union

import msgspec

from commflock.bus.errors import MessageError
from commflock.bus.faults import PROCESS_NAME, FaultAction

__all__ = [
    "Message",
    "encode_fields",
    "Clock",
    "WorldState",
    "Sense",
    "Link",
    "Status",
    "R2RFrame",
    "R2R_FAMILIES",
    "Inbox",
    "R2RFrames",
    "Logged",
    "WorldLog",
    "Event",
    "FormationHeading",
    "BaseReceived",
    "Stop",
    "StopRecorder",
    "STOP_IDLE_S",
    "statuses_in_world_log",
    "Resume",
    "FaultRequest",
    "ProcessStats",
    "Unresponsive",
    "MESSAGE_TYPES",
    "RETIRED_TYPES",
    "RetiredMessage",
    "CMD_KINDS",
    "encode",
    "decode",
    "decode_as",
    "decoder_of",
    "refusal",
    "RejectCounter",
]

#: A number that is not NaN: NaN fails every comparison, so a lower bound at the most
#: negative float refuses it (and -inf, which no message has a use for); an integer on
#: the wire is read as a float, a boolean is refused.
Real = Annotated[float, msgspec.Meta(ge=-sys.float_info.max)]
#: a process id (Linux's pid_max is at most 2**22)
Pid = Annotated[int, msgspec.Meta(ge=0, lt=2**31)]
#: the most processes one message may name (a run of the largest swarm, with room)
MAX_PROCESSES = 100_000
#: the values of the behavior- and event-specific maps (``Status.extra`` ...)
Scalar = Union[Real, bool, str, None]
Scalars = dict[str, Scalar]

CMD_KINDS = ("velocity", "unicycle", "car", "accel")
#: the robot-to-robot message families (docs/messages.md, "Robot-to-robot messages")
R2R_FAMILIES = ("yield", "heading", "relay", "snr", "beacon", "data")
R2RFamily = Literal["yield", "heading", "relay", "snr", "beacon", "data"]
#: a field left out of the payload unless set (``msgspec.UNSET``): an ``ideal`` run's bytes
#: are those of a run without robot-to-robot radio
Unset = msgspec.UnsetType
CmdKind = Literal["velocity", "unicycle", "car", "accel"]


class Message(msgspec.Struct, frozen=True, kw_only=True, tag_field="_t"):
    """Base of all messages: ``seq`` is the publisher's sequence number on its key.

    ``_v`` is the version (a ``Literal``: a payload of another version is refused by
    name); ``TYPE`` and ``VERSION`` are the tag and version as class attributes.
    """

    TYPE: ClassVar[str] = ""
    VERSION: ClassVar[int] = 1
    DOC: ClassVar[str] = ""
    _v: Literal[1] = 1
    seq: int

    def to_wire(self) -> dict[str, Any]:
        """The payload as a plain map (type and version first; arrays as lists, bytes as bytes)."""
        return msgspec.to_builtins(self, builtin_types=(bytes,))


class Clock(Message, tag="clock", kw_only=True):
    """The GPS-like clock (thesis §4.5.1): every agent plans from the same instant."""

    DOC: ClassVar[str] = "tick k and simulated time t [s] of the tick the world is about to integrate"
    k: int
    t: Real
    dt: Real


class WorldState(Message, tag="world_state", kw_only=True):
    """All bodies at tick k, and the world's own safety counts so far."""

    DOC: ClassVar[str] = (
        "ids; poses (x [m], y [m], theta [rad]); velocities (vx, vy [m/s], omega [rad/s]); "
        "alive (token present); cumulative contact counts; smallest surface gap this tick [m]; "
        "cumulative missed commands; wall-clock timing of the previous tick [ms] (publish, wait, physics); "
        "bytes each agent offered the radio during the previous tick (relayed from its status); "
        "each dynamic car's wheel speed [m/s] (its speed state, signed along the heading); "
        "the seq of each agent's status whose command the previous tick integrated (-1: braked)"
    )
    k: int
    t: Real
    ids: tuple[int, ...]
    poses: tuple[tuple[Real, Real, Real], ...]
    velocities: tuple[tuple[Real, Real, Real], ...]
    alive: tuple[bool, ...]
    contacts_agent_agent: int
    contacts_agent_obstacle: int
    min_gap_m: Real
    deadline_misses: int
    timing: Scalars = {}
    offered_bytes: tuple[int, ...] = ()
    wheel_speeds: tuple[Real, ...] = ()
    # Which status the world acted on: a tick planned twice (a restarted world republishes
    # it) leaves two statuses of one k in the log, and only this tells them apart. Optional,
    # so logs written before it still decode.
    applied: tuple[int, ...] = ()
    # robot_to_robot = "radio" only: the frames the statuses of tick k - 1 offered, sender from its key
    frames: "tuple[R2RFrame, ...] | Unset" = msgspec.UNSET


class R2RFrame(msgspec.Struct, frozen=True, array_like=True):
    """One robot-to-robot frame offered during a tick (relayed by the world to the radio).

    ``sender`` is the agent whose key the status came on (never a payload field); ``to``
    is -1 for a broadcast to the sender's neighbours (within its ``r_max_m``), else one
    agent. ``value`` and ``stamp`` read by family: ``yield`` (the last tick yielding, the
    tick announced), ``heading`` (alpha [rad], the tick the leader set it), ``relay``
    (bytes, 0), ``snr`` (SNR [dB], the tick measured), ``beacon`` (the sender's route
    metric to a destination, that destination's id; -1: no route) and ``data`` (bytes,
    their destination's id).
    """

    family: R2RFamily
    sender: int
    to: int
    value: Real
    stamp: int


class Sense(Message, tag="sense", kw_only=True):
    """What agent ``id`` senses at tick k: its own pose (GPS) and bodies within r_max."""

    DOC: ClassVar[str] = (
        "own pose (x, y [m], theta [rad]) and velocity; ids, positions [m] and radii [m] "
        "of the bodies within r_max, whether each is yielding (the yield_until of its "
        "status of an earlier tick covers this one), their headings [rad] (a car's extent is seen) and "
        "whether each is silent: its robot's liveliness token was gone when the tick was "
        "published (dead, or frozen: past its lease or its deadlines), so its body will not move; a dynamic "
        "car's own wheel speed [m/s] (odometry: the ground's drift is not in it)"
    )
    k: int
    t: Real
    id: int
    pose: tuple[Real, Real, Real]
    velocity: tuple[Real, Real, Real]
    neighbor_ids: tuple[int, ...]
    neighbor_positions: tuple[tuple[Real, Real], ...]
    neighbor_radii: tuple[Real, ...]
    neighbor_yielding: tuple[bool, ...] = ()
    neighbor_headings: tuple[Real, ...] = ()
    neighbor_silent: tuple[bool, ...] = ()
    wheel_speed: Real | None = None


class Link(Message, tag="link", kw_only=True):
    """The radio's view of agent ``id``'s link at tick k (only what it could measure)."""

    DOC: ClassVar[str] = (
        "measured RSSI [dBm, whole dB] (None: no link), SNR [dB], PRR, capacity [bit/s], "
        "bytes delivered to the base station in the last tick"
    )
    k: int
    t: Real
    id: int
    rssi_dbm: int | None
    snr_db: Real
    prr: Real
    capacity_bps: Real
    delivered_bytes: int


class Status(Message, tag="status", kw_only=True):
    """What agent ``id`` decided at tick k: the command, and the behavior state behind it.

    One message per agent and tick carries both (version 2; until then a separate
    ``cmd`` message carried the command): a single put per tick, and the command and the
    state that explains it can never arrive apart. The world acts on the command fields;
    ``cmd_kind`` says how ``u`` reads: ``velocity`` (vx, vy [m/s]), ``unicycle``
    (v [m/s], omega [rad/s]), ``car`` (v [m/s], steering [rad]), ``accel``
    (a [m/s^2], steering [rad]).
    """

    DOC: ClassVar[str] = (
        "the command of tick k: cmd_kind (velocity|unicycle|car|accel) and its two inputs u; "
        "yield_until: the last tick the agent stands still yielding (§4.3.3), -1 if it does not yield; "
        "offered_bytes: what it offers the radio from its buffer during the tick (the world relays it). "
        "Then the behavior state behind it: behavior name, mode, waypoint [m] (None when not "
        "planning), safe region (polygon vertices [m]), buffer [bytes], lag [m], and "
        "behavior-specific scalars"
    )
    _v: Literal[2] = 2
    k: int
    t: Real
    id: int
    cmd_kind: CmdKind
    u: tuple[Real, Real]
    yield_until: int
    offered_bytes: int
    behavior: str
    mode: str
    waypoint: tuple[Real, Real] | None
    safe_region: tuple[tuple[Real, Real], ...]
    buffer_bytes: int
    lag_m: Real
    extra: Scalars = {}
    # robot_to_robot = "radio" only (absent otherwise): the formation heading (alpha [rad],
    # the tick its leader set it) this robot tells its neighbours, data it relays (to, bytes)
    # and its SNR to the base station it reports (SNR [dB], the tick measured); a routing
    # node's beacon (destination, route metric; -1: no route) and the data it forwards
    # (next hop, destination, bytes)
    heading_out: "tuple[Real, int] | Unset" = msgspec.UNSET
    relay: "tuple[int, int] | Unset" = msgspec.UNSET
    snr_out: "tuple[Real, int] | Unset" = msgspec.UNSET
    beacon_out: "tuple[tuple[int, Real], ...] | Unset" = msgspec.UNSET
    data_out: "tuple[tuple[int, int, int], ...] | Unset" = msgspec.UNSET


class Inbox(Message, tag="inbox", kw_only=True):
    """What robot ``id`` received from other robots by radio for tick k (``robot_to_robot = "radio"``)."""

    DOC: ClassVar[str] = (
        "radio -> agent, robot_to_robot = radio: the yield notices it holds that cover tick k (sender, last "
        "tick yielding), the newest formation heading it heard (alpha [rad], tick set) and from whom (-1: none), "
        "the relayed bytes that arrived for tick k (sender, bytes) and the newest SNR report it holds of each "
        "sender (sender, SNR [dB], tick measured), the beacon frames that arrived for tick k (sender, "
        "destination, route metric, RSSI [dBm, whole dB]) and the routed data that arrived (sender, "
        "destination, bytes); senders are the keys the statuses came on"
    )
    k: int
    t: Real
    id: int
    yielding: tuple[tuple[int, int], ...] = ()
    heading: tuple[Real, int] | None = None
    heading_from: int = -1
    relayed: tuple[tuple[int, int], ...] = ()
    snr: tuple[tuple[int, Real, int], ...] = ()
    beacons: tuple[tuple[int, int, Real, Real], ...] = ()
    data: tuple[tuple[int, int, int], ...] = ()


class R2RFrames(Message, tag="r2r_frames", kw_only=True):
    """The radio's robot-to-robot frames decided at tick k, and its counts so far."""

    DOC: ClassVar[str] = (
        "radio -> recorder, robot_to_robot = radio: each frame sent to one receiver during tick k - 1 "
        "(family, sender, receiver, the packet reception ratio of their link, the tick it arrives or -1 if "
        "lost), then per family the cumulative counts of frames sent, delivered and lost"
    )
    k: int
    family: tuple[R2RFamily, ...] = ()
    sender: tuple[int, ...] = ()
    receiver: tuple[int, ...] = ()
    prr: tuple[Real, ...] = ()
    arrival: tuple[int, ...] = ()
    sent: dict[str, int] = {}
    delivered: dict[str, int] = {}
    lost: dict[str, int] = {}


class Logged(msgspec.Struct, frozen=True, array_like=True):
    """One payload the world sent or received, as the recorder logs it."""

    key: str
    wall_ns: Annotated[int, msgspec.Meta(ge=0)]  # an MCAP log time (msgspec bounds ints to 64 bits)
    payload: bytes


class WorldLog(Message, tag="world_log", kw_only=True):
    """The recorder's copy of the world's senses and statuses: one message a tick (and one before a fault barrier)."""

    DOC: ClassVar[str] = (
        "world -> recorder, just before the world_state of tick k: each (key, wall time [ns], payload) of the "
        "senses the world put since its last world_log, then of every payload it took on an agent's status "
        "key since then, valid or not, in the order taken; the recorder logs each payload on its own key"
    )
    k: int
    t: Real
    entries: tuple[Logged, ...] = ()


class Event(Message, tag="event", kw_only=True):
    """Something the orchestrator did or saw: launch, death, kill, restart, end."""

    DOC: ClassVar[str] = "wall time [s since run start], last tick seen, kind, target, details"
    wall_s: Real
    k: int
    kind: str
    target: str
    detail: Scalars = {}


class FormationHeading(Message, tag="formation_heading", kw_only=True):
    """Operator steering of the linear weight (4.14): heading alpha [rad]."""

    DOC: ClassVar[str] = ("operator (`commflock steer`) -> the steerable agents: heading alpha [rad] "
                          "of the formation's linear weight")
    alpha: Real


class BaseReceived(Message, tag="base_received", kw_only=True):
    """The base station's received byte totals per agent at tick k."""

    DOC: ClassVar[str] = "agent ids and total bytes received from each"
    k: int
    ids: tuple[int, ...]
    total_bytes: tuple[int, ...]


class Stop(Message, tag="stop", kw_only=True):
    """Orchestrator -> agents, world, radio (and watchers): the run ends, stop now."""

    DOC: ClassVar[str] = ("orchestrator -> agents, world, radio, watch: the run ends; each process "
                          "publishes its stats and exits (no fields)")


#: After a stop that names no processes, the recorder ends its log once nothing has come
#: for this long [s]; the orchestrator gives a process that died without its stats as
#: long, from its death to the stop, for what it sent to arrive.
STOP_IDLE_S = 0.2


class StopRecorder(Message, tag="stop_recorder", kw_only=True):
    """Orchestrator -> recorder, once every other process has stopped: finish the log.

    ``stats_due`` names each process that stopped cleanly with the pid of its last
    instance; each put its :class:`ProcessStats` last, after everything else it sent on
    the same link, so once the recorder holds those stats it holds all they sent. None
    when the orchestrator cannot know (agents on other hosts): the recorder then finishes
    once nothing has come for :data:`STOP_IDLE_S`.
    """

    DOC: ClassVar[str] = ("orchestrator -> recorder, after the others stopped: write what is queued, "
                          "the final counts, and close the log; stats_due: the (process, pid) of each process "
                          "that stopped cleanly, whose stats end what it sent (null: not known, finish when idle)")
    stats_due: Annotated[tuple[tuple[Annotated[str, msgspec.Meta(pattern=PROCESS_NAME)], Pid], ...],
                         msgspec.Meta(max_length=MAX_PROCESSES)] | None = None


class Resume(Message, tag="resume", kw_only=True):
    """Orchestrator -> world: the faults of lock-step tick ``k`` are applied, go on.

    ``dead`` lists the agents the orchestrator saw die at the barrier, so the world stops
    waiting for them at this very tick, and ``back`` those it restarted there, whose tokens
    the world waits to see (``commflock.world.process.WorldLoop.wait_at_barrier``).
    """

    DOC: ClassVar[str] = ("orchestrator -> world at a lock-step fault barrier: the faults of tick k "
                          "are applied; dead: the agents they took down (not waited for from tick k); "
                          "back: the agents restarted there, whose new tokens the world waits to see")
    k: int
    dead: tuple[int, ...] = ()
    back: tuple[int, ...] = ()


class FaultRequest(Message, tag="fault_request", kw_only=True):
    """Operator -> orchestrator: apply ``action`` to process ``target`` now (``commflock kill ...``)."""

    DOC: ClassVar[str] = ("operator (`commflock kill|term|freeze|thaw|restart`) -> orchestrator: "
                          "the action (kill|term|freeze|thaw|restart) and the process it targets "
                          "(agent/<id>, radio/0, world/0 or recorder/0), applied and recorded as a planned fault")
    action: FaultAction
    target: Annotated[str, msgspec.Meta(pattern=PROCESS_NAME)]


class ProcessStats(Message, tag="process_stats", kw_only=True):
    """What a process counted, sent once as it stops."""

    DOC: ClassVar[str] = ("role, id, payloads rejected (did not decode or validate) by reason, "
                          "the CPU time the process used [s] (all its threads, zenoh's included), "
                          "the part of it since its first tick [s] (0 if it never ticked): start-up excluded, "
                          "and the process's pid (0: not told)")
    role: str
    ident: str
    rejected: int
    by_reason: Scalars = {}
    cpu_s: Real = 0.0
    cpu_ticking_s: Real = 0.0
    pid: Pid = 0


class Unresponsive(Message, tag="unresponsive", kw_only=True):
    """The world's verdict on agents that stopped answering, sent when it changes.

    An agent that missed its command's deadline ``[supervision] freeze_after_misses``
    ticks in a row, having sent nothing for ``freeze_after_s`` of wall time, is taken for
    frozen: silent and braked, as if its token had gone, until it answers again.
    """

    DOC: ClassVar[str] = (
        "tick k; the agents taken for frozen at it (they missed their deadlines freeze_after_misses ticks "
        "in a row, sending nothing) and how long each had been silent [s, wall time]; the agents taken "
        "for frozen earlier that answered again (back)"
    )
    k: int
    frozen: tuple[int, ...] = ()
    silent_s: tuple[Real, ...] = ()
    back: tuple[int, ...] = ()


_ALL = (Clock, WorldState, Sense, Link, Status, Inbox, R2RFrames, WorldLog, Event, FormationHeading, BaseReceived,
        Stop, StopRecorder, Resume, FaultRequest, ProcessStats, Unresponsive)
for _cls in _ALL:  # the tag and the version default, as plain class attributes
    _cls.TYPE = _cls.__struct_config__.tag
    _cls.VERSION = next(f.default for f in msgspec.structs.fields(_cls) if f.name == "_v")

MESSAGE_TYPES: dict[str, type[Message]] = {cls.TYPE: cls for cls in _ALL}

#: Tags of message types that are no longer part of the contract but appear in logs
#: recorded with them: ``uplink`` (the offered bytes travel in ``status``), ``yield`` (the
#: yield in ``status.yield_until``, relayed in ``sense.neighbor_yielding``) and ``control``
#: (one string command, now a type per action). Readers of a log skip and count them;
#: a live process rejects them like any unknown payload.
RETIRED_TYPES = frozenset({"uplink", "yield", "control"})


def _plain(value: Any) -> Any:
    """numpy scalars and arrays as Python numbers and lists (as msgpack packs them)."""
    convert = getattr(value, "tolist", None)
    if convert is None:
        raise TypeError(f"cannot encode {type(value).__name__}")
    return convert()


_encoder = msgspec.msgpack.Encoder(enc_hook=_plain)
_any_decoder = msgspec.msgpack.Decoder(Union[_ALL])  # type: ignore[valid-type]
_decoders = {cls: msgspec.msgpack.Decoder(cls) for cls in _ALL}


def encode(message: Message) -> bytes:
    """msgpack bytes of ``message``."""
    return _encoder.encode(message)


def encode_fields(cls: type[Message], **values: Any) -> bytes:
    """The bytes of ``encode(cls(**values))`` (kept for the publishers that call it).

    Fields left out take their defaults; an unknown or missing field raises TypeError, as
    ``cls`` does.
    """
    return _encoder.encode(cls(**values))


_AT = re.compile(r" - at `\$\.?([^`]*)`$")


def refusal(exc: Exception, payload: bytes, expected: type[Message] | None) -> MessageError:
    """Our wording of msgspec's complaint (a ``msgspec.DecodeError`` of ``payload``, decoded as
    ``expected`` or any type): the message type, the field, the problem."""
    if not isinstance(exc, msgspec.ValidationError):  # (a ValidationError is a DecodeError too)
        return MessageError(f"not msgpack: {exc}")
    text = str(exc)
    where = _AT.search(text)
    path = where.group(1) if where else ""
    problem = text[: where.start()] if where else text
    if path == "" and problem.startswith("Expected `object`"):
        return MessageError(f"expected a map, got {problem.split('got ')[-1].strip('`')}")
    raw = _raw_map(payload)
    kind = raw.get("_t")
    if isinstance(kind, str) and kind in RETIRED_TYPES:
        return RetiredMessage(kind)
    if path == "_t" or problem == "Object missing required field `_t`":
        if expected is not None and isinstance(kind, str) and kind in MESSAGE_TYPES:
            return MessageError(f"expected {expected.TYPE}, got {kind}")
        return MessageError(f"unknown message type {kind!r}")
    cls = MESSAGE_TYPES.get(kind) if isinstance(kind, str) else expected
    name = cls.TYPE if cls is not None else str(kind)
    if path == "_v":
        return MessageError(f"{name}: unsupported version {raw.get('_v')!r} (expected {cls.VERSION if cls else '?'})")
    if problem.startswith("Object missing required field"):
        return MessageError(f"{name}: missing field '{problem.split('`')[1]}'")
    if "`float` >=" in problem:
        problem = "is NaN (or -inf)"
    return MessageError(f"{name}: field '{path}': {problem}")


class RetiredMessage(MessageError):
    """A payload of a retired type (:data:`RETIRED_TYPES`): ``tag`` names it."""

    def __init__(self, tag: str) -> None:
        super().__init__(f"retired message type {tag!r}")
        self.tag = tag


def _raw_map(payload: bytes) -> dict:
    """A payload that failed to validate, as a plain map (for the complaint only; {} if it is none)."""
    try:
        raw = msgspec.msgpack.decode(payload)
    except Exception:  # garbage: there is nothing to name
        return {}
    return raw if isinstance(raw, dict) else {}


def decode(payload: bytes) -> Message:
    """Decode and validate a payload; raise :class:`MessageError` on anything wrong."""
    try:
        return _any_decoder.decode(payload)
    except msgspec.DecodeError as exc:  # ValidationError included
        raise refusal(exc, payload, None) from None


def statuses_in_world_log(payload: bytes) -> list[tuple[str, bytes]]:
    """The ``(key, payload)`` of each status a :class:`WorldLog` carries, in the world's order
    (none if the payload is no valid world log): the one way a live viewer sees every status,
    whether it reached the world on zenoh or on a local link."""
    try:
        bundle = _decoders[WorldLog].decode(payload)
    except msgspec.DecodeError:
        return []
    return [(e.key, e.payload) for e in bundle.entries if e.key.endswith("/status")]


def decoder_of(cls: type[Message]) -> msgspec.msgpack.Decoder:
    """The msgspec decoder of ``cls`` (what :func:`decode_as` calls): a loop that decodes one
    type every tick calls its ``decode`` itself and words a ``msgspec.DecodeError`` with
    :func:`refusal`."""
    return _decoders[cls]


def decode_as(payload: bytes, cls: type[Message]) -> Message:
    """Decode and require the message to be of type ``cls``."""
    try:
        return _decoders[cls].decode(payload)
    except msgspec.DecodeError as exc:  # ValidationError included
        raise refusal(exc, payload, cls) from None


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

        What a process spends after it is the cost of running (``cpu_ticking_s``); up to it,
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
                                cpu_ticking_s=0.0 if first is None else now - first, pid=os.getpid())

    def decode(self, payload: bytes, cls: type[Message]) -> Message | None:
        """Decode as ``cls``, or count the rejection and return None."""
        try:
            return decode_as(payload, cls)
        except MessageError as exc:
            self.reject(exc)
            return None
