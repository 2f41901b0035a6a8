"""Voronoi geometry an agent computes from what it senses (thesis §4.2.1–§4.2.2).

Cells are built exactly as intersections of half-planes (Definition 1, eq. 4.1): a
convex start polygon (the world box, optionally a polygonal sensing disc) is clipped by
one half-plane per neighbour. Mirroring follows Definition 4 (eq. 4.2) and the rule of
Algorithm 2, lines 6–10.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from commflock.agents.geometry.centroid import weighted_centroid

__all__ = [
    "bisector_halfplanes",
    "box_halfplanes",
    "clip_convex",
    "clip_points",
    "in_convex_hull",
    "mirror",
    "mirror_if_outside",
    "regular_polygon",
    "voronoi_cell",
    "weighted_centroid",
]


def mirror(position: ArrayLike, neighbors: ArrayLike, d: float) -> NDArray[np.float64]:
    """Mirror neighbours in the agent's position at a fixed distance (Definition 4, eq. 4.2).

    ``q_ji = q_i + d (q_i - q_j) / ||q_i - q_j||`` for every neighbour ``j``.

    Parameters
    ----------
    position : (2,) array_like
        The agent's position q_i, metres.
    neighbors : (M, 2) array_like
        Neighbour positions q_j, metres. A neighbour at the agent's own position has no
        direction and is left out.
    d : float
        Mirror distance, metres (the preferred inter-agent distance).

    Returns
    -------
    (K, 2) ndarray
        The virtual mirror agents, K <= M, metres.

    Examples
    --------
    >>> mirror([0.0, 0.0], [[2.0, 0.0], [0.0, -1.0]], 1.0)
    array([[-1.,  0.],
           [ 0.,  1.]])
    """
    q_i = np.asarray(position, dtype=float).reshape(2)
    q_j = np.asarray(neighbors, dtype=float).reshape(-1, 2)
    away = q_i - q_j
    norm = np.hypot(away[:, 0], away[:, 1])
    keep = norm > 0.0
    return q_i + d * away[keep] / norm[keep, None]


def in_convex_hull(position: ArrayLike, neighbors: ArrayLike) -> bool:
    """Whether the agent lies in the interior of the convex hull of its neighbours.

    Used by Algorithm 2, line 6. The test is angular: ``q_i`` is interior exactly when
    the directions towards the neighbours leave no angular gap of π or more. The
    boundary of the hull counts as outside, and so does a degenerate hull (fewer than 3
    neighbours, or all neighbours collinear with no gap below π): in those cases the
    plain Voronoi cell is unbounded on one side, and mirroring is what keeps it bounded
    (the purpose the thesis gives for the rule). Neighbours coinciding with ``q_i`` carry
    no direction and are ignored.

    Parameters
    ----------
    position : (2,) array_like
        The agent's position q_i, metres.
    neighbors : (M, 2) array_like
        Neighbour positions, metres.

    Returns
    -------
    bool

    Examples
    --------
    >>> in_convex_hull([0, 0], [[1, 0], [-1, 1], [-1, -1]])
    True
    >>> in_convex_hull([0, 0], [[1, 0], [-1, 0]])
    False
    """
    qx, qy = np.asarray(position, dtype=float).reshape(2).tolist()
    # Plain floats: a handful of neighbours, where array calls cost more than the maths.
    ang = sorted(math.atan2(y - qy, x - qx) for x, y in np.asarray(neighbors, dtype=float).reshape(-1, 2).tolist()
                 if x != qx or y != qy)
    if len(ang) < 3:
        return False
    gap = max(b - a for a, b in zip(ang, ang[1:]))
    return max(gap, ang[0] + 2.0 * math.pi - ang[-1]) < math.pi - 1e-12


def mirror_if_outside(position: ArrayLike, neighbors: ArrayLike, d: float) -> tuple[NDArray[np.float64], bool]:
    """The neighbour set of Algorithm 2, lines 6–10.

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    neighbors : (M, 2) array_like
        Sensed neighbours, metres.
    d : float
        Mirror distance, metres.

    Returns
    -------
    mirrors : (K, 2) ndarray
        The virtual mirror agents ``M_d(N_i, i)`` when q_i is not interior to
        ``convhull(N_i)`` (see :func:`in_convex_hull`), else an empty (0, 2) array.
        With no neighbours there is nothing to mirror.
    mirrored : bool
        Whether mirrors were added.
    """
    q_j = np.asarray(neighbors, dtype=float).reshape(-1, 2)
    if q_j.shape[0] == 0 or in_convex_hull(position, q_j):
        return np.empty((0, 2)), False
    return mirror(position, q_j, d), True


def regular_polygon(center: ArrayLike, radius: float, segments: int) -> NDArray[np.float64]:
    """Vertices of a regular polygon inscribed in a circle, counter-clockwise.

    Parameters
    ----------
    center : (2,) array_like
        Circle centre, metres.
    radius : float
        Circumradius, metres.
    segments : int
        Number of vertices (>= 3).

    Returns
    -------
    (segments, 2) ndarray
        Vertices, metres, not closed.
    """
    if segments < 3:
        raise ValueError(f"segments: need at least 3, got {segments!r}")
    c = np.asarray(center, dtype=float).reshape(2)
    return c + radius * _unit_polygon(int(segments))


@lru_cache(maxsize=32)
def _unit_polygon(segments: int) -> NDArray[np.float64]:
    ang = 2.0 * np.pi * np.arange(segments) / segments
    out = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    out.setflags(write=False)
    return out


def box_halfplanes(bounds: ArrayLike, erosion: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The world rectangle as four half-planes ``n·x <= c`` with unit normals.

    Parameters
    ----------
    bounds : (4,) array_like
        ``(xmin, ymin, xmax, ymax)``, metres.
    erosion : float
        Distance to move every side inwards, metres.

    Returns
    -------
    normals : (4, 2) ndarray
    offsets : (4,) ndarray
        metres.
    """
    xmin, ymin, xmax, ymax = (float(v) for v in np.asarray(bounds, dtype=float).reshape(4))
    if not (xmin < xmax and ymin < ymax):
        raise ValueError(f"bounds: expected xmin<xmax and ymin<ymax, got {bounds!r}")
    normals = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
    offsets = np.array([xmax, ymax, -xmin, -ymin]) - erosion
    return normals, offsets


