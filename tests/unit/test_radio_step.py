"""The radio's pure step: links from a world state, deliveries of the offers it relays.

Unit tests: no processes, no zenoh.
"""

from __future__ import annotations

import numpy as np

from commflock.bus.messages import WorldState, encode
from commflock.bus.scenario import parse_scenario
from commflock.radio import step as radio_step
from commflock.radio.model import RadioModel

SCENARIO = parse_scenario({
    "name": "links", "seed": 3, "duration_s": 1.0, "dt_s": 0.1,
    "world": {"bounds": [0.0, 0.0, 20.0, 20.0]},
    "radio": {"environment": "lab", "base_stations": [{"position": [10.0, 10.0]}]},
    "groups": [{"count": 2, "behavior": "hold", "radius_m": 0.2,
                "start": {"kind": "explicit", "positions": [[9.0, 10.0], [18.0, 18.0]]}}],
}, source="test:links")


def _world(k: int, offered=(0, 0), n: int = 2) -> WorldState:
    poses = ((9.0, 10.0, 0.0), (18.0, 18.0, 0.0), (1.0, 1.0, 0.0))[:n]
    return WorldState(seq=0, k=k, t=0.1 * k, ids=tuple(range(n)), poses=poses, velocities=((0.0,) * 3,) * n,
                      alive=(True,) * n, contacts_agent_agent=0, contacts_agent_obstacle=0, min_gap_m=1.0,
                      deadline_misses=0, offered_bytes=offered)


def _answers(ticks: int) -> list[bytes]:
    model, state = RadioModel(SCENARIO), radio_step.initial_state(2)
    out_bytes = []
    for k in range(ticks):
        state, out = radio_step.step(model, state, _world(k, offered=(500, 500) if k else (0, 0)))
        out_bytes += [encode(m) for m in out.links] + [encode(out.base)]
    return out_bytes


def test_the_same_world_states_give_the_same_bytes():
    assert _answers(5) == _answers(5)


def test_offers_are_delivered_over_the_previous_link_and_totalled():
    model = RadioModel(SCENARIO)
    state, first = radio_step.step(model, radio_step.initial_state(2), _world(0))
    assert [m.delivered_bytes for m in first.links] == [0, 0]  # nothing offered, and no link before
    before = state.totals.copy()
    state, second = radio_step.step(model, state, _world(1, offered=(500, 500)))
    assert np.array_equal(before, np.zeros(2))  # the state given is not written to
    near = second.links[0].delivered_bytes
    assert 0 < near <= 500 and second.base.total_bytes == tuple(int(x) for x in state.totals)
    assert second.links[0].prr >= second.links[1].prr  # the near agent's link is at least as good


def test_a_world_state_of_another_size_is_ignored():
    model, state = RadioModel(SCENARIO), radio_step.initial_state(2)
    after, out = radio_step.step(model, state, _world(0, offered=(0, 0, 0), n=3))
    assert out is None and after is state
