"""Steering a formation by position (``heading_legs``, agents/formation/legs.py) and the sliding step clip."""

import numpy as np
import pytest
from shapely.geometry import Polygon

from commflock.agents.behavior import AgentContext, Observation, prepare_run
from commflock.agents.formation.behavior import Formation, farthest_inside, nearest_inside, steering
from commflock.agents.formation.legs import Leg, leg_after, parse_legs, parse_schedule
from commflock.bus.errors import ScenarioError
from commflock.bus.params import parse_record
from commflock.bus.scenario import parse_scenario
from commflock.bus.settings import FormationSettings

EAST, NORTH = 0.0, np.pi / 2
#: an L-shaped route past the end of a wall: east until x >= 20, north until y >= 12, hold
ROUTE = [{"alpha": EAST, "past": [20.0, 0.0]}, {"alpha": NORTH, "past": [0.0, 12.0]}, {"hold": True}]


def test_a_leg_ends_on_the_far_side_of_its_line_perpendicular_to_its_heading():
    west = Leg(np.pi, (20.0, 0.0))
    assert not west.passed((21.0, 50.0)) and west.passed((19.9, -3.0)) and west.passed((5.0, 9.0))
    assert not Leg(None).passed((1e6, 1e6)) and not Leg(EAST).passed((1e6, 0.0))


def test_legs_only_advance_and_skip_every_line_already_passed():
    legs = parse_legs(ROUTE)
    assert leg_after(legs, 0, (10.0, 30.0)) == 0          # north of the second line, but not past the first
    assert leg_after(legs, 0, (25.0, 30.0)) == 2
    assert leg_after(legs, 1, (0.0, 0.0)) == 1            # back behind the first line: stays on leg 1
    assert leg_after(legs, 2, (0.0, 0.0)) == 2


@pytest.mark.parametrize("value,says", [
    ([], "non-empty list"),
    ([{"alpha": 0.0, "past": [1.0]}, {"hold": True}], "heading_legs[0].past"),
    ([{"past": [1.0, 2.0]}, {"hold": True}], "heading_legs[0].alpha"),
    ([{"alpha": "east", "past": [1.0, 2.0]}, {"hold": True}], "heading_legs[0].alpha"),
    ([{"alpha": 0.0, "past": [1.0, 2.0], "until": 3}, {"hold": True}], "unknown keys ['until']"),
    ([{"hold": True}, {"alpha": 0.0}], "only the last leg may hold"),
    ([{"alpha": 0.0, "past": [1.0, 2.0]}, {"alpha": 1.0, "past": [0.0, 3.0]}], "the last leg never ends"),
    ([{"alpha": 0.0, "past": [1.0, 2.0]}, {"hold": True, "alpha": 1.0}], "a hold leg has no alpha"),
    ([{"alpha": 0.0, "past": [1.0, 2.0]}, {"hold": "yes"}], "heading_legs[1].hold"),
    ([[0.0, 1.0, 2.0]], "expected a table"),
])
def test_malformed_legs_say_which_leg_and_what(value, says):
    with pytest.raises(ValueError, match=None) as err:
        parse_legs(value)
    assert says in str(err.value)


@pytest.mark.parametrize("params,says", [
    ({"heading_legs": ROUTE, "heading_schedule": [[0.0, 0.0]]}, "not both"),
    ({"heading_legs": ROUTE, "weight": "navigation"}, "steer the linear weight"),
    ({"heading_schedule": [[5.0, 0.0], [1.0, 1.0]]}, "must not decrease"),
    ({"heading_schedule": [[5.0]]}, "heading_schedule[0]"),
    ({"step_clip": "slide"}, "must be one of segment, nearest"),
])
def test_steering_params_are_checked(params, says):
    # the record checks the combinations and the schedule's order; steering, each leg
    with pytest.raises((ScenarioError, ValueError)) as err:
        steering(parse_record(FormationSettings, params, source="legs.toml", path="params"))
    assert says in str(err.value)


def test_the_time_schedule_still_works():
    settings = parse_record(FormationSettings, {"heading_schedule": [[0.0, 0.0], [25.0, 1.5]]},
                            source="legs.toml", path="params")
    schedule, legs = steering(settings)
    assert legs is None and schedule == ((0.0, 0.0), (25.0, 1.5))
    assert parse_schedule([[0, 1]]) == ((0.0, 1.0),)


