"""Grid navigation function NF of thesis §4.2.3 (after Ögren and Leonard, 2005).

The workspace is covered by a square grid of spacing ξ. Grid values solve the thesis
recursion ``NF(g) = 0``, ``NF(x) = ξ + min_{(x, y) ∈ E} NF(y)`` exactly (breadth-first
distance, computed with Dijkstra on unit edges), and values between grid points are
bilinear in each free grid cell. The interpolant has a single local minimum, at the goal
(see :class:`NavigationFunction` for the argument).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable, Hashable, Iterable
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TypeVar

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra
from shapely.geometry.base import BaseGeometry

from commflock.agents.lazy import lazy_module

_T = TypeVar("_T")

kernels = lazy_module("commflock.agents.flocking.kernels")  # numba loads on the first evaluation

__all__ = [
    "Bounds",
    "NavigationFunction",
    "cache_key",
    "cells_hit",
    "local_minima_mask",
    "obstacle_parts",
    "snap_goal",
]

Bounds = tuple[float, float, float, float]
"""World rectangle ``(xmin, ymin, xmax, ymax)``, metres."""

_FORMAT_VERSION = "commflock-nf-v1"
_SNAP = 1e-9  # grid units


def obstacle_parts(obstacles: BaseGeometry | Iterable[BaseGeometry] | None) -> list[BaseGeometry]:
    """Split obstacles into a list of non-empty polygons.

    Parameters
    ----------
    obstacles : Polygon, MultiPolygon, sequence of them, or None
        Obstacle geometry, metres.

    Returns
    -------
    list of Polygon
        The polygonal parts; empty when there are no obstacles.
    """
    if obstacles is None:
        return []
    if isinstance(obstacles, BaseGeometry):
        items = [obstacles]
    else:
        items = list(obstacles)
    parts: list[BaseGeometry] = []
    for item in items:
        if not isinstance(item, BaseGeometry):
            raise ValueError(f"obstacles: expected shapely geometries, got {type(item).__name__}")
        for part in shapely.get_parts(item):
            if part.is_empty:
                continue
            if part.geom_type != "Polygon":
                raise ValueError(f"obstacles: expected polygons, got {part.geom_type}")
            parts.append(part)
    return parts


def cells_hit(parts: list[BaseGeometry], origin: NDArray[np.float64], xi: float, ii: NDArray[np.intp],
              jj: NDArray[np.intp]) -> NDArray[np.bool_]:
    """Which grid cells' closed squares intersect (or touch) an obstacle.

    Parameters
    ----------
    parts : list of Polygon
        Obstacles (:func:`obstacle_parts`), metres; not empty.
    origin : (2,) ndarray
        Node ``(0, 0)``, metres.
    xi : float
        Grid spacing ξ, metres.
    ii, jj : (K,) ndarray of int
        Cell indices; cell ``(i, j)`` is the square from node ``(i, j)`` to ``(i+1, j+1)``.

    Returns
    -------
    (K,) ndarray of bool
        True where cell ``(ii[k], jj[k])`` meets an obstacle.
    """
    x0 = origin[0] + ii * xi
    y0 = origin[1] + jj * xi
    boxes = shapely.box(x0, y0, x0 + xi, y0 + xi)
    hit_boxes, _ = shapely.STRtree(parts).query(boxes, predicate="intersects")
    hit = np.zeros(ii.size, dtype=bool)
    hit[hit_boxes] = True
    return hit


def snap_goal(has_edge: NDArray[np.bool_], origin: NDArray[np.float64], ny: int, xi: float,
              goal: NDArray[np.float64]) -> int:
    """The node nearest to ``goal`` among those with an edge (the lowest index of a tie).

    Parameters
    ----------
    has_edge : (nx ny,) ndarray of bool
        Nodes ``i ny + j`` that are a corner of a free cell.
    origin : (2,) ndarray
        Node ``(0, 0)``, metres.
    ny : int
        Nodes per grid column.
    xi : float
        Grid spacing ξ, metres.
    goal : (2,) ndarray
        Requested goal, metres.

    Returns
    -------
    int
        The goal node's index ``i ny + j``.
    """
    cand = np.flatnonzero(has_edge)
    cx = origin[0] + (cand // ny) * xi
    cy = origin[1] + (cand % ny) * xi
    return int(cand[np.argmin((cx - goal[0]) ** 2 + (cy - goal[1]) ** 2)])


def _check_bounds(bounds: ArrayLike) -> NDArray[np.float64]:
    b = np.asarray(bounds, dtype=float).reshape(-1)
    if b.shape != (4,) or not np.all(np.isfinite(b)) or b[2] <= b[0] or b[3] <= b[1]:
        raise ValueError(f"bounds: expected finite (xmin, ymin, xmax, ymax) with xmin<xmax, ymin<ymax, got {bounds!r}")
    return b


def cache_key(
    obstacles: BaseGeometry | Iterable[BaseGeometry] | None,
    bounds: ArrayLike,
    goal: ArrayLike,
    xi: float,
) -> str:
    """Content hash identifying a navigation function, for an on-disk cache.

    The key is the SHA-256 of a format version, the bounds, the goal, ξ and the
    normalised WKB of every obstacle polygon, sorted, so it does not depend on the order
    of the obstacles, on ring orientation or on the starting vertex of a ring.

    Parameters
    ----------
    obstacles : Polygon, MultiPolygon, sequence of them, or None
        Obstacles, metres.
    bounds : (4,) array_like
        ``(xmin, ymin, xmax, ymax)``, metres.
    goal : (2,) array_like
        Requested goal, metres.
    xi : float
        Grid spacing ξ, metres.

    Returns
    -------
    str
        64 hexadecimal digits.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> cache_key([box(0, 0, 1, 1)], (0, 0, 5, 5), (4, 4), 0.5) == cache_key(
    ...     box(0, 0, 1, 1), (0.0, 0.0, 5.0, 5.0), [4.0, 4.0], 0.5)
    True
    """
    b = _check_bounds(bounds)
    g = np.asarray(goal, dtype=float).reshape(-1)
    if g.shape != (2,):
        raise ValueError(f"goal: expected (x, y), got {goal!r}")
    x = float(xi)
    if not np.isfinite(x) or x <= 0.0:
        raise ValueError(f"xi: must be a positive finite spacing, got {xi!r}")
    blobs = sorted(
        shapely.to_wkb(shapely.normalize(p), output_dimension=2, byte_order=1, include_srid=False)
        for p in obstacle_parts(obstacles)
    )
    h = hashlib.sha256()
    h.update(_FORMAT_VERSION.encode())
    h.update(np.asarray(np.concatenate([b, g, [x]]), dtype="<f8").tobytes())
    for blob in blobs:
        h.update(len(blob).to_bytes(8, "little"))
        h.update(blob)
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class NavigationFunction:
    """Interpolated grid navigation function NF (thesis §4.2.3).

    Construction (``NavigationFunction.build``):

    1. Grid nodes ``x0 + i ξ``, ``y0 + j ξ`` cover the bounds.
    2. A grid *cell* is free when its closed square does not intersect (or touch) any
       obstacle. The edge set ``E`` consists of the sides of free cells; every such edge
       is obstacle free, so this is the thesis rule "remove all edges that intersect
       obstacles" with one further restriction: an edge that is obstacle free but borders
       no free cell is also removed, because no interpolation cell would contain it and
       nodes reachable only through it would become local minima of the interpolant.
       Corridors narrower than about 2ξ may therefore close; choose ξ accordingly.
    3. The goal is snapped to the nearest node of ``E``; ``NF(goal) = 0``.
    4. ``NF(x) = ξ + min_{(x,y) ∈ E} NF(y)`` is solved exactly by Dijkstra from the goal
       on unit edge weights (``scipy.sparse.csgraph.dijkstra``), so grid values are exact
       multiples of ξ. An eikonal / fast-marching solver would instead approximate the
       Euclidean geodesic distance, which is a different function that does not satisfy
       this recursion.
    5. Inside a free, reachable cell NF is the bilinear interpolant of its four corners.
       Everywhere else (obstacles, cells touching obstacles, unreachable cells, outside
       the grid) NF is ``inf``.

    No local minima except the goal: the grid graph is bipartite, so the values of two
    grid neighbours joined by an edge differ by exactly ξ. A free cell therefore has
    corner values ``(m, m+ξ, m+2ξ, m+ξ)`` in cyclic order, where the interpolant is
    planar with non-zero gradient, or ``(m, m+ξ, m, m+ξ)``, where it is
    ``m + ξ(s + t - 2st)`` with only a saddle. On a cell side it is linear with slope
    ±1, and every node with ``NF > 0`` has a neighbour one ξ lower along an edge of a free
    cell (step 2). Hence every point of finite NF other than the goal has points of lower
    NF arbitrarily close by. Local maxima (ridge points of saddle cells, as between the
    two 9s of thesis figure 4.3) form a set of measure zero. Bilinear interpolation is a convex
    combination, so ``NF(x) >= ||x - goal||`` still holds between nodes (Prop. 4.3.3).

    Parameters
    ----------
    origin : (2,) ndarray
        Coordinates of node ``(0, 0)``, metres.
    xi : float
        Grid spacing ξ, metres.
    values : (nx, ny) ndarray
        NF at the nodes, metres; ``inf`` where unreachable.
    cell_ok : (nx-1, ny-1) ndarray of bool
        Cells where the bilinear interpolant is used.
    goal : (2,) ndarray
        The snapped goal node, metres.
    requested_goal : (2,) ndarray
        The goal as given to ``build``, metres.

    Examples
    --------
    >>> nav = NavigationFunction.build([], (0.0, 0.0, 4.0, 4.0), (0.0, 0.0), 1.0)
    >>> nav([[3.0, 2.0], [0.5, 0.5], [9.0, 9.0]]).tolist()
    [5.0, 1.0, inf]
    """

    origin: NDArray[np.float64]
    xi: float
    values: NDArray[np.float64]
    cell_ok: NDArray[np.bool_]
    goal: NDArray[np.float64]
    requested_goal: NDArray[np.float64]
    _cell_vals: NDArray[np.float64] = field(init=False, repr=False)
    _cache: dict = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        values = np.asarray(self.values, dtype=float)
        cell_ok = np.asarray(self.cell_ok, dtype=bool)
        if values.ndim != 2 or min(values.shape) < 2:
            raise ValueError(f"values: expected an (nx, ny) array with nx, ny >= 2, got {values.shape}")
        if cell_ok.shape != (values.shape[0] - 1, values.shape[1] - 1):
            raise ValueError(f"cell_ok: expected shape {(values.shape[0] - 1, values.shape[1] - 1)}, got {cell_ok.shape}")
        if not np.isfinite(self.xi) or self.xi <= 0:
            raise ValueError(f"xi: must be positive, got {self.xi!r}")
        for name in ("origin", "goal", "requested_goal"):
            arr = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if arr.shape != (2,):
                raise ValueError(f"{name}: expected (x, y), got {getattr(self, name)!r}")
            object.__setattr__(self, name, arr)
        ok = cell_ok & np.isfinite(values[:-1, :-1]) & np.isfinite(values[1:, :-1])
        ok &= np.isfinite(values[:-1, 1:]) & np.isfinite(values[1:, 1:])
        object.__setattr__(self, "values", values)
        object.__setattr__(self, "cell_ok", ok)
        object.__setattr__(self, "xi", float(self.xi))
        # Per-cell corner values (v00, v10, v01, v11); inf for cells that are not usable.
        cv = np.stack(
            [values[:-1, :-1], values[1:, :-1], values[:-1, 1:], values[1:, 1:]], axis=-1
        )
        cv = np.where(ok[..., None], cv, np.inf)
        object.__setattr__(self, "_cell_vals", cv.reshape(-1, 4))

    def __repr__(self) -> str:
        nx, ny = self.shape
        return (f"NavigationFunction(shape=({nx}, {ny}), xi={self.xi}, origin={self.origin.tolist()}, "
                f"goal={self.goal.tolist()})")

    # ------------------------------------------------------------------ build
    @classmethod
    def build(
        cls,
        obstacles: BaseGeometry | Iterable[BaseGeometry] | None,
        bounds: ArrayLike,
        goal: ArrayLike,
        xi: float,
    ) -> NavigationFunction:
        """Compute NF on a grid of spacing ξ over the bounds.

        Parameters
        ----------
        obstacles : Polygon, MultiPolygon, sequence of them, or None
            Obstacles, metres.
        bounds : (4,) array_like
            ``(xmin, ymin, xmax, ymax)``, metres; node ``(0, 0)`` is at ``(xmin, ymin)``.
        goal : (2,) array_like
            Goal, metres; snapped to the nearest node of a free cell.
        xi : float
            Grid spacing ξ, metres.

        Returns
        -------
        NavigationFunction
        """
        b = _check_bounds(bounds)
        g = np.asarray(goal, dtype=float).reshape(-1)
        if g.shape != (2,) or not np.all(np.isfinite(g)):
            raise ValueError(f"goal: expected finite (x, y), got {goal!r}")
        xi = float(xi)
        if not np.isfinite(xi) or xi <= 0.0:
            raise ValueError(f"xi: must be a positive finite spacing, got {xi!r}")
        nx = int(np.floor((b[2] - b[0]) / xi + 1e-9)) + 1
        ny = int(np.floor((b[3] - b[1]) / xi + 1e-9)) + 1
        if nx < 2 or ny < 2:
            raise ValueError(f"xi: {xi} is too coarse for bounds {tuple(b)}")
        if nx * ny > 20_000_000:
            raise ValueError(f"xi: {xi} gives {nx * ny} grid nodes, more than 2e7")
        origin = b[:2].copy()

        # Free cells: closed square disjoint from every obstacle.
        free = np.ones((nx - 1, ny - 1), dtype=bool)
        parts = obstacle_parts(obstacles)
        if parts:
            ii, jj = np.meshgrid(np.arange(nx - 1), np.arange(ny - 1), indexing="ij")
            free.reshape(-1)[cells_hit(parts, origin, xi, ii.ravel(), jj.ravel())] = False

        # Edges: sides of free cells (horizontal between (i,j)-(i+1,j), vertical (i,j)-(i,j+1)).
        hor = np.zeros((nx - 1, ny), dtype=bool)
        hor[:, :-1] |= free
        hor[:, 1:] |= free
        ver = np.zeros((nx, ny - 1), dtype=bool)
        ver[:-1, :] |= free
        ver[1:, :] |= free
        node = np.arange(nx * ny).reshape(nx, ny)
        hi, hj = np.nonzero(hor)
        vi, vj = np.nonzero(ver)
        src = np.concatenate([node[hi, hj], node[vi, vj]])
        dst = np.concatenate([node[hi + 1, hj], node[vi, vj + 1]])
        if src.size == 0:
            raise ValueError("obstacles: no free grid cell; the workspace is blocked at this xi")
        has_edge = np.zeros(nx * ny, dtype=bool)
        has_edge[src] = True
        has_edge[dst] = True

        gnode = snap_goal(has_edge, origin, ny, xi, g)

        graph = coo_matrix(
            (np.ones(src.size), (src, dst)), shape=(nx * ny, nx * ny)
        ).tocsr()
        hops = dijkstra(graph, directed=False, indices=gnode)
        values = (hops * xi).reshape(nx, ny)
        goal_xy = origin + xi * np.array([gnode // ny, gnode % ny], dtype=float)
        return cls(origin=origin, xi=xi, values=values, cell_ok=free, goal=goal_xy, requested_goal=g)

    # ------------------------------------------------------------- properties
    @property
    def shape(self) -> tuple[int, int]:
        """Number of grid nodes ``(nx, ny)``."""
        return self.values.shape  # type: ignore[return-value]

    @property
    def bounds(self) -> Bounds:
        """Extent of the node grid ``(xmin, ymin, xmax, ymax)``, metres."""
        hit = self._cache.get("bounds")
        if hit is None:
            nx, ny = self.shape
            hit = (
                float(self.origin[0]),
                float(self.origin[1]),
                float(self.origin[0] + (nx - 1) * self.xi),
                float(self.origin[1] + (ny - 1) * self.xi),
            )
            self._cache["bounds"] = hit
        return hit

    def grid(self) -> tuple[float, float, float, int, int, NDArray[np.float64]]:
        """The function as the compiled kernels take it (:mod:`commflock.agents.flocking.kernels`).

        Returns
        -------
        ox, oy : float
            Grid origin, metres.
        xi : float
            Node spacing, metres.
        nx, ny : int
            Node counts.
        cells : (C, 4) ndarray
            Corner values ``(v00, v10, v01, v11)`` of each cell (row ``i (ny - 1) + j``),
            metres; inf where the cell is unusable.
        """
        nx, ny = self.values.shape
        ox, oy = self._origin_xy()
        return ox, oy, self.xi, int(nx), int(ny), self._cell_vals

    def node_xy(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Node coordinates as two (nx, ny) arrays ``X, Y``, metres."""
        nx, ny = self.shape
        xs = self.origin[0] + self.xi * np.arange(nx)
        ys = self.origin[1] + self.xi * np.arange(ny)
        return np.meshgrid(xs, ys, indexing="ij")

    def blocked_region(self) -> BaseGeometry:
        """Part of the grid rectangle where NF is ``inf`` (prepared, cached).

        The union of the unusable cells (touching obstacles or unreachable), built from
        row runs of cells. Outside the grid rectangle (:attr:`bounds`) NF is also
        ``inf``; that part is not included.

        Returns
        -------
        shapely geometry
            Possibly empty (Multi)Polygon, metres.
        """
        hit = self._cache.get("blocked")
        if hit is not None:
            return hit
        bad = ~self.cell_ok.T  # rows: y index j, columns: x index i
        padded = np.zeros((bad.shape[0], bad.shape[1] + 2), dtype=np.int8)
        padded[:, 1:-1] = bad
        step = np.diff(padded, axis=1)
        rs, cs = np.nonzero(step == 1)
        re, ce = np.nonzero(step == -1)  # same row order as the starts
        if rs.size == 0:
            geom: BaseGeometry = shapely.Polygon()
        else:
            x0 = self.origin[0] + cs * self.xi
            x1 = self.origin[0] + ce * self.xi
            y0 = self.origin[1] + rs * self.xi
            geom = shapely.union_all(shapely.box(x0, y0, x1, y0 + self.xi))
        shapely.prepare(geom)
        self._cache["blocked"] = geom
        return geom

    def derived(self, key: Hashable, make: Callable[[], _T]) -> _T:
        """A value derived from this function, made by ``make()`` on first use and kept with it."""
        hit = self._cache.get(key)
        if hit is None:
            hit = self._cache[key] = make()
        return hit

    def usable_within(self, x0: float, y0: float, x1: float, y1: float) -> bool:
        """Whether NF is finite and bilinear on all of the box ``[x0, x1] × [y0, y1]`` (metres).

        A cheap sufficient test that the box misses :meth:`blocked_region` and lies in
        :attr:`bounds`: True when every grid cell within one cell of the box is usable.
        False does not mean the box meets an unusable cell.
        """
        gx0, gy0, gx1, gy1 = self.bounds
        if not (x0 >= gx0 and y0 >= gy0 and x1 <= gx1 and y1 <= gy1):
            return False
        ox, oy = self._origin_xy()
        ni, nj = self.cell_ok.shape
        i0 = max(int((x0 - ox) / self.xi) - 1, 0)
        j0 = max(int((y0 - oy) / self.xi) - 1, 0)
        i1 = min(int((x1 - ox) / self.xi) + 2, ni)
        j1 = min(int((y1 - oy) / self.xi) + 2, nj)
        return bool(self.cell_ok[i0:i1, j0:j1].all())

    # ------------------------------------------------------------- evaluate
    def __call__(self, points: ArrayLike) -> NDArray[np.float64]:
        """Evaluate NF at points.

        Parameters
        ----------
        points : (M, 2) or (2,) array_like
            Query points, metres.

        Returns
        -------
        (M,) ndarray or float
            NF, metres; ``inf`` outside the free, reachable cells. A point on the common
            side of a usable and an unusable cell gets the usable cell's value.
        """
        p = np.asarray(points, dtype=float)
        if p.ndim == 1:
            if p.shape != (2,):
                raise ValueError(f"points: expected (2,) or (M, 2), got shape {p.shape}")
            return self.value(float(p[0]), float(p[1]))
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"points: expected (2,) or (M, 2), got shape {p.shape}")
        return kernels.nf_points(np.ascontiguousarray(p), *self.grid())

    def value(self, x: float, y: float) -> float:
        """NF at one point ``(x, y)``, metres (scalar fast path of ``__call__``).

        A point on the common side of cells takes the least value of the usable ones;
        computed by the compiled :func:`commflock.agents.flocking.kernels.nf_value`.
        """
        return kernels.nf_value(float(x), float(y), *self.grid())

    def numpy_values(self, p: NDArray[np.float64]) -> NDArray[np.float64]:
        """``__call__`` on (M, 2) points in numpy: the reference the compiled
        :func:`commflock.agents.flocking.kernels.nf_points` is tested against."""
        nx, ny = self.values.shape
        # Both coordinates at once, (M, 2): u = uv[:, 0], v = uv[:, 1] (few array calls,
        # which dominate for the few hundred points of a centroid quadrature).
        uv = (p - self.origin) / self.xi
        # Coordinates within 1e-9 cells of a grid line are put on it, so that round-off
        # does not move a point on a cell side into the unusable neighbour.
        r = np.rint(uv)
        uv = np.where(np.abs(uv - r) < _SNAP, r, uv)
        top, last_cell = self._grid_top()
        inside = (uv >= 0.0) & (uv <= top)
        inside = inside[:, 0] & inside[:, 1]
        all_in = bool(inside.all())
        if not all_in:
            uv[~inside] = 0.0
        ij = np.minimum(uv.astype(np.intp), last_cell)
        st = uv - ij
        i, j = ij[:, 0], ij[:, 1]
        s, t = st[:, 0], st[:, 1]
        out = self._bilinear(i, j, s, t)
        if not all_in:
            out[~inside] = np.inf
        bad = np.isinf(out)
        if not bad.any():
            return out
        # Points on a cell side: try the neighbouring cell when this one is unusable.
        redo = bad & ((s == 0.0) | (t == 0.0))
        if not all_in:
            redo &= inside
        if np.any(redo):
            k = np.flatnonzero(redo)
            for di, dj in ((1, 0), (0, 1), (1, 1)):
                ok_i = (s[k] == 0.0) & (i[k] >= 1) if di else np.ones(k.size, dtype=bool)
                ok_j = (t[k] == 0.0) & (j[k] >= 1) if dj else np.ones(k.size, dtype=bool)
                sel = k[ok_i & ok_j]
                if sel.size == 0:
                    continue
                alt = self._bilinear(
                    i[sel] - di, j[sel] - dj,
                    np.where(di, 1.0, s[sel]), np.where(dj, 1.0, t[sel]),
                )
                out[sel] = np.minimum(out[sel], alt)
        return out

    def _origin_xy(self) -> tuple[float, float]:
        """The origin as two Python floats (cached; scalar arithmetic on them is faster)."""
        hit = self._cache.get("origin")
        if hit is None:
            hit = (float(self.origin[0]), float(self.origin[1]))
            self._cache["origin"] = hit
        return hit

    def _grid_top(self) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
        """``(nx - 1, ny - 1)`` and ``(nx - 2, ny - 2)``: last node and last cell (cached)."""
        hit = self._cache.get("top")
        if hit is None:
            top = np.array(self.values.shape, dtype=np.intp) - 1
            hit = (top, top - 1)
            self._cache["top"] = hit
        return hit

    def _bilinear(self, i, j, s, t) -> NDArray[np.float64]:
        c = self._cell_vals.take(i * (self.values.shape[1] - 1) + j, axis=0)
        c0 = c[:, 0]
        # Convex-combination form: exact at the corners. Unusable cells hold inf in all
        # four corners, giving inf or nan; both are mapped to inf.
        unusable = np.isinf(c0)
        if not unusable.any():
            return _blend(c0, c[:, 1], c[:, 2], c[:, 3], s, t)
        with np.errstate(invalid="ignore"):
            val = _blend(c0, c[:, 1], c[:, 2], c[:, 3], s, t)
        val[unusable] = np.inf
        return val

    # ---------------------------------------------------------- persistence
    def cache_arrays(self) -> dict[str, NDArray]:
        """The ready-made arrays :meth:`from_cache_arrays` takes back (no copies).

        Returns
        -------
        dict
            ``values`` (nx, ny) float64, metres; ``cell_ok`` (nx-1, ny-1) bool, the final
            usable mask (after the finiteness checks); ``cell_vals`` ((nx-1)(ny-1), 4)
            float64, the corner table of :meth:`grid`, metres.
        """
        return {"values": self.values, "cell_ok": self.cell_ok, "cell_vals": self._cell_vals}

    @classmethod
    def from_cache_arrays(
        cls,
        values: NDArray[np.float64],
        cell_ok: NDArray[np.bool_],
        cell_vals: NDArray[np.float64],
        *,
        origin: ArrayLike,
        xi: float,
        goal: ArrayLike,
        requested_goal: ArrayLike,
    ) -> NavigationFunction:
        """Wrap the arrays of :meth:`cache_arrays` without recomputing them.

        The constructor would rebuild the usable mask and the corner table (several
        milliseconds and a private copy on a large grid); here the arrays are used as
        given, so memory-mapped ones stay shared. Shapes and dtypes are checked, contents
        are trusted: they must come from :meth:`cache_arrays` of a built function.

        Parameters
        ----------
        values : (nx, ny) ndarray of float64
            NF at the nodes, metres.
        cell_ok : (nx-1, ny-1) ndarray of bool
            The final usable mask.
        cell_vals : ((nx-1)(ny-1), 4) ndarray of float64
            Corner values of each cell, metres; inf where unusable.
        origin, goal, requested_goal : (2,) array_like
            Node ``(0, 0)``, the snapped goal and the goal as requested, metres.
        xi : float
            Grid spacing ξ, metres.

        Returns
        -------
        NavigationFunction

        Raises
        ------
        ValueError
            When a shape, a dtype or ξ does not fit (a truncated or mismatched entry).
        """
        v = _plain_c(values, np.float64, "values")
        if v.ndim != 2 or min(v.shape) < 2:
            raise ValueError(f"values: expected an (nx, ny) array with nx, ny >= 2, got {v.shape}")
        cells = (v.shape[0] - 1, v.shape[1] - 1)
        ok = _plain_c(cell_ok, np.bool_, "cell_ok")
        if ok.shape != cells:
            raise ValueError(f"cell_ok: expected shape {cells}, got {ok.shape}")
        cv = _plain_c(cell_vals, np.float64, "cell_vals")
        if cv.shape != (cells[0] * cells[1], 4):
            raise ValueError(f"cell_vals: expected shape {(cells[0] * cells[1], 4)}, got {cv.shape}")
        x = float(xi)
        if not np.isfinite(x) or x <= 0:
            raise ValueError(f"xi: must be positive, got {xi!r}")
        state = {"origin": origin, "goal": goal, "requested_goal": requested_goal}
        for name, raw in state.items():
            arr = np.array(raw, dtype=float).reshape(-1)
            if arr.shape != (2,):
                raise ValueError(f"{name}: expected (x, y), got {raw!r}")
            state[name] = arr
        state.update(xi=x, values=v, cell_ok=ok, _cell_vals=cv, _cache={})
        # Bypass __init__ (and so __post_init__); every field is set here.
        nav = object.__new__(cls)
        for f in fields(cls):
            object.__setattr__(nav, f.name, state[f.name])
        return nav

    def to_arrays(self) -> dict[str, NDArray]:
        """The function as plain arrays (inverse of :meth:`from_arrays`)."""
        return {
            "format": np.array(_FORMAT_VERSION),
            "origin": self.origin.copy(),
            "xi": np.array(self.xi),
            "values": self.values.copy(),
            "cell_ok": self.cell_ok.copy(),
            "goal": self.goal.copy(),
            "requested_goal": self.requested_goal.copy(),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, NDArray]) -> NavigationFunction:
        """Rebuild from the output of :meth:`to_arrays` (or an opened ``.npz``)."""
        fmt = str(np.asarray(arrays["format"])) if "format" in arrays else _FORMAT_VERSION
        if fmt != _FORMAT_VERSION:
            raise ValueError(f"arrays: unsupported format {fmt!r}, expected {_FORMAT_VERSION!r}")
        return cls(
            origin=np.asarray(arrays["origin"], dtype=float),
            xi=float(np.asarray(arrays["xi"])),
            values=np.asarray(arrays["values"], dtype=float),
            cell_ok=np.asarray(arrays["cell_ok"], dtype=bool),
            goal=np.asarray(arrays["goal"], dtype=float),
            requested_goal=np.asarray(arrays["requested_goal"], dtype=float),
        )

    def save(self, path: str | Path) -> None:
        """Write the function to an uncompressed ``.npz`` file at ``path``."""
        with open(path, "wb") as fh:
            np.savez(fh, **self.to_arrays())

    @classmethod
    def load(cls, path: str | Path) -> NavigationFunction:
        """Read a function written by :meth:`save`."""
        with np.load(path, allow_pickle=False) as data:
            return cls.from_arrays({k: data[k] for k in data.files})


