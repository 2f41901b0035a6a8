"""Voronoi cells, mirroring, line of sight and weighted centroids (thesis §4.2–§4.3)."""

from __future__ import annotations

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from commflock.agents.geometry.centroid import fan_triangles, quadrature_nodes, triangulate, weighted_centroid
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.visibility import ObstacleMap, visibility_polygon, visible_part
from commflock.agents.geometry.voronoi import (
    clip_convex,
    in_convex_hull,
    mirror,
    mirror_if_outside,
    regular_polygon,
    voronoi_cell,
)

BIG = (-50.0, -50.0, 50.0, 50.0)


# ------------------------------------------------------------------ cells
def test_hexagonal_cell_for_six_neighbours():
    d = 1.7
    ang = np.pi / 3 * np.arange(6)
    nbrs = d * np.stack([np.cos(ang), np.sin(ang)], 1)
    cell = voronoi_cell([0.0, 0.0], nbrs, bounds=BIG)
    # Regular hexagon with apothem d/2, circumradius d/√3: area (3√3/2)(d/√3)² = (√3/2)d².
    assert cell.area == pytest.approx(np.sqrt(3) / 2 * d**2, rel=1e-12)
    radii = np.hypot(*np.asarray(cell.exterior.coords)[:-1].T)
    np.testing.assert_allclose(radii, d / np.sqrt(3), rtol=1e-12)
    assert len(cell.exterior.coords) == 7


def test_cell_clipped_to_bounds_and_open_side():
    cell = voronoi_cell([1.0, 1.0], [[3.0, 1.0]], bounds=(0, 0, 4, 2))
    assert cell.normalize().equals_exact(box(0, 0, 2, 2).normalize(), 1e-12)


def test_shares_move_the_bisector():
    half = voronoi_cell([0, 0], [[2.0, 0.0]], bounds=(-1, -1, 3, 1))
    far = voronoi_cell([0, 0], [[2.0, 0.0]], bounds=(-1, -1, 3, 1), shares=[0.95])
    near = voronoi_cell([0, 0], [[2.0, 0.0]], bounds=(-1, -1, 3, 1), shares=[0.05])
    assert half.bounds[2] == pytest.approx(1.0)
    assert far.bounds[2] == pytest.approx(1.9)
    assert near.bounds[2] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="shares"):
        voronoi_cell([0, 0], [[2.0, 0.0]], bounds=(-1, -1, 3, 1), shares=[1.0])


def _reference_cell(q, nbrs, bounds):
    """Independent construction: intersect big shapely half-plane boxes."""
    cell = box(*bounds)
    for p in nbrs:
        m = 0.5 * (q + p)
        n = (p - q) / np.linalg.norm(p - q)
        t = np.array([-n[1], n[0]])
        big = 1e3
        half = Polygon([m + big * t, m - big * t, m - big * t - big * n, m + big * t - big * n])
        cell = cell.intersection(half)
    return cell


points = st.lists(
    st.tuples(st.floats(-5, 5, allow_nan=False), st.floats(-5, 5, allow_nan=False)), min_size=1, max_size=15
)


@settings(max_examples=60, deadline=None)
@given(points, st.tuples(st.floats(-4, 4), st.floats(-4, 4)))
def test_cell_matches_reference_and_is_convex(nbr_list, qt):
    q = np.array(qt)
    nbrs = np.array(nbr_list)
    nbrs = nbrs[np.hypot(*(nbrs - q).T) > 1e-3]
    bounds = (-6.0, -6.0, 6.0, 6.0)
    cell = voronoi_cell(q, nbrs, bounds=bounds)
    ref = _reference_cell(q, nbrs, bounds)
    assert cell.is_valid
    assert cell.symmetric_difference(ref).area < 1e-9 * max(1.0, ref.area)
    assert cell.convex_hull.area == pytest.approx(cell.area, rel=1e-9, abs=1e-12)
    assert cell.buffer(1e-9).contains(Point(q))
    # Every sampled point of the cell is at least as close to q as to any neighbour.
    x0, y0, x1, y1 = cell.bounds
    s = np.random.default_rng(0).uniform([x0, y0], [x1, y1], (300, 2))
    s = s[shapely.contains_xy(cell, s[:, 0], s[:, 1])]
    if nbrs.shape[0] == 0:
        assert cell.area == pytest.approx(144.0)
        return
    dq = np.hypot(*(s - q).T)
    dn = np.hypot(s[:, None, 0] - nbrs[None, :, 0], s[:, None, 1] - nbrs[None, :, 1]).min(axis=1)
    assert np.all(dq <= dn + 1e-9)


