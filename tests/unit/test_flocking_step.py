"""The constrained flocking step (4.4)–(4.9), yielding (§4.3.3) and a small swarm."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import shapely
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from commflock.agents.analysis.flocking_sim import simulate_flocking
from commflock.agents.flocking.step.centroid import region_centroid
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.region import safe_region
from commflock.agents.flocking.step.waypoint import flocking_step
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.agents.geometry.voronoi import bisector_halfplanes, box_halfplanes, clip_convex, mirror_if_outside, regular_polygon
from commflock.agents.geometry.centroid import weighted_centroid
from commflock.agents.flocking.yielding import YieldState, next_yield_state, should_yield, yield_shares

BOUNDS = (0.0, 0.0, 16.0, 16.0)
OBSTACLES = [
    Polygon([(6, 5), (10, 4.5), (11, 7), (8, 8.5)]),
    Polygon([(12, 8), (15.5, 8.5), (15.5, 10), (12.5, 9.5)]),
    box(2, 9, 7, 10.5),
]
GOAL = (13.0, 14.0)
PARAMS = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.15, margin=0.03)
DELTA = PARAMS.clearance


@pytest.fixture(scope="module")
def world():
    omap = ObstacleMap.from_geometries(OBSTACLES)
    nav = NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, 0.25)
    return nav, omap


def _free(nav, omap, p, clearance):
    p = np.asarray(p, dtype=float)
    inside = (p >= np.array(BOUNDS[:2]) + clearance).all() and (p <= np.array(BOUNDS[2:]) - clearance).all()
    return bool(inside and np.isfinite(nav(p)) and omap.distance(p[None])[0] >= clearance)


xy = st.tuples(st.floats(0.5, 15.5), st.floats(0.5, 15.5))
offsets = st.lists(st.tuples(st.floats(0.0, 2 * np.pi), st.floats(0.4, 2.9)), max_size=12)


# ------------------------------------------------------------ single step
@settings(max_examples=50, deadline=None)
@given(xy, offsets, st.sampled_from([0.0, 1.0]))
def test_step_satisfies_constraints(world, qt, offs, k_phi):
    nav, omap = world
    q = np.array(qt)
    assume(_free(nav, omap, q, DELTA))
    nbrs = np.array([q + r * np.array([np.cos(a), np.sin(a)]) for a, r in offs]).reshape(-1, 2)
    params = replace(PARAMS, k_phi=k_phi)
    s = flocking_step(q, nbrs, nav, params, obstacles=omap, bounds=BOUNDS)
    wp = s.waypoint
    assert np.linalg.norm(wp - q) < params.u_max
    if s.stayed:
        assert np.array_equal(wp, q) and s.method == "none"
        return
    # (4.5): NF decreases by more than ε.
    assert nav(wp) < nav(q) - params.epsilon
    assert s.nf_after == nav(wp) and not s.nf_increased
    # (4.6)-(4.8) with bodies: inside the shrunk safe region, which lies in W.
    assert s.safe_region.distance(Point(wp)) < 1e-9
    assert s.safe_region.difference(s.region).area < 1e-9
    # The body at the waypoint and on the way there is clear of obstacles.
    path = shapely.LineString([q, wp]).buffer(params.body_radius)
    assert not path.intersects(omap.union)
    for p in nbrs:  # beyond the (possibly mirrored) bisector by at least δ
        n = (p - q) / np.linalg.norm(p - q)
        assert (wp - q) @ n <= 0.5 * np.linalg.norm(p - q) - DELTA + 1e-9


@settings(max_examples=50, deadline=None)
@given(xy, st.floats(0.0, 2 * np.pi), st.floats(2 * DELTA, 3.5), offsets)
def test_two_agents_never_collide(world, qt, ang, dist, others):
    """Safety (Prop. 4.3.1) for bodies: waypoints stay 2·(body radius + margin) apart."""
    nav, omap = world
    a = np.array(qt)
    b = a + dist * np.array([np.cos(ang), np.sin(ang)])
    assume(_free(nav, omap, a, DELTA) and _free(nav, omap, b, DELTA))
    third = np.array([a + r * np.array([np.cos(t), np.sin(t)]) for t, r in others]).reshape(-1, 2)
    third = third[(np.hypot(*(third - a).T) > 2 * DELTA) & (np.hypot(*(third - b).T) > 2 * DELTA)]
    sense = PARAMS.r_max
    na = np.vstack([b[None] if dist < sense else np.empty((0, 2)), third[np.hypot(*(third - a).T) < sense]])
    nb = np.vstack([a[None] if dist < sense else np.empty((0, 2)), third[np.hypot(*(third - b).T) < sense]])
    sa = flocking_step(a, na, nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    sb = flocking_step(b, nb, nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    gap = np.linalg.norm(sa.waypoint - sb.waypoint)
    assert gap >= 2 * PARAMS.body_radius
    assert gap >= 2 * DELTA - 1e-9
    if dist < sense:
        assert sa.safe_region.intersection(sb.safe_region).area < 1e-12
        assert sa.safe_region.distance(sb.safe_region) >= 2 * DELTA - 1e-9


def _reference_regions(q, nbrs, params, bounds, shares):
    """W and W_δ (no obstacles) the straightforward way: the disc polygon clipped by every half-plane, twice."""
    mirrors, _ = mirror_if_outside(q, nbrs, params.d)
    parts = [bisector_halfplanes(q, nbrs, shares), box_halfplanes(bounds)]
    if len(mirrors):
        parts.append(bisector_halfplanes(q, mirrors))
    n = np.concatenate([p[0] for p in parts])
    c = np.concatenate([p[1] for p in parts])
    r, delta, segs = 0.5 * params.r_max, params.clearance, params.disc_segments
    region = clip_convex(regular_polygon(q, r, segs), n, c)
    shrunk = clip_convex(regular_polygon(q, r - delta, segs), n, c - delta)
    return [Polygon(p) if len(p) >= 3 else Polygon() for p in (region, shrunk)]


def _same_polygon(a, b, tol=1e-9):
    if a.is_empty or b.is_empty:
        return a.area < tol and b.area < tol
    # Vertex sets within tol and equal areas: GEOS's overlay (symmetric_difference) can
    # return a whole triangle's area for two copies that differ by 1e-16 in one vertex.
    return shapely.hausdorff_distance(a, b) < tol and abs(a.area - b.area) < tol


@settings(max_examples=150, deadline=None)
@given(xy, st.lists(st.tuples(st.floats(0.0, 2 * np.pi), st.floats(0.05, 2.9), st.booleans()), max_size=20),
       st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 3.0)), st.sampled_from([16, 64]))
@example(qt=(0.5, 0.5), offs=[(0.8203125, 0.8203125, True)], wall=(0.0, 0.0), segments=64)
def test_fused_regions_match_two_separate_clips(qt, offs, wall, segments):
    """W_δ is cut by W's bounding half-planes only (erosion distributes over intersection): same sets."""
    q = np.array(qt)
    bounds = (q[0] - 0.2 - wall[0], q[1] - 0.2 - wall[1], 16.0 + wall[0], 16.0 + wall[1])
    nbrs = np.array([q + r * np.array([np.cos(a), np.sin(a)]) for a, r, _ in offs]).reshape(-1, 2)
    flags = np.array([y for _, _, y in offs], dtype=bool)
    params = replace(PARAMS, disc_segments=segments)
    shares = yield_shares(flags, distances=np.hypot(*(nbrs - q).T), share=params.yield_share,
                          clearance=params.clearance) if len(offs) else None
    sr = safe_region(q, nbrs, params, bounds=bounds, yielding_neighbors=flags if len(offs) else None)
    region, shrunk = _reference_regions(q, nbrs, params, bounds, shares)
    assert sr.convex
    assert _same_polygon(sr.region, region) and _same_polygon(sr.shrunk, shrunk)
    np.testing.assert_array_equal(np.asarray(sr.region.exterior.coords)[:-1] if not region.is_empty
                                  else np.empty((0, 2)), sr.region_xy)


