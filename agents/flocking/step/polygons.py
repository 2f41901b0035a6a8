"""Polygon helpers of the reference (shapely) step: half-planes, disc cells, nearest points, and sets of polygons."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
import shapely
from numpy.typing import NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from commflock.agents.geometry.voronoi import box_halfplanes, clip_convex, clip_points, regular_polygon

__all__: list[str] = []


_INSIDE_TOL = 1e-10  # metres: boundary points (projections) count as inside
_TOUCH_TOL = 1e-9  # metres: a half-plane with a cell vertex this close to its line bounds the cell
_FEW_HALFPLANES = 8  # up to this many, clip without the vectorised pre-test of clip_convex


def _edge_halfplanes(poly: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Half-planes ``n·x <= c`` (unit n) of a convex counter-clockwise polygon's edges."""
    t = np.concatenate([poly[1:], poly[:1]]) - poly
    length = np.hypot(t[:, 0], t[:, 1])
    keep = length > 0.0
    t, base = t[keep], poly[keep]
    n = np.stack([t[:, 1], -t[:, 0]], axis=1) / length[keep, None]
    return n, (n * base).sum(1)


def _edge_lines(poly: list[list[float]]) -> list[tuple[float, float, float]]:
    """:func:`_edge_halfplanes` on plain floats: ``(nx, ny, c)`` per edge of non-zero length."""
    out = []
    for (x0, y0), (x1, y1) in zip(poly, poly[1:] + poly[:1]):
        tx, ty = x1 - x0, y1 - y0
        length = math.hypot(tx, ty)
        if length > 0.0:
            nx, ny = ty / length, -tx / length
            out.append((nx, ny, nx * x0 + ny * y0))
    return out


