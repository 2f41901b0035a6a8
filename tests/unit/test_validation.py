"""The one check before a run (`validate_for_run`): each problem refused by the file and the dotted field."""

from __future__ import annotations

import copy

import pytest

from commflock.agents.behavior import prepare_run
from commflock.bus.errors import CommflockError, ScenarioError
from commflock.bus.scenario import MAX_AGENTS, check_scenario, parse_scenario
from commflock.orchestrator.scenarios import resolve_scenario
from commflock.orchestrator.validation import validate_for_run

SOURCE = "v.toml"

GOOD = {
    "name": "v",
    "seed": 1,
    "duration_s": 1.0,
    "dt_s": 0.1,
    "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
    "goal": {"position": [3.0, 3.0], "radius_m": 0.5},
    "groups": [{"count": 3, "behavior": "hold", "radius_m": 0.2,
                "start": {"kind": "grid", "origin": [-2.0, -2.0], "spacing_m": 1.0, "columns": 3}}],
}

# four walls round the goal (3, 3): the box [1.5, 4.5]² with an inside of [2, 4]²
RING = [
    {"polygon": [[1.5, 1.5], [4.5, 1.5], [4.5, 2.0], [1.5, 2.0]]},
    {"polygon": [[1.5, 4.0], [4.5, 4.0], [4.5, 4.5], [1.5, 4.5]]},
    {"polygon": [[1.5, 2.0], [2.0, 2.0], [2.0, 4.0], [1.5, 4.0]]},
    {"polygon": [[4.0, 2.0], [4.5, 2.0], [4.5, 4.0], [4.0, 4.0]]},
]


def table(**changes) -> dict:
    """GOOD with top-level keys replaced; ``group`` updates the first group."""
    data = copy.deepcopy(GOOD)
    data["groups"][0].update(changes.pop("group", {}))
    data.update(changes)
    return data


def refused(data: dict, field: str, says: str, **overrides) -> ScenarioError:
    """Assert ``data`` (with ``overrides``) is refused naming ``field`` with ``says`` in one line."""
    with pytest.raises(ScenarioError) as info:
        scenario = parse_scenario(data, source=SOURCE)
        if overrides:
            scenario = scenario.with_overrides(**overrides)
        validate_for_run(scenario, cache_dir=CACHE[0])
    exc = info.value
    assert (exc.source, exc.field) == (SOURCE, field), str(exc)
    assert says in exc.problem and "\n" not in str(exc), str(exc)
    return exc


CACHE: list[str] = []


@pytest.fixture(autouse=True)
def _nav_cache(tmp_path):
    CACHE[:] = [str(tmp_path / "nav")]
    yield
    CACHE.clear()


def test_the_good_table_passes():
    validate_for_run(parse_scenario(table(), source=SOURCE), cache_dir=CACHE[0])


@pytest.mark.parametrize("name", ["crossing", "faults", "fig4.7", "fig4.14", "passage", "station-cars"])
def test_shipped_scenarios_pass(name):
    # every one, by the command line, is tests/integration/test_scenario_cli.py's (the
    # tracking tables take minutes to synthesise in a fresh cache)
    validate_for_run(resolve_scenario(name), cache_dir=CACHE[0])


# -- ticks -------------------------------------------------------------------------------
def test_a_run_of_no_tick():
    refused(table(duration_s=0.05), "duration_s", "0 ticks")


def test_a_duration_override_of_no_tick():
    refused(table(), "duration_s", "0 ticks", duration_s=0.01)


# -- bounds and numbers --------------------------------------------------------------------
@pytest.mark.parametrize("bounds, says", [
    ([5.0, -5.0, -5.0, 5.0], "xmin < xmax"),
    ([-5.0, 5.0], "four finite numbers"),
    ([-float("inf"), -5.0, float("inf"), 5.0], "four finite numbers"),
    ([float("nan"), -5.0, 5.0, 5.0], "four finite numbers"),
])
def test_bad_bounds(bounds, says):
    refused(table(world={"bounds": bounds}), "world.bounds", says)


