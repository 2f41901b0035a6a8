"""Messages round-trip; every malformed payload is rejected with a counted error."""

import msgpack
import msgspec
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from commflock.bus.errors import MessageError
from commflock.bus.messages import (
    MESSAGE_TYPES, RETIRED_TYPES, BaseReceived, Clock, Event, FaultRequest, FormationHeading, Inbox, Link, ProcessStats,
    R2RFrame, R2RFrames, RejectCounter, Resume, RetiredMessage, Sense, Status, Stop, StopRecorder, WorldState, decode, decode_as, encode,
)
from commflock.bus.messages import Logged, Unresponsive, WorldLog

EXAMPLES = [
    Clock(seq=1, k=3, t=0.3, dt=0.1),
    WorldState(seq=0, k=2, t=0.2, ids=(0, 1), poses=((0.0, 1.0, 0.5), (2.0, 3.0, -1.0)),
               velocities=((0.1, 0.0, 0.0), (0.0, 0.0, 0.2)), alive=(True, False), contacts_agent_agent=4,
               contacts_agent_obstacle=1, min_gap_m=0.25, deadline_misses=2),
    Sense(seq=5, k=2, t=0.2, id=1, pose=(1.0, 2.0, 0.0), velocity=(0.0, 0.0, 0.0), neighbor_ids=(0, 3),
          neighbor_positions=((0.0, 0.0), (1.5, 2.5)), neighbor_radii=(0.2, 0.3)),
    Link(seq=0, k=1, t=0.1, id=2, rssi_dbm=-71, snr_db=9.5, prr=0.8, capacity_bps=15000.0, delivered_bytes=120),
    Link(seq=0, k=1, t=0.1, id=2, rssi_dbm=None, snr_db=-20.0, prr=0.0, capacity_bps=0.0, delivered_bytes=0),
    Status(seq=1, k=4, t=0.4, id=0, cmd_kind="car", u=(0.5, -0.5), yield_until=9, offered_bytes=30,
           behavior="goto", mode="driving", waypoint=(1.0, 1.0),
           safe_region=((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)), buffer_bytes=10, lag_m=-0.2, extra={"a": 1.5, "b": True}),
    Status(seq=1, k=4, t=0.4, id=0, cmd_kind="velocity", u=(0.0, 0.0), yield_until=-1, offered_bytes=0,
           behavior="hold", mode="", waypoint=None, safe_region=(), buffer_bytes=0, lag_m=0.0),
    Event(seq=0, wall_s=1.5, k=10, kind="death", target="agent/3", detail={"at_s": 1.4}),
    FormationHeading(seq=0, alpha=1.2),
    BaseReceived(seq=0, k=1, ids=(0, 1), total_bytes=(10, 20)),
    Inbox(seq=2, k=4, t=0.4, id=1, yielding=((0, 5),), heading=(1.5, 3), heading_from=0, relayed=((2, 50),)),
    R2RFrames(seq=1, k=4, family=("yield", "relay"), sender=(0, 2), receiver=(1, 1), prr=(0.5, 0.9), arrival=(4, -1),
              sent={"yield": 1, "heading": 0, "relay": 1}, delivered={"yield": 1, "heading": 0, "relay": 0},
              lost={"yield": 0, "heading": 0, "relay": 1}),
    WorldState(seq=1, k=3, t=0.3, ids=(0,), poses=((0.0, 1.0, 0.5),), velocities=((0.1, 0.0, 0.0),), alive=(True,),
               contacts_agent_agent=0, contacts_agent_obstacle=0, min_gap_m=1.0, deadline_misses=0,
               frames=(R2RFrame(family="yield", sender=0, to=-1, value=4.0, stamp=2),)),
    Stop(seq=0),
    StopRecorder(seq=1),
    Resume(seq=3, k=40, dead=(2, 5)),
    Resume(seq=0, k=7),
    FaultRequest(seq=0, action="freeze", target="agent/12"),
    FaultRequest(seq=2, action="restart", target="world/0"),
    ProcessStats(seq=0, role="agent", ident="3", rejected=2, by_reason={"sense": 2.0}),
    Unresponsive(seq=0, k=12, frozen=(2,), silent_s=(1.05,), back=(4,)),
    WorldLog(seq=4, k=4, t=0.4, entries=(Logged(key="commflock/r/agent/0/status", wall_ns=10**18, payload=b"\x80"),
                                         Logged(key="commflock/r/agent/0/sense", wall_ns=10**18 + 5, payload=b""))),
]


