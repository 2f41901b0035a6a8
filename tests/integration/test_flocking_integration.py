"""Voronoi flocking over real processes: safety, Prop. 4.3.3, goal convergence, lattice (§4.3)."""

from dataclasses import replace

import pytest

from common import processes_of_run, run
from commflock.bus.log import read_log
from commflock.bus.messages import Status
from commflock.orchestrator.logs.flock_metrics import (
    convergence_tick,
    flocking_bound_violations,
    load_trajectories,
    nearest_neighbour_stats,
)
from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.scenarios import resolve_scenario

pytestmark = pytest.mark.integration


def test_fig4_7_is_safe_flocks_and_converges(tmp_path):
    # all 20 are in the goal region from tick 360 on (deterministic): 400 ticks hold the whole approach
    scenario = resolve_scenario("fig4.7").with_overrides(duration_s=40.0)
    result = run(scenario, tmp_path)
    tr = load_trajectories(tmp_path / "log.mcap")
    # Proposition 4.3.1: no contacts at all, in the world's own count, with bodies of real size.
    assert tr.contacts == (0, 0)
    assert tr.min_gap_m > 0.0
    # Proposition 4.3.3: the spread stays within 2 max NF of the start, at every tick.
    violations, worst, bound = flocking_bound_violations(tr)
    assert violations == 0 and worst <= bound
    # Proposition 4.3.2 and the thesis's simulations: every agent reaches the goal region.
    k = convergence_tick(tr, scenario.goal.radius_m, scenario.goal.position)
    assert k is not None and k < 450
    assert result.summary["goal"]["reached"] == 20
    assert check_log(tmp_path / "log.mcap").ok
    assert processes_of_run(result.run) == []


def test_open_field_settles_near_d(tmp_path):
    scenario = resolve_scenario("fig4.9").with_overrides(duration_s=60.0)
    run(scenario, tmp_path)
    tr = load_trajectories(tmp_path / "log.mcap")
    assert tr.contacts == (0, 0)
    mean, std = nearest_neighbour_stats(tr.positions[-1])
    d = scenario.groups[0].params["d"]
    assert abs(mean - d) < 0.15 * d, (mean, std)
    assert std < 0.2 * d


def test_yielding_variant_is_safe_and_deterministic(tmp_path):
    base = resolve_scenario("passage").with_overrides(duration_s=20.0)
    group = base.groups[0]
    scenario = replace(base, groups=(replace(group, params={**group.params, "yielding": True}),))
    first = run(scenario, tmp_path / "a")
    second = run(scenario, tmp_path / "b")
    assert first.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    statuses = read_log(tmp_path / "a" / "log.mcap").decoded("commflock/*/agent/*/status", Status)
    assert any(st.yield_until >= 0 for st in statuses)  # some agent yielded (its status says until when)
    assert (tmp_path / "a" / "trajectories.csv").read_text() == (tmp_path / "b" / "trajectories.csv").read_text()
    assert check_log(tmp_path / "a" / "log.mcap").ok


@pytest.mark.parametrize("name,duration", [("fig4.8", 30.0), ("fig4.10", 40.0)])
def test_k_phi_zero_runs_are_safe(tmp_path, name, duration):
    """Proposition 4.3.1 holds with k_phi = 0 too (the thesis's Figs. 4.8 and 4.10)."""
    run(resolve_scenario(name).with_overrides(duration_s=duration), tmp_path)
    tr = load_trajectories(tmp_path / "log.mcap")
    assert tr.contacts == (0, 0)
    violations, _, _ = flocking_bound_violations(tr)
    assert violations == 0


def test_fig4_6_blocking_and_yielding_giving_way(tmp_path):
    """Two agents before a gap one body wide: blocked for good, unless one yields (§4.3.3)."""
    base = resolve_scenario("fig4.6").with_overrides(duration_s=20.0)
    group = base.groups[0]
    ends = {}
    for flag in (False, True):
        scenario = replace(base, groups=(replace(group, params={**group.params, "yielding": flag}),))
        result = run(scenario, tmp_path / str(flag))
        assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
        ends[flag] = load_trajectories(tmp_path / str(flag) / "log.mcap").positions
    blocked, yielding = ends[False], ends[True]
    assert (blocked[-1][:, 1] < 6.0).all()  # nobody past the wall ...
    assert abs(blocked[-1] - blocked[len(blocked) // 2]).max() < 1e-3  # ... and nobody moving any more
    assert (yielding[-1][:, 1] > 6.4).all()  # both through the gap


def test_yield_course_blocks_the_swarm_without_yielding(tmp_path):
    """yield-pairs as processes, without yielding: the front pair blocks the gap for good (§4.3.3, Fig. 4.6a),
    the bodies' tracking errors notwithstanding, and nobody gets through."""
    from commflock.orchestrator.experiments.reproductions.flocking_yielding import YIELD_COURSE, yield_variant

    scenario = yield_variant(resolve_scenario(YIELD_COURSE), "off").with_overrides(duration_s=20.0)
    result = run(scenario, tmp_path)
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    positions = load_trajectories(tmp_path / "log.mcap").positions
    wall_top = max(y for o in scenario.world.obstacles for _, y in o.polygon)
    assert (positions[-1][:, 1] < wall_top).all()  # nobody through ...
    assert abs(positions[-1] - positions[len(positions) // 2]).max() < 1e-3  # ... and nobody moving any more


def test_yield_course_no_yield_blocking_sets_in_between_the_rows_epsilons(tmp_path):
    """yield-pairs as processes, without yielding: at ε 0.0105 m the bodies' tracking errors free the front pair
    and all reach the goal; at 0.011 m nobody gets through and the bodies come to rest (the yielding row's table)."""
    from commflock.orchestrator.experiments.reproductions.flocking_yielding import YIELD_COURSE, yield_variant

    base = resolve_scenario(YIELD_COURSE)
    passes = yield_variant(base, "off", epsilon=0.0105).with_overrides(duration_s=20.0)
    blocks = yield_variant(base, "off", epsilon=0.011).with_overrides(duration_s=30.0)
    run(passes, tmp_path / "passes")
    run(blocks, tmp_path / "blocks")
    wall_top = max(y for o in base.world.obstacles for _, y in o.polygon)
    through = load_trajectories(tmp_path / "passes" / "log.mcap")
    assert convergence_tick(through, base.goal.radius_m, base.agent_goal(0)) is not None
    held = load_trajectories(tmp_path / "blocks" / "log.mcap").positions
    assert (held[-1][:, 1] < wall_top).all()
    assert abs(held[-1] - held[len(held) // 2]).max() < 1e-3