@pytest.mark.parametrize("where, field", [
    ({"goal": {"position": [float("nan"), 3.0]}}, "goal.position"),
    ({"group": {"start": {"kind": "explicit", "positions": [[0.0, 0.0], [1.0, float("inf")], [2.0, 0.0]]}}},
     "groups[0].start.positions[1]"),
    ({"world": {"obstacles": [{"polygon": [[0.0, 0.0], [1.0, 0.0], [float("nan"), 1.0]]}]}},
     "world.obstacles[0].polygon[2]"),
    ({"group": {"radius_m": float("inf")}}, "groups[0].radius_m"),
    ({"group": {"params": {"goal_tol_m": float("nan")}}}, "groups[0].params.goal_tol_m"),
])
def test_a_number_that_is_not_finite(where, field):
    refused(table(**where), field, "finite")


# -- the map ---------------------------------------------------------------------------
def test_a_goal_outside_the_map():
    refused(table(goal={"position": [30.0, 3.0]}), "goal.position", "outside world.bounds")


def test_a_group_goal_inside_an_obstacle():
    data = table(world={"bounds": GOOD["world"]["bounds"],
                        "obstacles": [{"polygon": [[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]], "name": "box"}]},
                 group={"goal": [3.0, 3.0]})
    refused(data, "groups[0].goal", "in obstacle 0 (box)")


@pytest.mark.parametrize("polygon, says", [
    ([], "at least 3 vertices"),
    ([[0.0, 0.0], [1.0, 1.0]], "at least 3 vertices"),
    ([[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]], "simple polygon"),  # a bow tie
    ([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]], "simple polygon"),  # no area
])
def test_an_obstacle_that_is_not_a_simple_polygon(polygon, says):
    refused(table(world={"obstacles": [{"polygon": polygon}]}), "world.obstacles[0].polygon", says)


def test_an_obstacle_outside_the_map():
    refused(table(world={"bounds": GOOD["world"]["bounds"],
                         "obstacles": [{"polygon": [[10.0, 10.0], [11.0, 10.0], [11.0, 11.0]]}]}),
            "world.obstacles[0].polygon", "outside world.bounds")


def test_an_obstacle_across_the_edge_of_the_map_is_a_wall():
    data = table(world={"bounds": GOOD["world"]["bounds"],
                        "obstacles": [{"polygon": [[4.5, -6.0], [6.0, -6.0], [6.0, 6.0], [4.5, 6.0]]}]})
    validate_for_run(parse_scenario(data, source=SOURCE), cache_dir=CACHE[0])


@pytest.mark.parametrize("start, says", [
    ({"kind": "grid", "origin": [20.0, -2.0], "spacing_m": 1.0, "columns": 3}, "outside world.bounds"),
    ({"kind": "grid", "origin": [2.5, 2.5], "spacing_m": 0.5, "columns": 3}, "inside obstacle 0"),
])
def test_a_start_outside_the_map_or_in_an_obstacle(start, says):
    data = table(world={"bounds": GOOD["world"]["bounds"],
                        "obstacles": [{"polygon": [[2.0, 2.0], [4.0, 2.0], [4.0, 4.0], [2.0, 4.0]]}]},
                 goal={"position": [-4.0, 4.0]}, group={"start": start})
    refused(data, "groups[0].start", says)


@pytest.mark.parametrize("behavior", ["flocking", "goto"])
def test_a_goal_walled_off_from_the_starts(behavior):
    data = table(world={"bounds": GOOD["world"]["bounds"], "obstacles": RING}, group={"behavior": behavior})
    exc = refused(data, "goal.position", "wall it off")
    assert "agent 0's start" in exc.problem and "3 of 3 agents" in exc.problem


def test_a_goal_in_a_pocket_without_a_free_cell():
    # a 0.5 m hole in a 4 m block: no cell of the 0.25 m grid is free in it, so the goal
    # node snaps out of the block, farther than goal.radius_m + xi
    data = table(world={"bounds": [-6.0, -6.0, 6.0, 6.0], "obstacles": [
        {"polygon": [[1.0, 1.0], [5.0, 1.0], [5.0, 2.75], [1.0, 2.75]]},
        {"polygon": [[1.0, 3.25], [5.0, 3.25], [5.0, 5.0], [1.0, 5.0]]},
        {"polygon": [[1.0, 2.75], [2.75, 2.75], [2.75, 3.25], [1.0, 3.25]]},
        {"polygon": [[3.25, 2.75], [5.0, 2.75], [5.0, 3.25], [3.25, 3.25]]},
    ]}, goal={"position": [3.0, 3.0], "radius_m": 0.2}, group={"behavior": "flocking"})
    refused(data, "goal.position", "no free cell")


