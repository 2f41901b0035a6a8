"""Line-of-sight set L_i of thesis §4.3.2 among polygonal obstacles.

``L_i`` holds the points x such that the segment from q_i to x meets no obstacle. Within
a radius it is computed exactly (up to the polygonal approximation of the radius
circle) as the disc minus the union of the *shadows* of obstacle edges that face q_i:
the region behind an edge, bounded by the edge and the two rays from q_i through its
end points. A ray from q_i that reaches the inside of an obstacle first crosses an
edge facing q_i, so these shadows cover every invisible point (and the obstacles
themselves) for convex and non-convex polygons alike, holes included.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from commflock.agents.geometry.navigation import obstacle_parts
from commflock.agents.geometry.voronoi import regular_polygon

__all__ = ["ObstacleMap", "as_obstacle_map", "visibility_polygon", "visible_part"]

_BUFFER_QUAD_SEGS = 8


@dataclass(frozen=True, eq=False)
class ObstacleMap:
    """Obstacle polygons prepared once per map for repeated visibility queries.

    Parameters
    ----------
    polygons : tuple of Polygon
        Obstacles, metres.

    Attributes
    ----------
    union : shapely geometry
        Union of all obstacles (prepared).
    edge_a, edge_b : (E, 2) ndarray
        Edge end points, oriented with the obstacle on the left.
    edge_n : (E, 2) ndarray
        Outward unit normals of the edges.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> m = ObstacleMap.from_geometries([box(1, -1, 2, 1)])
    >>> m.edge_a.shape
    (4, 2)
    """

    polygons: tuple[Polygon, ...]
    union: BaseGeometry = field(init=False, repr=False)
    edge_a: NDArray[np.float64] = field(init=False, repr=False)
    edge_b: NDArray[np.float64] = field(init=False, repr=False)
    edge_n: NDArray[np.float64] = field(init=False, repr=False)
    _dilated: dict = field(init=False, repr=False, default_factory=dict)
    _extent: tuple[float, float, float, float] | None = field(init=False, repr=False, default=None)
    _edge_t: NDArray[np.float64] = field(init=False, repr=False)
    _edge_tt: NDArray[np.float64] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        polys = tuple(obstacle_parts(list(self.polygons)))
        object.__setattr__(self, "polygons", polys)
        union = shapely.union_all(polys) if polys else Polygon()
        shapely.prepare(union)
        object.__setattr__(self, "union", union)
        a_list, b_list = [], []
        for p in polys:
            p = shapely.orient_polygons(p, exterior_cw=False)  # exterior CCW, holes CW
            for ring in (p.exterior, *p.interiors):
                xy = np.asarray(ring.coords, dtype=float)
                a_list.append(xy[:-1])
                b_list.append(xy[1:])
        if a_list:
            a = np.concatenate(a_list)
            b = np.concatenate(b_list)
            keep = np.any(a != b, axis=1)
            a, b = a[keep], b[keep]
            t = b - a
            n = np.stack([t[:, 1], -t[:, 0]], axis=1) / np.hypot(t[:, 0], t[:, 1])[:, None]
        else:
            a = b = n = np.empty((0, 2))
        object.__setattr__(self, "edge_a", a)
        object.__setattr__(self, "edge_b", b)
        object.__setattr__(self, "edge_n", n)
        object.__setattr__(self, "_edge_t", b - a)
        object.__setattr__(self, "_edge_tt", ((b - a) ** 2).sum(1))
        if polys:
            object.__setattr__(self, "_extent", tuple(float(v) for v in union.bounds))

    @classmethod
    def from_geometries(cls, obstacles: BaseGeometry | Iterable[BaseGeometry] | None) -> ObstacleMap:
        """Build from a Polygon, MultiPolygon or sequence of them (None: no obstacles)."""
        return cls(tuple(obstacle_parts(obstacles)))

    @property
    def empty(self) -> bool:
        """True when the map holds no obstacle."""
        return len(self.polygons) == 0

    def dilated(self, delta: float, *, cache: bool = True) -> ObstacleMap:
        """Obstacles grown by ``delta`` (configuration space of a disc of radius delta).

        The buffer polygon is circumscribed about the true offset curve (its radius is
        enlarged by ``1/cos(π/(4·8))``, 8 segments per quarter circle), so it contains
        every point within ``delta`` of an obstacle. Results are cached per ``delta``
        unless ``cache`` is false (for one-off values that would only fill the cache).

        Parameters
        ----------
        delta : float
            Growth distance, metres (>= 0).
        cache : bool
            Keep the result for the next call with the same ``delta``.
        """
        if not delta >= 0.0:
            raise ValueError(f"delta: must be non-negative, got {delta!r}")
        key = float(delta)
        hit = self._dilated.get(key)
        if hit is not None:
            return hit
        if key == 0.0 or self.empty:
            out = self
        else:
            grow = key / np.cos(np.pi / (4 * _BUFFER_QUAD_SEGS))
            merged = shapely.union_all(
                shapely.buffer(np.asarray(self.polygons, dtype=object), grow, quad_segs=_BUFFER_QUAD_SEGS)
            )
            out = ObstacleMap(tuple(shapely.get_parts(merged)))
        if cache:
            self._dilated[key] = out
        return out

    def far_from(self, position: ArrayLike, radius: float) -> bool:
        """Whether every obstacle is at least ``radius`` from ``position`` (a cheap sufficient test).

        True when the obstacles' bounding box is at least ``radius > 0`` away: then no
        edge is nearer (:meth:`edges_near` is empty) and ``position`` is outside them.
        False does not mean an obstacle is near. An empty map is far from everything.
        """
        if self._extent is None:
            return True
        x, y = np.asarray(position, dtype=float).reshape(2).tolist()
        x0, y0, x1, y1 = self._extent
        dx = max(x0 - x, 0.0, x - x1)
        dy = max(y0 - y, 0.0, y - y1)
        return radius > 0.0 and dx * dx + dy * dy >= radius * radius

    def contains_inside(self, position: ArrayLike, tolerance: float = 1e-9) -> bool:
        """Whether ``position`` lies inside an obstacle by more than ``tolerance`` metres.

        A point on an obstacle's boundary (where a waypoint projected onto a grown
        obstacle lands) is outside: it still sees, edge-on, along that boundary.
        """
        if self.empty:
            return False
        x, y = np.asarray(position, dtype=float).reshape(2).tolist()
        if not shapely.contains_xy(self.union, x, y):
            return False
        return bool(self.union.boundary.distance(shapely.Point(x, y)) > tolerance)

    def clearance_room(self, position: ArrayLike, delta: float) -> float:
        """The largest growth ``<= delta`` whose dilation leaves ``position`` outside, metres.

        A body driven to the edge of its clearance can end a hair inside it (the physics
        integrates a pull, not a teleport); growing the obstacles by the full ``delta``
        would then swallow the body's own position and leave it no region at all. The
        room it still has keeps it where it is and lets no step take it closer.
        """
        if self.empty:
            return float(delta)
        # Keep 0.1 mm between the viewpoint and the grown boundary, so the viewpoint is
        # strictly outside and its own cell of the visibility cut is not degenerate.
        room = float(self.distance(position)[0]) * np.cos(np.pi / (4 * _BUFFER_QUAD_SEGS)) - 1e-4
        return float(min(delta, max(room, 0.0)))

    def distance(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from each point to the nearest obstacle (0 inside), metres."""
        p = np.asarray(points, dtype=float).reshape(-1, 2)
        if self.empty:
            return np.full(p.shape[0], np.inf)
        return shapely.distance(shapely.points(p), self.union)

    def edges_near(self, position: ArrayLike, radius: float) -> NDArray[np.intp]:
        """Indices of edges closer than ``radius`` to ``position``."""
        q = np.asarray(position, dtype=float).reshape(2)
        if self.edge_a.shape[0] == 0:
            return np.empty(0, dtype=np.intp)
        a, t, tt = self.edge_a, self._edge_t, self._edge_tt
        with np.errstate(invalid="ignore", divide="ignore"):
            lam = np.minimum(np.maximum(((q - a) * t).sum(1) / tt, 0.0), 1.0)
        c = a + lam[:, None] * t - q
        return np.flatnonzero(c[:, 0] ** 2 + c[:, 1] ** 2 < radius * radius)


