"""The measured flocking rows' library parts: NF descent (Fig. 4.3), blockings, the yielding course."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import box

from commflock.agents.analysis.flocking_sim import convergence_iteration, simulate_scenario
from commflock.agents.analysis.navigation_checks import check_descent, nodes_without_descent
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.orchestrator.experiments.reproductions.flocking_props import _gap_course, blocked_iterations
from commflock.orchestrator.experiments.reproductions.flocking_yielding import (
    EPSILON_STEPS,
    YIELD_COURSE,
    _transition_text,
    yield_variant,
)
from commflock.orchestrator.scenarios import resolve_scenario


def test_descent_holds_around_obstacles():
    nav = NavigationFunction.build([box(1.2, 1.2, 2.8, 2.8), box(3.1, 0.0, 3.4, 3.0)], (0, 0, 5, 4), (4.5, 0.5), 0.25)
    c = check_descent(nav)
    assert c.free_nodes > 100 and c.samples > 1000
    assert (c.nodes_without_descent, c.sample_minima) == (0, 0)


def test_descent_check_finds_a_pit():
    nav = NavigationFunction.build(None, (0, 0, 4, 4), (1.0, 1.0), 0.5)
    arrays = nav.to_arrays()
    arrays["values"][6, 6] -= 2.0  # node (6, 6), at (3, 3), below all its neighbours
    pit = NavigationFunction.from_arrays(arrays)
    assert nodes_without_descent(pit).tolist() == [[6, 6]]
    c = check_descent(pit)  # the pit is a node: interior samples of its cells still have lower points
    assert c.nodes_without_descent == 1


def test_blocked_iterations_counts_runs_of_stuck_agents():
    # agent 0 walks to the goal; agent 1, far from it, stands still in iterations 2-4
    steps = [[0.1, 0.1], [0.1, 0.1], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [0.1, 0.1]]
    pos = np.zeros((7, 2, 2))
    pos[1:, 1] = np.cumsum(steps, axis=0)
    pos[:, 0] = [[9.0, 9.0]] * 7
    assert blocked_iterations(pos, (9.0, 9.0), 0.5, 0.1) == (3, 3)


def test_gap_course_copy_has_the_width_asked():
    sc = _gap_course(0.55)
    south, north = sc.world.obstacles
    top = max(y for _, y in south.polygon)
    assert min(y for _, y in north.polygon) - top == pytest.approx(0.55)
    assert resolve_scenario("yield-gap").world.obstacles != sc.world.obstacles


def _wall_top(sc) -> float:
    return max(y for o in sc.world.obstacles for _, y in o.polygon)


def test_yield_course_blocks_without_yielding():
    """Without yielding the front pair blocks the gap's mouth for good in the library (bodies exactly at their
    waypoints) and nobody gets through. Runs of the swarm are measured by the yielding row itself."""
    sc = resolve_scenario(YIELD_COURSE)
    res = simulate_scenario(yield_variant(sc, "off"), iterations=200)  # at rest from iteration 60 on
    assert (res.positions[-1][:, 1] < _wall_top(sc)).all()
    assert convergence_iteration(res, sc.agent_goal(0), sc.goal.radius_m) is None
    # stuck, not slow: nobody moves over the last 100 iterations
    assert np.abs(res.positions[-1] - res.positions[-101]).max() < 1e-9
    assert res.min_separation.min() >= 2 * sc.groups[0].radius_m


def test_yield_course_thesis_trigger_resolves_the_blocking():
    """With the thesis's trigger alone (a step that raises NF near a lower id) all pass the gap in the library."""
    sc = resolve_scenario(YIELD_COURSE)
    res = simulate_scenario(yield_variant(sc, "thesis"), iterations=300)
    assert (res.positions[-1][:, 1] > _wall_top(sc)).all()
    assert convergence_iteration(res, sc.agent_goal(0), sc.goal.radius_m) is not None
    assert res.min_separation.min() >= 2 * sc.groups[0].radius_m


def test_yield_variant_sets_epsilon_and_keeps_the_rest():
    sc = resolve_scenario(YIELD_COURSE)
    params = yield_variant(sc, "thesis", epsilon=0.011).groups[0].params
    assert params["epsilon"] == 0.011 and params["yielding"] and not params["yield_on_stall"]
    assert {k: v for k, v in params.items() if k not in ("epsilon", "yielding", "yield_on_stall")} == \
        {k: v for k, v in sc.groups[0].params.items() if k not in ("epsilon", "yielding", "yield_on_stall")}
    assert yield_variant(sc, "off").groups[0].params["epsilon"] == sc.groups[0].params["epsilon"]


def test_yield_course_blocks_in_the_library_at_every_epsilon_of_the_row():
    """The smaller ε the yielding row measures still give the library's permanent blocking (bodies exactly at their
    waypoints): whatever frees the swarm's front pair there is the bodies' tracking error, not the course."""
    sc = resolve_scenario(YIELD_COURSE)
    for eps in EPSILON_STEPS:
        res = simulate_scenario(yield_variant(sc, "off", epsilon=eps), iterations=200)
        assert (res.positions[-1][:, 1] < _wall_top(sc)).all(), eps
        assert np.abs(res.positions[-1] - res.positions[-51]).max() < 1e-9, eps


def test_transition_text_names_the_jump_and_a_count_near_500():
    rows = [{"epsilon_m": 0.01, "off": 130, "thesis": 120}, {"epsilon_m": 0.011, "off": None, "thesis": 150},
            {"epsilon_m": 0.03, "off": None, "thesis": 172}]
    text = _transition_text(rows)
    assert "jumps from 130 at ε 0.01 m to never at 0.011 m" in text and "none of these ε" in text
    rows[0]["off"] = 480
    assert "ε 0.01 m gives 480, near the thesis's ~500" in _transition_text(rows)
