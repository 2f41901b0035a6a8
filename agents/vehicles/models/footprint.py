"""Footprints against a safe region: swept checks along sampled paths, margins, and the batched check of many car footprints."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from commflock.agents.vehicles.models.bodies import Vehicle, _CarGeometry
from commflock.agents.vehicles.models.poses import PoseState

__all__ = [
    "point_travel",
    "FootprintCheck",
    "footprint_inside",
    "footprint_margin",
    "path_inside",
    "swept_inflation",
    "swept_violation",
]


def point_travel(vehicle: Vehicle, poses: ArrayLike) -> NDArray[np.float64]:
    """Bound on how far any footprint point travels between consecutive poses, metres.

    Consecutive poses are assumed joined by a constant-curvature arc of the reference
    point (what :meth:`Vehicle.step` produces within a tick). The reference point drives
    ``chord * (dtheta/2) / sin(dtheta/2)``, and a point at distance ``rho`` from it adds
    at most ``rho * |dtheta|``; ``rho`` is :attr:`Vehicle.reach` (zero for discs).

    Parameters
    ----------
    vehicle : Vehicle
    poses : (N, 3) array_like

    Returns
    -------
    (N - 1,) ndarray
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if p.shape[0] < 2:
        return np.zeros(0)
    chord = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    dth = np.abs(np.diff(p[:, 2]))
    arc = chord / np.sinc(np.minimum(dth, 1.9 * np.pi) / (2.0 * np.pi))
    return arc + vehicle.reach * dth


def _prepared_region(safe_region: Polygon, tol: float):
    region = safe_region.buffer(tol) if tol > 0.0 else safe_region
    shapely.prepare(region)
    return region


_T8 = math.tan(math.pi / 8.0)          # the octagon of an inflated rectangle (footprint_coords)
_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class _Segments:
    """Boundary segments ``a -> b`` with unit normals ``n`` and offsets ``k = n . a``."""

    a: NDArray[np.float64]      # (E, 2)
    b: NDArray[np.float64]
    n: NDArray[np.float64]
    k: NDArray[np.float64]      # (E,)
    mid: NDArray[np.float64]    # (E, 2) midpoints
    half: NDArray[np.float64]   # (E,) half lengths
    nw: NDArray[np.float64]     # (2E, 2): n, then n turned clockwise (n . w = nw . u)

    @staticmethod
    def of(a: NDArray, b: NDArray) -> "_Segments":
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        keep = length > 0.0
        a, b, d, length = a[keep], b[keep], d[keep], length[keep]
        n = np.stack([d[:, 1], -d[:, 0]], axis=1) / length[:, None]
        turned = np.stack([n[:, 1], -n[:, 0]], axis=1)
        return _Segments(a, b, n, np.einsum("ij,ij->i", n, a), 0.5 * (a + b), 0.5 * length,
                         np.concatenate([n, turned]))

    def __len__(self) -> int:
        return self.a.shape[0]


def _ring_segments(ring) -> tuple[NDArray, NDArray]:
    xy = np.asarray(ring.coords, dtype=float)[:, :2]
    return xy[:-1], xy[1:]


