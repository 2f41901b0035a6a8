"""Navigation function NF (thesis §4.2.3): closed forms and properties."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from shapely.geometry import MultiPolygon, Polygon, box

from commflock.agents.geometry.navigation import NavigationFunction, cache_key, local_minima_mask

BOUNDS = (0.0, 0.0, 12.0, 10.0)
# A wall, a non-convex U open away from the goal and a triangle.
U_SHAPE = Polygon([(6, 2), (9, 2), (9, 6), (8, 6), (8, 3), (7, 3), (7, 6), (6, 6)])
OBSTACLES = [box(2.0, 3.0, 3.0, 9.5), U_SHAPE, Polygon([(9.5, 7.0), (11.0, 7.5), (10.0, 8.8)])]


@pytest.fixture(scope="module")
def nav_obst() -> NavigationFunction:
    return NavigationFunction.build(OBSTACLES, BOUNDS, (10.0, 1.0), 0.25)


def test_open_field_nodes_are_manhattan_multiples_of_xi():
    xi = 0.5
    nav = NavigationFunction.build(None, BOUNDS, (4.0, 3.0), xi)
    X, Y = nav.node_xy()
    hops = np.abs(X - 4.0) / xi + np.abs(Y - 3.0) / xi
    assert np.array_equal(nav.values, xi * np.rint(hops))
    k = nav.values / xi
    assert np.array_equal(k, np.rint(k))  # exact multiples of ξ
    assert nav([4.0, 3.0]) == 0.0


def test_open_field_interpolant_is_manhattan_distance():
    nav = NavigationFunction.build([], BOUNDS, (4.0, 3.0), 0.5)
    pts = np.random.default_rng(0).uniform([0, 0], [12, 10], (2000, 2))
    expect = np.abs(pts[:, 0] - 4.0) + np.abs(pts[:, 1] - 3.0)
    np.testing.assert_allclose(nav(pts), expect, rtol=0, atol=1e-12)


def test_goal_snaps_to_free_node():
    nav = NavigationFunction.build([box(3.9, 2.9, 4.6, 3.6)], BOUNDS, (4.2, 3.2), 0.5)
    assert nav(nav.goal) == 0.0
    assert not box(3.9, 2.9, 4.6, 3.6).intersects(box(*nav.goal, *nav.goal))
    np.testing.assert_allclose(nav.requested_goal, [4.2, 3.2])


def test_nf_grows_around_an_obstacle(nav_obst):
    # From inside the U's notch the path leaves through the top, away from the goal:
    # NF exceeds the Manhattan distance by the detour.
    p = np.array([[7.5, 4.0], [7.5, 3.5]])
    manhattan = np.abs(p - nav_obst.goal).sum(1)
    assert np.all(nav_obst(p) > manhattan + 3.0)
    assert nav_obst([7.5, 3.5]) > nav_obst([7.5, 4.0])  # deeper in the notch is worse
    # Never below the Euclidean distance (basis of Proposition 4.3.3).
    pts = np.random.default_rng(1).uniform([0, 0], [12, 10], (5000, 2))
    f = nav_obst(pts)
    fin = np.isfinite(f)
    eucl = np.hypot(*(pts[fin] - nav_obst.goal).T)
    assert np.all(f[fin] >= eucl - 1e-12)


def test_inf_inside_obstacles_and_outside_grid(nav_obst):
    assert np.isinf(nav_obst([2.5, 5.0]))
    assert np.isinf(nav_obst([7.5, 2.5]))
    assert np.all(np.isinf(nav_obst([[-0.1, 1.0], [12.5, 1.0], [5.0, 10.01]])))


def test_enclosed_region_is_unreachable():
    ring = box(4, 4, 8, 8).difference(box(5, 5, 7, 7))
    nav = NavigationFunction.build([ring], BOUNDS, (1.0, 1.0), 0.25)
    assert np.isinf(nav([6.0, 6.0]))
    assert np.isfinite(nav([3.0, 3.0]))


def test_no_local_minima_on_a_fine_lattice(nav_obst):
    # Lattice aligned with the grid at ξ/4: every finite sample except the goal has an
    # 8-neighbour sample with strictly lower NF.
    h = nav_obst.xi / 4
    xs = np.arange(0.0, 12.0 + 1e-9, h)
    ys = np.arange(0.0, 10.0 + 1e-9, h)
    X, Y = np.meshgrid(xs, ys, indexing="ij")
    F = nav_obst(np.stack([X.ravel(), Y.ravel()], 1)).reshape(X.shape)
    P = np.pad(F, 1, constant_values=np.inf)
    lower = np.zeros(F.shape, dtype=bool)
    for di in (-1, 0, 1):
        for dj in (-1, 0, 1):
            if di or dj:
                lower |= P[1 + di : 1 + di + F.shape[0], 1 + dj : 1 + dj + F.shape[1]] < F
    at_goal = (np.abs(X - nav_obst.goal[0]) < 1e-9) & (np.abs(Y - nav_obst.goal[1]) < 1e-9)
    bad = np.isfinite(F) & ~lower & ~at_goal
    assert np.isfinite(F).sum() > 10000
    assert not bad.any(), np.argwhere(bad)[:5]


def test_no_local_minima_at_random_points(nav_obst):
    pts = np.random.default_rng(2).uniform([0, 0], [12, 10], (20000, 2))
    assert not local_minima_mask(nav_obst, pts, probe_radius=0.01).any()


def test_local_minima_mask_detects_a_minimum():
    nav = NavigationFunction.build(None, (0, 0, 4, 4), (1.0, 1.0), 0.5)
    arrays = nav.to_arrays()
    arrays["values"][6, 6] -= 2.0  # a pit at (3, 3)
    pit = NavigationFunction.from_arrays(arrays)
    pts = [[3.0, 3.0], [2.0, 2.0], [1.0, 1.0]]
    assert pit_mask(pit, pts).tolist() == [True, False, False]
    assert pit_mask(nav, pts).tolist() == [False, False, False]


def pit_mask(nav, pts):
    return local_minima_mask(nav, pts, probe_radius=0.05)


def test_scalar_and_vector_evaluation_agree(nav_obst):
    pts = np.random.default_rng(3).uniform([-1, -1], [13, 11], (500, 2))
    pts[:100] = np.round(pts[:100] * 4) / 4  # on grid lines
    vec = nav_obst(pts)
    assert np.array_equal(vec, np.array([nav_obst.value(*p) for p in pts]))


def test_cache_key_is_stable_and_discriminating():
    key = cache_key(OBSTACLES, BOUNDS, (10, 1), 0.25)
    assert len(key) == 64 and int(key, 16) >= 0
    # Order, ring orientation and start vertex, container type do not matter.
    u_rev = Polygon(list(U_SHAPE.exterior.coords)[::-1])
    u_rot = Polygon(list(U_SHAPE.exterior.coords)[3:-1] + list(U_SHAPE.exterior.coords)[:3])
    same = [OBSTACLES[2], u_rev, OBSTACLES[0]]
    assert cache_key(same, [0, 0, 12, 10], np.array([10.0, 1.0]), 0.25) == key
    assert cache_key([OBSTACLES[0], u_rot, OBSTACLES[2]], BOUNDS, (10, 1), 0.25) == key
    assert cache_key(MultiPolygon(OBSTACLES), BOUNDS, (10, 1), 0.25) == key
    # Anything that changes NF changes the key.
    assert cache_key(OBSTACLES, BOUNDS, (10, 1), 0.2) != key
    assert cache_key(OBSTACLES, BOUNDS, (10, 1.5), 0.25) != key
    assert cache_key(OBSTACLES, (0, 0, 12, 11), (10, 1), 0.25) != key
    assert cache_key(OBSTACLES[:2], BOUNDS, (10, 1), 0.25) != key


def test_arrays_and_npz_round_trip(nav_obst, tmp_path):
    pts = np.random.default_rng(4).uniform([0, 0], [12, 10], (1000, 2))
    again = NavigationFunction.from_arrays(nav_obst.to_arrays())
    assert np.array_equal(again(pts), nav_obst(pts))
    path = tmp_path / "nf.npz"
    nav_obst.save(path)
    loaded = NavigationFunction.load(path)
    assert np.array_equal(loaded(pts), nav_obst(pts))
    np.testing.assert_array_equal(loaded.goal, nav_obst.goal)
    assert loaded.xi == nav_obst.xi


def _scalars(nav: NavigationFunction) -> dict:
    return {"origin": nav.origin, "xi": nav.xi, "goal": nav.goal, "requested_goal": nav.requested_goal}


def test_cache_arrays_round_trip_without_recomputation(nav_obst):
    arrays = nav_obst.cache_arrays()
    again = NavigationFunction.from_cache_arrays(**arrays, **_scalars(nav_obst))
    for name, arr in again.cache_arrays().items():
        assert arr is nav_obst.cache_arrays()[name], name  # used as given, not copied
    for name in ("origin", "goal", "requested_goal"):
        assert np.array_equal(getattr(again, name), getattr(nav_obst, name))
    assert again.xi == nav_obst.xi
    pts = np.random.default_rng(5).uniform([0, 0], [12, 10], (500, 2))
    assert np.array_equal(again(pts), nav_obst(pts))


@pytest.mark.parametrize("name, bad", [
    ("values", lambda a: a[:1]),
    ("values", lambda a: a.astype(np.float32)),
    ("cell_ok", lambda a: a[:, :-1]),
    ("cell_ok", lambda a: a.astype(float)),
    ("cell_vals", lambda a: a[:-3]),
    ("cell_vals", lambda a: a[:, :3]),
])
def test_cache_arrays_of_the_wrong_shape_or_dtype_are_refused(nav_obst, name, bad):
    arrays = dict(nav_obst.cache_arrays())
    arrays[name] = bad(arrays[name])
    with pytest.raises(ValueError, match=name):
        NavigationFunction.from_cache_arrays(**arrays, **_scalars(nav_obst))


def test_blocked_region_covers_obstacles(nav_obst):
    blocked = nav_obst.blocked_region()
    for ob in OBSTACLES:
        assert blocked.buffer(1e-9).contains(ob)
    pts = np.random.default_rng(5).uniform([0.01, 0.01], [11.99, 9.99], (3000, 2))
    inside = shapely.contains_xy(blocked, pts[:, 0], pts[:, 1])
    on_edge = shapely.intersects_xy(blocked.boundary, pts[:, 0], pts[:, 1])
    assert np.all(np.isinf(nav_obst(pts[inside])))
    assert np.all(np.isfinite(nav_obst(pts[~inside & ~on_edge])))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"xi": 0.0}, "xi"),
        ({"xi": -1.0}, "xi"),
        ({"bounds": (0, 0, -1, 5)}, "bounds"),
        ({"goal": (1.0,)}, "goal"),
        ({"obstacles": ["not a polygon"]}, "obstacles"),
    ],
)
def test_validation_names_the_parameter(kwargs, name):
    args = {"obstacles": None, "bounds": BOUNDS, "goal": (1.0, 1.0), "xi": 0.5} | kwargs
    with pytest.raises(ValueError, match=name):
        NavigationFunction.build(**args)


def test_vectorised_evaluation_matches_the_scalar_path(nav_obst):
    """``nav(points)`` (arrays) and ``nav.value(x, y)`` (plain floats) agree exactly, on and off grid lines."""
    rng = np.random.default_rng(5)
    xi = nav_obst.xi
    pts = np.concatenate([
        rng.uniform(-0.5, 12.5, (400, 2)),                                  # inside and outside the grid
        np.round(rng.uniform(0.0, 12.0, (200, 2)) / xi) * xi,               # grid nodes
        np.stack([np.round(rng.uniform(0, 12, 200) / xi) * xi, rng.uniform(0, 10, 200)], axis=1),  # grid lines
        np.round(rng.uniform(1.5, 9.5, (200, 2)) / xi) * xi + rng.normal(0.0, 1e-10, (200, 2)),  # near them
    ])
    values = nav_obst(pts)
    reference = np.array([nav_obst.value(float(x), float(y)) for x, y in pts])
    assert np.array_equal(values, reference)
    assert np.isinf(values).any() and np.isfinite(values).any()


def test_usable_within_is_a_sufficient_test(nav_obst):
    """A box reported usable has finite NF everywhere and misses the blocked region."""
    rng = np.random.default_rng(6)
    blocked = nav_obst.blocked_region()
    seen = 0
    for _ in range(300):
        x0, y0 = rng.uniform(-0.5, 12.0, 2)
        x1, y1 = x0 + rng.uniform(0.0, 2.0), y0 + rng.uniform(0.0, 2.0)
        if nav_obst.usable_within(x0, y0, x1, y1):
            seen += 1
            assert not blocked.intersects(box(x0, y0, x1, y1))
            gx, gy = np.meshgrid(np.linspace(x0, x1, 7), np.linspace(y0, y1, 7))
            assert np.isfinite(nav_obst(np.stack([gx.ravel(), gy.ravel()], axis=1))).all()
    assert seen > 20
