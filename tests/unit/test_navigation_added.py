"""AddedObstacles: the map's navigation function plus added discs equals the full build, to the bit."""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Point, Polygon, box

from commflock.agents.geometry.navigation import NavigationFunction, cells_hit
from commflock.agents.geometry.navigation_added import AddedObstacles
from commflock.orchestrator.scenarios import resolve_scenario
from common import BOUNDS, GOAL, OBSTACLES, XI, assert_same


def _fig47():
    sc = resolve_scenario("fig4.7")
    return [Polygon(o.polygon) for o in sc.world.obstacles], sc.world.bounds, tuple(sc.goal.position), 0.25


# (obstacles, bounds, goal, xi): the cache tests' map (a ring with an unreachable inside),
# fig4.7's, an open field and one whose goal sits on a wall's corner.
MAPS = {
    "ring": (OBSTACLES, BOUNDS, GOAL, XI),
    "fig4.7": _fig47(),
    "open": ([], (-6.0, -4.0, 9.0, 7.5), (8.0, 7.0), 0.5),
    "goal-on-wall": ([box(4.0, 0.0, 5.0, 6.0)], (0.0, 0.0, 10.0, 8.0), (5.0, 6.0), 0.5),
}


def _discs(rng: np.random.Generator, bounds, goal, xi) -> list[Polygon]:
    """One to eight discs: anywhere (edges and beyond included), on the goal, or a ring
    of them walling a point off."""
    x0, y0, x1, y1 = bounds
    kind = rng.integers(4)
    n = int(rng.integers(1, 9))
    if kind == 0:  # anywhere, overlapping the bounds' edges too
        c = rng.uniform([x0 - 1.0, y0 - 1.0], [x1 + 1.0, y1 + 1.0], (n, 2))
    elif kind == 1:  # at the edges and corners
        c = rng.uniform([x0, y0], [x1, y1], (n, 2))
        axis = rng.integers(2, size=n)
        low = rng.random(n) < 0.5
        c[np.arange(n), axis] = np.where(low, np.array([x0, y0])[axis], np.array([x1, y1])[axis])
    elif kind == 2:  # on the goal and around it
        c = np.asarray(goal) + rng.normal(0.0, 2.0 * xi, (n, 2))
    else:  # a ring of touching discs around a point: its inside walled off
        centre = rng.uniform([x0, y0], [x1, y1])
        rad = rng.uniform(3.0, 6.0) * xi
        a = np.linspace(0.0, 2.0 * np.pi, 16, endpoint=False)
        ring = [Point(centre + rad * np.array([np.cos(t), np.sin(t)])).buffer(0.3 * rad + xi, quad_segs=8) for t in a]
        return ring
    r = rng.uniform(0.2, 4.0, n) * xi
    return [Point(p).buffer(float(s), quad_segs=8) for p, s in zip(c, r)]


@pytest.mark.parametrize("name", sorted(MAPS))
def test_added_discs_give_the_full_build_bit_for_bit(name):
    obstacles, bounds, goal, xi = MAPS[name]
    nav = NavigationFunction.build(obstacles, bounds, goal, xi)
    added = AddedObstacles(nav, obstacles, bounds)
    ii, jj = (k.ravel() for k in np.meshgrid(np.arange(nav.shape[0] - 1), np.arange(nav.shape[1] - 1), indexing="ij"))
    rng = np.random.default_rng(25)
    kinds = {"goal moved": 0, "walled off": 0}
    for _ in range(60):
        discs = _discs(rng, bounds, goal, xi)
        try:
            full = NavigationFunction.build(obstacles + discs, bounds, goal, xi)
        except ValueError as exc:
            with pytest.raises(ValueError, match=str(exc)):
                added.build(discs)
            continue
        fast = added.build(discs)
        assert_same(fast, full)
        assert fast.xi == full.xi
        kinds["goal moved"] += not np.array_equal(full.goal, nav.goal)
        # free cells the discs cut off from the goal (the map's own pockets aside)
        free = ~cells_hit(obstacles + discs, nav.origin, xi, ii, jj).reshape(full.cell_ok.shape)
        kinds["walled off"] += bool((free & ~full.cell_ok & nav.cell_ok).any())
    # the draws exercise both the goal's re-snapping and free cells the discs cut off
    assert kinds["goal moved"] > 0 and kinds["walled off"] > 0, kinds


def test_the_maps_free_cells_are_read_off_its_function():
    nav = NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, XI)
    ii, jj = np.meshgrid(np.arange(nav.shape[0] - 1), np.arange(nav.shape[1] - 1), indexing="ij")
    boxed = ~cells_hit(OBSTACLES, nav.origin, XI, ii.ravel(), jj.ravel()).reshape(ii.shape)
    free = AddedObstacles(nav, OBSTACLES, BOUNDS).map_free()
    assert np.array_equal(free, boxed)
    assert (free & ~nav.cell_ok).any()  # the ring's unreachable inside is free


def test_a_wall_of_discs_across_the_field_makes_the_far_side_inf():
    obstacles, bounds, goal, xi = MAPS["open"]
    nav = NavigationFunction.build(obstacles, bounds, goal, xi)
    wall = [Point(1.0, y).buffer(0.6) for y in np.arange(-4.0, 8.0, 0.5)]
    fast = AddedObstacles(nav, obstacles, bounds).build(wall)
    assert_same(fast, NavigationFunction.build(wall, bounds, goal, xi))
    assert np.isinf(fast([-3.0, 0.0])) and np.isfinite(fast([5.0, 0.0]))


def test_discs_covering_everything_are_refused_as_the_full_build_does():
    obstacles, bounds, goal, xi = MAPS["open"]
    nav = NavigationFunction.build(obstacles, bounds, goal, xi)
    with pytest.raises(ValueError, match="no free grid cell"):
        AddedObstacles(nav, obstacles, bounds).build([box(-10.0, -10.0, 10.0, 10.0)])


def test_a_function_of_another_grid_is_refused():
    nav = NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, XI)
    with pytest.raises(ValueError, match="nav: its grid"):
        AddedObstacles(nav, OBSTACLES, (0.0, 0.0, 14.0, 10.0))
