"""The compiled open-field step agrees with its numpy reference (commflock.agents.flocking.kernels)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import box

from commflock.agents.flocking import kernels
from commflock.agents.geometry.centroid import fan_triangles, quadrature_nodes, tensor_gauss_rule
from commflock.agents.flocking.step.centroid import region_centroid
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.region import safe_region
from commflock.agents.flocking.step.waypoint import constrained_waypoint, flocking_step
from commflock.agents.geometry.navigation import NavigationFunction

BOUNDS = (0.0, 0.0, 20.0, 20.0)


@pytest.fixture(scope="module")
def open_nav() -> NavigationFunction:
    return NavigationFunction.build(None, BOUNDS, (18.0, 17.0), 0.25)


@pytest.fixture(scope="module")
def walled_nav() -> NavigationFunction:
    """A map whose obstacles leave unusable cells (NF = inf) inside the grid."""
    return NavigationFunction.build([box(8.0, 3.0, 9.0, 15.0), box(12.0, 10.0, 16.0, 11.0)], BOUNDS, (18.0, 17.0), 0.5)


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, FlockingParams, np.ndarray | None]:
    """A position, its neighbours within R_max, parameters and (sometimes) yielding flags."""
    d = float(rng.uniform(0.5, 2.0))
    r_max = float(rng.uniform(1.5, 3.5)) * d
    params = FlockingParams(
        d=d, r_max=r_max, k_phi=float(rng.choice([0.0, 0.5, 1.0, 3.0])), epsilon=0.01 * d,
        u_max=float(rng.uniform(0.05, 0.4)) * d, body_radius=float(rng.uniform(0.0, 0.15)) * d,
        margin=0.05 * d, disc_segments=int(rng.choice([16, 32, 64])),
    )
    # Near the world's edge half of the time, so the box bounds the cell too.
    q = rng.uniform(0.3, 19.7, 2) if rng.random() < 0.5 else rng.uniform(0.5, 4.0, 2)
    m = int(rng.integers(0, 14))
    ang = rng.uniform(0, 2 * np.pi, m)
    rad = rng.uniform(0.3 * d, r_max, m)
    nbrs = q + np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)
    if rng.random() < 0.2 and m:  # a hexagonal ring exactly: ties in the clipping order
        k = np.arange(6)
        nbrs = q + d * np.stack([np.cos(k * np.pi / 3), np.sin(k * np.pi / 3)], axis=1)
    ylds = rng.random(nbrs.shape[0]) < 0.3 if rng.random() < 0.3 else None
    return q, nbrs, params, ylds


def reference(params: FlockingParams) -> FlockingParams:
    return replace(params, compiled=False)


def distinct_vertices(ring: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """The ring without vertices that repeat the one before them (within ``tol``)."""
    if ring.shape[0] == 0:
        return ring
    step = np.abs(ring - np.roll(ring, 1, axis=0)).max(axis=1)
    return ring[step > tol]


def assert_same_ring(a: np.ndarray, b: np.ndarray, atol: float = 1e-12) -> None:
    """The same polygon, vertex for vertex, up to repeated vertices and which comes first.

    Where three boundaries meet in one point (a hexagonal ring of neighbours), a line
    through a vertex may leave that vertex twice or once, as the last bit of a half-plane
    offset falls (numpy's matrix product may fuse its multiply-adds, the loops do not).
    """
    a, b = distinct_vertices(a), distinct_vertices(b)
    assert a.shape == b.shape
    if a.shape[0] == 0:
        return
    for shift in range(a.shape[0]):
        if np.allclose(np.roll(a, shift, axis=0), b, rtol=0, atol=atol):
            return
    np.testing.assert_allclose(a, b, rtol=0, atol=atol)


def test_safe_regions_agree_with_the_reference() -> None:
    rng = np.random.default_rng(11)
    mirrored = 0
    for _ in range(400):
        q, nbrs, params, ylds = random_case(rng)
        fast = safe_region(q, nbrs, params, bounds=BOUNDS, yielding_neighbors=ylds)
        ref = safe_region(q, nbrs, reference(params), bounds=BOUNDS, yielding_neighbors=ylds)
        assert fast.convex and ref.convex
        assert fast.mirrored == ref.mirrored
        mirrored += fast.mirrored
        assert_same_ring(fast.region_xy, ref.region_xy)
        assert_same_ring(fast.shrunk_xy, ref.shrunk_xy)
    assert 50 < mirrored < 350  # both branches of the mirroring rule were exercised


def test_centroids_and_waypoints_agree_with_the_reference(open_nav: NavigationFunction) -> None:
    rng = np.random.default_rng(12)
    methods: dict[str, int] = {}
    for _ in range(300):
        q, nbrs, params, ylds = random_case(rng)
        sr = safe_region(q, nbrs, params, bounds=BOUNDS, yielding_neighbors=ylds)
        c_fast = region_centroid(sr, open_nav, params)
        c_ref = region_centroid(sr, open_nav, reference(params))
        np.testing.assert_allclose(c_fast, c_ref, rtol=0, atol=1e-11)
        fast = constrained_waypoint(q, sr, c_fast, open_nav, params)
        ref = constrained_waypoint(q, sr, c_fast, open_nav, reference(params))
        assert (fast.method, fast.stayed, fast.mirrored) == (ref.method, ref.stayed, ref.mirrored)
        np.testing.assert_allclose(fast.waypoint, ref.waypoint, rtol=0, atol=1e-10)
        assert fast.nf_before == pytest.approx(ref.nf_before, abs=1e-12)
        assert fast.nf_after == pytest.approx(ref.nf_after, abs=1e-10)
        methods[fast.method] = methods.get(fast.method, 0) + 1
    assert methods.get("centroid", 0) > 100 and methods.get("search", 0) > 30, methods


def test_whole_steps_agree_to_the_quadrature_accuracy(open_nav: NavigationFunction) -> None:
    # Each path computes the safe region to round-off, but a vertex that lands 2e-16
    # outside the navigation grid sends the reference's centroid to a Delaunay
    # triangulation instead of the fan: the same integral, to the quadrature's accuracy.
    rng = np.random.default_rng(15)
    same_method = 0
    for _ in range(300):
        q, nbrs, params, ylds = random_case(rng)
        fast = flocking_step(q, nbrs, open_nav, params, yielding_neighbors=ylds)
        ref = flocking_step(q, nbrs, open_nav, reference(params), yielding_neighbors=ylds)
        same_method += fast.method == ref.method
        assert np.hypot(*(fast.waypoint - ref.waypoint)) < 2e-3 * params.d
    assert same_method >= 290


def test_scalar_navigation_values_agree_with_the_vectorised_ones_next_to_unusable_cells(walled_nav: NavigationFunction) -> None:
    rng = np.random.default_rng(13)
    ox, oy, xi, nx, ny, cells = walled_nav.grid()
    # Points on grid lines and nodes around the walls, inside and just outside the grid.
    i = rng.integers(-2, nx + 2, 3000)
    j = rng.integers(-2, ny + 2, 3000)
    frac = rng.choice([0.0, 0.0, 0.5, 1e-12, 0.999], (3000, 2))
    pts = np.stack([ox + (i + frac[:, 0]) * xi, oy + (j + frac[:, 1]) * xi], axis=1)
    scalar = np.array([kernels.nf_value(x, y, ox, oy, xi, nx, ny, cells) for x, y in pts])
    vector = walled_nav(pts)  # kernels.nf_points
    expected = walled_nav.numpy_values(pts)  # the vectorised numpy reference
    finite = np.isfinite(expected)
    for got in (scalar, vector):
        assert np.array_equal(np.isinf(got), np.isinf(expected))
        np.testing.assert_allclose(got[finite], expected[finite], rtol=0, atol=1e-12)
    assert 0 < np.isinf(expected).sum() < len(pts) - 100


def test_the_fan_centroid_weights_unusable_nodes_zero_as_the_reference(walled_nav: NavigationFunction) -> None:
    # region_centroid cuts W by the unusable cells before integrating; the kernel itself
    # must still treat inf nodes as the reference weights do, for every region it is given.
    rng = np.random.default_rng(14)
    ga, gb, gw = tensor_gauss_rule(2)
    seen_partial = 0
    for _ in range(200):
        centre = rng.uniform([6.0, 2.0], [11.0, 16.0])
        ang = np.sort(rng.uniform(0, 2 * np.pi, int(rng.integers(3, 9))))
        rad = rng.uniform(0.5, 2.0)
        poly = centre + rad * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        panel, k_phi = 0.3, 1.0
        cx, cy, status = kernels.fan_centroid(poly, panel, ga, gb, gw, k_phi, *walled_nav.grid())
        nodes, area = quadrature_nodes(fan_triangles(poly), panel)
        f = walled_nav.numpy_values(nodes)
        finite = np.isfinite(f)
        if not finite.any():
            assert status == kernels.CENTROID_NO_FINITE
            continue
        assert status == kernels.CENTROID_OK
        seen_partial += not finite.all()
        phi = np.where(finite, np.exp(-k_phi * (np.where(finite, f, 0.0) - f[finite].min())), 0.0)
        wts = area * phi
        np.testing.assert_allclose([cx, cy], (wts @ nodes) / wts.sum(), rtol=0, atol=1e-11)
    assert seen_partial > 20


def test_a_neighbour_on_the_agent_is_still_an_error() -> None:
    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.1, margin=0.02)
    with pytest.raises(ValueError, match="coincides"):
        safe_region([2.0, 2.0], [[2.0, 2.0], [3.0, 2.0]], params, bounds=BOUNDS)


def test_a_compiled_swarm_follows_the_reference_trajectory(open_nav: NavigationFunction) -> None:
    # Ten agents, forty synchronous steps: round-off differences must not grow into
    # different decisions.
    from commflock.agents.analysis.flocking_sim import simulate_flocking

    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.15, margin=0.03)
    start = np.array([[2.0 + 1.1 * (k % 4), 2.0 + 1.1 * (k // 4)] for k in range(10)])
    fast = simulate_flocking(start, open_nav, params, iterations=40)
    ref = simulate_flocking(start, open_nav, reference(params), iterations=40)
    np.testing.assert_allclose(fast.positions, ref.positions, rtol=0, atol=1e-9)
    assert np.linalg.norm(fast.positions[-1].mean(0) - start.mean(0)) > 3.0  # it did flock towards the goal


def test_status_vertices_of_a_convex_region_are_those_of_its_polygon() -> None:
    from commflock.agents.flocking.behavior import polygon_vertices, region_vertices

    rng = np.random.default_rng(16)
    for _ in range(100):
        q, nbrs, params, ylds = random_case(rng)
        sr = safe_region(q, nbrs, params, bounds=BOUNDS, yielding_neighbors=ylds)
        assert "_pair" not in sr.__dict__  # nothing built the polygons yet
        fast = (region_vertices(sr, shrunk=True), region_vertices(sr, shrunk=False))
        assert "_pair" not in sr.__dict__
        assert fast == (polygon_vertices(sr.shrunk), polygon_vertices(sr.region))


def test_centroids_of_regions_cut_by_obstacles_agree_with_the_reference(walled_nav: NavigationFunction) -> None:
    # Obstacles in view: W is a shapely polygon, Delaunay-triangulated (or cut by the
    # unusable NF cells first); the triangles' quadrature runs compiled.
    from commflock.agents.geometry.visibility import ObstacleMap

    omap = ObstacleMap.from_geometries([box(8.0, 3.0, 9.0, 15.0), box(12.0, 10.0, 16.0, 11.0)])
    rng = np.random.default_rng(17)
    concave = 0
    for _ in range(150):
        q, nbrs, params, ylds = random_case(rng)
        q = rng.uniform([6.5, 2.0], [10.5, 16.0])  # next to the long wall
        nbrs = nbrs - nbrs.mean(axis=0) + q if nbrs.shape[0] else nbrs
        nbrs = nbrs[np.hypot(*(nbrs - q).T) > 1e-3]
        try:
            sr = safe_region(q, nbrs, params, bounds=BOUNDS, obstacles=omap)
        except ValueError:
            continue  # q inside an obstacle: not a configuration an agent reaches
        concave += not sr.convex
        c_fast = region_centroid(sr, walled_nav, params)
        c_ref = region_centroid(sr, walled_nav, reference(params))
        np.testing.assert_allclose(c_fast, c_ref, rtol=0, atol=1e-11)
    assert concave > 50


def _unfused_step(q, nbrs, nav, params, obstacles=None):
    """flocking_step's general path: five kernel calls with Python between them."""
    sr = safe_region(q, nbrs, params, bounds=BOUNDS, obstacles=obstacles)
    return constrained_waypoint(q, sr, region_centroid(sr, nav, params), nav, params)


@pytest.mark.parametrize("nav_name", ["open_nav", "walled_nav"])
def test_the_one_call_step_is_the_general_path_to_the_bit(nav_name: str, request) -> None:
    """commflock.agents.flocking.kernels.open_step against the kernels called one by one: the same
    waypoint, centroid, regions, flags, NF values and method, bit for bit, over random
    configurations (near walls of unusable NF cells too, where it hands the step back)."""
    nav = request.getfixturevalue(nav_name)
    rng = np.random.default_rng(11)
    methods, fused = set(), 0
    for _ in range(400):
        q, nbrs, params, _ = random_case(rng)
        params = replace(params, yielding=bool(rng.random() < 0.3))
        got = flocking_step(q, nbrs, nav, params, bounds=BOUNDS)
        want = _unfused_step(q, nbrs, nav, params)
        fused += got.regions.convex and params.k_phi != 0.0
        methods.add(got.method)
        np.testing.assert_array_equal(got.waypoint, want.waypoint)
        np.testing.assert_array_equal(got.centroid, want.centroid)
        np.testing.assert_array_equal(got.regions.region_xy, want.regions.region_xy)
        np.testing.assert_array_equal(got.regions.shrunk_xy, want.regions.shrunk_xy)
        assert (got.stayed, got.mirrored, got.nf_increased, got.method) == \
            (want.stayed, want.mirrored, want.nf_increased, want.method)
        assert (got.nf_before, got.nf_after) == (want.nf_before, want.nf_after) or \
            (np.isinf(got.nf_before) and np.isinf(want.nf_before))
    assert fused > 100 and {"none", "centroid", "search"} <= methods


def test_the_one_call_step_leaves_obstacles_in_view_to_the_general_path(walled_nav: NavigationFunction) -> None:
    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.1, margin=0.05)
    wall = [box(8.0, 3.0, 9.0, 15.0)]
    q, nbrs = np.array([7.2, 8.0]), np.array([[6.2, 8.0], [7.2, 9.0]])
    got = flocking_step(q, nbrs, walled_nav, params, bounds=BOUNDS, obstacles=wall)
    want = _unfused_step(q, nbrs, walled_nav, params, obstacles=wall)
    assert not got.regions.convex
    np.testing.assert_array_equal(got.waypoint, want.waypoint)