@dataclass(frozen=True)
class _HullModel:
    """A polygon as its convex hull (half-planes ``n . x <= k``) plus the boundary segments
    that do not lie on the hull (``rest``: the walls of its pockets and holes)."""

    hull: _Segments
    rest: _Segments
    polygon: Polygon            # prepared, for point queries when ``rest`` is not empty

    @staticmethod
    def of(polygon: Polygon, eps: float) -> "_HullModel | None":
        hull = polygon.convex_hull
        if hull.geom_type != "Polygon" or not hull.area > 0.0:
            return None
        ring = hull.exterior if hull.exterior.is_ccw else hull.exterior.reverse()
        h = _Segments.of(*_ring_segments(ring))
        a, b = _ring_segments(polygon.exterior)
        # an exterior segment lies on the hull when both ends are within eps/4 of one hull
        # line (they are inside the hull): a footprint kept eps inside every hull line
        # cannot touch it
        da = h.k[None, :] - a @ h.n.T
        db = h.k[None, :] - b @ h.n.T
        on_hull = np.any((da <= 0.25 * eps) & (db <= 0.25 * eps), axis=1)
        parts = [(a[~on_hull], b[~on_hull])]
        parts += [_ring_segments(r) for r in polygon.interiors]
        rest = _Segments.of(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
        if len(rest):
            shapely.prepare(polygon)
        return _HullModel(h, rest, polygon)


class _RectangleRegion:
    """Exact-in-effect containment of (inflated) car footprints in one safe region.

    Decides each footprint with margins that absorb rounding, against W itself (inside
    W implies inside W buffered by tol) and against a region that contains W buffered by
    tol (outside it implies outside); what neither decides goes to shapely.
    """

    def __init__(self, vehicle: "_CarGeometry", inner: _HullModel, outer: _HullModel | None,
                 tol_out: float, eps: float) -> None:
        back, front = -vehicle.overhang, vehicle.length - vehicle.overhang
        self.cx = 0.5 * (back + front)              # rectangle centre ahead of the axle
        self.a, self.b = 0.5 * vehicle.length, 0.5 * vehicle.width
        self.inner, self.outer = inner, outer
        self.tol_out, self.eps = tol_out, eps

    @staticmethod
    def build(vehicle: Vehicle, safe_region, tol: float) -> "_RectangleRegion | None":
        if not isinstance(vehicle, _CarGeometry):
            return None
        if getattr(safe_region, "geom_type", None) != "Polygon" or safe_region.is_empty \
                or not safe_region.is_valid:
            return None
        scale = 1.0 + float(np.max(np.abs(safe_region.bounds))) + 2.0 * (vehicle.reach + vehicle.length)
        eps = 1e-12 * scale                          # >> rounding of the coordinates
        if not tol >= 1e-9 * scale:
            return None
        inner = _HullModel.of(safe_region, eps)
        if inner is None:
            return None
        # GEOS buffers with round joins put the arc vertices on the circle, each chord
        # spanning at most 1.5 (pi/2) / quad_segs, and may fill concavities shallower than
        # 1 % of the distance: W.buffer(tol) lies within 1.01 tol of W (and in its hull
        # grown by tol), hence inside every hull line moved out by 1.5 tol, and inside
        # W.buffer(1.5 tol, quad_segs=4), whose chords stay >= 1.5 tol cos(3 pi/32) away
        tol_out = 1.5 * tol
        outer = None
        if len(inner.rest):
            grown = safe_region.buffer(tol_out, quad_segs=4)
            if grown.geom_type != "Polygon":
                return None
            outer = _HullModel.of(grown, eps)
            if outer is None:
                return None
            shapely.prepare(outer.polygon)
        return _RectangleRegion(vehicle, inner, outer, tol_out, eps)

    def _walls(self, frame, seg: _Segments, crossing: bool) -> NDArray[np.bool_]:
        """Per footprint: with ``crossing`` False, whether every segment is robustly apart
        from it (a gap >= eps on some separating axis: its four edge directions or the
        segment's normal); else whether some segment robustly enters its interior (an
        overlap > eps on every axis)."""
        mx, my, c, s, g = frame
        n, eps = mx.shape[0], self.eps
        # pairs whose bounding discs are apart need no more
        reach = (np.hypot(self.a + g, self.b + g) + eps)[:, None] + seg.half[None, :]
        dx = mx[:, None] - seg.mid[None, :, 0]
        dy = my[:, None] - seg.mid[None, :, 1]
        i, e = np.nonzero(dx * dx + dy * dy <= reach * reach)
        out = np.zeros(n, dtype=bool) if crossing else np.ones(n, dtype=bool)
        if i.size == 0:
            return out
        mxi, myi, ci, si, gi = mx[i], my[i], c[i], s[i], g[i]
        ax, ay = seg.a[e, 0] - mxi, seg.a[e, 1] - myi
        bx, by = seg.b[e, 0] - mxi, seg.b[e, 1] - myi
        xa, ya = ci * ax + si * ay, ci * ay - si * ax        # body frame about the centre
        xb, yb = ci * bx + si * by, ci * by - si * bx
        s1 = self.a + gi
        s2 = self.b + gi
        s3 = self.a + self.b + (1.0 + _T8) * gi
        nx, ny = seg.n[e, 0], seg.n[e, 1]
        au = np.abs(ci * nx + si * ny)
        aw = np.abs(ci * ny - si * nx)
        h = self.a * au + self.b * aw + gi * np.maximum(au + _T8 * aw, _T8 * au + aw)
        dist = np.abs(nx * ax + ny * ay)
        axes = ((xa, xb, s1, eps), (ya, yb, s2, eps),
                (xa + ya, xb + yb, s3, _SQRT2 * eps), (xa - ya, xb - yb, s3, _SQRT2 * eps))
        if crossing:
            hit = dist < h - eps
            for pa, pb, half, tol in axes:
                hit &= (np.minimum(pa, pb) < half - tol) & (np.maximum(pa, pb) > tol - half)
            out[i[hit]] = True
        else:
            apart = dist >= h + eps
            for pa, pb, half, tol in axes:
                apart |= (np.minimum(pa, pb) >= half + tol) | (np.maximum(pa, pb) <= -half - tol)
            out[i[~apart]] = False
        return out

    def classify(self, poses: NDArray, grow: NDArray) -> NDArray[np.int8]:
        """1: inside W (so inside W buffered by tol), 0: outside W buffered by tol, -1: undecided."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        mx = poses[:, 0] + self.cx * c               # the rectangle's centre
        my = poses[:, 1] + self.cx * s
        g = np.ascontiguousarray(grow, dtype=float)
        # most outward reach beyond the hull lines n . x <= k, over the lines: the
        # footprint's support along n (n in the body frame: |n . u|, |n . w|) plus n . centre
        hull = self.inner.hull
        e = hull.k.shape[0]
        proj = hull.nw @ np.stack([c, s])             # (2E, N): n . u, n . w
        np.abs(proj, out=proj)
        au, aw = proj[:e], proj[e:]
        over = hull.n @ np.stack([mx, my])
        over -= hull.k[:, None]
        over += self.a * au
        over += self.b * aw
        over += g * np.maximum(au + _T8 * aw, _T8 * au + aw)
        worst = over.max(axis=0)
        inside = worst <= -self.eps
        outside = worst > self.tol_out + self.eps
        if len(self.inner.rest):
            frame = (mx, my, c, s, g)
            todo = np.flatnonzero(inside)
            if todo.size:
                sub = tuple(f[todo] for f in frame)
                ok = shapely.contains_xy(self.inner.polygon, sub[0], sub[1])
                inside[todo] = ok & self._walls(sub, self.inner.rest, crossing=False)
            todo = np.flatnonzero(~inside & ~outside)
            if todo.size:
                sub = tuple(f[todo] for f in frame)
                out = ~shapely.contains_xy(self.outer.polygon, sub[0], sub[1])
                if len(self.outer.rest):
                    out |= self._walls(sub, self.outer.rest, crossing=True)
                outside[todo] = out
        status = np.full(poses.shape[0], -1, dtype=np.int8)
        status[outside] = 0
        status[inside] = 1
        return status


class FootprintCheck:
    """Which footprints of a vehicle lie in a safe region, without a polygon per footprint.

    ``check.inside(poses, inflate)`` is ``shapely.covers(R, vehicle.footprints(poses,
    inflate))`` with R the prepared ``safe_region.buffer(tol)``: the same answer, for
    every footprint. For the cars (rectangles, octagons when inflated) in a valid Polygon
    W with ``tol > 0`` it is computed in closed form: a convex footprint F lies in W iff
    it lies in W's convex hull (its support along each hull normal, a formula of the
    pose), no boundary segment of W off the hull (the walls of W's pockets and holes)
    enters F (a separating-axis test on F's four edge directions and the segment's
    normal) and F's centre is in W. Each test carries a margin ``eps`` far above
    rounding: F counts as inside when it is inside W by ``eps`` (then it is inside R), as
    outside when it leaves a region containing R by ``eps``; the footprints within these
    margins of W's boundary (a band about ``1.5 tol`` wide) are decided by shapely.
    Other vehicles (discs) and regions (MultiPolygons, invalid ones, ``tol = 0``) are
    decided by shapely throughout.

    Parameters
    ----------
    vehicle : Vehicle
    safe_region : shapely Polygon
        The region W.
    tol : float
        Allowed excursion beyond W, metres, >= 0.
    """

    def __init__(self, vehicle: Vehicle, safe_region: Polygon, tol: float = 1e-6) -> None:
        if not (math.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"tol must be >= 0, got {tol}")
        self.vehicle = vehicle
        self.safe_region = safe_region
        self.tol = float(tol)
        self.region = _prepared_region(safe_region, self.tol)
        self._fast = _RectangleRegion.build(vehicle, safe_region, self.tol)

    @property
    def closed_form(self) -> bool:
        """Whether footprints are decided in closed form (else all by shapely)."""
        return self._fast is not None

    def inside(self, poses: ArrayLike, inflate: ArrayLike = 0.0) -> NDArray[np.bool_]:
        """Per pose: the footprint (grown by ``inflate``) lies in W buffered by ``tol``.

        Parameters
        ----------
        poses : (N, 3) array_like
        inflate : float or (N,) array_like
            As :meth:`Vehicle.footprint_coords`, metres.
        """
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        grow = np.broadcast_to(np.asarray(inflate, dtype=float), (p.shape[0],))
        if p.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        if self._fast is None:
            return shapely.covers(self.region, self.vehicle.footprints(p, grow))
        status = np.concatenate([self._fast.classify(p[i:i + 2048], grow[i:i + 2048])
                                 for i in range(0, p.shape[0], 2048)])
        ok = status > 0
        band = np.flatnonzero(status < 0)
        if band.size:
            ok[band] = shapely.covers(self.region, self.vehicle.footprints(p[band], grow[band]))
        return ok


def swept_inflation(vehicle: Vehicle, poses: ArrayLike, margin: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Inflation of each sampled footprint that covers the sweep to its neighbours, metres.

    Half the larger :func:`point_travel` of the two adjacent intervals, plus ``margin``
    (one value, or one per pose: each interval takes the larger of its two ends').
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    travel = point_travel(vehicle, p)
    m = np.array(np.broadcast_to(np.asarray(margin, dtype=float), (p.shape[0],)))
    half = m.copy()
    if travel.size:
        edge = np.maximum(m[:-1], m[1:]) + 0.5 * travel
        half[:-1] = np.maximum(half[:-1], edge)
        half[1:] = np.maximum(half[1:], edge)
    return half


def swept_violation(vehicle: Vehicle, poses: ArrayLike, safe_region: Polygon, *,
                    tol: float = 1e-6, margin: ArrayLike = 0.0,
                    check: FootprintCheck | None = None) -> int | None:
    """First sampled pose whose swept footprint leaves the safe region, or None.

    Each sampled footprint is inflated by half the larger :func:`point_travel` of its two
    adjacent intervals, which covers everything swept between the samples.

    Parameters
    ----------
    vehicle : Vehicle
    poses : (N, 3) array_like
        Poses along a path made of constant-curvature pieces between samples.
    safe_region : shapely Polygon
        The region W, metres.
    tol : float
        Allowed excursion beyond W, metres.
    margin : float or (N,) array_like
        Extra clearance required from W's boundary, metres (>= 0), one for all poses or
        one per pose.
    check : FootprintCheck, optional
        ``FootprintCheck(vehicle, safe_region, tol)``, for callers that check many paths
        against one region (then ``safe_region`` and ``tol`` are not used).

    Returns
    -------
    int or None
        Index into ``poses`` of the first violation.
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if check is None:
        check = FootprintCheck(vehicle, safe_region, tol)
    ok = check.inside(p, swept_inflation(vehicle, p, margin))
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else None


def footprint_inside(footprint_polygon: Polygon, safe_region: Polygon, *, tol: float = 1e-6) -> bool:
    """Whether a footprint lies inside the safe region, allowing ``tol`` metres outside.

    Parameters
    ----------
    footprint_polygon : shapely Polygon
        E.g. :meth:`Vehicle.footprint`.
    safe_region : shapely Polygon
        The region W.
    tol : float
        Metres, >= 0.

    >>> from shapely.geometry import box
    >>> footprint_inside(box(0, 0, 1, 1), box(0, 0, 2, 2)), footprint_inside(box(1, 1, 3, 2), box(0, 0, 2, 2))
    (True, False)
    """
    if tol < 0.0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    if safe_region.covers(footprint_polygon):
        return True
    return -footprint_margin(footprint_polygon, safe_region) <= tol


def footprint_margin(footprint_polygon: Polygon, safe_region: Polygon) -> float:
    """Signed clearance between a footprint and the boundary of the safe region, metres.

    Positive: the footprint is inside W and this is its distance to W's boundary.
    Negative: the footprint sticks out and this is minus the largest distance of an
    outside point from W.

    >>> from shapely.geometry import box
    >>> footprint_margin(box(0.5, 0.5, 1, 1), box(0, 0, 2, 2))
    0.5
    """
    if safe_region.covers(footprint_polygon):
        return float(footprint_polygon.distance(safe_region.boundary))
    outside = footprint_polygon.difference(safe_region)
    if outside.is_empty:
        return 0.0
    pts = shapely.points(shapely.get_coordinates(outside))
    return -float(np.max(shapely.distance(safe_region, pts)))


def path_inside(vehicle: Vehicle, poses: Sequence[PoseState] | ArrayLike,
                safe_regions: Polygon | Sequence[Polygon], *, tol: float = 1e-6,
                swept: bool = False) -> int | None:
    """Index of the first pose whose footprint leaves its safe region, or None.

    Parameters
    ----------
    vehicle : Vehicle
    poses : sequence of PoseState or (N, 3) array_like
        The path, e.g. logged poses.
    safe_regions : Polygon or sequence of Polygon
        One region for all poses, or one per pose (the W in force at that pose).
    tol : float
        Allowed excursion, metres.
    swept : bool
        Also check between samples (see :func:`swept_violation`), assuming
        constant-curvature arcs between consecutive poses under the same region.
    """
    if len(poses) and isinstance(poses[0], PoseState):
        arr = np.array([p.as_array() for p in poses], dtype=float)
    else:
        arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = arr.shape[0]
    if isinstance(safe_regions, Polygon) or hasattr(safe_regions, "geom_type"):
        regions = [safe_regions] * n
    else:
        regions = list(safe_regions)
        if len(regions) != n:
            raise ValueError(f"safe_regions must be one polygon or {n} polygons, got {len(regions)}")
    if n == 0:
        return None
    # group consecutive poses under the same region for vectorised checks
    start = 0
    while start < n:
        stop = start + 1
        while stop < n and regions[stop] is regions[start]:
            stop += 1
        chunk = arr[start:stop]
        if swept:
            bad = swept_violation(vehicle, chunk, regions[start], tol=tol)
        else:
            region = _prepared_region(regions[start], tol)
            ok = shapely.covers(region, vehicle.footprints(chunk))
            idx = np.flatnonzero(~ok)
            bad = int(idx[0]) if idx.size else None
        if bad is not None:
            return start + bad
        start = stop
    return None
