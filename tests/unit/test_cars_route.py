"""Routes measured on the map: NF descent lengths against closed forms, and fig4.16's labyrinth."""

import math

import numpy as np
import pytest
from shapely.geometry import box

from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.route import descent_path, route_length
from commflock.orchestrator.logs.car_pace import car_pace, scenario_route_m
from commflock.orchestrator.scenarios import resolve_scenario


def test_open_field_route_is_the_straight_line_within_the_grids_octile_error():
    nav = NavigationFunction.build([], (0.0, 0.0, 40.0, 40.0), (35.0, 30.0), 1.0)
    length = route_length(nav, (5.0, 10.0))
    straight = math.hypot(30.0, 20.0)
    # NF is a Manhattan distance: its descent runs diagonally, then straight (octile,
    # at most 8.2 % above the Euclidean length), never the Manhattan 50 m
    assert straight - 0.5 <= length <= 1.083 * straight


def test_route_round_a_wall_is_at_least_the_taut_string():
    wall = box(10.0, 0.0, 12.0, 30.0)
    nav = NavigationFunction.build([wall], (0.0, 0.0, 40.0, 40.0), (20.0, 5.0), 1.0)
    path = descent_path(nav, (2.0, 5.0))
    length = float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
    taut = math.hypot(8.0, 25.0) + math.hypot(8.0, 25.0) + 2.0  # over the wall's top
    # NF's cells keep one ξ off the wall: the string round the wall grown by 1 m, octile
    grown = math.hypot(7.0, 26.0) + 4.0 + math.hypot(7.0, 26.0)
    assert taut <= length <= 1.083 * grown
    assert path[:, 1].max() >= 30.0  # it went round, not through


def test_a_start_inside_an_obstacle_is_refused():
    nav = NavigationFunction.build([box(10.0, 10.0, 20.0, 20.0)], (0.0, 0.0, 40.0, 40.0), (35.0, 35.0), 1.0)
    with pytest.raises(ValueError, match="NF is infinite"):
        route_length(nav, (15.0, 15.0))


def test_fig4_16_labyrinth_route_fits_the_thesis_pace():
    """§4.4.4: a 100 m square labyrinth done in about 2.5 min at up to 1 m/s: at most 150 m."""
    scenario = resolve_scenario("fig4.16")
    x0, y0, x1, y1 = scenario.world.bounds
    assert (x1 - x0, y1 - y0) == (100.0, 100.0)
    route = scenario_route_m(scenario)
    assert route <= 150.0
    # still a labyrinth: the walls make the route well longer than the straight line
    start = np.mean([g.start.origin for g in scenario.groups], axis=0)
    assert route > 1.3 * math.dist(start, scenario.goal.position)


def test_fig4_16_last_leg_runs_over_the_goal_and_holds_there():
    """The formation parks over the goal: the last heading from where the formation's centre
    turns onto it passes within d of the goal, and the hold line lies at most d short of it
    (the cars stack behind the first ones holding)."""
    from commflock.agents.formation.legs import parse_legs

    scenario = resolve_scenario("fig4.16")
    settings = scenario.groups[0].settings.behavior
    *_, turn, last, hold = parse_legs(settings.heading_legs)
    assert hold.alpha is None
    heading = np.array([math.cos(last.alpha), math.sin(last.alpha)])
    to_goal = np.asarray(scenario.goal.position) - np.asarray(turn.past)
    assert abs(heading[0] * to_goal[1] - heading[1] * to_goal[0]) <= settings.d
    short_of_goal = float((np.asarray(scenario.goal.position) - np.asarray(last.past)) @ heading)
    assert 0.0 <= short_of_goal <= settings.d


def test_car_pace_speed_is_the_path_to_the_goal_over_the_arrival_time():
    t = np.arange(0.0, 11.0)
    # car 0 drives east at 2 m/s and arrives at x = 16 (t = 8 s); car 1 starts in the goal;
    # car 2 never arrives
    p = np.stack([np.column_stack([2.0 * t, 0 * t]), np.column_stack([0 * t + 20.0, 0 * t]),
                  np.column_stack([0 * t, 0 * t - 50.0])], axis=1)
    pace = car_pace(p, 1.0, (20.0, 0.0), 4.0)
    assert pace.arrival_s[:2].tolist() == [8.0, 0.0] and math.isnan(pace.arrival_s[2])
    assert pace.driven_m.tolist() == [16.0, 0.0, 0.0]
    assert pace.mean_speed_m_s == 2.0


def test_fig4_16_cars_turn_and_reverse_at_their_top_speed():
    """The kinematic car (4.16) does not slip: fig4.16's low level turns and reverses at v_max,
    and the group's settings reach the low level of every car."""
    from commflock.agents.behavior import AgentContext
    from commflock.agents.formation.behavior import Formation
    from commflock.agents.vehicles.twolevel import TwoLevel

    scenario = resolve_scenario("fig4.16")
    ctx = AgentContext(0, scenario, scenario.agent_group(0))
    car = TwoLevel(ctx, Formation(ctx))
    assert (car.low_params.turn_speed, car.low_params.reverse_speed) == (1.0, 1.0)


@pytest.mark.parametrize("reverse_speed", [0.25, 1.0])
def test_a_car_reverses_to_a_waypoint_behind_it_at_its_reverse_speed(reverse_speed):
    from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
    from commflock.agents.vehicles.lowlevel.state import LowLevelParams, initial_state
    from commflock.agents.vehicles.models.bodies import KinematicCar
    from commflock.agents.vehicles.models.poses import PoseState

    car = KinematicCar(length=1.6, width=0.8, wheelbase=1.0, delta_max=0.6, v_max=1.0)
    state = initial_state(car, LowLevelParams(reverse_speed=reverse_speed))
    _, (v, steer) = lowlevel_step(state, PoseState(0.0, 0.0, 0.0), (-1.0, 0.0), box(-3, -3, 3, 3), 0.1)
    assert (v, steer) == (-reverse_speed * car.v_max, 0.0)
