"""§4.5.3's start sets: valid fig4.20 scenarios on every side of the goal, and their table rows."""

import math

import numpy as np

from commflock.bus.scenario_checks import check_scenario
from commflock.bus.starts import start_positions
from commflock.orchestrator.experiments.reproductions.car_starts import (START_SETS, START_TABLE_HEADER,
                                                                        start_set_scenario, start_table_row)
from commflock.orchestrator.scenarios import resolve_scenario


def test_five_start_sets_lie_around_the_goal_and_are_valid_fig4_20_runs():
    base = resolve_scenario("fig4.20")
    assert len(START_SETS) >= 5
    gx, gy = base.goal.position
    bearings = []
    for origin in START_SETS.values():
        scenario = start_set_scenario(base, origin)
        check_scenario(scenario)  # inside the world, clear of the ditches
        centre = np.mean(start_positions(scenario), axis=0)
        assert math.dist(centre, origin) < 30.0
        bearings.append(math.atan2(centre[1] - gy, centre[0] - gx))
        assert scenario.groups[0].params == base.groups[0].params  # only the start moves
    # "around the world": no half-plane through the goal holds them all
    gaps = np.diff(np.sort(np.concatenate([bearings, [min(bearings) + 2 * math.pi]])))
    assert gaps.max() < math.pi


def test_a_row_says_through_time_speed_and_safety():
    figures = {"goal_reached_s": 201.26, "at_goal_at_end": 10, "mean_speed_m_s": 4.123,
               "contacts_agent_agent": 0, "contacts_agent_obstacle": 1, "footprint_violations": 0,
               "footprint_checks": 1000}
    row = dict(zip(START_TABLE_HEADER, start_table_row("A", (820.0, 600.0), 873.14, figures)))
    assert row == {"start": "A", "origin_x_m": 820.0, "origin_y_m": 600.0, "route_m": 873.1, "all_through": True,
                   "at_goal": 10, "time_s": 201.3, "mean_speed_m_s": 4.12, "contacts": 1,
                   "footprints_outside": 0, "footprint_checks": 1000}
    late = start_table_row("west", (150.0, 1150.0), 1060.6, {**figures, "goal_reached_s": None, "at_goal_at_end": 7})
    assert late[4] is False and late[6] is None
