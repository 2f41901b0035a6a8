"""The safe region W of one agent among its neighbours and the obstacles (thesis (4.3))."""

from __future__ import annotations

import math
from collections.abc import Iterable
from functools import lru_cache

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from commflock.agents.flocking.step.params import FlockingParams, SafeRegion
from commflock.agents.flocking.step.polygons import _box_halfplanes, _disc_cells, _edge_halfplanes, _part_near
from commflock.agents.flocking.yielding import yield_shares
from commflock.agents.geometry.visibility import ObstacleMap, as_obstacle_map, visible_part
from commflock.agents.geometry.voronoi import bisector_halfplanes, clip_convex, mirror_if_outside, regular_polygon
from commflock.agents.lazy import lazy_module

__all__ = ["safe_region"]

kernels = lazy_module("commflock.agents.flocking.kernels")  # numba loads on the first compiled step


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
    keep_in: ArrayLike | None = None,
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
    keep_in : (K, 2) array_like, optional
        A convex polygon (counter-clockwise, metres) that both W and W_δ are cut to,
        e.g. the region a line-of-sight pair shares
        (:func:`commflock.agents.geometry.pair_sight.shared_sight_region`); cutting only
        shrinks the region, so the safety of Prop. 4.3.1 holds.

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
    if keep_in is not None:
        keep = np.asarray(keep_in, dtype=float).reshape(-1, 2)
        if keep.shape[0] < 3:  # an empty polygon cuts everything away
            region_xy = shrunk_xy = np.empty((0, 2))
        else:
            normals, offsets = _edge_halfplanes(keep)
            region_xy, shrunk_xy = clip_convex(region_xy, normals, offsets), clip_convex(shrunk_xy, normals, offsets)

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