def test_clip_convex_empty_and_untouched():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)
    assert clip_convex(sq, [[1.0, 0.0]], [-1.0]).shape == (0, 2)
    np.testing.assert_array_equal(clip_convex(sq, [[1.0, 0.0]], [5.0]), sq)


def test_coincident_neighbour_is_rejected():
    with pytest.raises(ValueError, match="neighbors"):
        voronoi_cell([1, 1], [[1, 1]], bounds=BIG)


# -------------------------------------------------------------- mirroring
def test_convex_hull_test():
    tri = [[1, 0], [-1, 1], [-1, -1]]
    assert in_convex_hull([0, 0], tri)
    assert not in_convex_hull([2, 0], tri)
    assert in_convex_hull([1, 0.0], [[2, 0], [0, 1], [0, -1]])
    assert not in_convex_hull([0, 0.0], [[2, 0], [0, 1], [0, -1]])  # on the boundary: outside
    assert not in_convex_hull([0, 0], [[1, 0], [-1, 0]])  # degenerate hull
    assert not in_convex_hull([0, 0], [[1, 0], [2, 0], [3, 0]])  # collinear
    assert not in_convex_hull([0, 0], [])


def test_mirroring_rule_bounds_the_cell():
    q = np.array([0.0, 0.0])
    nbrs = np.array([[1.0, 0.2], [0.8, -0.9]])
    mirrors, used = mirror_if_outside(q, nbrs, 1.0)
    assert used
    np.testing.assert_allclose(np.hypot(*mirrors.T), 1.0)
    np.testing.assert_allclose(mirrors, mirror(q, nbrs, 1.0))
    cell = voronoi_cell(q, np.vstack([nbrs, mirrors]), bounds=BIG)
    assert cell.area < 2.0  # bounded near q instead of reaching the 100 m box
    inside = np.array([[1, 0], [-1, 1], [-1, -1]], dtype=float)
    m2, used2 = mirror_if_outside(q, inside, 1.0)
    assert not used2 and m2.shape == (0, 2)


# -------------------------------------------------------------- visibility
def _brute_visible(q, pts, obstacles):
    segs = shapely.linestrings(np.stack([np.broadcast_to(q, pts.shape), pts], axis=1))
    union = shapely.union_all(obstacles)
    return ~shapely.intersects(segs, union)


def test_visibility_behind_a_box():
    q = np.array([0.0, 0.0])
    ob = box(1, -1, 2, 1)
    vis = visibility_polygon(q, [ob], radius=3.0, segments=256)
    assert not vis.contains(Point(2.5, 0.0))  # in the shadow
    assert not vis.contains(Point(1.5, 0.0))  # inside the obstacle
    assert vis.contains(Point(0.9, 0.0)) and vis.contains(Point(1.5, 1.8))  # in front / beside
    # Shadow within radius 3: the wedge between y = ±x beyond x = 1 cut by the circle.
    wedge = Polygon([(1, 1), (1, -1), (3, -3), (3, 3)]).intersection(Point(0, 0).buffer(3, 256))
    disc = Polygon(regular_polygon(q, 3.0, 256))
    assert vis.area == pytest.approx(disc.area - wedge.area, rel=2e-3)