def _disc_cells(
    q: NDArray[np.float64],
    radius: float,
    delta: float,
    segments: int,
    normals: NDArray[np.float64],
    offsets: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The polygons of W and W_δ before the line of sight, in one pass over the half-planes.

    W's is the regular ``segments``-gon of circumradius ``radius`` about q cut by the
    half-planes ``n·x <= c``; W_δ's is the ``segments``-gon of circumradius
    ``radius - δ`` cut by the same half-planes moved inwards by δ. Each is clipped from
    the square circumscribing its disc first (few vertices); only if the result leaves
    the polygonal disc is the disc itself clipped. Erosion distributes over
    intersection, ``(A ∩ B) ⊖ D = (A ⊖ D) ∩ (B ⊖ D)``, and W's square cell is the
    intersection of its square with the half-planes it has a vertex on, so W_δ is cut by
    those alone (a handful of all), offset by δ.
    """
    region = clip_convex(_square(q, radius), normals, offsets) if radius > 0.0 else np.empty((0, 2))
    if region.shape[0] < 3:
        return region, np.empty((0, 2))
    touching = (region @ normals.T - offsets).max(axis=0) >= -_TOUCH_TOL
    n_t = normals[touching]
    c_t = offsets[touching] - delta
    shrunk = _square_cell(q, radius - delta, segments, n_t, c_t)
    if not _inside_disc(region.tolist(), q, radius, segments):
        # By the edges of the square cell, as ever: W's vertices fix its triangulation,
        # hence the centroid's quadrature nodes.
        region = clip_convex(regular_polygon(q, radius, segments), *_edge_halfplanes(region))
    return region, shrunk


@lru_cache(maxsize=16)
def _box_halfplanes(bounds: tuple[float, ...]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`commflock.agents.geometry.voronoi.box_halfplanes` of a world rectangle, cached (read-only arrays)."""
    out = box_halfplanes(bounds)
    for arr in out:
        arr.setflags(write=False)
    return out


def _square(q: NDArray[np.float64], radius: float) -> list[list[float]]:
    """Counter-clockwise corners of the square circumscribing the disc of ``radius`` about q."""
    x, y = float(q[0]), float(q[1])
    return [[x - radius, y - radius], [x + radius, y - radius], [x + radius, y + radius], [x - radius, y + radius]]


def _square_cell(
    q: NDArray[np.float64], radius: float, segments: int, normals: NDArray[np.float64], offsets: NDArray[np.float64]
) -> NDArray[np.float64]:
    """The ``segments``-gon of ``radius`` about q cut by a few half-planes, via its square.

    As for W in :func:`_disc_cells`, on plain floats when there are few half-planes.
    """
    if radius <= 0.0:
        return np.empty((0, 2))
    if normals.shape[0] > _FEW_HALFPLANES:
        pts = clip_convex(_square(q, radius), normals, offsets).tolist()
    else:
        pts = clip_points(_square(q, radius), zip(normals.tolist(), offsets.tolist()))
    if len(pts) < 3:
        return np.empty((0, 2))
    if _inside_disc(pts, q, radius, segments):
        return np.array(pts)
    return clip_convex(regular_polygon(q, radius, segments), normals, offsets)


def _inside_disc(cell: list, q: NDArray[np.float64], radius: float, segments: int) -> bool:
    """Whether the vertices lie in the inscribed circle of the ``segments``-gon of ``radius`` about q."""
    x, y = float(q[0]), float(q[1])
    return max((px - x) ** 2 + (py - y) ** 2 for px, py in cell) <= (radius * math.cos(math.pi / segments)) ** 2


def _polygons(a: NDArray[np.float64], b: NDArray[np.float64]) -> tuple[Polygon, Polygon]:
    """``Polygon(a), Polygon(b)`` (empty below 3 vertices), in one shapely call when both have area."""
    if a.shape[0] < 3 or b.shape[0] < 3:
        return (Polygon(a) if a.shape[0] >= 3 else Polygon(), Polygon(b) if b.shape[0] >= 3 else Polygon())
    ka, kb = a.shape[0] + 1, b.shape[0] + 1
    coords = np.concatenate([a, a[:1], b, b[:1]])
    pa, pb = shapely.from_ragged_array(shapely.GeometryType.POLYGON, coords, (np.array([0, ka, ka + kb]), _TWO_RINGS))
    return pa, pb


_TWO_RINGS = np.array([0, 1, 2])  # ring offsets of two polygons without holes


def _convex_centroid(poly: NDArray[np.float64]) -> NDArray[np.float64]:
    """Area centroid of a simple polygon given by vertices (shoelace)."""
    x, y = poly[:, 0] - poly[0, 0], poly[:, 1] - poly[0, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cr = x * yn - xn * y
    a = cr.sum()
    if a == 0.0:
        return poly.mean(axis=0)
    return poly[0] + np.array([((x + xn) * cr).sum(), ((y + yn) * cr).sum()]) / (3.0 * a)


def _nearest_on_ring(ring: NDArray[np.float64], p: NDArray[np.float64]) -> NDArray[np.float64]:
    """Closest point to p on a closed polyline given by unclosed vertices."""
    a = ring
    t = np.concatenate([ring[1:], ring[:1]]) - a
    tt = (t * t).sum(1)
    with np.errstate(invalid="ignore", divide="ignore"):
        lam = np.clip(np.where(tt > 0, ((p - a) * t).sum(1) / tt, 0.0), 0.0, 1.0)
    c = a + lam[:, None] * t
    k = int(np.argmin(((c - p) ** 2).sum(1)))
    return c[k]


def _polygon_parts(geom: BaseGeometry) -> list[Polygon]:
    parts = shapely.get_parts(geom)
    return [p for p in parts if p.geom_type == "Polygon" and not p.is_empty]


def _part_near(geom: BaseGeometry, q: NDArray[np.float64]) -> Polygon:
    """The polygonal part of ``geom`` nearest to q (the one containing q, if any)."""
    if geom.geom_type == "Polygon":
        return geom
    parts = _polygon_parts(geom)
    if not parts:
        return Polygon()
    if len(parts) == 1:
        return parts[0]
    dist = shapely.distance(np.asarray(parts, dtype=object), shapely.Point(q))
    return parts[int(np.argmin(dist))]


class _PolygonSet:
    """Membership, projection and boundary sampling for a polygonal waypoint set D."""

    def __init__(self, geom: Polygon) -> None:
        self.geom = geom
        shapely.prepare(geom)
        self.rings = [np.asarray(r.coords)[:-1] for p in _polygon_parts(geom) for r in (p.exterior, *p.interiors)]

    def bounds(self) -> tuple[float, float, float, float]:
        return tuple(shapely.bounds(self.geom).tolist())  # type: ignore[return-value]

    def contains(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        return shapely.intersects_xy(self.geom, pts[:, 0], pts[:, 1])

    def project(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        if self.contains(p[None])[0]:
            return p.copy()
        best = None
        for ring in self.rings:
            c = _nearest_on_ring(ring, p)
            if best is None or ((c - p) ** 2).sum() < ((best - p) ** 2).sum():
                best = c
        return best

    def boundary_paths(self, spacing: float) -> list[NDArray[np.float64]]:
        return [_ring_samples(r, spacing) for r in self.rings]


class _PolygonDiscSet:
    """D = P ∩ B for a convex polygon P and the disc B of radius r about q, exactly.

    The disc is the true circle (no polygon). The projection of a point c uses the
    optimality conditions of a convex intersection: if the projection onto one set lies
    in the other it is the answer; otherwise both boundaries are active and the answer
    is the nearest crossing of the circle with an edge of P.
    """

    def __init__(self, poly: NDArray[np.float64], q: NDArray[np.float64], r: float) -> None:
        self.poly = poly
        self.q = q
        self.r = r
        # The single-point tests (emptiness, projection) run on plain floats: a cell has
        # a handful of edges, where array calls cost more than the arithmetic.
        self._qx, self._qy = q.tolist()
        self._lines = _edge_lines(poly.tolist())
        self._arrays: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None

    def _halfplanes(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        if self._arrays is None:
            lines = np.array(self._lines).reshape(-1, 3)
            self._arrays = (lines[:, :2], lines[:, 2])
        return self._arrays

    def _in_poly(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        n, c = self._halfplanes()
        return np.all(pts @ n.T - c <= _INSIDE_TOL, axis=1)

    def _in_disc(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        d = pts - self.q
        return d[:, 0] ** 2 + d[:, 1] ** 2 <= (self.r + _INSIDE_TOL) ** 2

    def _point_in_poly(self, x: float, y: float) -> bool:
        return all(nx * x + ny * y - c <= _INSIDE_TOL for nx, ny, c in self._lines)

    def _point_in_disc(self, x: float, y: float) -> bool:
        dx, dy = x - self._qx, y - self._qy
        return dx * dx + dy * dy <= (self.r + _INSIDE_TOL) ** 2

    def contains(self, pts: NDArray[np.float64]) -> NDArray[np.bool_]:
        return self._in_poly(pts) & self._in_disc(pts)

    def empty(self) -> bool:
        if self._point_in_poly(self._qx, self._qy):
            return not self._point_in_disc(self._qx, self._qy)
        return not self._point_in_disc(*_nearest_on_ring(self.poly, self.q).tolist())

    def bounds(self) -> tuple[float, float, float, float]:
        lo = np.maximum(self.poly.min(axis=0), self.q - self.r)
        hi = np.minimum(self.poly.max(axis=0), self.q + self.r)
        return float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1])

    def project(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        px, py = p.tolist()
        pin = self._point_in_poly(px, py)
        if pin and self._point_in_disc(px, py):
            return p.copy()
        dx, dy = px - self._qx, py - self._qy
        nd = math.hypot(dx, dy)
        if nd > 0.0:
            k = self.r / nd
            bx, by = self._qx + k * dx, self._qy + k * dy
            if self._point_in_poly(bx, by):
                return np.array([bx, by])
        pp = p.copy() if pin else _nearest_on_ring(self.poly, p)
        if self._point_in_disc(*pp.tolist()):
            return pp
        cross = self._crossings()
        if cross.shape[0] == 0:
            return pp  # D is empty; callers check emptiness first
        return cross[int(np.argmin(((cross - p) ** 2).sum(1)))]

    def _crossings(self) -> NDArray[np.float64]:
        a = self.poly
        t = np.concatenate([a[1:], a[:1]]) - a
        f = a - self.q
        aa = (t * t).sum(1)
        bb = 2.0 * (f * t).sum(1)
        cc = (f * f).sum(1) - self.r * self.r
        disc = bb * bb - 4.0 * aa * cc
        ok = (disc >= 0.0) & (aa > 0.0)
        root = np.sqrt(np.where(ok, disc, 0.0))
        out = []
        for sign in (-1.0, 1.0):
            with np.errstate(invalid="ignore", divide="ignore"):
                lam = (-bb + sign * root) / (2.0 * aa)
            sel = ok & (lam >= 0.0) & (lam <= 1.0)
            out.append(a[sel] + lam[sel, None] * t[sel])
        return np.concatenate(out)

    def boundary_paths(self, spacing: float) -> list[NDArray[np.float64]]:
        # D is convex, so the chord between any two of these points stays in D.
        edge = _ring_samples(self.poly, spacing)
        edge = edge[self._in_disc(edge)]
        k = max(8, int(np.ceil(2.0 * np.pi * self.r / spacing)))
        ang = 2.0 * np.pi * np.arange(k) / k
        arc = self.q + self.r * np.stack([np.cos(ang), np.sin(ang)], axis=1)
        arc = arc[self._in_poly(arc)]
        return [edge, arc, self._crossings()]


def _ring_samples(ring: NDArray[np.float64], spacing: float) -> NDArray[np.float64]:
    """Points every ``spacing`` (or closer) along a closed polyline, vertices included."""
    t = np.concatenate([ring[1:], ring[:1]]) - ring
    length = np.hypot(t[:, 0], t[:, 1])
    k = np.maximum(1, np.ceil(length / spacing).astype(int))
    seg = np.repeat(np.arange(ring.shape[0]), k)
    start = np.cumsum(k) - k
    frac = (np.arange(k.sum()) - np.repeat(start, k)) / np.repeat(k, k)
    return ring[seg] + frac[:, None] * t[seg]
