"""What --agents grows: starts at the same density, the map only where the starts leave it."""

import math

import pytest

from commflock.bus.errors import ScenarioError
from commflock.bus.grow import grown_start, growth_notes
from commflock.bus.scenario import StartSpec, parse_scenario, start_positions
from commflock.orchestrator.scenarios import resolve_scenario


def _table(start: dict, count: int = 20, bounds=(0.0, 0.0, 40.0, 40.0)) -> dict:
    return {"name": "grow", "seed": 2, "world": {"bounds": list(bounds)},
            "groups": [{"count": count, "behavior": "hold", "radius_m": 0.2, "start": start}]}


def test_own_count_or_fewer_leaves_the_scenario_as_written():
    written = resolve_scenario("fig4.9")
    for n in (written.agent_count, 7):
        same = written.with_overrides(agents=n)
        assert same.groups[0].start == written.groups[0].start and same.world == written.world
        assert growth_notes(written, same) == []
    assert written.with_overrides(agents=written.agent_count) == written


def test_fig4_9_grows_its_grid_keeping_its_aspect_and_its_map():
    written = resolve_scenario("fig4.9")  # 20 agents, 5 columns of 1.5 m, bounds 0..160
    grown = written.with_overrides(agents=1000)
    assert grown.agent_count == 1000
    assert grown.groups[0].start.columns == math.ceil(5 * math.sqrt(1000 / 20)) == 36
    assert grown.world.bounds == written.world.bounds  # 36 x 28 agents 1.5 m apart fit the field
    assert growth_notes(written, grown) == ["groups[0].start.columns: 5 -> 36"]
    # deterministic: the same override gives the same starts
    assert start_positions(grown) == start_positions(written.with_overrides(agents=1000))


def test_the_map_grows_only_on_the_sides_the_starts_cross():
    # 9 agents on a 3-column grid 1 m apart at (1, 1): 1 m from the left and bottom walls
    written = parse_scenario(_table({"kind": "grid", "origin": [1.0, 1.0], "spacing_m": 1.0, "columns": 3},
                                    count=9, bounds=(0.0, 0.0, 4.0, 4.0)), source="test")
    grown = written.with_overrides(agents=900)  # 30 x 30
    xmin, ymin, xmax, ymax = grown.world.bounds
    assert (xmin, ymin) == (0.0, 0.0)
    # the farthest body edge (1 + 29 m + 0.2 m radius) plus the smallest own margin (0.8 m)
    assert xmax == pytest.approx(1.0 + 29.0 + 0.2 + 0.8) and ymax == pytest.approx(xmax)
    assert any(n.startswith("world.bounds: [0, 0, 4, 4] -> [0, 0, 31, 31]") for n in growth_notes(written, grown))


def test_a_random_start_grows_its_box_in_area_with_the_count():
    start = StartSpec(kind="random", box=(0.0, 0.0, 4.0, 2.0), min_separation_m=0.5)
    box = grown_start(start, 10, 40).box
    assert box == pytest.approx((-2.0, -1.0, 6.0, 3.0))  # twice each side about the centre: 4x the area
    written = parse_scenario(_table({"kind": "random", "box": [10.0, 10.0, 12.0, 12.0], "min_separation_m": 0.5},
                                    count=10, bounds=(0.0, 0.0, 40.0, 40.0)), source="test")
    grown = written.with_overrides(agents=200)
    assert len(start_positions(grown)) == 200 and grown.world.bounds == written.world.bounds


def test_explicit_starts_still_cannot_grow():
    written = parse_scenario(_table({"kind": "explicit", "positions": [[1.0, 1.0], [2.0, 1.0]]}, count=2),
                             source="test")
    with pytest.raises(ScenarioError, match="explicit start positions"):
        written.with_overrides(agents=3)