def test_every_message_type_has_an_example():
    assert {type(m) for m in EXAMPLES} == set(MESSAGE_TYPES.values())


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_round_trip(message):
    assert decode(encode(message)) == message
    assert decode_as(encode(message), type(message)) == message


def _wire(message):
    return message.to_wire()


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_missing_field_rejected(message):
    for f in msgspec.structs.fields(message):
        if f.name == "_v":
            continue
        name = f.name
        raw = _wire(message)
        if name not in raw:  # a field left unset (msgspec.UNSET) is not on the wire
            continue
        del raw[name]
        if not f.required:
            # A field added later with a default: older payloads without it decode to the default.
            expected = f.default if f.default is not msgspec.NODEFAULT else f.default_factory()
            assert getattr(decode(msgpack.packb(raw)), name) == expected
            continue
        with pytest.raises(MessageError, match=f"missing field '{name}'"):
            decode(msgpack.packb(raw))


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_wrong_field_type_rejected(message):
    for name, value in _wire(message).items():
        if name.startswith("_") or value is None:
            continue
        raw = _wire(message)
        raw[name] = {"not": "this"} if not isinstance(value, dict) else [1, 2]
        with pytest.raises(MessageError, match=name):
            decode(msgpack.packb(raw))


def test_wrong_version_and_type_rejected():
    raw = _wire(EXAMPLES[0])
    raw["_v"] = 99
    with pytest.raises(MessageError, match="version"):
        decode(msgpack.packb(raw))
    raw = _wire(EXAMPLES[0])
    raw["_t"] = "nonsense"
    with pytest.raises(MessageError, match="unknown message type"):
        decode(msgpack.packb(raw))
    with pytest.raises(MessageError, match="expected status"):
        decode_as(encode(EXAMPLES[0]), Status)


def test_nan_and_bool_are_not_numbers():
    raw = _wire(Clock(seq=1, k=3, t=0.3, dt=0.1))
    raw["t"] = float("nan")
    with pytest.raises(MessageError, match="NaN"):
        decode(msgpack.packb(raw))
    raw["t"] = True
    with pytest.raises(MessageError):
        decode(msgpack.packb(raw))


@pytest.mark.parametrize("field, value, problem", [
    ("pose", [1.0, float("nan"), 0.0], r"pose\[1\]'.*NaN"),
    ("pose", [1.0, True, 0.0], r"pose\[1\]'.*Expected `float`, got `bool`"),
    ("pose", [1.0, float("-inf"), 0.0], r"pose\[1\]'.*NaN \(or -inf\)"),
    ("neighbor_positions", [[0.0, 0.0], [1.0, float("nan")]], r"neighbor_positions\[1\]\[1\]'.*NaN"),
    ("neighbor_positions", [[0.0, 0.0], [1.0]], r"neighbor_positions\[1\]'.*length 2"),
    ("neighbor_positions", [[0.0, 0.0], "xy"], r"neighbor_positions\[1\]'"),
    ("neighbor_radii", [0.2, float("nan")], r"neighbor_radii\[1\]'.*NaN"),
    ("neighbor_ids", [0, True], r"neighbor_ids\[1\]'.*Expected `int`"),
    ("neighbor_ids", [0, 1.0], r"neighbor_ids\[1\]'.*Expected `int`"),
    ("neighbor_yielding", [False, 1], r"neighbor_yielding\[1\]'.*Expected `bool`"),
])
def test_every_element_of_a_list_is_checked(field, value, problem):
    # The decoder's fast path for well-formed lists must not let a bad element through,
    # and the slow path names the element.
    raw = _wire(EXAMPLES[2])
    raw[field] = value
    with pytest.raises(MessageError, match=problem):
        decode(msgpack.packb(raw))


def test_integers_where_numbers_are_expected_decode_as_floats():
    raw = _wire(EXAMPLES[2])
    raw["pose"], raw["neighbor_positions"], raw["neighbor_radii"] = [1, 2, 0], [[0, 0], [1, 2.5]], [1, 0.3]
    sense = decode(msgpack.packb(raw))
    assert sense.pose == (1.0, 2.0, 0.0) and all(type(v) is float for v in sense.pose)
    assert sense.neighbor_positions == ((0.0, 0.0), (1.0, 2.5))
    assert all(type(v) is float for row in sense.neighbor_positions for v in row)
    assert all(type(v) is float for v in sense.neighbor_radii)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_never_escape_as_other_exceptions(payload):
    counter = RejectCounter()
    result = counter.decode(payload, Sense)
    assert result is None or isinstance(result, Sense)
    assert counter.total == (0 if result is not None else 1)