def _plain_c(arr: ArrayLike, dtype: type, name: str) -> NDArray:
    """``arr`` as a plain, C-contiguous ndarray of exactly ``dtype``, without a copy
    when it already is one (a ``np.memmap`` becomes a plain view of the same pages:
    numba then sees the same array type as for a built function)."""
    a = np.asarray(arr)
    if a.dtype != dtype:
        raise ValueError(f"{name}: expected dtype {np.dtype(dtype)}, got {a.dtype}")
    return a if a.flags.c_contiguous else np.ascontiguousarray(a)


def _blend(c00, c10, c01, c11, s, t):
    """Bilinear interpolation of corner values at cell coordinates ``(s, t)``."""
    s1 = 1 - s
    return (c00 * s1 + c10 * s) * (1 - t) + (c01 * s1 + c11 * s) * t


def local_minima_mask(
    nav: NavigationFunction,
    points: ArrayLike,
    *,
    probe_radius: float,
    n_directions: int = 16,
    goal_radius: float | None = None,
) -> NDArray[np.bool_]:
    """Gradient-free test for local minima of NF at sample points.

    A point is flagged when its NF is finite, it lies farther than ``goal_radius`` from
    the goal, and none of ``n_directions`` probes on the circle of radius
    ``probe_radius`` around it has a strictly lower NF.

    Parameters
    ----------
    nav : NavigationFunction
        The function to check.
    points : (M, 2) array_like
        Sample points, metres.
    probe_radius : float
        Probe circle radius, metres; small compared with ξ to resolve one cell.
    n_directions : int
        Number of probe directions, evenly spaced, starting along +x (includes the four
        axis directions when divisible by 4).
    goal_radius : float, optional
        Points this close to the goal are not flagged; default ``2 * probe_radius``.

    Returns
    -------
    (M,) ndarray of bool
        True where the point looks like a local minimum.
    """
    if not probe_radius > 0:
        raise ValueError(f"probe_radius: must be positive, got {probe_radius!r}")
    if n_directions < 3:
        raise ValueError(f"n_directions: need at least 3, got {n_directions!r}")
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    rad = 2.0 * probe_radius if goal_radius is None else float(goal_radius)
    f0 = nav(p)
    ang = 2.0 * np.pi * np.arange(n_directions) / n_directions
    probes = p[:, None, :] + probe_radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)[None]
    fp = nav(probes.reshape(-1, 2)).reshape(p.shape[0], n_directions)
    lower = np.any(fp < f0[:, None], axis=1)
    far = np.hypot(p[:, 0] - nav.goal[0], p[:, 1] - nav.goal[1]) > rad
    return np.isfinite(f0) & far & ~lower
