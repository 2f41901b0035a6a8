"""The recorder's times of a payload: read from its header, the same as from the whole."""

import msgpack
import msgspec
import pytest
from hypothesis import given, settings, strategies as st

from commflock.bus.messages import Logged, Sense, WorldState, encode
from commflock.orchestrator.runtime.recorder import _MAX_T_S, SequenceTracker, checked_times, payload_times, timed_rows
from test_messages import EXAMPLES


def _whole(payload):
    """The reference: :func:`payload_times` by decoding the whole payload with msgpack itself."""
    try:
        raw = msgpack.unpackb(payload, raw=False)
    except Exception:
        return -1, -1, 0
    if not isinstance(raw, dict):
        return -1, -1, 0
    return checked_times(raw.get("seq", -1), raw.get("k", -1), raw.get("t"))


def _long(message):
    """The message padded to a long payload (a sense of 40 neighbours, a 200-body world)."""
    if isinstance(message, Sense):
        n = 40
        return msgspec.structs.replace(message, neighbor_ids=tuple(range(n)), neighbor_positions=((1.0, 2.0),) * n,
                                   neighbor_radii=(0.2,) * n)
    if isinstance(message, WorldState):
        n = 200
        return msgspec.structs.replace(message, ids=tuple(range(n)), poses=((1.0, 2.0, 3.0),) * n,
                                   velocities=((0.0, 0.0, 0.0),) * n, alive=(True,) * n)
    return message


@pytest.mark.parametrize("message", EXAMPLES + [_long(m) for m in EXAMPLES if isinstance(m, (Sense, WorldState))],
                         ids=lambda m: f"{m.TYPE}-{len(encode(m))}B")
def test_every_message_types_times_match_a_whole_decode(message):
    payload = encode(message)
    assert payload_times(payload) == _whole(payload)


def test_a_long_payloads_times():
    payload = encode(_long(next(m for m in EXAMPLES if isinstance(m, WorldState))))
    assert len(payload) > 4000
    assert payload_times(payload) == (0, 2, 200_000_000)


@settings(max_examples=300, deadline=None)
@given(st.dictionaries(st.sampled_from(["seq", "k", "t", "_t", "x", "pose"]),
                       st.none() | st.booleans() | st.integers(-2**63, 2**63 - 1) | st.floats(allow_nan=False)
                       | st.text(max_size=300) | st.lists(st.floats(), max_size=40), max_size=6))
def test_any_map_gives_the_whole_decodes_times(value):
    payload = msgpack.packb(value)
    assert payload_times(payload) == _whole(payload)


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=600))
def test_garbage_gives_ints_and_never_raises(payload):
    seq, k, t_ns = payload_times(payload)
    assert all(type(v) is int for v in (seq, k, t_ns))


@pytest.mark.parametrize("t", [1.8e299, float("inf"), float("nan"), -1.0, 2.0**70])
def test_a_time_beyond_the_log_is_zero_not_a_crash(t):
    payload = msgpack.packb({"_t": "sense", "_v": 1, "seq": 1, "k": 2, "t": t})
    assert payload_times(payload) == (1, 2, 0)
    assert payload_times(payload + bytes(300)) == (-1, -1, 0)  # trailing bytes: not one message


def _rows_one_by_one(payloads, dt_s):
    """The reference for :func:`timed_rows`: each payload's times from :func:`payload_times`."""
    seqs, rows = SequenceTracker(), []
    for i, payload in enumerate(payloads):
        seq, k, t_ns = payload_times(payload)
        if t_ns == 0 and 0 <= k * dt_s < _MAX_T_S:
            t_ns = int(round(k * dt_s * 1e9))
        if seq >= 0:
            seqs.see(f"a/{i % 3}", seq)
        rows.append((f"a/{i % 3}", payload, i, t_ns, max(seq, 0)))
    return rows, seqs.lost


@settings(max_examples=300, deadline=None)
@given(st.lists(st.dictionaries(st.sampled_from(["seq", "k", "t", "_t", "x"]),
                                st.none() | st.booleans() | st.integers(-2**63, 2**64 - 1) | st.floats()
                                | st.text(max_size=20), max_size=5)
                | st.binary(max_size=40), max_size=8))
def test_a_bundles_rows_match_each_payloads_times(values):
    payloads = [v if isinstance(v, bytes) else msgpack.packb(v) for v in values]
    seqs = SequenceTracker()
    rows = timed_rows([Logged(f"a/{i % 3}", i, p) for i, p in enumerate(payloads)], seqs, 0.1)
    assert (rows, seqs.lost) == _rows_one_by_one(payloads, 0.1)
    assert all(type(v) is int for row in rows for v in row[2:])
