"""The world's pure steps: same inputs, same bytes; braking, deadlines, yields, offers, restore.

Unit tests: a real pymunk world, no processes, no zenoh.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy.spatial import cKDTree

from commflock.bus.messages import Status, encode
from commflock.bus.scenario import parse_scenario
from commflock.world import step as world_step
from commflock.world.physics import CMD_BRAKE
from commflock.world.sensing import neighbor_lists


def _scenario(mode: str = "lockstep"):
    return parse_scenario({
        "name": "steps", "seed": 4, "duration_s": 1.0, "dt_s": 0.1, "mode": mode,
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
        "groups": [{"count": 3, "behavior": "hold", "radius_m": 0.2, "v_max": 1.0, "r_max_m": 3.0,
                    "start": {"kind": "explicit", "positions": [[0.0, 0.0], [1.0, 0.0], [4.0, 4.0]]}}],
    }, source="test:steps")


def _status(i: int, k: int, *, u=(0.5, 0.0), seq: int | None = None, yield_until: int = -1, offered: int = 0):
    return Status(seq=k if seq is None else seq, k=k, t=0.1 * k, id=i, cmd_kind="velocity", u=u,
                  yield_until=yield_until, offered_bytes=offered, behavior="test", mode="", waypoint=None,
                  safe_region=(), buffer_bytes=0, lag_m=0.0)


def _bytes(out: world_step.TickMessages) -> list[bytes]:
    return [encode(out.state)] + [encode(s) for s in out.senses]


def _run(ticks: int) -> list[list[bytes]]:
    """Every message of ``ticks`` ticks under fixed inputs: 0 and 1 drive apart, 2 is silent from tick 2."""
    state, out = world_step.publish(world_step.initial_state(_scenario()), [True] * 3)
    published = [_bytes(out)]
    for k in range(ticks):
        held = [_status(0, k, u=(-0.4, 0.1), yield_until=k + 2 if k == 1 else -1), _status(1, k, u=(0.3, 0.2)),
                _status(2, k)]
        state, out = world_step.step(state, held, [True, True, k < 1], notices=held, timing={"publish_ms": 1.0})
        published.append(_bytes(out))
    return published


def test_two_worlds_given_the_same_inputs_publish_the_same_bytes():
    assert _run(6) == _run(6)


def test_publishing_changes_nothing_but_the_notices_and_the_flags():
    state = world_step.initial_state(_scenario())
    again, first = world_step.publish(state, [True] * 3)
    _, second = world_step.publish(again, [True] * 3)
    assert _bytes(first) == _bytes(second)
    assert again.k == state.k and again.published_alive == (True,) * 3


def test_a_command_not_of_this_tick_brakes_and_counts_in_lockstep():
    state, _ = world_step.publish(world_step.initial_state(_scenario()), [True] * 3)
    cmds, after = world_step.commands(state, [_status(0, 0), _status(1, -1), None])
    assert cmds[0] == ("velocity", (0.5, 0.0)) and cmds[1] == CMD_BRAKE and cmds[2] == CMD_BRAKE
    assert after.deadline_misses == 2
    assert after.applied == (0, -1, -1)


def test_in_real_time_a_recent_command_drives_and_the_dead_are_not_counted():
    state, _ = world_step.publish(replace(world_step.initial_state(_scenario("realtime")), k=5), [True] * 3)
    held = [_status(0, 5 - world_step.STALE_TICKS), _status(1, 5 - world_step.STALE_TICKS - 1), None]
    cmds, after = world_step.commands(state, held, alive_now=[True, True, False])
    assert cmds[0] == ("velocity", (0.5, 0.0)) and cmds[1] == CMD_BRAKE and cmds[2] == CMD_BRAKE
    assert after.deadline_misses == 1  # agent 2 died during the tick: not a missed deadline


def test_a_yield_notice_covers_the_ticks_after_the_one_it_came_with():
    state, _ = world_step.publish(replace(world_step.initial_state(_scenario()), k=3), [True] * 3)
    state = world_step.integrate(state, [_status(0, 3, yield_until=5), _status(1, 3), _status(2, 3)])
    for k, expected in ((4, (True,)), (5, (True,)), (6, (False,))):
        state, out = world_step.publish(state, [True] * 3, notices=[_status(0, 3, yield_until=5)] if k == 4 else ())
        assert out.senses[1].neighbor_yielding == expected, k  # agent 1 senses agent 0
        state = world_step.integrate(state, [None] * 3)


def test_the_offers_of_the_integrated_commands_go_out_with_the_next_state():
    state, _ = world_step.publish(world_step.initial_state(_scenario()), [True, True, False])
    state, out = world_step.step(state, [_status(0, 0, offered=120), _status(1, 0, offered=-3),
                                         _status(2, 0, offered=50)], [True] * 3)
    assert out.state.offered_bytes == (120, 0, 0)  # negative offers are none; 2 was silent: braked


def test_a_world_restored_from_its_state_publishes_that_state_again():
    state, out = world_step.publish(world_step.initial_state(_scenario()), [True] * 3)
    for k in range(4):
        state, out = world_step.step(state, [_status(0, k, u=(0.3, 0.3)), _status(1, k), None], [True] * 3)
    restored, again = world_step.publish(world_step.initial_state(_scenario(), restore=out.state.to_wire()), [True] * 3)
    assert restored.k == out.state.k == 4
    fields = ("poses", "velocities", "contacts_agent_agent", "deadline_misses", "wheel_speeds")
    assert all(getattr(again.state, f) == getattr(out.state, f) for f in fields)
    assert again.state.deadline_misses == 4 and again.state.applied == (-1,) * 3


@pytest.mark.parametrize("alive", [[True, True, True], [True, False, True]])
def test_silent_flags_follow_the_tokens_at_publication(alive):
    _, out = world_step.publish(world_step.initial_state(_scenario()), alive)
    assert out.state.alive == tuple(alive)
    assert out.senses[0].neighbor_silent == (not alive[1],)


def test_each_agent_senses_the_bodies_within_its_own_radius_and_not_itself():
    rng = np.random.default_rng(7)
    positions, r_max = rng.uniform(-4.0, 4.0, (60, 2)), rng.uniform(0.5, 3.0, 60)
    found = neighbor_lists(cKDTree(positions), r_max)
    gaps = np.linalg.norm(positions[:, None] - positions[None], axis=2)
    assert found == [[j for j in range(60) if j != i and gaps[i, j] <= r_max[i]] for i in range(60)]


def test_a_sense_lists_each_neighbours_fields_in_id_order():
    # agents 0 and 1 see each other only (one neighbour each); agent 2 sees nobody
    _, out = world_step.publish(world_step.initial_state(_scenario()), [True, False, True])
    first, second, alone = out.senses
    assert (first.neighbor_ids, first.neighbor_positions, first.neighbor_radii, first.neighbor_silent) == \
        ([1], ([1.0, 0.0],), (0.2,), (True,))
    assert second.neighbor_ids == [0] and second.neighbor_silent == (False,) and second.neighbor_yielding == (False,)
    assert alone.neighbor_ids == [] and alone.neighbor_positions == ()