def test_the_clipping_order_is_numpys_stable_sort_ties_included() -> None:
    """The kernels' own sorts (numba's generic ones cost seconds of compilation) order as
    ``np.argsort(kind="mergesort")`` does, equal depths in index order; the angles of the
    hull test come out as ``np.sort`` gives them, NaN last."""
    rng = np.random.default_rng(11)
    for _ in range(300):
        n = int(rng.integers(0, 40))
        excess = rng.choice([-1.0, 0.0, 0.25, 0.5, 1.0, np.inf], n) if rng.random() < 0.5 else rng.normal(size=n)
        cut = np.flatnonzero(excess > 0.0)
        expected = cut[np.argsort(-excess[cut], kind="mergesort")]
        np.testing.assert_array_equal(kernels._deepest_first(excess), expected)
    for _ in range(300):
        m = int(rng.integers(0, 9))
        nbrs = 0.5 + rng.choice([-1.0, 0.0, 1.0], (m, 2)) * rng.choice([1.0, 2.0], (m, 1))  # equal angles
        if rng.random() < 0.2 and m:
            nbrs[int(rng.integers(m))] = np.nan
        assert kernels._in_convex_hull(0.5, 0.5, nbrs) == _hull_by_np_sort(0.5, 0.5, nbrs)


def _hull_by_np_sort(qx: float, qy: float, nbrs: np.ndarray) -> bool:
    """The kernel's angular hull test with ``np.sort``: no angular gap of π or more."""
    ang = np.array([math.atan2(y - qy, x - qx) for x, y in nbrs.tolist() if x != qx or y != qy])
    if ang.shape[0] < 3:
        return False
    a = np.sort(ang)
    gap = a[0] + 2.0 * np.pi - a[-1]
    for k in range(a.shape[0] - 1):
        if a[k + 1] - a[k] > gap:
            gap = a[k + 1] - a[k]
    return bool(gap < np.pi - 1e-12)
