"""Scenario validation: every broken file gives one clear error naming the field."""

import textwrap

import numpy as np
import pytest

from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import load_scenario_file, scenario_from_dict, start_positions
from commflock.orchestrator.scenarios import builtin_names, resolve_scenario

from common import VALID_SCENARIO as VALID

BROKEN = [
    ("no name", VALID.replace('name = "ok"', ""), "name", "required"),
    ("bad toml", VALID + "\n[[groups\n", "<toml>", "not valid TOML"),
    ("negative duration", VALID.replace("duration_s = 2.0", "duration_s = -1.0"), "duration_s", "must be >"),
    ("string dt", VALID.replace("duration_s = 2.0", 'duration_s = 2.0\ndt_s = "fast"'), "dt_s", "finite number"),
    ("unknown top field", "speed = 3\n" + VALID, "speed", "unknown field"),
    ("bad mode", VALID.replace("duration_s = 2.0", 'duration_s = 2.0\nmode = "turbo"'), "mode", "one of"),
    ("bounds order", VALID.replace("[-5.0, -5.0, 5.0, 5.0]", "[5.0, -5.0, -5.0, 5.0]"), "world.bounds", "xmin < xmax"),
    ("goal outside", VALID.replace("[4.0, 4.0]", "[40.0, 4.0]"), "goal.position", "outside world.bounds"),
    ("zero count", VALID.replace("count = 3", "count = 0"), "groups[0].count", ">= 1"),
    ("typo in group", VALID.replace("behavior =", "behaviour ="), "groups[0].behaviour", "unknown field"),
    ("bad vehicle", VALID.replace('behavior = "goto"', 'behavior = "goto"\nvehicle = "tank"'),
     "groups[0].vehicle", "one of"),
    ("bad point", VALID.replace("origin = [-2.0, 0.0]", "origin = [-2.0]"), "groups[0].start.origin", "point"),
    ("start in obstacle", VALID.replace("[goal]", '[[world.obstacles]]\npolygon = [[-2.5, -0.5], [-1.5, -0.5], '
                                        '[-1.5, 0.5], [-2.5, 0.5]]\n[goal]'), "groups[0].start", "inside obstacle"),
    ("self-crossing obstacle", VALID.replace("[goal]", "[[world.obstacles]]\npolygon = [[0, 0], [1, 1], [1, 0], "
                                             "[0, 1]]\n[goal]"), "world.obstacles[0].polygon", "simple polygon"),
    ("overlapping starts", VALID.replace("spacing_m = 1.0", "spacing_m = 0.1"), "groups", "overlap"),
    ("no groups", VALID.split("[[groups]]")[0], "groups", "at least one"),
    ("fault without time", VALID + '\n[[faults]]\naction = "kill"\ntarget = "agent/1"\n', "faults[0].at_s",
     "exactly one"),
    ("fault bad target", VALID + '\n[[faults]]\naction = "kill"\ntarget = "moon"\nat_s = 1.0\n', "faults[0].target",
     "must be"),
    ("negative restart limit", VALID + "\n[supervision]\nmax_restarts = -1\n", "supervision.max_restarts", ">= 0"),
    ("fractional restart limit", VALID + "\n[supervision]\nmax_restarts = 2.5\n", "supervision.max_restarts",
     "integer"),
    ("empty restart window", VALID + "\n[supervision]\nrestart_window_s = 0\n", "supervision.restart_window_s",
     "must be >"),
]


@pytest.mark.parametrize("label,text,field,problem", BROKEN, ids=[b[0] for b in BROKEN])
def test_broken_file_names_field(tmp_path, label, text, field, problem):
    path = tmp_path / "s.toml"
    path.write_text(textwrap.dedent(text))
    with pytest.raises(ScenarioError) as info:
        load_scenario_file(path)
    assert info.value.field == field, str(info.value)
    assert problem in info.value.problem
    assert str(path) in str(info.value)


def test_valid_file_parses(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(VALID)
    s = load_scenario_file(path)
    assert s.agent_count == 3 and s.ticks == 20
    assert start_positions(s) == [(-2.0, 0.0), (-1.0, 0.0), (0.0, 0.0)]


@pytest.mark.parametrize("name", builtin_names())
def test_builtins_are_valid_and_round_trip(name):
    s = resolve_scenario(name)
    assert scenario_from_dict(s.to_dict()) == s


def test_overrides():
    s = resolve_scenario("crossing").with_overrides(seed=7, agents=8, duration_s=3.0)
    assert (s.seed, s.agent_count, s.duration_s) == (7, 8, 3.0)


def test_more_agents_than_the_start_holds_grow_it_and_a_start_grown_into_an_obstacle_is_a_clear_error():
    grown = resolve_scenario("hold").with_overrides(agents=20)  # 3 columns of 7 rows would leave the map
    assert grown.groups[0].start.columns == 6 and grown.world.bounds == resolve_scenario("hold").world.bounds
    with pytest.raises(ScenarioError, match="inside obstacle"):
        resolve_scenario("fig4.7").with_overrides(agents=1000)


def test_start_jitter_is_seeded_and_bounded():
    base = resolve_scenario("fig4.20")
    data = base.to_dict()
    data["groups"][0]["start"]["jitter_m"] = 2.0
    jittered = scenario_from_dict(data)
    grid = np.asarray(start_positions(base))
    one, again = np.asarray(start_positions(jittered)), np.asarray(start_positions(jittered))
    other = np.asarray(start_positions(jittered.with_overrides(seed=2)))
    assert np.array_equal(one, again)                        # the seed decides
    assert not np.allclose(one, other)                       # and another seed moves them
    moved = np.hypot(*(one - grid).T)
    assert moved.max() <= 2.0 and moved.min() > 0.0
    assert np.array_equal(grid, np.asarray(start_positions(base.with_overrides(seed=2))))  # no jitter: fixed


def test_seed_override_rechecks_jittered_starts():
    data = resolve_scenario("fig4.20").to_dict()
    data["groups"][0]["start"]["jitter_m"] = 30.0  # 10 m apart: some seed makes two overlap
    jittered = scenario_from_dict(data)
    with pytest.raises(ScenarioError, match="overlap|obstacle"):
        for seed in range(20):
            jittered.with_overrides(seed=seed)


def test_restart_limit_defaults_and_round_trip(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text(VALID + "\n[supervision]\nmax_restarts = 5\n")
    scenario = load_scenario_file(path)
    assert (scenario.supervision.max_restarts, scenario.supervision.restart_window_s) == (5, 30.0)
    assert scenario_from_dict(scenario.to_dict()).supervision == scenario.supervision
