"""Voronoi vertices and neighbour sets one agent computes from what it senses.

This is the local geometry of thesis §4.2.1–§4.2.2: for an agent at ``q_i`` that senses
the positions of some neighbours, the Voronoi vertices ``X_i`` (Definition 1), the
Delaunay neighbours ``D_i`` (Definition 2: neighbours sharing at least one vertex) and
the Voronoi neighbours ``C_i`` (Definition 3: neighbours sharing two vertices, i.e. an
edge of the cell with both ends finite).

Construction
------------
The vertices are the circumcentres of the triangles incident to ``q_i`` in a Delaunay
triangulation of ``{q_i} ∪ neighbours`` (``scipy.spatial.Delaunay``). Only finite
triangles exist, so an agent on the convex hull of the set (an unbounded cell) gets
only the finite vertices of its cell, and ``bounded`` is ``False``.

Cocircular degeneracies (four or more points on one empty circle, e.g. a square, or an
agent together with mirror agents that happen to land on a common circle) make the
triangulation ambiguous: qhull splits such a circle into several triangles with the
same circumcentre, or leaves one of the cocircular points out of the triangles
incident to ``q_i``. Both are repaired here: circumcentres closer than ``tol`` are
merged into one vertex, and the points *on* a vertex's circle are found by distance
(``| |v - q_j| - |v - q_i| | <= tol``), not from the triangle's corners. A point
touching a vertex of the cell is therefore a Delaunay neighbour whichever diagonal
qhull picked.

Collinear points on the boundary of a formation are the limiting case of this
degeneracy (a circle of infinite radius): if the middle one of three collinear hull
agents dips inwards by ``h``, the outer two become Delaunay neighbours through a vertex
about ``d²/2h`` away. The optional ``horizon`` is the tolerance for that case: vertices
farther than it are treated as lying at infinity.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import Delaunay

__all__ = ["VoronoiNeighbourhood", "circumcentres", "voronoi_neighbourhood"]

#: Default tolerance, relative to the largest neighbour distance.
RELATIVE_TOL = 1e-9


@dataclass(frozen=True)
class VoronoiNeighbourhood:
    """The Voronoi cell of one agent as seen from its sensed neighbours.

    Attributes
    ----------
    position : (2,) ndarray
        The agent's position ``q_i``, metres.
    points : (M, 2) ndarray
        The neighbour positions as given, metres; indices below refer to this array.
    vertices : (K, 2) ndarray
        The finite Voronoi vertices ``X_i`` (Definition 1), metres, ordered
        counter-clockwise about ``q_i``. Merged within ``tol``.
    vertex_points : tuple of tuple of int
        For each vertex, the indices of the neighbours on its empty circle.
    delaunay : (|D_i|,) ndarray of int
        Delaunay neighbours ``D_i`` (Definition 2): neighbours touching at least one vertex.
    voronoi : (|C_i|,) ndarray of int
        Voronoi neighbours ``C_i`` (Definition 3): neighbours touching two or more vertices.
    bounded : bool
        Whether the cell is bounded, i.e. ``q_i`` lies strictly inside the convex hull of
        the used neighbours (every angular gap between neighbour directions is below pi).
    ignored : (L,) ndarray of int
        Neighbours left out of the geometry: at the agent's own position or duplicating
        an earlier neighbour (within ``tol``).
    tol : float
        The length tolerance used, metres.
    """

    position: NDArray[np.float64]
    points: NDArray[np.float64]
    vertices: NDArray[np.float64]
    vertex_points: tuple[tuple[int, ...], ...]
    delaunay: NDArray[np.intp]
    voronoi: NDArray[np.intp]
    bounded: bool
    ignored: NDArray[np.intp]
    tol: float


def circumcentres(a: ArrayLike, b: ArrayLike, c: ArrayLike) -> NDArray[np.float64]:
    """Circumcentres of triangles ``(a, b, c)``: the point equidistant from all three.

    This is the shared vertex ``v(k, i, j)`` of eq. (4.13), evaluated relative to ``a``
    for accuracy. Collinear triangles give ``inf``/``nan``.

    Parameters
    ----------
    a, b, c : (..., 2) array_like
        Triangle corners, metres.

    Returns
    -------
    (..., 2) ndarray
        Circumcentres, metres.

    Examples
    --------
    >>> circumcentres([0.0, 0.0], [2.0, 0.0], [0.0, 2.0])
    array([1., 1.])
    """
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    ac = np.asarray(c, dtype=float) - a
    det = 2.0 * (ab[..., 0] * ac[..., 1] - ab[..., 1] * ac[..., 0])
    nb = ab[..., 0] ** 2 + ab[..., 1] ** 2
    nc = ac[..., 0] ** 2 + ac[..., 1] ** 2
    num = np.stack([ac[..., 1] * nb - ab[..., 1] * nc, ab[..., 0] * nc - ac[..., 0] * nb], axis=-1)
    flat = det == 0
    if np.any(flat):
        det = np.where(flat, np.nan, det)
    return a + num / det[..., None]


def voronoi_neighbourhood(
    position: ArrayLike,
    neighbors: ArrayLike,
    *,
    tol: float | None = None,
    horizon: float | None = None,
) -> VoronoiNeighbourhood:
    """Voronoi vertices ``X_i`` and neighbour sets ``D_i``, ``C_i`` of one agent.

    Parameters
    ----------
    position : (2,) array_like
        The agent's position ``q_i``, metres.
    neighbors : (M, 2) array_like
        Sensed neighbour positions (real or virtual), metres. ``M`` may be 0.
    tol : float, optional
        Length tolerance, metres, for merging vertices, for cocircularity and for
        discarding coincident points. Default ``1e-9`` times the largest neighbour
        distance.
    horizon : float, optional
        Vertices farther than this from ``q_i``, metres, are treated as lying at infinity:
        they are left out of ``vertices``, a neighbour sharing only such vertices is not a
        Delaunay neighbour, and the cell counts as unbounded. ``None``: no horizon.

    Returns
    -------
    VoronoiNeighbourhood

    Raises
    ------
    ValueError
        If ``position`` is not a 2-vector, ``neighbors`` not ``(M, 2)``, a coordinate is not
        finite, ``tol`` is negative or ``horizon`` not positive.

    Notes
    -----
    When all points (agent included) are collinear the cell has no vertices; ``D_i`` is
    then the nearest neighbour on each side along the line (the Delaunay graph of
    collinear points is a path), ``C_i`` is empty and the cell is unbounded.
    """
    q = np.asarray(position, dtype=float)
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise ValueError(f"position must be a finite 2-vector, got {np.asarray(position)!r}")
    pts = np.asarray(neighbors, dtype=float)
    if pts.size == 0:
        pts = pts.reshape(0, 2)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise ValueError(f"neighbors must have shape (M, 2), got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise ValueError("neighbors must be finite")
    if tol is not None and tol < 0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    if horizon is not None and not horizon > 0:
        raise ValueError(f"horizon must be > 0, got {horizon}")

    rel = pts - q
    dist = np.hypot(rel[:, 0], rel[:, 1])
    scale = float(dist.max()) if len(dist) else 1.0
    atol = float(tol) if tol is not None else RELATIVE_TOL * max(scale, np.finfo(float).tiny)

    used, ignored = _distinct(pts, dist, atol)
    empty = np.zeros(0, dtype=np.intp)
    if len(used) == 0:
        return VoronoiNeighbourhood(q, pts, np.zeros((0, 2)), (), empty, empty, False, ignored, atol)

    ru = rel[used]
    bounded = _strictly_surrounded(ru)
    if _collinear(ru, dist[used], atol):
        delaunay = _collinear_neighbours(ru, used)
        return VoronoiNeighbourhood(q, pts, np.zeros((0, 2)), (), delaunay, empty, False, ignored, atol)

    local = np.vstack([np.zeros(2), ru])
    tri = Delaunay(local)
    incident = tri.simplices[np.any(tri.simplices == 0, axis=1)]
    corners = local[incident]
    area2 = np.abs(
        (corners[:, 1, 0] - corners[:, 0, 0]) * (corners[:, 2, 1] - corners[:, 0, 1])
        - (corners[:, 1, 1] - corners[:, 0, 1]) * (corners[:, 2, 0] - corners[:, 0, 0])
    )
    corners = corners[area2 > atol * scale]
    centres = circumcentres(corners[:, 0], corners[:, 1], corners[:, 2])
    centres = _merge(centres, atol)
    if horizon is not None and len(centres):
        near = np.hypot(centres[:, 0], centres[:, 1]) <= horizon
        bounded = bounded and bool(np.all(near))
        centres = centres[near]
    # Counter-clockwise order about the agent.
    centres = centres[np.argsort(np.arctan2(centres[:, 1], centres[:, 0]), kind="stable")]

    radius = np.hypot(centres[:, 0], centres[:, 1])
    diff = ru[None, :, :] - centres[:, None, :]
    on = np.abs(np.hypot(diff[..., 0], diff[..., 1]) - radius[:, None]) <= atol
    touching = tuple(tuple(int(k) for k in used[row]) for row in on)
    counts = np.zeros(len(pts), dtype=int)
    counts[used] = on.sum(axis=0)
    delaunay = np.flatnonzero(counts >= 1).astype(np.intp)
    voronoi = np.flatnonzero(counts >= 2).astype(np.intp)
    return VoronoiNeighbourhood(
        q, pts, centres + q, touching, delaunay, voronoi, bounded, ignored, atol
    )


def _distinct(
    pts: NDArray[np.float64], dist: NDArray[np.float64], atol: float
) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """Indices of usable neighbours: not at the agent, not duplicating an earlier one."""
    bad = dist <= atol
    if len(pts) > 1:
        gap = pts[:, None, :] - pts[None, :, :]
        close = gap[..., 0] ** 2 + gap[..., 1] ** 2 <= atol * atol
        close[np.triu_indices(len(pts))] = False
        bad |= close.any(axis=1)
    return np.flatnonzero(~bad), np.flatnonzero(bad)


def _strictly_surrounded(rel: NDArray[np.float64]) -> bool:
    """Whether the origin is strictly inside the convex hull of ``rel`` (angular gaps < pi)."""
    if len(rel) < 3:
        return False
    ang = np.sort(np.arctan2(rel[:, 1], rel[:, 0]))
    gaps = np.diff(np.concatenate([ang, [ang[0] + 2.0 * np.pi]]))
    return bool(gaps.max() < np.pi - 1e-12)


def _collinear(rel: NDArray[np.float64], dist: NDArray[np.float64], atol: float) -> bool:
    """Whether the origin and all ``rel`` lie on one line, to ``atol`` (distance to the line)."""
    if len(rel) < 2:
        return True
    far = rel[np.argmax(dist)] / dist.max()
    off_line = np.abs(rel[:, 0] * far[1] - rel[:, 1] * far[0])
    return bool(off_line.max() <= atol)


def _collinear_neighbours(rel: NDArray[np.float64], used: NDArray[np.intp]) -> NDArray[np.intp]:
    """Nearest neighbour on each side of the origin along the common line."""
    direction = rel[np.argmax(np.hypot(rel[:, 0], rel[:, 1]))]
    t = rel @ (direction / np.hypot(*direction))
    out = []
    if np.any(t > 0):
        out.append(int(used[np.flatnonzero(t > 0)[np.argmin(t[t > 0])]]))
    if np.any(t < 0):
        out.append(int(used[np.flatnonzero(t < 0)[np.argmax(t[t < 0])]]))
    return np.asarray(sorted(out), dtype=np.intp)


def _merge(centres: NDArray[np.float64], atol: float) -> NDArray[np.float64]:
    """Merge points closer than ``atol`` into the mean of each group (grouped by first match)."""
    if len(centres) < 2:
        return centres
    diff = centres[:, None, :] - centres[None, :, :]
    close = np.hypot(diff[..., 0], diff[..., 1]) <= atol
    first = np.argmax(close, axis=1)  # the first point each one is close to
    if np.array_equal(first, np.arange(len(centres))):
        return centres
    leaders, group = np.unique(first, return_inverse=True)
    sums = np.zeros((len(leaders), 2))
    np.add.at(sums, group, centres)
    return sums / np.bincount(group)[:, None]
