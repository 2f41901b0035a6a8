"""One iteration of Voronoi flocking, Algorithm 2 of the thesis (§4.3.2), for bodies.

The step, for agent i at q with sensed neighbours N_i:

1. mirror all neighbours when q is not interior to their convex hull (lines 6–10);
2. safe region ``W = V_i ∩ L_i ∩ S_i`` (line 11), with the Voronoi cell ``V_i`` of
   eq. (4.1), the line-of-sight set ``L_i`` and the open sensing disc ``S_i`` of radius
   ``R_max / 2`` (an inscribed regular polygon);
3. weighted centroid ``c(W)`` of eq. (4.3), ``φ = exp(-k_φ NF)``;
4. the waypoint ``q'`` closest to ``c(W)`` subject to (4.5)–(4.9), or ``q' = q``.

Bodies. The thesis's agents are points. Here every agent is a disc of radius
``body_radius`` and keeps ``margin`` spare, ``δ = body_radius + margin``. Constraints
(4.6)–(4.8) use the *shrunk* safe region ``W_δ``: the Voronoi half-planes, world box and
sensing disc moved inwards by δ (Minkowski erosion, exact for half-planes and discs),
intersected with the line-of-sight set of the obstacles grown by δ. A waypoint in
``W_δ`` is at least δ from every cell boundary, so two agents that sense each other end
at least 2δ apart, and the straight path to it keeps the body δ clear of obstacles
(the visibility is computed in configuration space, which also covers the swept disc).
Agents that do not sense each other are farther than R_max apart and each moves less
than ``R_max/2 - δ``. The centroid is taken over the unshrunk W, as in the thesis.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from commflock.agents.geometry.centroid import fan_triangles, quadrature_nodes, tensor_gauss_rule, triangulate
from commflock.agents.lazy import lazy_module
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.visibility import ObstacleMap, as_obstacle_map, visible_part
from commflock.agents.geometry.voronoi import (
    bisector_halfplanes,
    box_halfplanes,
    clip_convex,
    clip_points,
    mirror_if_outside,
    regular_polygon,
)
from commflock.agents.flocking.yielding import YieldState, next_yield_state, should_yield, yield_shares

kernels = lazy_module("commflock.agents.flocking.kernels")  # numba loads on the first compiled step

__all__ = [
    "FlockingParams",
    "FlockingStep",
    "SafeRegion",
    "SimulationResult",
    "constrained_waypoint",
    "flocking_step",
    "retreat_step",
    "yield_decision",
    "region_centroid",
    "safe_region",
    "simulate_flocking",
]


@dataclass(frozen=True)
class FlockingParams:
    """Parameters of Algorithm 2 (lengths in metres).

    Parameters
    ----------
    d : float
        Mirror distance, the preferred inter-agent distance (Definition 4).
    r_max : float
        Sensing radius R_max; the sensing disc S_i has radius ``r_max / 2``.
    k_phi : float
        Weight exponent k_φ of ``φ = exp(-k_φ NF)``, 1/m; 0 gives the plain centroid.
    epsilon : float
        Minimum NF decrease ε of constraint (4.5), metres.
    u_max : float
        Step bound of constraint (4.9), metres.
    body_radius : float
        Agent body radius, metres.
    margin : float
        Extra clearance kept around the body, metres.
    yielding : bool
        Use the deadlock-yielding variant of §4.3.3, which drops constraint (4.5).
    yield_share : float
        Share of the distance taken towards a yielding neighbour (0.95 in the thesis).
    yield_on_stall : bool
        Also yield when blocked — a step shorter than ``u_max / 10`` that fails to lower
        NF by ε — not only after a step that raises NF (see
        :func:`commflock.agents.flocking.yielding.should_yield`); the blocked agent steps back first
        (:func:`retreat_step`).
    disc_segments : int
        Vertices of the polygons standing for the discs S_i and ``||q' - q|| < u_max``.
    quad_max_edge : float or None
        Centroid quadrature panel size; None means ``0.2 d``.
    search_resolution : float or None
        Coarse sample spacing of the waypoint search; None means ``u_max / 10``. The
        search refines to an eighth of it.
    compiled : bool
        Run the step's polygon arithmetic, centroid quadrature and (without obstacles
        in view) waypoint search with the compiled kernels of
        :mod:`commflock.agents.flocking.kernels`; False runs the numpy reference they are tested
        against. Both give the same step to round-off.
    """

    d: float
    r_max: float
    k_phi: float
    epsilon: float
    u_max: float
    body_radius: float
    margin: float
    yielding: bool = False
    yield_share: float = 0.95
    yield_on_stall: bool = True
    disc_segments: int = 64
    quad_max_edge: float | None = None
    search_resolution: float | None = None
    compiled: bool = True

    def __post_init__(self) -> None:
        for name in ("d", "r_max", "u_max"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive and finite, got {v!r}")
        for name in ("k_phi", "epsilon", "body_radius", "margin"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be non-negative and finite, got {v!r}")
        if not self.r_max / 2 > self.clearance:
            raise ValueError(
                f"r_max: r_max/2 = {self.r_max / 2} must exceed body_radius + margin = {self.clearance}"
            )
        if not 0.5 <= self.yield_share < 1.0:
            raise ValueError(f"yield_share: must be in [0.5, 1), got {self.yield_share!r}")
        if int(self.disc_segments) != self.disc_segments or self.disc_segments < 8:
            raise ValueError(f"disc_segments: must be an integer >= 8, got {self.disc_segments!r}")
        for name in ("quad_max_edge", "search_resolution"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive or None, got {v!r}")

    def yield_stall(self, position: ArrayLike, waypoint: ArrayLike) -> float:
        """The ``stall`` of :func:`commflock.agents.flocking.yielding.should_yield` for a step, metres.

        ε when ``yield_on_stall`` and the step is shorter than a tenth of ``u_max`` (the
        agent is blocked, not merely slowed by the flock ahead), else 0: the thesis's
        trigger alone.
        """
        step = np.asarray(waypoint, dtype=float) - np.asarray(position, dtype=float)
        blocked = float(np.hypot(step[0], step[1])) < 0.1 * self.u_max
        return float(self.epsilon) if self.yield_on_stall and blocked else 0.0

    @property
    def clearance(self) -> float:
        """δ = body_radius + margin, metres: the erosion of the safe region."""
        return float(self.body_radius + self.margin)

    @property
    def panel(self) -> float:
        """Centroid quadrature panel size, metres."""
        return float(self.quad_max_edge) if self.quad_max_edge is not None else 0.2 * self.d

    @property
    def search_step(self) -> float:
        """Coarse waypoint-search spacing, metres."""
        return float(self.search_resolution) if self.search_resolution is not None else self.u_max / 10.0


@dataclass(frozen=True)
class SafeRegion:
    """Safe region of Algorithm 2, line 11, with and without the body erosion.

    Attributes
    ----------
    convex : bool
        True when no obstacle is in view, so both are convex polygons.
    region_xy, shrunk_xy : (K, 2) ndarray
        Counter-clockwise vertices (unclosed) when ``convex``; else empty.
    mirrored : bool
        Whether mirror neighbours were used.
    polygons : (Polygon, Polygon) or None
        ``(region, shrunk)`` when not ``convex``; for a convex region they are built
        from the vertices when first asked for (the open-field step never needs them).
    region : Polygon
        ``W = V_i ∩ L_i ∩ S_i`` for a point agent, metres.
    shrunk : Polygon
        ``W_δ``: eroded half-planes and disc, configuration-space line of sight.
    """

    convex: bool
    region_xy: NDArray[np.float64] = field(repr=False)
    shrunk_xy: NDArray[np.float64] = field(repr=False)
    mirrored: bool
    polygons: tuple[Polygon, Polygon] | None = field(default=None, repr=False)

    @cached_property
    def _pair(self) -> tuple[Polygon, Polygon]:
        return self.polygons if self.polygons is not None else _polygons(self.region_xy, self.shrunk_xy)

    @property
    def region(self) -> Polygon:
        return self._pair[0]

    @property
    def shrunk(self) -> Polygon:
        return self._pair[1]

    @property
    def shrunk_empty(self) -> bool:
        """Whether ``W_δ`` is empty (without building it when convex)."""
        return self.shrunk_xy.shape[0] < 3 if self.convex else self.shrunk.is_empty


@dataclass(frozen=True)
class FlockingStep:
    """Result of :func:`flocking_step`.

    Attributes
    ----------
    waypoint : (2,) ndarray
        q', metres.
    regions : SafeRegion
        The safe region the step was computed in.
    safe_region : Polygon
        Shrunk safe region ``W_δ`` that contains the waypoint (``regions.shrunk``).
    region : Polygon
        Unshrunk ``W``, over which the centroid is taken (``regions.region``).
    centroid : (2,) ndarray
        c(W), metres (NaN when W is empty).
    stayed : bool
        No feasible point: ``q' = q``.
    mirrored : bool
        Mirror neighbours were used.
    nf_increased : bool
        ``NF(q') > NF(q)`` (possible only in the yielding variant).
    nf_before, nf_after : float
        NF(q) and NF(q'), metres.
    method : str
        ``"centroid"`` (the projection of c onto the feasible disc part satisfied all
        constraints, exact optimum), ``"search"`` (sampled, see :func:`flocking_step`),
        ``"retreat"`` (a blocked agent's step back, :func:`retreat_step`) or ``"none"``
        (stayed).
    """

    waypoint: NDArray[np.float64]
    regions: SafeRegion
    centroid: NDArray[np.float64]
    stayed: bool
    mirrored: bool
    nf_increased: bool
    nf_before: float
    nf_after: float
    method: str

    @property
    def safe_region(self) -> Polygon:
        return self.regions.shrunk

    @property
    def region(self) -> Polygon:
        return self.regions.region


# ---------------------------------------------------------------- helpers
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


def _closest_feasible(
    pts: NDArray[np.float64], c: NDArray[np.float64], nav: NavigationFunction, bound: float
) -> NDArray[np.float64] | None:
    if pts.shape[0] == 0:
        return None
    ok = nav(pts) < bound
    if not np.any(ok):
        return None
    cand = pts[ok]
    return cand[int(np.argmin(((cand - c) ** 2).sum(1)))]


def _coarse_samples(
    dom: _PolygonSet | _PolygonDiscSet, q: NDArray[np.float64], h: float
) -> tuple[NDArray[np.float64], list[NDArray[np.float64]]]:
    """Points of D on a grid of spacing h aligned on q, and its boundary every h/2."""
    x0, y0, x1, y1 = dom.bounds()
    gx = q[0] + h * np.arange(np.floor((x0 - q[0]) / h), np.ceil((x1 - q[0]) / h) + 1)
    gy = q[1] + h * np.arange(np.floor((y0 - q[1]) / h), np.ceil((y1 - q[1]) / h) + 1)
    grid = np.stack(np.meshgrid(gx, gy, indexing="ij"), axis=-1).reshape(-1, 2)
    return grid[dom.contains(grid)], [p for p in dom.boundary_paths(0.5 * h) if p.shape[0]]


def _within_step(region: Polygon, q: NDArray[np.float64], params: FlockingParams) -> Polygon:
    """The part of ``region`` around q within the step bound (4.9), as its inscribed polygon."""
    disc = Polygon(regular_polygon(q, params.u_max * (1.0 - 1e-9), int(params.disc_segments)))
    return _part_near(region.intersection(disc), q)


def _search(
    dom: _PolygonSet | _PolygonDiscSet,
    q: NDArray[np.float64],
    c: NDArray[np.float64],
    p0: NDArray[np.float64],
    nav: NavigationFunction,
    bound: float,
    h: float,
) -> NDArray[np.float64] | None:
    """Sampled minimiser of ||x - c|| over ``{x ∈ D : NF(x) < bound}`` (two passes)."""
    grid, paths = _coarse_samples(dom, q, h)
    line = q + np.linspace(0.0, 1.0, 33)[:, None] * (p0 - q)
    pts = np.concatenate([grid, line, *paths])
    best = _closest_feasible(pts, c, nav, bound)
    if best is None:
        return None
    # Refine in a window of half-width h around the coarse optimum: a grid of spacing
    # h/8 and every boundary piece near the window cut into eighths.
    fine = h / 8.0
    off = fine * np.arange(-8, 9)
    win = np.stack(np.meshgrid(best[0] + off, best[1] + off, indexing="ij"), axis=-1).reshape(-1, 2)
    win = win[dom.contains(win)]
    extra = [win, best[None]]
    frac = np.arange(1, 8)[None, :, None] / 8.0
    for path in paths:
        if path.shape[0] < 2:
            continue
        nxt = np.concatenate([path[1:], path[:1]])
        near = (np.max(np.abs(path - best), axis=1) <= 1.5 * h) | (np.max(np.abs(nxt - best), axis=1) <= 1.5 * h)
        if np.any(near):
            a, b = path[near], nxt[near]
            extra.append((a[:, None, :] + frac * (b - a)[:, None, :]).reshape(-1, 2))
    better = _closest_feasible(np.concatenate(extra), c, nav, bound)
    return best if better is None else better


# ------------------------------------------------------------ safe region
def _reference_cells(
    q: NDArray[np.float64], nbrs: NDArray[np.float64], shares: NDArray[np.float64] | None,
    box: tuple[float, ...], r_s: float, delta: float, params: FlockingParams,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool]:
    """W and W_δ before the line of sight, and whether mirrors were used (numpy reference)."""
    mirrors, mirrored = mirror_if_outside(q, nbrs, params.d)
    nv, cv = bisector_halfplanes(q, nbrs, shares)
    nb, cb = _box_halfplanes(box)
    if mirrors.shape[0]:
        nm, cm = bisector_halfplanes(q, mirrors)
        normals = np.concatenate([nv, nm, nb])
        offsets = np.concatenate([cv, cm, cb])
    else:
        normals = np.concatenate([nv, nb])
        offsets = np.concatenate([cv, cb])
    region_xy, shrunk_xy = _disc_cells(q, r_s, delta, int(params.disc_segments), normals, offsets)
    return region_xy, shrunk_xy, mirrored


@lru_cache(maxsize=16)
def _unit_disc(segments: int) -> tuple[NDArray[np.float64], float]:
    """The unit regular ``segments``-gon (writable, as the kernels take it) and ``cos(π / segments)``."""
    return regular_polygon((0.0, 0.0), 1.0, segments), math.cos(math.pi / segments)


@lru_cache(maxsize=16)
def _box_array(box: tuple[float, ...]) -> NDArray[np.float64]:
    return np.array(box, dtype=float)


def _compiled_cells(
    q: NDArray[np.float64], nbrs: NDArray[np.float64], shares: NDArray[np.float64] | None,
    box: tuple[float, ...], r_s: float, delta: float, params: FlockingParams,
) -> tuple[NDArray[np.float64], NDArray[np.float64], bool] | None:
    """:func:`_reference_cells` compiled; None when the reference must decide (it raises)."""
    if len(box) != 4 or not (box[0] < box[2] and box[1] < box[3]):
        return None
    unit, cos_half = _unit_disc(int(params.disc_segments))
    s = np.full(nbrs.shape[0], 0.5) if shares is None else np.ascontiguousarray(shares, dtype=float)
    region_xy, shrunk_xy, mirrored, status = kernels.open_cells(
        np.ascontiguousarray(q), np.ascontiguousarray(nbrs), s, float(params.d), _box_array(box),
        float(r_s), float(delta), unit, cos_half)
    if status != kernels.OK:
        return None
    return region_xy, shrunk_xy, bool(mirrored)


def safe_region(
    position: ArrayLike,
    neighbors: ArrayLike,
    params: FlockingParams,
    *,
    bounds: ArrayLike,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None = None,
    yielding_neighbors: ArrayLike | None = None,
) -> SafeRegion:
    """Safe region ``W = V_i ∩ L_i ∩ S_i`` and its body-shrunk version (Alg. 2, l. 6–11).

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    neighbors : (M, 2) array_like
        Sensed neighbours (within R_max), metres.
    params : FlockingParams
    bounds : (4,) array_like
        World rectangle ``(xmin, ymin, xmax, ymax)``, metres; bodies stay inside it.
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence or None
        Obstacles; pass a prepared :class:`ObstacleMap` for speed.
    yielding_neighbors : (M,) array_like of bool, optional
        Neighbours currently yielding (§4.3.3); boundaries towards them are placed at
        ``yield_share`` of the distance, keeping δ clear of their bodies.

    Returns
    -------
    SafeRegion
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    if q.shape != (2,) or not np.isfinite(q).all():
        raise ValueError(f"position: expected finite (x, y), got {position!r}")
    nbrs = np.asarray(neighbors, dtype=float).reshape(-1, 2)
    if not np.isfinite(nbrs).all():
        raise ValueError("neighbors: positions must be finite")
    delta = params.clearance
    m = nbrs.shape[0]
    if yielding_neighbors is None:
        shares = None
    else:
        ymask = np.asarray(yielding_neighbors, dtype=bool).reshape(-1)
        if ymask.shape[0] != m:
            raise ValueError(f"yielding_neighbors: expected {m} flags, got {ymask.shape[0]}")
        dist = np.hypot(nbrs[:, 0] - q[0], nbrs[:, 1] - q[1])
        shares = yield_shares(ymask, distances=dist, share=params.yield_share, clearance=delta)
    box = tuple(np.asarray(bounds, dtype=float).reshape(-1).tolist())
    r_s = 0.5 * params.r_max
    segs = int(params.disc_segments)
    cells = _compiled_cells(q, nbrs, shares, box, r_s, delta, params) if params.compiled else None
    if cells is None:
        region_xy, shrunk_xy, mirrored = _reference_cells(q, nbrs, shares, box, r_s, delta, params)
    else:
        region_xy, shrunk_xy, mirrored = cells

    omap = as_obstacle_map(obstacles)
    grown = omap.dilated(delta)
    in_view = False
    if not grown.far_from(q, r_s):  # else nothing within r_s, q outside: as below, cheaply
        if grown.contains_inside(q, 1e-7):
            grown = omap.dilated(omap.clearance_room(q, delta), cache=False)
        in_view = not grown.empty and (
            grown.edges_near(q, r_s).size > 0 or shapely.intersects_xy(grown.union, q[0], q[1])
        )
    if not in_view:
        return SafeRegion(convex=True, region_xy=region_xy, shrunk_xy=shrunk_xy, mirrored=mirrored)
    empty = np.empty((0, 2))
    region = _part_near(visible_part(q, region_xy, omap), q) if region_xy.shape[0] >= 3 else Polygon()
    shrunk = _part_near(visible_part(q, shrunk_xy, grown), q) if shrunk_xy.shape[0] >= 3 else Polygon()
    return SafeRegion(convex=False, region_xy=empty, shrunk_xy=empty, mirrored=mirrored, polygons=(region, shrunk))


# --------------------------------------------------------------- centroid
_GAUSS = tensor_gauss_rule(2)  # the rule quadrature_nodes uses by default


def _compiled_centroid(sr: SafeRegion, nav: NavigationFunction, params: FlockingParams,
                       tris: NDArray[np.float64] | None = None) -> NDArray[np.float64]:
    """:func:`region_centroid` (``k_φ > 0``) by the kernels: over ``tris`` (T, 3, 2) when
    given, else over the fan of the convex ``sr.region_xy``."""
    if tris is None:
        cx, cy, status = kernels.fan_centroid(sr.region_xy, params.panel, *_GAUSS, float(params.k_phi), *nav.grid())
    else:
        cx, cy, status = kernels.triangles_centroid(tris, params.panel, *_GAUSS, float(params.k_phi), *nav.grid())
    if status == kernels.CENTROID_OK:
        return np.array([cx, cy])
    if status == kernels.CENTROID_NO_AREA:
        return np.full(2, np.nan)
    cc = sr.region.centroid  # NF is inf at every node: the area centroid
    return np.array([cc.x, cc.y])


def region_centroid(
    sr: SafeRegion, nav: NavigationFunction, params: FlockingParams
) -> NDArray[np.float64]:
    """Weighted centroid ``c(W)`` of eq. (4.3), ``φ = exp(-k_φ NF)``, over the unshrunk W.

    NF is infinite (φ = 0) on cells that touch obstacles or are unreachable; W is cut
    by :meth:`NavigationFunction.blocked_region` first so the quadrature never straddles
    that jump, then integrated with :func:`commflock.agents.geometry.centroid.quadrature_nodes` at panel
    size ``params.panel``. φ is scaled by ``exp(k_φ min NF)`` over the nodes to avoid
    underflow (the centroid does not depend on the scale). With ``k_φ = 0`` the exact
    area centroid is returned.

    Parameters
    ----------
    sr : SafeRegion
        From :func:`safe_region`.
    nav : NavigationFunction
    params : FlockingParams

    Returns
    -------
    (2,) ndarray
        c(W), metres; NaN when W is empty. If all of W has NF = inf, the area centroid.
    """
    if params.compiled and sr.convex and params.k_phi != 0.0 and sr.region_xy.shape[0] >= 3:
        lo, hi = sr.region_xy.min(axis=0), sr.region_xy.max(axis=0)
        if nav.usable_within(lo[0], lo[1], hi[0], hi[1]):  # the open field: no shapely at all
            return _compiled_centroid(sr, nav, params)
    w = sr.region
    if w.is_empty or w.area <= 0.0:
        return np.full(2, np.nan)
    if params.k_phi == 0.0:
        if sr.convex:
            return _convex_centroid(sr.region_xy)
        cc = w.centroid
        return np.array([cc.x, cc.y])
    # NF is inf (φ = 0) outside the usable grid cells: integrate over W minus that part,
    # so the quadrature never straddles the jump.
    gx0, gy0, gx1, gy1 = nav.bounds
    x0, y0, x1, y1 = w.bounds
    cut = False
    if not nav.usable_within(x0, y0, x1, y1):  # else W misses that part (cheap grid test)
        blocked = nav.blocked_region()
        cut = not (x0 >= gx0 and y0 >= gy0 and x1 <= gx1 and y1 <= gy1)
        if not cut and not blocked.is_empty:
            cut = blocked.intersects(w)
    if cut:
        wc = w.intersection(shapely.box(gx0, gy0, gx1, gy1))
        if not blocked.is_empty:
            wc = wc.difference(blocked)
        tris = triangulate(wc)
    elif sr.convex:
        if params.compiled:
            return _compiled_centroid(sr, nav, params)
        tris = fan_triangles(sr.region_xy)
    else:
        tris = triangulate(w)
    if params.compiled:
        return _compiled_centroid(sr, nav, params, np.ascontiguousarray(tris, dtype=float))
    nodes, area = quadrature_nodes(tris, params.panel)
    if nodes.shape[0] == 0:
        cc = w.centroid
        return np.array([cc.x, cc.y])
    f = nav(nodes)
    finite = np.isfinite(f)
    if finite.all():
        phi = np.exp(-params.k_phi * (f - f.min()))
    elif not finite.any():
        cc = w.centroid
        return np.array([cc.x, cc.y])
    else:
        phi = np.where(finite, np.exp(-params.k_phi * (np.where(finite, f, 0.0) - f[finite].min())), 0.0)
    wts = area * phi
    return (wts @ nodes) / wts.sum()


# ------------------------------------------------------------------- step
def flocking_step(
    position: ArrayLike,
    neighbors: ArrayLike,
    nav: NavigationFunction,
    params: FlockingParams,
    *,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None = None,
    bounds: ArrayLike | None = None,
    yielding_neighbors: ArrayLike | None = None,
) -> FlockingStep:
    """One iteration of Algorithm 2: waypoint from the constrained problem (4.4)–(4.9).

    ``min ||q' - c(W)||²`` subject to ``NF(q') < NF(q) - ε`` (4.5), ``q' ∈ W_δ``
    (4.6–4.8 with the body erosion, see the module docstring) and
    ``||q' - q|| < u_max`` (4.9, a circle of radius ``u_max (1 - 1e-9)``; with obstacles
    in view its inscribed ``disc_segments``-gon). Without a feasible point ``q' = q``.
    The yielding variant (``params.yielding``) replaces (4.5) by ``NF(q') < inf``, so an
    agent does not step into the band where NF is undefined (cells touching obstacles).
    An agent already in that band has no (4.5) to keep and steps towards ``c(W)``.

    Method. Let ``D = W_δ ∩ {||x - q|| < u_max}`` and ``p0`` the point of D closest to
    ``c(W)``, computed exactly (for convex D from the optimality conditions of a
    polygon–disc intersection, otherwise by projection onto the polygon's rings). If
    ``p0`` satisfies (4.5) it is the exact optimum (method ``"centroid"``). Otherwise the
    non-convex constraint is handled by sampling (``"search"``): a grid of spacing
    ``h = params.search_step`` (default ``u_max / 10``) aligned on q covering D, points
    every h/2 along the boundary of D and 33 points on the segment q–p0; the feasible
    sample closest to c is then refined with a 17 × 17 grid of spacing h/8 around it and
    the nearby boundary cut into eighths. The result is always feasible. Its distance to
    c exceeds the optimal distance by at most about ``h / √2`` after the coarse pass,
    and by about ``h / 8`` after refinement when the optimum lies within h of the coarse
    choice; a feasible sliver thinner than h can be missed (then the agent may stay).

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    neighbors : (M, 2) array_like
        Sensed neighbours (within R_max), metres.
    nav : NavigationFunction
        NF of the map.
    params : FlockingParams
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence or None
        Obstacles; pass a prepared :class:`ObstacleMap` for speed.
    bounds : (4,) array_like, optional
        World rectangle, metres; default ``nav.bounds``.
    yielding_neighbors : (M,) array_like of bool, optional
        Neighbours currently yielding (§4.3.3).

    Returns
    -------
    FlockingStep

    Examples
    --------
    >>> nav = NavigationFunction.build(None, (0, 0, 10, 10), (9, 9), 0.25)
    >>> p = FlockingParams(d=1, r_max=3, k_phi=1, epsilon=0.01, u_max=0.3, body_radius=0.1, margin=0.02)
    >>> s = flocking_step([2, 2], [[3, 2], [2, 3]], nav, p)
    >>> bool(s.nf_after < s.nf_before - p.epsilon), bool(np.hypot(*(s.waypoint - [2, 2])) < p.u_max)
    (True, True)
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    b = nav.bounds if bounds is None else bounds
    if params.compiled and yielding_neighbors is None:
        fast = _open_step(q, neighbors, nav, params, b, obstacles)
        if fast is not None:
            return fast
    sr = safe_region(q, neighbors, params, bounds=b, obstacles=obstacles, yielding_neighbors=yielding_neighbors)
    return constrained_waypoint(q, sr, region_centroid(sr, nav, params), nav, params)


def _open_step_inputs(params: FlockingParams, nav: NavigationFunction) -> tuple:
    """What :func:`commflock.agents.flocking.kernels.open_step` takes besides the position, the
    neighbours and the box, for these parameters and this navigation function: the unit
    disc, the Gauss rule, ``cell_ok`` (C-contiguous), the grid's bounds, cells and node
    counts, and ``consts`` (cached on the function: one lookup a step)."""
    key = ("open_step", params)
    hit = nav._cache.get(key)
    if hit is None:
        unit, cos_half = _unit_disc(int(params.disc_segments))
        ox, oy, xi, nx, ny, cells = nav.grid()
        consts = np.array([params.d, 0.5 * params.r_max, params.clearance, cos_half, params.panel, params.k_phi,
                           params.u_max * (1.0 - 1e-9), params.epsilon, 1.0 if params.yielding else 0.0,
                           params.search_step, ox, oy, xi], dtype=float)
        usable = np.ascontiguousarray(nav.cell_ok, dtype=np.bool_)
        hit = nav._cache[key] = (unit, *_GAUSS, usable, np.array(nav.bounds, dtype=float), cells, nx, ny, consts)
    return hit


#: FlockingStep.method by the kernel's METHOD_NONE, METHOD_CENTROID, METHOD_SEARCH (0, 1, 2;
#: not read from the kernels here, which would load numba on import)
_METHODS = ("none", "centroid", "search")


def _open_step(q: NDArray[np.float64], neighbors: ArrayLike, nav: NavigationFunction, params: FlockingParams,
               bounds: ArrayLike, obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None,
               ) -> FlockingStep | None:
    """:func:`flocking_step` in one kernel call (:func:`commflock.agents.flocking.kernels.open_step`)
    when no obstacle is in view and nobody yields; None leaves the step to the general
    path (which also raises on bad input). The same results as that path, bit for bit."""
    box = tuple(np.asarray(bounds, dtype=float).reshape(-1).tolist())
    if q.shape != (2,) or len(box) != 4 or not (box[0] < box[2] and box[1] < box[3]):
        return None
    r_s = 0.5 * params.r_max
    if not as_obstacle_map(obstacles).dilated(params.clearance).far_from(q, r_s):
        return None
    nbrs = np.ascontiguousarray(neighbors, dtype=float).reshape(-1, 2)
    status, region_xy, shrunk_xy, mirrored, cx, cy, stayed, wx, wy, nf_q, nf_w, method = kernels.open_step(
        np.ascontiguousarray(q), nbrs, _box_array(box), *_open_step_inputs(params, nav))
    if status != kernels.STEP_OK:
        return None
    sr = SafeRegion(convex=True, region_xy=region_xy, shrunk_xy=shrunk_xy, mirrored=bool(mirrored))
    return FlockingStep(
        waypoint=q.copy() if stayed else np.array([wx, wy]), regions=sr, centroid=np.array([cx, cy]),
        stayed=bool(stayed), mirrored=sr.mirrored, nf_increased=bool(not stayed and nf_w > nf_q),
        nf_before=float(nf_q), nf_after=float(nf_w), method=_METHODS[method],
    )


def constrained_waypoint(
    position: ArrayLike,
    sr: SafeRegion,
    centroid: ArrayLike,
    nav: NavigationFunction,
    params: FlockingParams,
) -> FlockingStep:
    """Solve (4.4)–(4.9) for a given safe region and centroid (see :func:`flocking_step`).

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    sr : SafeRegion
        From :func:`safe_region` at ``position``.
    centroid : (2,) array_like
        The point to approach, c(W), metres.
    nav : NavigationFunction
    params : FlockingParams

    Returns
    -------
    FlockingStep
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    c = np.asarray(centroid, dtype=float).reshape(-1)
    fast = params.compiled and sr.convex
    nf_q = float(nav(q))

    def stay() -> FlockingStep:
        return FlockingStep(
            waypoint=q.copy(), regions=sr, centroid=c, stayed=True,
            mirrored=sr.mirrored, nf_increased=False, nf_before=nf_q, nf_after=nf_q, method="none",
        )

    if sr.shrunk_empty or not np.all(np.isfinite(c)):
        return stay()
    u_eff = params.u_max * (1.0 - 1e-9)
    dom: _PolygonSet | _PolygonDiscSet | None
    if fast:
        empty, px, py = kernels.disc_projection(sr.shrunk_xy, np.ascontiguousarray(q), u_eff,
                                                np.ascontiguousarray(c))
        if empty:
            return stay()
        p0 = np.array([px, py])
        nf_w = nav.value(px, py)
        dom = None  # the compiled search takes D as the kernels do
    else:
        if sr.convex:
            dom = _PolygonDiscSet(sr.shrunk_xy, q, u_eff)
            if dom.empty():
                return stay()
        else:
            dgeom = _within_step(sr.shrunk, q, params)
            if dgeom.is_empty:
                return stay()
            dom = _PolygonSet(dgeom)
        p0 = dom.project(c)
        nf_w = float(nav(p0))
    wp, method = p0, "centroid"
    # Already in the band where NF is undefined (a body may stop up to one cell from an
    # obstacle), there is no (4.5) to keep, and a step of u_max may not reach a cell with
    # a value: the centroid, weighted by the finite NF around, leads out.
    if math.isfinite(nf_q):
        # (4.5); the yielding variant drops it but still keeps NF finite.
        bound = np.inf if params.yielding else nf_q - params.epsilon
        if not nf_w < bound:
            if dom is None:  # compiled: D is the convex _PolygonDiscSet
                ok, fx, fy = kernels.disc_search(sr.shrunk_xy, np.ascontiguousarray(q), u_eff,
                                                 np.ascontiguousarray(c), p0, float(bound), params.search_step,
                                                 *nav.grid())
                found = np.array([fx, fy]) if ok else None
            else:
                found = _search(dom, q, c, p0, nav, bound, params.search_step)
            if found is None:
                return stay()
            wp, method = found, "search"
            nf_w = float(nav(wp))
    return FlockingStep(
        waypoint=wp, regions=sr, centroid=c, stayed=False,
        mirrored=sr.mirrored, nf_increased=bool(nf_w > nf_q), nf_before=nf_q, nf_after=nf_w, method=method,
    )


def retreat_step(position: ArrayLike, step: FlockingStep, nav: NavigationFunction,
                 params: FlockingParams) -> FlockingStep:
    """Give way (§4.3.3): the point of the step's feasible set with the highest NF.

    The thesis's agents "take one step back and then stand still" before a narrow
    passage; an agent that yields because it is blocked (see ``yield_on_stall``) has
    taken no step, and standing in the passage's mouth it would leave its lower-ID
    neighbour no room to pass. So its yielding step is a step back: within its own safe
    region and ``u_max`` (so as safe as any step), to the sampled point of highest finite
    NF. Without a point above ``NF(q)`` the step is returned unchanged.

    Parameters
    ----------
    position : (2,) array_like
        q_i, metres.
    step : FlockingStep
        The step computed at ``position`` (its ``safe_region`` bounds the retreat).
    nav : NavigationFunction
    params : FlockingParams

    Returns
    -------
    FlockingStep
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    if step.regions.shrunk_empty or not np.isfinite(step.nf_before):
        return step
    part = _within_step(step.safe_region, q, params)
    if part.is_empty:
        return step
    grid, paths = _coarse_samples(_PolygonSet(part), q, params.search_step)
    pts = np.concatenate([grid, *paths])
    values = nav(pts) if pts.shape[0] else np.empty(0)
    finite = np.isfinite(values)
    if not np.any(finite) or values[finite].max() <= step.nf_before:
        return step
    best = int(np.flatnonzero(finite)[np.argmax(values[finite])])
    return replace(step, waypoint=pts[best].copy(), stayed=False, nf_increased=True,
                   nf_after=float(values[best]), method="retreat")


def yield_decision(my_id: int, neighbor_ids: ArrayLike, position: ArrayLike, step: FlockingStep,
                   nav: NavigationFunction, params: FlockingParams) -> tuple[bool, FlockingStep]:
    """The yielding rule of §4.3.3 for one step: whether the agent yields, and its step.

    Without ``params.yielding`` the answer is ``(False, step)``. A blocked agent that
    yields steps back first (:func:`retreat_step`).

    Parameters
    ----------
    my_id : int
        The agent's ID.
    neighbor_ids : (M,) array_like of int
        IDs of its flockmates within R_max.
    position : (2,) array_like
        q_i, metres.
    step : FlockingStep
        The step computed at ``position``.
    nav : NavigationFunction
    params : FlockingParams

    Returns
    -------
    (bool, FlockingStep)
    """
    if not params.yielding:
        return False, step
    decided = should_yield(my_id, neighbor_ids, step.nf_before, step.nf_after,
                           stall=params.yield_stall(position, step.waypoint))
    if decided and not step.nf_after > step.nf_before:
        step = retreat_step(position, step, nav, params)
    return decided, step


# ------------------------------------------------------------- simulation
@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of :func:`simulate_flocking`.

    Attributes
    ----------
    positions : (T+1, N, 2) ndarray
        Positions after each iteration (index 0: start), metres.
    min_separation : (T+1,) ndarray
        Smallest centre distance between two agents, metres.
    max_separation : (T+1,) ndarray
        Largest centre distance between two agents, metres.
    min_clearance : (T+1,) ndarray
        Smallest distance from an agent centre to an obstacle, metres.
    nf : (T+1, N) ndarray
        NF of every agent, metres.
    yielding : (T+1, N) ndarray of bool
        Agents standing still for others in the following iteration.
    """

    positions: NDArray[np.float64]
    min_separation: NDArray[np.float64]
    max_separation: NDArray[np.float64]
    min_clearance: NDArray[np.float64]
    nf: NDArray[np.float64]
    yielding: NDArray[np.bool_]


def simulate_flocking(
    initial: ArrayLike,
    nav: NavigationFunction,
    params: FlockingParams,
    *,
    iterations: int,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None = None,
    bounds: ArrayLike | None = None,
    ids: ArrayLike | None = None,
    yield_period: int = 1,
) -> SimulationResult:
    """Synchronous multi-agent loop of Algorithm 2 (pure, no processes, no messages).

    Every iteration each agent senses the others within ``r_max`` and computes its step
    from the same snapshot; then all move. With ``params.yielding`` the §4.3.3 rule is
    applied: yield announcements made in one iteration take effect in the next.

    Parameters
    ----------
    initial : (N, 2) array_like
        Start positions, metres.
    nav : NavigationFunction
    params : FlockingParams
    iterations : int
        Number of synchronous updates.
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence or None
    bounds : (4,) array_like, optional
        World rectangle; default ``nav.bounds``.
    ids : (N,) array_like of int, optional
        Agent IDs for yielding; default ``0 .. N-1``.
    yield_period : int
        Iterations a yielding agent stands still.

    Returns
    -------
    SimulationResult
    """
    pos = np.array(initial, dtype=float).reshape(-1, 2)
    n = pos.shape[0]
    if iterations < 0:
        raise ValueError(f"iterations: must be non-negative, got {iterations!r}")
    agent_ids = np.arange(n) if ids is None else np.asarray(ids).reshape(-1)
    if agent_ids.shape[0] != n:
        raise ValueError(f"ids: expected {n} IDs, got {agent_ids.shape[0]}")
    omap = as_obstacle_map(obstacles)
    b = nav.bounds if bounds is None else bounds
    states = [YieldState() for _ in range(n)]
    hist = [pos.copy()]
    yflags = [np.zeros(n, dtype=bool)]
    for _ in range(iterations):
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        now_yielding = np.array([s.yielding for s in states])
        new = pos.copy()
        decided = np.zeros(n, dtype=bool)
        for i in range(n):
            if params.yielding and now_yielding[i]:
                continue
            sense = (dist[i] < params.r_max) & (np.arange(n) != i)
            step = flocking_step(
                pos[i], pos[sense], nav, params, obstacles=omap, bounds=b,
                yielding_neighbors=now_yielding[sense] if params.yielding else None,
            )
            decided[i], step = yield_decision(int(agent_ids[i]), agent_ids[sense], pos[i], step, nav, params)
            new[i] = step.waypoint
        states = [next_yield_state(s, decided=bool(dd), period=yield_period) for s, dd in zip(states, decided)]
        pos = new
        hist.append(pos.copy())
        yflags.append(np.array([s.yielding for s in states]))
    traj = np.stack(hist)
    iu = np.triu_indices(n, 1)
    d = np.hypot(*(traj[:, :, None, :] - traj[:, None, :, :]).transpose(3, 0, 1, 2))[:, iu[0], iu[1]]
    if d.shape[1] == 0:  # a single agent
        d = np.stack([np.full(traj.shape[0], np.inf), np.zeros(traj.shape[0])], axis=1)
    clear = omap.distance(traj.reshape(-1, 2)).reshape(traj.shape[0], n).min(axis=1)
    nfv = nav(traj.reshape(-1, 2)).reshape(traj.shape[0], n)
    return SimulationResult(
        positions=traj,
        min_separation=d.min(axis=1),
        max_separation=np.where(np.isfinite(d), d, 0.0).max(axis=1),
        min_clearance=clear,
        nf=nfv,
        yielding=np.stack(yflags),
    )