@pytest.mark.parametrize("q", [(7.5, 1.0), (7.5, 4.5), (5.0, 4.0), (10.0, 7.0)])
def test_visibility_non_convex_matches_brute_force(q):
    u_shape = Polygon([(6, 2), (9, 2), (9, 6), (8, 6), (8, 3), (7, 3), (7, 6), (6, 6)])
    holed = box(3, 5, 5, 9).difference(box(3.5, 6, 4.5, 8))
    obstacles = [u_shape, holed]
    q = np.array(q)
    vis = visibility_polygon(q, obstacles, radius=4.0, segments=128)
    pts = np.random.default_rng(1).uniform(q - 4, q + 4, (4000, 2))
    pts = pts[shapely.contains_xy(Polygon(regular_polygon(q, 4.0, 128)), pts[:, 0], pts[:, 1])]
    expect = _brute_visible(q, pts, obstacles)
    got = shapely.contains_xy(vis, pts[:, 0], pts[:, 1])
    near_edge = shapely.distance(shapely.points(pts), vis.boundary) < 1e-6
    assert np.all((got == expect) | near_edge)
    assert expect.any() and (~expect).any()


def test_visible_part_agrees_with_visibility_polygon():
    obstacles = ObstacleMap.from_geometries([box(1, -1, 2, 1), Polygon([(-2, 0.5), (-1, 2), (-2.5, 1.5)])])
    q = np.array([0.1, 0.2])
    cell = np.array([[-2.5, -2.0], [2.5, -2.0], [2.5, 2.0], [-2.5, 2.0]])
    a = visible_part(q, cell, obstacles)
    b = Polygon(cell).intersection(visibility_polygon(q, obstacles, radius=10.0))
    assert a.symmetric_difference(b).area < 1e-9


def test_viewpoint_inside_obstacle_sees_nothing():
    assert visibility_polygon([1.5, 0.0], [box(1, -1, 2, 1)], radius=2.0).is_empty


def test_dilated_map_contains_the_offset():
    m = ObstacleMap.from_geometries([box(0, 0, 1, 1)])
    g = m.dilated(0.2)
    ang = np.linspace(0, 2 * np.pi, 400)
    ring = np.stack([1 + 0.2 * np.cos(ang), 1 + 0.2 * np.sin(ang)], 1)  # around a corner
    assert np.all(shapely.intersects_xy(g.union, ring[:, 0], ring[:, 1]))
    assert g is m.dilated(0.2)  # cached


# ---------------------------------------------------------------- centroid
def _grid_centroid(region, weight, h):
    x0, y0, x1, y1 = region.bounds
    X, Y = np.meshgrid(np.arange(x0 + h / 2, x1, h), np.arange(y0 + h / 2, y1, h))
    X, Y = X.ravel(), Y.ravel()
    m = shapely.contains_xy(region, X, Y)
    P = np.stack([X[m], Y[m]], 1)
    w = weight(P)
    w = np.where(np.isfinite(w), w, 0.0)
    return (w @ P) / w.sum()


def test_unit_weight_centroid_is_polygon_centroid():
    poly = Polygon([(0, 0), (3, 0), (3, 1), (1, 1), (1, 3), (0, 3)])
    c = weighted_centroid(poly, lambda p: np.ones(len(p)), max_edge=0.7)
    np.testing.assert_allclose(c, [poly.centroid.x, poly.centroid.y], atol=1e-12)
    np.testing.assert_allclose(weighted_centroid(poly), [poly.centroid.x, poly.centroid.y], atol=1e-12)


def test_quadrature_is_exact_for_quadratics():
    tris = triangulate(Polygon([(0, 0), (2, 0), (2.5, 1.5), (0.5, 2.0)]))
    nodes, w = quadrature_nodes(tris, max_edge=0.9)
    fan_nodes, fan_w = quadrature_nodes(fan_triangles([(0, 0), (2, 0), (2.5, 1.5), (0.5, 2.0)]), max_edge=0.4)
    f = lambda p: 1 + p[:, 0] * p[:, 1] - 0.5 * p[:, 1] ** 2 + 3 * p[:, 0]  # noqa: E731
    assert (w * f(nodes)).sum() == pytest.approx((fan_w * f(fan_nodes)).sum(), rel=1e-12)
    assert w.sum() == pytest.approx(Polygon([(0, 0), (2, 0), (2.5, 1.5), (0.5, 2.0)]).area, rel=1e-12)


