"""Line of sight between pairs (§5.2): the shared convex region, its use in the step, the checks of los_pairs."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon, box

from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.waypoint import flocking_step
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.pair_sight import segment_clear, shared_sight_region
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.validation import validate_for_run

# fig4.7's non-convex "split block" and a pillar
OBSTACLES = [
    Polygon([[20.5, 7.0], [23.0, 6.2], [25.5, 7.4], [27.0, 9.5], [25.0, 9.0], [24.0, 10.5], [22.5, 9.2], [21.0, 10.0]]),
    box(18.0, 10.0, 19.0, 11.0),
]
OMAP = ObstacleMap.from_geometries(OBSTACLES)
DELTA, RHO = 0.15, 1.5


def pairs(rng, count):
    """Random position pairs around the obstacles, up to 2 ρ apart."""
    for _ in range(count):
        a = rng.uniform([17.0, 4.5], [28.5, 12.5])
        step = rng.uniform(-1.0, 1.0, 2)
        yield a, a + 2 * RHO * rng.uniform(0.0, 1.0) * step / np.hypot(*step)


def test_any_two_points_of_the_region_see_each_other_and_it_holds_both_positions():
    rng = np.random.default_rng(7)
    checked = 0
    for a, b in pairs(rng, 400):
        region = shared_sight_region(a, b, OMAP, clearance=DELTA, radius=RHO)
        if region is None:
            assert not segment_clear(a, b, OMAP)
            continue
        checked += 1
        poly = Polygon(region)
        assert poly.is_valid and shapely.LinearRing(region).is_ccw
        assert poly.buffer(1e-9).covers(shapely.LineString([a, b]))  # both current positions, and the segment
        assert not poly.intersects(OMAP.union)
        # points of the region: vertices and random convex combinations of them
        w = rng.dirichlet(np.ones(len(region)), size=40) @ region
        pts = np.vstack([region, w])
        i, j = rng.integers(len(pts), size=(2, 60))
        assert all(segment_clear(pts[p], pts[q], OMAP) for p, q in zip(i, j))
        # at most 2 ρ apart: a pair kept in it stays within sensing range R_max = 2 ρ
        assert np.hypot(*(pts[i] - pts[j]).T).max() <= 2 * RHO + 1e-6
    assert checked > 200


def test_both_partners_compute_the_same_floats_and_blocked_sight_gives_none():
    a, b = np.array([19.7, 8.0]), np.array([21.2, 10.9])
    assert np.array_equal(shared_sight_region(a, b, OMAP, clearance=DELTA, radius=RHO),
                          shared_sight_region(b, a, OMAP, clearance=DELTA, radius=RHO))
    assert shared_sight_region([20.0, 8.0], [26.0, 8.0], OMAP, clearance=DELTA, radius=RHO) is None
    assert not segment_clear([20.0, 8.0], [26.0, 8.0], OMAP)


def test_the_region_keeps_its_clearance_from_the_walls_when_the_segment_has_room():
    a, b = np.array([16.5, 10.2]), np.array([16.5, 11.2])  # 1.5 m west of the pillar
    region = shared_sight_region(a, b, OMAP, clearance=DELTA, radius=RHO)
    assert Polygon(region).distance(OMAP.union) >= DELTA - 1e-9
    free = shared_sight_region(a, b, ObstacleMap.from_geometries(None), clearance=DELTA, radius=RHO)
    assert Polygon(free).area > Polygon(region).area


def test_a_step_kept_in_the_region_ends_in_it_and_the_partners_still_see_each_other():
    nav = NavigationFunction.build(OBSTACLES, (14.0, 3.0, 30.0, 14.0), (22.0, 13.0), 0.25)
    p = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.1, body_radius=0.1, margin=0.05)
    a, b = np.array([21.0, 5.2]), np.array([22.2, 5.4])  # abreast below the split block
    region = shared_sight_region(a, b, OMAP, clearance=p.clearance, radius=p.r_max / 2)
    steps = [flocking_step(q, [o], nav, p, obstacles=OMAP, bounds=nav.bounds, keep_in=region) for q, o in ((a, b), (b, a))]
    inside = Polygon(region).buffer(1e-9)
    for s in steps:
        assert inside.covers(shapely.Point(s.waypoint)) and inside.covers(s.safe_region)
    assert segment_clear(steps[0].waypoint, steps[1].waypoint, OMAP)
    free = flocking_step(a, [b], nav, p, obstacles=OMAP, bounds=nav.bounds)
    assert free.regions.shrunk.area >= steps[0].regions.shrunk.area  # the cut only shrinks the safe region


def test_without_a_region_the_step_is_the_same():
    nav = NavigationFunction.build(None, (0, 0, 10, 10), (9, 9), 0.25)
    p = FlockingParams(d=1, r_max=3, k_phi=1, epsilon=0.01, u_max=0.3, body_radius=0.1, margin=0.02)
    plain = flocking_step([2, 2], [[3, 2], [2, 3]], nav, p)
    wide = flocking_step([2, 2], [[3, 2], [2, 3]], nav, p, keep_in=[[-50, -50], [50, -50], [50, 50], [-50, 50]])
    np.testing.assert_allclose(plain.waypoint, wide.waypoint, atol=1e-9)


GOOD = {
    "name": "v", "seed": 1, "duration_s": 1.0, "dt_s": 0.1,
    "world": {"bounds": [0.0, 0.0, 10.0, 10.0]},
    "goal": {"position": [8.0, 8.0], "radius_m": 1.0},
    "groups": [{"count": 4, "behavior": "flocking", "radius_m": 0.1, "params": {"los_pairs": [[0, 1]]},
                "start": {"kind": "grid", "origin": [1.0, 1.0], "spacing_m": 1.0, "columns": 2}}],
}


@pytest.mark.parametrize("pairs_,field,says", [
    ([[0, 0]], "groups[0].params.los_pairs[0]", "with itself"),
    ([[0, 1.5]], "groups[0].params.los_pairs[0]", "agent ids"),
    ([[0, 1], [1, 0]], "groups[0].params.los_pairs[1]", "listed twice"),
    ([[0, -1]], "groups[0].params.los_pairs[0]", "agent ids"),
    ([[0]], "groups[0].params.los_pairs[0]", "pair"),
    ([[0, 4]], "groups[0].params.los_pairs[0]", "not in this group"),
])
def test_a_bad_pair_is_refused_in_one_line_naming_it(tmp_path, pairs_, field, says):
    data = copy.deepcopy(GOOD)
    data["groups"][0]["params"]["los_pairs"] = pairs_
    with pytest.raises(ScenarioError) as info:
        validate_for_run(parse_scenario(data, source="v.toml"), cache_dir=str(tmp_path))
    assert info.value.field == field and says in info.value.problem, str(info.value)
    assert "\n" not in str(info.value)


def test_good_pairs_pass_and_name_each_agents_partners(tmp_path):
    data = copy.deepcopy(GOOD)
    data["groups"][0]["params"]["los_pairs"] = [[0, 1], [3, 1]]
    scenario = parse_scenario(data, source="v.toml")
    validate_for_run(scenario, cache_dir=str(tmp_path))
    assert scenario.groups[0].settings.behavior.los_partners == {0: (1,), 1: (0, 3), 3: (1,)}