def test_a_goal_behind_a_wall_with_a_way_round_is_reachable():
    # the ring without its east wall
    data = table(world={"bounds": GOOD["world"]["bounds"], "obstacles": RING[:3]}, group={"behavior": "flocking"})
    validate_for_run(parse_scenario(data, source=SOURCE), cache_dir=CACHE[0])


# -- behaviors ---------------------------------------------------------------------------
@pytest.mark.parametrize("behavior", ["goto", "flocking"])
def test_a_behavior_that_needs_a_goal_without_one(behavior):
    data = table(group={"behavior": behavior})
    del data["goal"]
    refused(data, "goal.position", f"behavior '{behavior}' of groups[0] needs a goal")


def test_formation_navigating_without_a_goal():
    data = table(group={"behavior": "formation", "params": {"weight": "navigation"}})
    del data["goal"]
    refused(data, "goal.position", "weight 'navigation' needs a goal")


@pytest.mark.parametrize("behavior", ["hold", "formation"])
def test_a_behavior_that_needs_no_goal(behavior):
    data = table(group={"behavior": behavior})
    del data["goal"]
    validate_for_run(parse_scenario(data, source=SOURCE), cache_dir=CACHE[0])


@pytest.mark.parametrize("behavior, says", [
    ("nosuch", "unknown behavior 'nosuch'"),
    ("os:getcwd", "'os:getcwd' is not a behavior: it is a builtin_function_or_method"),
    ("os:path", "is not a behavior: it is a module"),
    ("collections:OrderedDict", "no initial_state or step() method"),
])
def test_not_a_behavior(behavior, says):
    refused(table(group={"behavior": behavior}), "groups[0].behavior", says)


def test_prepare_run_does_the_same_lookup():
    # what a run calls: a scenario built past parse_scenario meets the same refusal
    scenario = parse_scenario(table(), source=SOURCE)
    from dataclasses import replace

    odd = replace(scenario, groups=(replace(scenario.groups[0], behavior="os:getcwd"),))
    with pytest.raises(ScenarioError, match="groups\\[0\\].behavior.*not a behavior"):
        prepare_run(odd)


# -- faults ----------------------------------------------------------------------------
def _fault(target: str, action: str = "kill") -> dict:
    return table(faults=[{"at_s": 0.5, "action": action, "target": target}])


@pytest.mark.parametrize("target, says", [
    ("agent/99", "there is no agent/99: the scenario has agents 0 to 2"),
    ("agent/3", "there is no agent/3"),
    ("agent/x", "'agent/x' is not agent/<id>"),
    ("agent/-1", "is not agent/<id>"),
    ("agent/01", "is not agent/<id>"),
    ("radio", "no radio process"),
])
def test_a_fault_on_a_process_the_run_does_not_have(target, says):
    refused(_fault(target), "faults[0].target", says)


def test_an_unknown_role_and_an_unknown_action():
    refused(_fault("pilot"), "faults[0].target", "must be agent/<id>")
    refused(_fault("agent/1", action="explode"), "faults[0].action", "must be one of")


def test_fewer_agents_leave_a_fault_without_its_target():
    refused(_fault("agent/2"), "faults[0].target", "no agent/2", agents=2)


# -- the agent cap -----------------------------------------------------------------------
def test_more_agents_than_the_cap():
    refused(table(), "groups", f"--agents must be 1 to {MAX_AGENTS}", agents=20000)
    refused(table(group={"count": MAX_AGENTS + 1}), "groups[0].count", f"<= {MAX_AGENTS}")
    two = table()
    two["groups"] = [dict(two["groups"][0], count=MAX_AGENTS // 2 + 1) for _ in range(2)]
    refused(two, "groups", "more than the")


# -- the name --------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["../../x", "/abs", "", "a\x00b", "..", ".hidden", "a/b", "x" * 65, "a b"])
def test_a_name_that_could_become_a_path(name):
    refused(table(name=name), "name", "runs/<name>")


@pytest.mark.parametrize("name", ["fig4.7", "station-cars", "a_b-1.2", "x" * 64])
def test_names_that_are_folder_names(name):
    check_scenario(parse_scenario(table(name=name), source=SOURCE))


def test_a_run_name_that_is_not_one():
    with pytest.raises(CommflockError, match="--run-name"):
        validate_for_run(parse_scenario(table(), source=SOURCE), run_name="../x")