@settings(max_examples=200, deadline=None)
@given(st.recursive(st.none() | st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats() | st.text(max_size=5),
                    lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=4), c, max_size=4),
                    max_leaves=20))
def test_wrong_schema_msgpack_is_counted(value):
    counter = RejectCounter()
    assert counter.decode(msgpack.packb(value), Status) is None
    assert counter.total == 1


def test_reject_counter_counts_by_reason():
    counter = RejectCounter()
    counter.decode(b"\xc1", Clock)
    counter.decode(encode(EXAMPLES[0]), Status)
    assert counter.total == 2
    assert sum(counter.by_reason.values()) == 2


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_encode_fields_gives_the_messages_own_bytes(message):
    from commflock.bus.messages import encode_fields

    given = {f.name: getattr(message, f.name) for f in msgspec.structs.fields(message)}
    assert encode_fields(type(message), **given) == encode(message)
    # fields with defaults may be left out, as in the constructor
    required = {f.name: given[f.name] for f in msgspec.structs.fields(message) if f.required}
    assert encode_fields(type(message), **required) == encode(type(message)(**required))


@pytest.mark.parametrize("message", EXAMPLES, ids=lambda m: m.TYPE)
def test_the_wire_format_is_a_plain_msgpack_map(message):
    # the bytes msgpack itself makes of {"_t", "_v", fields...}: what every log holds
    # since the first version, and what any msgpack reader can read
    wire = _wire(message)
    assert list(wire)[:3] == ["_t", "_v", "seq"]
    assert msgpack.packb(wire, use_bin_type=True) == encode(message)


def test_numpy_numbers_are_encoded_as_python_numbers():
    plain = Clock(seq=1, k=3, t=0.5, dt=0.1)
    assert encode(Clock(seq=np.int64(1), k=np.int32(3), t=np.float64(0.5), dt=0.1)) == encode(plain)
    with pytest.raises(TypeError):
        encode(Clock(seq=1, k=3, t=object(), dt=0.1))


def test_encode_fields_refuses_what_the_constructor_refuses():
    from commflock.bus.messages import encode_fields

    with pytest.raises(TypeError, match="Missing required argument 'dt'"):
        encode_fields(Clock, seq=0, k=1, t=0.1)
    with pytest.raises(TypeError, match="Unexpected keyword argument 'dt_s'"):
        encode_fields(Clock, seq=0, k=1, t=0.1, dt=0.1, dt_s=0.1)


@pytest.mark.parametrize("target", ["agent/03", "agent/-1", "agent/x", "agent", "world", "radio/1", "router/0",
                                    "agent/3 kill", ""])
def test_a_fault_request_names_one_process_of_the_run(target):
    """The target grammar of a scenario's [[faults]] (bus/faults.py), as process names."""
    raw = FaultRequest(seq=0, action="kill", target="agent/1").to_wire() | {"target": target}
    with pytest.raises(MessageError, match="fault_request: field 'target'"):
        decode(msgpack.packb(raw))


def test_a_fault_request_takes_only_a_fault_action():
    raw = FaultRequest(seq=0, action="kill", target="agent/1").to_wire() | {"action": "explode"}
    with pytest.raises(MessageError, match="fault_request: field 'action'"):
        decode(msgpack.packb(raw))


@pytest.mark.parametrize("raw", [
    {"_t": "uplink", "_v": 1, "seq": 0, "k": 1, "id": 2, "offered_bytes": 50},
    {"_t": "yield", "_v": 1, "seq": 0, "k": 3, "id": 4, "until_k": 4},
    {"_t": "control", "_v": 1, "seq": 1, "command": "stop-recorder"},
], ids=lambda raw: raw["_t"])
def test_a_retired_type_is_refused_by_name(raw):
    """Older logs hold them: a reader tells them from malformed payloads by the tag."""
    assert raw["_t"] in RETIRED_TYPES and raw["_t"] not in MESSAGE_TYPES
    for refuse in (lambda p: decode(p), lambda p: decode_as(p, Status)):
        with pytest.raises(RetiredMessage, match=f"retired message type '{raw['_t']}'") as info:
            refuse(msgpack.packb(raw))
        assert info.value.tag == raw["_t"]