def _reference_quadrature(tris, max_edge, g=2):
    """quadrature_nodes written out triangle by triangle, panel by panel (collapsed coordinates)."""
    x, w = np.polynomial.legendre.leggauss(g)
    x, w = 0.5 * (x + 1.0), 0.5 * w
    nodes, weights = [], []
    for t in np.asarray(tris, dtype=float):
        sides = [t[2] - t[1], t[0] - t[2], t[1] - t[0]]
        lengths = [np.hypot(*s) for s in sides]
        k = int(np.argmin(lengths))
        a, b = t[k], t[(k + 1) % 3]
        ab, bc = b - a, sides[k]
        area = 0.5 * abs(ab[0] * bc[1] - ab[1] * bc[0])
        nu = max(1, int(np.ceil(max(lengths[(k + 1) % 3], lengths[(k + 2) % 3]) / max_edge - 1e-9)))
        nv = max(1, int(np.ceil(lengths[k] / max_edge - 1e-9)))
        for iu in range(nu):
            for iv in range(nv):
                for i in range(g):
                    for j in range(g):
                        u, v = (iu + x[i]) / nu, (iv + x[j]) / nv
                        nodes.append(a + u * ab + u * v * bc)
                        weights.append(2.0 * area / (nu * nv) * u * w[i] * w[j])
    return np.array(nodes).reshape(-1, 2), np.array(weights)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=3, max_size=12),
       st.floats(0.25, 2.0), st.integers(1, 3))
def test_quadrature_nodes_match_a_triangle_by_triangle_reference(pts, max_edge, g):
    hull = shapely.MultiPoint(pts).convex_hull
    if hull.geom_type != "Polygon" or hull.area < 1e-6:
        return
    for tris in (fan_triangles(np.asarray(hull.exterior.coords)[:-1]), triangulate(hull)):
        nodes, w = quadrature_nodes(tris, max_edge, gauss_points=g)
        ref_nodes, ref_w = _reference_quadrature(tris, max_edge, g)
        np.testing.assert_allclose(nodes, ref_nodes, rtol=0, atol=1e-12)
        np.testing.assert_allclose(w, ref_w, rtol=1e-12, atol=0)


@pytest.mark.parametrize("k_phi", [1.0, 3.0])
@pytest.mark.parametrize("where", [(6.6, 5.0), (4.4, 5.5), (10.8, 10.6)])
def test_exponential_weight_centroid_matches_fine_grid(k_phi, where):
    d = 1.0
    obstacles = [box(5, 2, 6, 9), Polygon([(7, 6), (9, 6.5), (8, 9)])]
    nav = NavigationFunction.build(obstacles, (0, 0, 12, 12), (11, 11), 0.25)
    q = np.array(where)
    ang = np.pi / 3 * np.arange(6) + 0.3
    nbrs = q + d * np.stack([np.cos(ang), np.sin(ang)], 1) * [1.0, 0.9]
    region = voronoi_cell(q, nbrs, bounds=(0, 0, 12, 12)).intersection(Point(q).buffer(1.5))
    # φ = 0 where NF is inf: integrate over the usable part, as the flocking step does.
    region = region.difference(nav.blocked_region())
    f0 = nav(q)
    weight = lambda p: np.exp(-k_phi * (nav(p) - f0))  # noqa: E731
    c = weighted_centroid(region, weight, max_edge=0.2 * d)
    ref = _grid_centroid(region, weight, 1.5e-3)
    assert np.linalg.norm(c - ref) < 1e-3 * d


def test_visible_part_from_outside_the_polygon():
    # q lies outside the polygon; the wall between them hides part of it.
    obstacles = [box(1.0, -0.5, 1.2, 0.5)]
    q = np.array([0.0, 0.0])
    cell = np.array([[2.0, -1.0], [3.0, -1.0], [3.0, 1.0], [2.0, 1.0]])
    a = visible_part(q, cell, obstacles)
    b = Polygon(cell).intersection(visibility_polygon(q, obstacles, radius=10.0))
    assert a.area < 2.0
    assert a.symmetric_difference(b).area < 1e-9


def test_viewpoint_deep_inside_a_large_obstacle_sees_nothing():
    big = box(-10, -10, 10, 10)
    assert visibility_polygon([0.0, 0.0], [big], radius=1.0).is_empty
    assert visible_part([0.0, 0.0], [[-1, -1], [1, -1], [1, 1], [-1, 1]], [big]).is_empty