def bisector_halfplanes(
    position: ArrayLike,
    neighbors: ArrayLike,
    shares: ArrayLike | None = None,
    erosion: float = 0.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Half-planes bounding the Voronoi cell of ``position`` (eq. 4.1).

    For neighbour ``j`` at distance ``r_j`` in unit direction ``n_j`` the half-plane is
    ``n_j·(x - q_i) <= s_j r_j - erosion``; ``s_j = 1/2`` is the perpendicular bisector
    of Definition 1, other shares give the asymmetric boundaries of §4.3.3.

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    neighbors : (M, 2) array_like
        Neighbour positions, metres; none may coincide with ``position``.
    shares : (M,) array_like, optional
        Fraction of the distance, from q_i towards each neighbour, where the boundary
        lies; default 0.5. Each must be in (0, 1).
    erosion : float
        Inward shift of every boundary, metres (Minkowski erosion of the cell).

    Returns
    -------
    normals : (M, 2) ndarray
        Unit normals.
    offsets : (M,) ndarray
        Right-hand sides, metres.
    """
    q = np.asarray(position, dtype=float).reshape(2)
    q_j = np.asarray(neighbors, dtype=float).reshape(-1, 2)
    rel = q_j - q
    dist = np.hypot(rel[:, 0], rel[:, 1])
    if np.any(dist == 0.0):
        raise ValueError("neighbors: a neighbour coincides with position")
    if shares is None:
        s = np.full(q_j.shape[0], 0.5)
    else:
        s = np.asarray(shares, dtype=float).reshape(-1)
        if s.shape[0] != q_j.shape[0]:
            raise ValueError(f"shares: expected {q_j.shape[0]} values, got {s.shape[0]}")
        if np.any(~(s > 0.0) | ~(s < 1.0)):
            raise ValueError("shares: every share must lie in (0, 1)")
    normals = rel / dist[:, None]
    offsets = normals @ q + s * dist - erosion
    return normals, offsets


def clip_convex(
    vertices: ArrayLike, normals: ArrayLike, offsets: ArrayLike
) -> NDArray[np.float64]:
    """Intersect a convex polygon with half-planes ``n_k·x <= c_k``.

    Sutherland–Hodgman clipping, one half-plane at a time; a vertex on a boundary line
    counts as inside. Half-planes that do not cut the input polygon are dropped with
    one vectorised test; the others are applied deepest-first so the polygon shrinks
    early.

    Parameters
    ----------
    vertices : (K, 2) array_like
        Convex polygon, counter-clockwise, not closed, metres.
    normals : (H, 2) array_like
        Half-plane normals (any length).
    offsets : (H,) array_like
        Right-hand sides.

    Returns
    -------
    (K', 2) ndarray
        The clipped polygon, counter-clockwise, not closed; (0, 2) when empty.

    Examples
    --------
    >>> sq = [[0, 0], [2, 0], [2, 2], [0, 2]]
    >>> clip_convex(sq, [[1.0, 0.0]], [1.0]).tolist()
    [[0.0, 0.0], [1.0, 0.0], [1.0, 2.0], [0.0, 2.0]]
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    n = np.asarray(normals, dtype=float).reshape(-1, 2)
    c = np.asarray(offsets, dtype=float).reshape(-1)
    if n.shape[0] != c.shape[0]:
        raise ValueError(f"offsets: expected {n.shape[0]} values, got {c.shape[0]}")
    if v.shape[0] < 3:
        return np.empty((0, 2))
    if n.shape[0] == 0:
        return v.copy()
    excess = (v @ n.T - c).max(axis=0)  # how far each half-plane cuts into the polygon
    cutting = np.flatnonzero(excess > 0.0)
    if cutting.size == 0:
        return v.copy()
    # Stable, so half-planes that cut equally deep keep their given order on every
    # machine (numpy's default sort is vectorised per CPU and leaves ties unordered).
    order = cutting[np.argsort(-excess[cutting], kind="stable")]
    pts = clip_points(v.tolist(), zip(n[order].tolist(), c[order].tolist()))
    return np.array(pts, dtype=float) if pts else np.empty((0, 2))


def clip_points(
    points: Sequence[Sequence[float]], halfplanes: Iterable[tuple[Sequence[float], float]]
) -> list[tuple[float, float]]:
    """Sutherland–Hodgman core of :func:`clip_convex` on plain floats.

    Parameters
    ----------
    points : sequence of (x, y)
        Convex polygon, counter-clockwise, not closed, metres.
    halfplanes : iterable of ((nx, ny), c)
        Half-planes ``nx x + ny y <= c``, applied in this order; a vertex on a boundary
        line counts as inside.

    Returns
    -------
    list of (x, y)
        The clipped polygon (vertices that no half-plane cut are passed on as given);
        empty when fewer than 3 vertices remain.

    Examples
    --------
    >>> clip_points([(0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0)], [((0.0, 1.0), 1.0)])
    [(0.0, 1.0), (0.0, 0.0), (2.0, 0.0), (2.0, 1.0)]
    """
    pts = points
    if len(pts) < 3:
        return []
    # Plain-float loop: for the few-vertex polygons met here it beats array calls
    # (a half-plane that no longer cuts costs one pass over the vertices).
    for (nx, ny), ck in halfplanes:
        dist = [nx * x + ny * y - ck for x, y in pts]
        if max(dist) <= 0.0:
            continue
        out = []
        px, py = pts[-1]
        pd = dist[-1]
        for (x, y), dd in zip(pts, dist):
            if (pd > 0.0 and dd < 0.0) or (pd < 0.0 and dd > 0.0):
                t = pd / (pd - dd)
                out.append((px + t * (x - px), py + t * (y - py)))
            if dd <= 0.0:
                out.append((x, y))
            px, py, pd = x, y, dd
        if len(out) < 3:
            return []
        pts = out
    return pts


def voronoi_cell(
    position: ArrayLike,
    neighbors: ArrayLike,
    *,
    bounds: ArrayLike,
    shares: ArrayLike | None = None,
) -> Polygon:
    """Voronoi cell of ``position`` among ``neighbors``, clipped to the world box (Def. 1).

    No mirroring is applied (see :func:`mirror_if_outside`). The cell is the exact
    intersection of the box with one half-plane per neighbour.

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    neighbors : (M, 2) array_like
        Neighbour positions, metres; none may coincide with ``position``.
    bounds : (4,) array_like
        ``(xmin, ymin, xmax, ymax)``, metres.
    shares : (M,) array_like, optional
        Boundary position as a fraction of the distance to each neighbour (default
        0.5, the bisector; 0.95 towards a yielding neighbour, §4.3.3).

    Returns
    -------
    shapely.geometry.Polygon
        The cell (empty when it does not meet the box).

    Examples
    --------
    >>> cell = voronoi_cell([0, 0], [[2, 0], [0, 2]], bounds=(-1, -1, 3, 3))
    >>> cell.area
    4.0
    """
    xmin, ymin, xmax, ymax = np.asarray(bounds, dtype=float).reshape(4)
    start = np.array([[xmin, ymin], [xmax, ymin], [xmax, ymax], [xmin, ymax]])
    nv, cv = bisector_halfplanes(position, neighbors, shares)
    verts = clip_convex(start, nv, cv)
    return Polygon(verts) if verts.shape[0] >= 3 else Polygon()