@settings(max_examples=60, deadline=None)
@given(xy, offsets)
def test_step_matches_a_shapely_reference(world, qt, offs):
    """Centroid over W and the exact waypoint agree with plain shapely/grid computations."""
    nav, omap = world
    q = np.array(qt)
    assume(_free(nav, omap, q, DELTA))
    nbrs = np.array([q + r * np.array([np.cos(a), np.sin(a)]) for a, r in offs]).reshape(-1, 2)
    s = flocking_step(q, nbrs, nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    if s.region.is_empty:
        return
    # c(W): the generic weighted centroid (constrained Delaunay, no fan, no shortcut tests).
    phi = lambda p: np.exp(-PARAMS.k_phi * nav(p))  # noqa: E731
    cut = s.region.intersection(box(*nav.bounds)).difference(nav.blocked_region())
    ref_c = weighted_centroid(cut, phi, max_edge=PARAMS.panel) if cut.area > 0 else np.full(2, np.nan)
    # Both are quadratures of the same integral over different triangulations; they agree
    # to the accuracy the centroid is specified to (1e-3 d; 7.6e-4 d seen at a wall).
    np.testing.assert_allclose(s.centroid, ref_c, atol=1e-3 * PARAMS.d)
    if s.method == "centroid":  # the point of W_δ within u_max closest to c
        if safe_region(q, nbrs, PARAMS, bounds=BOUNDS, obstacles=omap).convex:  # the circle (inscribed: 4e-7 m)
            disc = Point(q).buffer(PARAMS.u_max, quad_segs=1024)
        else:  # obstacles in view: its polygon
            disc = Polygon(regular_polygon(q, PARAMS.u_max * (1 - 1e-9), PARAMS.disc_segments))
        dom = s.safe_region.intersection(disc)
        assert dom.distance(Point(s.waypoint)) < 1e-6
        assert abs(np.hypot(*(s.waypoint - s.centroid)) - dom.distance(Point(s.centroid))) < 1e-6


def test_agent_at_goal_stays(world):
    nav, omap = world
    s = flocking_step(nav.goal, [[12.0, 14.0]], nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    assert s.stayed and s.method == "none" and np.array_equal(s.waypoint, nav.goal)


def test_isolated_agent_moves_downhill_by_u_max(world):
    nav, omap = world
    q = np.array([13.0, 2.0])
    s = flocking_step(q, np.empty((0, 2)), nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    assert not s.stayed and not s.mirrored
    assert np.linalg.norm(s.waypoint - q) == pytest.approx(PARAMS.u_max, rel=1e-6)
    assert s.region.area == pytest.approx(np.pi * 1.5**2, rel=3e-3)  # the whole S_i polygon


def test_mirroring_when_outside_the_hull(world):
    nav, omap = world
    q = np.array([13.0, 3.0])
    nbrs = q + np.array([[0.0, 1.0], [0.8, 0.7], [-0.8, 0.7]])  # all above q
    sr = safe_region(q, nbrs, PARAMS, bounds=BOUNDS, obstacles=omap)
    assert sr.mirrored
    assert sr.region.bounds[1] >= q[1] - 0.5 * PARAMS.d / np.cos(np.arctan2(0.8, 0.7)) - 1e-9
    surrounded = np.vstack([nbrs, q + [[0.0, -1.0]]])
    assert not safe_region(q, surrounded, PARAMS, bounds=BOUNDS, obstacles=omap).mirrored


def test_zero_k_phi_uses_the_area_centroid(world):
    nav, omap = world
    p0 = replace(PARAMS, k_phi=0.0)
    q = np.array([13.0, 3.0])
    nbrs = q + np.array([[1.0, 0.1], [-0.2, 1.1], [-0.9, -0.6], [0.3, -1.0]])
    s = flocking_step(q, nbrs, nav, p0, obstacles=omap, bounds=BOUNDS)
    np.testing.assert_allclose(s.centroid, [s.region.centroid.x, s.region.centroid.y], atol=1e-12)


@pytest.mark.parametrize("q", [(13.0, 3.0), (10.6, 8.0), (11.8, 7.4)])
def test_step_centroid_matches_fine_grid(world, q):
    """c(W) of (4.3) within 1e-3 d, also near obstacles where NF = inf on a band."""
    nav, omap = world
    q = np.array(q)
    ang = np.pi / 3 * np.arange(6) + 0.2
    nbrs = q + 1.1 * np.stack([np.cos(ang), np.sin(ang)], 1)
    s = flocking_step(q, nbrs, nav, PARAMS, obstacles=omap, bounds=BOUNDS)
    W = s.region
    h = 1.5e-3
    x0, y0, x1, y1 = W.bounds
    X, Y = np.meshgrid(np.arange(x0 + h / 2, x1, h), np.arange(y0 + h / 2, y1, h))
    X, Y = X.ravel(), Y.ravel()
    m = shapely.contains_xy(W, X, Y)
    P = np.stack([X[m], Y[m]], 1)
    f = nav(P)
    w = np.where(np.isfinite(f), np.exp(-PARAMS.k_phi * (np.where(np.isfinite(f), f, 0) - np.nanmin(f))), 0.0)
    ref = (w @ P) / w.sum()
    assert np.linalg.norm(s.centroid - ref) < 1e-3 * PARAMS.d


def test_params_validation():
    with pytest.raises(ValueError, match="u_max"):
        replace(PARAMS, u_max=0.0)
    with pytest.raises(ValueError, match="r_max"):
        replace(PARAMS, r_max=0.3)
    with pytest.raises(ValueError, match="yield_share"):
        replace(PARAMS, yield_share=1.0)


# ---------------------------------------------------------------- yielding
def test_a_blocked_agent_yields_only_with_the_stall_rule():
    params = replace(PARAMS, yielding=True)
    assert params.yield_stall([0.0, 0.0], [0.0, 0.001]) == params.epsilon  # blocked: barely moved
    assert params.yield_stall([0.0, 0.0], [0.0, 0.2]) == 0.0  # moving: the thesis's rule alone
    assert replace(params, yield_on_stall=False).yield_stall([0.0, 0.0], [0.0, 0.0]) == 0.0
    assert should_yield(4, [2], 5.0, 5.0, stall=0.01) and not should_yield(4, [2], 5.0, 4.98, stall=0.01)


GAP_WALLS = [box(0, 6.0, 5.75, 6.4), box(6.25, 6.0, 12, 6.4)]  # a gap of 0.5 m: one body at a time


@pytest.fixture(scope="module")
def gap_course():
    return NavigationFunction.build(GAP_WALLS, (0, 0, 12, 12), (6.0, 10.0), 0.1), ObstacleMap.from_geometries(GAP_WALLS)


@pytest.mark.parametrize("yielding", [False, True])
def test_two_agents_before_a_one_body_gap(gap_course, yielding):
    """Fig. 4.6a: blocked for good without yielding; with it the higher id steps back."""
    nav, omap = gap_course
    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.1, body_radius=0.1, margin=0.05,
                            yielding=yielding)
    res = simulate_flocking([[5.5, 4.0], [6.5, 4.0]], nav, params, iterations=120, obstacles=omap,
                            bounds=(0, 0, 12, 12))
    # Safety holds to the margin, also where waypoints land on the grown walls' boundary
    # (before a fix the region then reached through the wall: clearance 0.071 m).
    assert res.min_clearance.min() >= params.clearance - 1e-9
    assert res.min_separation.min() >= 2 * params.clearance - 1e-9
    through = (res.positions[-1][:, 1] > 6.4).sum()
    assert through == (2 if yielding else 0)


def test_yield_decision():
    assert should_yield(4, [9, 2], 5.0, 5.1)
    assert not should_yield(1, [9, 2], 5.0, 5.1)  # lowest ID never yields
    assert not should_yield(4, [9, 2], 5.0, 4.9)  # moving downhill
    assert not should_yield(4, [], 5.0, 5.1)  # nobody around
    s = next_yield_state(YieldState(), decided=True, period=2)
    assert s.yielding and next_yield_state(s, decided=False).yielding
    assert not next_yield_state(next_yield_state(s, decided=False), decided=False).yielding


def test_yield_shares_are_capped_by_clearance():
    s = yield_shares([True, False, True], distances=[2.0, 2.0, 0.5], share=0.95, clearance=0.2)
    np.testing.assert_allclose(s, [0.9, 0.5, 0.6])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 2 * np.pi), st.floats(2 * DELTA, 2.5))
