"""Weighted centroid of a planar region, eq. (4.3) of the thesis.

``c(W) = (1/m(W)) ∫_W x φ(x) dx`` with ``m(W) = ∫_W φ(x) dx``. The region is
triangulated (a fan for convex vertex lists, constrained Delaunay otherwise) and each
triangle is integrated with a composite collapsed-coordinate Gauss rule whose panels
are no larger than ``max_edge``. The weight is evaluated once, vectorised, on all nodes.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

__all__ = [
    "Weight",
    "fan_triangles",
    "quadrature_nodes",
    "tensor_gauss_rule",
    "triangulate",
    "weighted_centroid",
    "weighted_centroid_from_nodes",
]

Weight = Callable[[NDArray[np.float64]], NDArray[np.float64]]
"""A density: maps an (M, 2) array of points (metres) to M non-negative values."""


def fan_triangles(vertices: ArrayLike) -> NDArray[np.float64]:
    """Fan triangulation of a convex polygon around its vertex mean.

    Parameters
    ----------
    vertices : (K, 2) array_like
        Convex polygon vertices in order, not closed, metres.

    Returns
    -------
    (K, 3, 2) ndarray
        Triangles ``(m, v_k, v_{k+1})`` with ``m`` the mean vertex (interior to a
        convex polygon); degenerate triangles of zero area carry zero weight.
    """
    v = np.asarray(vertices, dtype=float).reshape(-1, 2)
    if v.shape[0] < 3:
        return np.empty((0, 3, 2))
    out = np.empty((v.shape[0], 3, 2))
    out[:, 0] = v.mean(axis=0)
    out[:, 1] = v
    out[:-1, 2] = v[1:]
    out[-1, 2] = v[0]
    return out


def triangulate(region: BaseGeometry) -> NDArray[np.float64]:
    """Triangulate the polygonal parts of a geometry exactly, holes respected.

    Parameters
    ----------
    region : Polygon, MultiPolygon or GeometryCollection
        The region, metres; points and lines (for instance left over by a set
        operation) carry no area and are dropped.

    Returns
    -------
    (T, 3, 2) ndarray
        Triangles covering the region without overlap (constrained Delaunay).
    """
    if region.is_empty:
        return np.empty((0, 3, 2))
    parts = shapely.get_parts(region)
    parts = parts[np.isin(shapely.get_type_id(parts), (3, 6))]
    if parts.size == 0:
        return np.empty((0, 3, 2))
    geom = parts[0] if parts.size == 1 else shapely.multipolygons(shapely.get_parts(parts))
    tris = shapely.get_parts(shapely.constrained_delaunay_triangles(geom))
    if tris.size == 0:
        return np.empty((0, 3, 2))
    coords = shapely.get_coordinates(shapely.get_exterior_ring(tris))
    return coords.reshape(-1, 4, 2)[:, :3, :]


def quadrature_nodes(
    triangles: ArrayLike, max_edge: float, *, gauss_points: int = 2
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Composite Gauss nodes and area weights over triangles.

    Each triangle is mapped from the unit square, ``A + u (B - A) + u v (C - B)`` with
    area element ``2 |T| u du dv``, with its apex A at the vertex opposite the shortest
    side (collapsed coordinates), so thin triangles (fans of arcs) are cut
    only along their length: ``ceil(long side / max_edge)`` panels along the apex
    direction times ``ceil(short side / max_edge)`` across, with ``gauss_points²``
    nodes per panel. With 2 points per axis the rule is exact for polynomials of
    degree 2 on every triangle; kinks of the density across grid lines are what limits
    the accuracy, so panel size is the control parameter.

    Parameters
    ----------
    triangles : (T, 3, 2) array_like
        Triangles, metres.
    max_edge : float
        Panel size, metres.
    gauss_points : int
        Gauss–Legendre points per panel axis.

    Returns
    -------
    nodes : (P, 2) ndarray
        metres.
    weights : (P,) ndarray
        Area weights, m²; they sum to the total area.
    """
    if not max_edge > 0:
        raise ValueError(f"max_edge: must be positive, got {max_edge!r}")
    if gauss_points < 1:
        raise ValueError(f"gauss_points: must be at least 1, got {gauss_points!r}")
    t = np.asarray(triangles, dtype=float).reshape(-1, 3, 2)
    if t.shape[0] == 0:
        return np.empty((0, 2)), np.empty(0)
    # Side k is opposite vertex k: (C - B, A - C, B - A).
    sides = t[:, _NEXT2] - t[:, _NEXT1]
    lengths = np.hypot(sides[..., 0], sides[..., 1])
    apex = lengths.argmin(axis=1)
    idx = np.arange(t.shape[0])
    a = t[idx, apex]
    after = _NEXT1[apex]
    ab = t[idx, after] - a
    bc = sides[idx, apex]
    area = 0.5 * np.abs(ab[:, 0] * bc[:, 1] - ab[:, 1] * bc[:, 0])
    long_side = np.maximum(lengths[idx, after], lengths[idx, _NEXT2[apex]])
    nu = np.maximum(1, np.ceil(long_side / max_edge - 1e-9)).astype(np.int64)
    nv = np.maximum(1, np.ceil(lengths[idx, apex] / max_edge - 1e-9)).astype(np.int64)
    # Triangle t has nu[t] * nv[t] panels of gauss_points² nodes; the nodes' collapsed
    # coordinates depend only on (nu, nv), so they come from a cache, in triangle order.
    rules = [_panel_rule(i, j, gauss_points) for i, j in zip(nu.tolist(), nv.tolist())]
    count = [r[0].shape[0] for r in rules]
    u = np.concatenate([r[0] for r in rules])
    uv = np.concatenate([r[1] for r in rules])
    wab = np.concatenate([r[2] for r in rules])
    scale = np.repeat(2.0 * area / (nu * nv), count)
    wt = scale * u * wab
    nodes = np.repeat(a, count, axis=0) + u[:, None] * np.repeat(ab, count, axis=0)
    nodes += uv[:, None] * np.repeat(bc, count, axis=0)
    return nodes, wt