def as_obstacle_map(obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None) -> ObstacleMap:
    """Return ``obstacles`` as an :class:`ObstacleMap` (built if needed; pass one to reuse)."""
    if isinstance(obstacles, ObstacleMap):
        return obstacles
    return ObstacleMap.from_geometries(obstacles)


def _shadows(q: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64], reach: float) -> NDArray:
    """Shadow polygons of edges a→b seen from q, extended beyond ``reach``."""
    ra = a - q
    rb = b - q
    la = np.hypot(ra[:, 0], ra[:, 1])
    lb = np.hypot(rb[:, 0], rb[:, 1])
    ua = ra / la[:, None]
    ub = rb / lb[:, None]
    mid = ua + ub
    mid /= np.hypot(mid[:, 0], mid[:, 1])[:, None]
    # Edges facing q subtend less than π, so the far chain at length L lies farther
    # than L cos(π/4) from q; 2 * reach clears the disc. Long edges extend further.
    far = np.maximum(2.0 * reach, 1.01 * np.maximum(la, lb))[:, None]
    ring = np.stack([a, b, q + far * ub, q + far * mid, q + far * ua, a], axis=1)
    return shapely.polygons(ring)


def visibility_polygon(
    position: ArrayLike,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None,
    *,
    radius: float,
    segments: int = 64,
) -> Polygon:
    """Points within ``radius`` of ``position`` that are visible from it.

    Parameters
    ----------
    position : (2,) array_like
        Viewpoint q_i, metres.
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence of them, or None
        Opaque obstacles, metres. Pass an :class:`ObstacleMap` to reuse its preparation.
    radius : float
        Visibility radius, metres. The circle is the inscribed regular polygon with
        ``segments`` vertices.
    segments : int
        Vertices of the radius polygon.

    Returns
    -------
    shapely.geometry.Polygon
        The visible set, star-shaped with respect to ``position``; empty when
        ``position`` is inside an obstacle (by more than 1e-9 m; on a boundary it sees
        along it).

    Examples
    --------
    >>> from shapely.geometry import box
    >>> vis = visibility_polygon([0, 0], [box(1, -1, 2, 1)], radius=3.0)
    >>> vis.contains(shapely.Point(2.5, 0.0)), vis.contains(shapely.Point(0.5, 0.0))
    (False, True)
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise ValueError(f"position: expected finite (x, y), got {position!r}")
    if not radius > 0.0:
        raise ValueError(f"radius: must be positive, got {radius!r}")
    omap = as_obstacle_map(obstacles)
    disc = Polygon(regular_polygon(q, radius, segments))
    if omap.empty:
        return disc
    if omap.contains_inside(q):
        return Polygon()
    near = omap.edges_near(q, radius)
    if near.size == 0:
        return disc
    a = omap.edge_a[near]
    b = omap.edge_b[near]
    facing = ((q - a) * omap.edge_n[near]).sum(1) > 1e-12
    if not np.any(facing):
        return disc
    shadows = _shadows(q, a[facing], b[facing], radius)
    return _part_nearest(disc.difference(shapely.union_all(shadows)), q)


def _part_nearest(visible: BaseGeometry, q: NDArray[np.float64]) -> Polygon:
    """The polygon of ``visible`` nearest ``q`` [m] (an empty one when it has none).

    Cutting shadows out can leave slivers apart from the viewpoint's own piece, and
    what is seen from ``q`` is one connected polygon.
    """
    if visible.geom_type == "Polygon":
        return visible
    parts = shapely.get_parts(visible)
    parts = parts[shapely.get_type_id(parts) == 3]
    if parts.size == 0:
        return Polygon()
    return parts[int(np.argmin(shapely.distance(parts, shapely.Point(q))))]


def _edges_meeting_convex(
    a: NDArray[np.float64], b: NDArray[np.float64], poly: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Which segments a–b meet (or touch) the convex counter-clockwise polygon ``poly``.

    Separating-axis test on the polygon's edge normals and each segment's normal.
    """
    t = np.concatenate([poly[1:], poly[:1]]) - poly
    n = np.stack([t[:, 1], -t[:, 0]], axis=1)
    c = (n * poly).sum(1)
    pa = a @ n.T - c
    pb = b @ n.T - c
    split_poly = np.any((pa > 0.0) & (pb > 0.0), axis=1)
    d = b - a
    m = np.stack([d[:, 1], -d[:, 0]], axis=1)
    side = poly @ m.T - (m * a).sum(1)  # (V, E)
    split_seg = np.all(side > 0.0, axis=0) | np.all(side < 0.0, axis=0)
    return ~(split_poly | split_seg)