def _scenario(params: dict, count: int = 7):
    return parse_scenario({
        "name": "legs", "seed": 4, "duration_s": 10.0, "dt_s": 0.1,
        "world": {"bounds": [0.0, 0.0, 40.0, 30.0],
                  "obstacles": [{"name": "wall", "polygon": [[0.0, 8.0], [16.0, 8.0], [16.0, 9.0], [0.0, 9.0]]}]},
        "groups": [{"count": count, "behavior": "formation", "radius_m": 0.2, "v_max": 1.0, "r_max_m": 6.0,
                    "start": {"kind": "hex", "origin": [5.0, 4.0], "spacing_m": 2.0},
                    "params": {"d": 2.0, "slope": 0.5, "plan_period_s": 1.0, "noise": [-0.05, 0.05],
                               "heading_legs": ROUTE, **params}}],
    }, source="test:legs")


def test_a_bad_route_is_a_scenario_error_before_launch():
    scenario = _scenario({"heading_legs": [{"alpha": 0.0}, {"hold": True}]})
    with pytest.raises(ScenarioError) as err:
        prepare_run(scenario)
    assert err.value.field == "groups[0].params" and "heading_legs[0].past" in err.value.problem


def _drive(scenario, iterations: int) -> tuple[np.ndarray, np.ndarray]:
    """Point agents that reach every waypoint: positions and legs per iteration."""
    n = scenario.agent_count
    behaviors = [Formation(AgentContext(i, scenario, scenario.agent_group(i))) for i in range(n)]
    states = [b.initial_state() for b in behaviors]
    from commflock.bus.scenario import start_positions

    q = np.asarray(start_positions(scenario), dtype=float)
    path, legs = [q.copy()], []
    for k in range(iterations):
        nxt = q.copy()
        for i, b in enumerate(behaviors):
            near = [j for j in range(n) if j != i and np.hypot(*(q[j] - q[i])) <= scenario.groups[0].r_max_m]
            obs = Observation(k=k, t=k * 1.0, pose=np.array([q[i, 0], q[i, 1], 0.0]), velocity=np.zeros(3),
                              neighbor_ids=np.array(near, dtype=int), neighbor_positions=q[near].reshape(-1, 2),
                              neighbor_radii=np.full(len(near), 0.2))
            states[i], action = b.step(states[i], obs)
            nxt[i] = action.waypoint
        q = nxt
        path.append(q.copy())
        legs.append([s.leg for s in states])
    return np.asarray(path), np.asarray(legs)


def test_each_agent_turns_when_it_has_passed_the_line_and_the_formation_gathers_past_the_wall():
    path, legs = _drive(_scenario({"step_clip": "nearest"}), 120)
    # legs only advance, and an agent is on leg 1 or 2 only once it was itself past x = 20
    assert np.all(np.diff(legs, axis=0) >= 0)
    for i in range(legs.shape[1]):
        first = int(np.argmax(legs[:, i] >= 1))
        assert legs[-1, i] == 2 and path[first, i, 0] >= 20.0        # judged where it planned from
        assert np.all(path[:first, i, 0] < 20.0)
    # everybody came round the wall and holds north of it
    assert np.all(path[-1, :, 1] > 9.0 + 0.2)
    assert np.ptp(path[-10:], axis=0).max() < 0.6
    again, legs_again = _drive(_scenario({"step_clip": "nearest"}), 50)
    assert np.array_equal(path[:51], again) and np.array_equal(legs[:50], legs_again)   # seeded: bit for bit


def test_nearest_clip_slides_along_a_wall_where_the_segment_clip_stands():
    region = Polygon([(0, 0), (10, 0), (10, 1.0), (0, 1.0)])      # a wall above y = 1
    q = np.array([5.0, 0.999])
    target = np.array([4.2, 1.2])                                  # west, and a little into the wall
    assert np.hypot(*(farthest_inside(region, q, target) - q)) < 0.01
    slid = nearest_inside(region, q, target)
    assert slid == pytest.approx([4.2, 1.0]) and np.hypot(*(slid - q)) <= np.hypot(*(target - q))
    assert np.array_equal(nearest_inside(region, np.array([5.0, 2.0]), target), [5.0, 2.0])  # outside: stay