def test_intruding_on_a_yielding_neighbour_keeps_clearance(world, ang, dist):
    nav, omap = world
    y = np.array([13.0, 3.0])  # the yielding agent stands still
    a = y + dist * np.array([np.cos(ang), np.sin(ang)])
    p = replace(PARAMS, yielding=True)
    s = flocking_step(a, y[None], nav, p, obstacles=omap, bounds=BOUNDS, yielding_neighbors=[True])
    assert np.linalg.norm(s.waypoint - y) >= 2 * DELTA - 1e-9
    plain = safe_region(a, y[None], p, bounds=BOUNDS, obstacles=omap)
    asym = safe_region(a, y[None], p, bounds=BOUNDS, obstacles=omap, yielding_neighbors=[True])
    assert asym.shrunk.area >= plain.shrunk.area - 1e-12


def test_yielding_step_may_increase_nf(world):
    nav, omap = world
    p = replace(PARAMS, yielding=True, k_phi=0.0)
    q = np.array([13.0, 3.0])
    s = flocking_step(q, q + np.array([[0.0, 0.9], [0.8, 0.5], [-0.8, 0.5]]), nav, p, obstacles=omap, bounds=BOUNDS)
    # Neighbours uphill of the goal direction push the agent down: NF rises, allowed here.
    assert s.nf_increased and not s.stayed