def visible_part(
    position: ArrayLike,
    region_xy: ArrayLike,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None,
) -> Polygon:
    """Points of a convex polygon R that are visible from ``position``: ``R ∩ L_i``.

    Only obstacle edges that meet ``conv(R ∪ {q})`` can hide any of R (every sight line
    from q to R lies in that hull, which is R itself when q ∈ R), so only their shadows
    are subtracted. Cheaper than :func:`visibility_polygon` followed by an
    intersection.

    Parameters
    ----------
    position : (2,) array_like
        Viewpoint q_i, metres (normally inside the polygon; if not, the hull of the
        polygon and the viewpoint is used to select the obstacle edges).
    region_xy : (K, 2) array_like
        Convex polygon, counter-clockwise, not closed, metres.
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence of them, or None
        Opaque obstacles.

    Returns
    -------
    shapely.geometry.Polygon
        The visible part (the polygonal part containing ``position``); empty when
        ``position`` is inside an obstacle (by more than 1e-9 m), or the polygon is
        degenerate.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> vis = visible_part([0, 0], [[-3, -3], [3, -3], [3, 3], [-3, 3]], [box(1, -1, 2, 1)])
    >>> round(vis.area, 6)
    28.0
    """
    q = np.asarray(position, dtype=float).reshape(-1)
    if q.shape != (2,) or not np.all(np.isfinite(q)):
        raise ValueError(f"position: expected finite (x, y), got {position!r}")
    poly = np.asarray(region_xy, dtype=float).reshape(-1, 2)
    if poly.shape[0] < 3:
        return Polygon()
    omap = as_obstacle_map(obstacles)
    region = Polygon(poly)
    if omap.edge_a.shape[0] == 0:
        return region
    if omap.contains_inside(q):
        return Polygon()
    a, b, n = omap.edge_a, omap.edge_b, omap.edge_n
    side = ((q - a) * n).sum(1)
    facing = side > 1e-12
    # A viewpoint on an edge's line (a waypoint projected onto the boundary of the grown
    # obstacles lands exactly there) sees that edge edge-on: it casts no shadow, and the
    # obstacle behind it would stay in the region. Then the obstacles are cut out too.
    grazing = bool(np.any(np.abs(side) <= 1e-9))
    idx = np.flatnonzero(facing)
    if idx.size:
        # Sight lines from q to the polygon lie in conv(polygon ∪ {q}).
        hull = poly
        if not shapely.intersects_xy(region, q[0], q[1]):
            hull = np.asarray(shapely.MultiPoint(np.vstack([poly, q])).convex_hull.exterior.coords)[:-1]
            hull = hull if shapely.LinearRing(hull).is_ccw else hull[::-1]
        idx = idx[_edges_meeting_convex(a[idx], b[idx], hull)]
    if idx.size == 0:
        return region.difference(omap.union) if grazing else region
    reach = float(np.sqrt(((poly - q) ** 2).sum(1).max()))
    shadows = _shadows(q, a[idx], b[idx], reach)
    if grazing:
        shadows = np.append(shadows, omap.union)
    cover = shadows[0] if shadows.size == 1 else shapely.union_all(shadows)
    return _part_nearest(region.difference(cover), q)
