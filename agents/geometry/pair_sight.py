"""A convex obstacle-free region shared by two robots that must keep line of sight (§5.2).

Two partners at a and b that see each other (the segment ``[a, b]`` meets no obstacle)
both compute the same convex set ``C(a, b)``:

1. the disc ``D`` of radius ``ρ`` about the midpoint ``m = (a + b) / 2`` (its inscribed
   regular polygon), with ``ρ = R_max / 2`` (or just enough to hold a and b);
2. for each obstacle edge within δ of ``D``, nearest first, unless an earlier half-plane
   already puts the whole edge on its far side: the half-plane separating the segment
   from the edge at their nearest points ``p ∈ [a, b]``, ``r`` on the edge, moved ``g``
   towards the segment, ``n·x <= n·r - g`` with ``n = (r - p) / |r - p|``;
3. ``C`` is ``D`` cut by those half-planes, with ``g = min(δ, gap / 2)``, gap the
   segment's distance to the nearest obstacle edge in ``D``.

``C`` is convex and contains ``[a, b]``. Every point of ``C`` is at least ``g`` from every
obstacle edge: from a considered edge by its own half-plane (or an earlier one the whole
edge lies beyond), from any other because it is more than δ from ``D``. So ``C`` holds
no obstacle point (one would be joined to the segment by a path in ``C`` crossing the
obstacle's boundary), any two points of ``C`` see each other with ``g`` to spare, and, as
``C ⊂ D``, they are less than ``2ρ`` apart. The construction is symmetric: the two points are put in one order
first, so both partners get the same floats.

The separating half-planes taken nearest first are those of the "safe flight corridor"
constructions used in path planning; ``C`` is large, not the largest such set.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from commflock.agents.geometry.visibility import ObstacleMap
from commflock.agents.geometry.voronoi import clip_convex, regular_polygon

__all__ = ["segment_clear", "shared_sight_region"]


def segment_clear(a: ArrayLike, b: ArrayLike, obstacles: ObstacleMap) -> bool:
    """Whether the segment from a to b [m] meets no obstacle (touching counts as blocked)."""
    pa = np.asarray(a, dtype=float).reshape(2)
    pb = np.asarray(b, dtype=float).reshape(2)
    if obstacles.empty:
        return True
    geom = shapely.Point(pa) if np.array_equal(pa, pb) else shapely.LineString([pa, pb])
    return not obstacles.union.intersects(geom)


def shared_sight_region(
    a: ArrayLike,
    b: ArrayLike,
    obstacles: ObstacleMap,
    *,
    clearance: float,
    radius: float,
    segments: int = 64,
) -> NDArray[np.float64] | None:
    """The convex region ``C(a, b)`` of two partners that see each other (module docstring).

    Parameters
    ----------
    a, b : (2,) array_like
        The partners' positions, metres; the result does not depend on their order.
    obstacles : ObstacleMap
        Opaque obstacles (the map both partners know), metres.
    clearance : float
        δ, the distance ``C`` keeps from the obstacle edges when the segment is at
        least 2δ clear of them, metres.
    radius : float
        ρ, the radius of the disc about the midpoint, metres (normally ``R_max / 2``,
        so two points of ``C`` stay within sensing range); enlarged when the inscribed
        polygon would not hold a and b.
    segments : int
        Vertices of the disc's polygon.

    Returns
    -------
    (K, 2) ndarray or None
        Vertices of ``C``, counter-clockwise, not closed, metres; None when the
        segment meets an obstacle (no convex obstacle-free set holds both).

    Examples
    --------
    >>> from shapely.geometry import box
    >>> m = ObstacleMap.from_geometries([box(1.0, 0.5, 2.0, 1.5)])
    >>> c = shared_sight_region([0.0, 0.0], [3.0, 0.0], m, clearance=0.1, radius=2.0)
    >>> bool(c[:, 1].max() <= 0.4 + 1e-12), shared_sight_region([0, 1], [3, 1], m, clearance=0.1, radius=2.0)
    (True, None)
    """
    if not (math.isfinite(clearance) and clearance >= 0.0):
        raise ValueError(f"clearance: must be non-negative and finite, got {clearance!r}")
    if not (math.isfinite(radius) and radius > 0.0):
        raise ValueError(f"radius: must be positive and finite, got {radius!r}")
    pa = np.asarray(a, dtype=float).reshape(2)
    pb = np.asarray(b, dtype=float).reshape(2)
    if not (np.isfinite(pa).all() and np.isfinite(pb).all()):
        raise ValueError("a, b: positions must be finite")
    if (pb[0], pb[1]) < (pa[0], pa[1]):  # one order for both partners: the same floats
        pa, pb = pb, pa
    if not segment_clear(pa, pb, obstacles):
        return None
    mid = 0.5 * (pa + pb)
    half = 0.5 * math.hypot(pb[0] - pa[0], pb[1] - pa[1])
    # the inscribed polygon's inradius is ρ cos(π / segments): keep both ends inside it
    rho = max(float(radius), (half + 1e-6) / math.cos(math.pi / segments))
    disc = regular_polygon(mid, rho, segments)
    # edges within δ beyond D too, so that every point of C keeps g from every edge
    near = obstacles.edges_near(mid, rho + float(clearance))
    if near.size == 0:
        return disc
    ea, eb = obstacles.edge_a[near], obstacles.edge_b[near]
    seg = shapely.Point(pa) if half == 0.0 else shapely.LineString([pa, pb])
    nearest = shapely.get_coordinates(shapely.shortest_line(seg, shapely.linestrings(np.stack([ea, eb], axis=1))))
    p, r = nearest[0::2], nearest[1::2]
    gap = np.hypot(r[:, 0] - p[:, 0], r[:, 1] - p[:, 1])
    if not gap.min() > 0.0:
        return None
    g = min(float(clearance), 0.5 * float(gap.min()))
    normals: list[NDArray[np.float64]] = []
    sides: list[float] = []  # n·r: the line through the edge's nearest point
    for i in np.argsort(gap, kind="stable").tolist():
        if normals:
            n_arr, c_arr = np.array(normals), np.array(sides)
            beyond = (np.minimum(n_arr @ ea[i], n_arr @ eb[i]) >= c_arr)  # the whole edge on a far side
            if beyond.any():
                continue
        n = (r[i] - p[i]) / gap[i]
        normals.append(n)
        sides.append(float(n @ r[i]))
    out = clip_convex(disc, np.array(normals), np.array(sides) - g)
    return out if out.shape[0] >= 3 else None