_NEXT1 = np.array([1, 2, 0])  # vertex after k
_NEXT2 = np.array([2, 0, 1])  # vertex after that


@lru_cache(maxsize=256)
def _panel_rule(nu: int, nv: int, g: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Collapsed coordinates ``u``, ``u v`` and Gauss weights of a triangle's nu × nv panels.

    Panel ``k`` is ``(iu, iv) = divmod(k, nv)``; its nodes are ``u = (iu + a) / nu``,
    ``v = (iv + b) / nv`` for the tensor Gauss rule ``(a, b)`` of :func:`_gauss_square`.
    """
    xa, xb, wab = _gauss_square(g)
    k = np.arange(nu * nv)
    iu = k // nv
    iv = k - iu * nv
    u = (iu[:, None] + xa[None, :]) / nu
    v = (iv[:, None] + xb[None, :]) / nv
    out = (u.reshape(-1), (u * v).reshape(-1), np.broadcast_to(wab, u.shape).reshape(-1))
    for arr in out:
        arr.setflags(write=False)
    return out


def tensor_gauss_rule(g: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The tensor Gauss–Legendre rule on [0, 1]² of :func:`quadrature_nodes`, as writable copies.

    Returns node coordinates ``a``, ``b`` and weights, node k at ``(a[k], b[k])``, in
    the order :func:`quadrature_nodes` uses within a panel.
    """
    return tuple(np.array(arr) for arr in _gauss_square(int(g)))  # type: ignore[return-value]


@lru_cache(maxsize=8)
def _gauss_square(g: int) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Tensor Gauss–Legendre rule on [0, 1]²: node coordinates ``a``, ``b`` and weights."""
    x, w = np.polynomial.legendre.leggauss(g)
    x = 0.5 * (x + 1.0)
    w = 0.5 * w
    out = (np.repeat(x, g), np.tile(x, g), np.repeat(w, g) * np.tile(w, g))
    for arr in out:
        arr.setflags(write=False)
    return out


def weighted_centroid_from_nodes(
    nodes: NDArray[np.float64], weights: NDArray[np.float64], density: NDArray[np.float64]
) -> tuple[NDArray[np.float64], float]:
    """Centroid and mass from quadrature nodes, area weights and density values.

    Returns ``(c, m)``; ``c`` is NaN when the mass is zero.
    """
    w = weights * density
    m = float(w.sum())
    if not m > 0.0:
        return np.full(2, np.nan), 0.0
    return (w @ nodes) / m, m


def weighted_centroid(
    region: BaseGeometry,
    weight: Weight | None = None,
    *,
    max_edge: float | None = None,
) -> NDArray[np.float64]:
    """Centroid of ``region`` weighted by the density ``weight`` (thesis eq. 4.3).

    Parameters
    ----------
    region : Polygon or MultiPolygon
        Integration region W, metres.
    weight : callable, optional
        ``φ``: maps an (M, 2) array of points to M non-negative values (for Algorithm 2,
        ``exp(-k_φ NF(x))``). None means φ = 1 and the exact polygon centroid is returned.
    max_edge : float, optional
        Quadrature panel size, metres (see :func:`quadrature_nodes`). The density
        ``exp(-k_φ NF)`` of a grid NF has kinks along some grid lines and the error is
        dominated by them; panels of 0.2 d gave centroid errors below 2e-4 d for
        k_φ <= 3 in the tests. A density that jumps (for instance to 0 where NF is
        infinite) should be handled by cutting the region first, not by refining.
        Default: a twentieth of the region's bounding-box diagonal.

    Returns
    -------
    (2,) ndarray
        c(W), metres; NaN when the region is empty or carries zero mass.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> weighted_centroid(box(0, 0, 2, 1)).tolist()
    [1.0, 0.5]
    >>> c = weighted_centroid(box(0, 0, 1, 1), lambda p: p[:, 0])
    >>> [round(float(x), 12) for x in c]
    [0.666666666667, 0.5]
    """
    if region.is_empty or region.area == 0.0:
        return np.full(2, np.nan)
    if weight is None:
        c = region.centroid
        return np.array([c.x, c.y])
    if max_edge is None:
        x0, y0, x1, y1 = region.bounds
        max_edge = float(np.hypot(x1 - x0, y1 - y0)) / 20.0
    nodes, area_w = quadrature_nodes(triangulate(region), max_edge)
    density = np.asarray(weight(nodes), dtype=float).reshape(-1)
    if density.shape[0] != nodes.shape[0]:
        raise ValueError(f"weight: returned {density.shape[0]} values for {nodes.shape[0]} points")
    density = np.where(np.isfinite(density), density, 0.0)
    c, _ = weighted_centroid_from_nodes(nodes, area_w, density)
    return c