# ------------------------------------------------------------------- swarm
def _start(n_cols=5, n_rows=4):
    xs, ys = np.meshgrid(np.arange(n_cols), np.arange(n_rows))
    return np.stack([11.0 + xs.ravel(), 1.0 + ys.ravel()], 1)


def test_swarm_reaches_goal_safely_and_flocks(world):
    nav, omap = world
    start = _start()
    assert start.shape == (20, 2)
    res = simulate_flocking(start, nav, PARAMS, iterations=300, obstacles=omap, bounds=BOUNDS)
    # Zero contacts: bodies never overlap each other or obstacles, at any iteration.
    assert res.min_separation.min() >= 2 * PARAMS.body_radius
    assert res.min_clearance.min() >= PARAMS.body_radius
    # Proposition 4.3.3 at every iteration.
    assert np.all(res.max_separation <= 2.0 * res.nf[0].max())
    # NF never increases for any agent (4.5), and the swarm gathers at the goal.
    assert np.all(np.diff(res.nf, axis=0) <= 1e-12)
    assert res.nf[-1].max() < 3.0
    assert res.nf[-1].mean() < 0.15 * res.nf[0].mean()


def test_yielding_swarm_through_a_gap_is_safe():
    wall = [box(0, 7, 7.3, 8), box(8.7, 7, 16, 8)]  # a 1.4 m gap
    omap = ObstacleMap.from_geometries(wall)
    nav = NavigationFunction.build(wall, BOUNDS, (8.0, 12.0), 0.25)
    p = replace(PARAMS, yielding=True)
    start = np.array([[6.5 + i, 4.0 + j] for i in range(3) for j in range(2)], dtype=float)
    res = simulate_flocking(start, nav, p, iterations=120, obstacles=omap, bounds=BOUNDS)
    assert res.min_separation.min() >= 2 * p.body_radius
    assert res.min_clearance.min() >= p.body_radius
    assert res.yielding.any()
    assert res.nf[-1].mean() < res.nf[0].mean() - 3.0


def test_agent_inside_a_large_obstacle_stays():
    big = [box(0, 0, 10, 10)]
    nav = NavigationFunction.build(big, (0, 0, 20, 20), (15.0, 15.0), 0.5)
    s = flocking_step([5.0, 5.0], np.empty((0, 2)), nav, PARAMS, obstacles=ObstacleMap.from_geometries(big))
    assert s.stayed and s.safe_region.is_empty
