"""One flocking step: the constrained waypoint of (4.4)-(4.9), the retreat of a yielding agent and its decision."""

from __future__ import annotations

import functools
import math
from collections.abc import Iterable
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

from commflock.agents.flocking.step.centroid import _GAUSS, region_centroid
from commflock.agents.flocking.step.params import FlockingParams, FlockingStep, SafeRegion
from commflock.agents.flocking.step.polygons import _PolygonDiscSet, _PolygonSet
from commflock.agents.flocking.step.region import _box_array, _unit_disc, safe_region
from commflock.agents.flocking.step.search import _coarse_samples, _search, _within_step
from commflock.agents.flocking.yielding import should_yield
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.visibility import ObstacleMap, as_obstacle_map
from commflock.agents.lazy import lazy_module

__all__ = ["constrained_waypoint", "flocking_step", "open_field_step", "open_field_inputs", "retreat_step",
           "yield_decision"]

kernels = lazy_module("commflock.agents.flocking.kernels")  # numba loads on the first compiled step


def flocking_step(
    position: ArrayLike,
    neighbors: ArrayLike,
    nav: NavigationFunction,
    params: FlockingParams,
    *,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None = None,
    bounds: ArrayLike | None = None,
    yielding_neighbors: ArrayLike | None = None,
    keep_in: ArrayLike | None = None,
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
    keep_in : (K, 2) array_like, optional
        A convex polygon the safe region is cut to (:func:`safe_region`): with it the
        waypoint, or ``q`` when the agent stays, lies in it.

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
    if params.compiled and yielding_neighbors is None and keep_in is None:
        fast = open_field_step(q, neighbors, nav, params, b, obstacles)
        if fast is not None:
            return fast
    sr = safe_region(q, neighbors, params, bounds=b, obstacles=obstacles, yielding_neighbors=yielding_neighbors,
                     keep_in=keep_in)
    return constrained_waypoint(q, sr, region_centroid(sr, nav, params), nav, params)


def open_field_inputs(params: FlockingParams, nav: NavigationFunction) -> tuple:
    """What :func:`commflock.agents.flocking.kernels.open_step` takes besides the position, the
    neighbours and the box, for these parameters and this navigation function: the unit
    disc, the Gauss rule, ``cell_ok`` (C-contiguous), the grid's bounds, cells and node
    counts, and ``consts`` (kept with the function: one lookup a step).

    Kept by the parameters' identity (the entry holds them, so the id stays theirs): a
    step does not hash the parameter record's fields."""
    by_params = nav.derived("open_step", dict)
    hit = by_params.get(id(params))
    if hit is None or hit[0] is not params:
        if len(by_params) >= _INPUTS_KEPT:  # a sweep's many parameter records: keep the entries few
            by_params.clear()
        hit = by_params[id(params)] = (params, _open_field_inputs(params, nav))
    return hit[1]


#: parameter records whose kernel inputs one navigation function keeps (an agent has one)
_INPUTS_KEPT = 16


def _open_field_inputs(params: FlockingParams, nav: NavigationFunction) -> tuple:
    unit, cos_half = _unit_disc(int(params.disc_segments))
    ox, oy, xi, nx, ny, cells = nav.grid()
    consts = np.array([params.d, 0.5 * params.r_max, params.clearance, cos_half, params.panel, params.k_phi,
                       params.u_max * (1.0 - 1e-9), params.epsilon, 1.0 if params.yielding else 0.0,
                       params.search_step, ox, oy, xi], dtype=float)
    usable = np.ascontiguousarray(nav.cell_ok, dtype=np.bool_)
    return (unit, *_GAUSS, usable, np.array(nav.bounds, dtype=float), cells, nx, ny, consts)


#: FlockingStep.method by the kernel's METHOD_NONE, METHOD_CENTROID, METHOD_SEARCH (0, 1, 2;
#: not read from the kernels here, which would load numba on import)
_METHODS = ("none", "centroid", "search")


def _float_tuple(values: ArrayLike) -> tuple[float, ...]:
    return tuple(np.asarray(values, dtype=float).reshape(-1).tolist())


@functools.lru_cache(maxsize=16)
def _open_box(bounds: tuple) -> NDArray[np.float64] | None:
    """The world rectangle as the kernel's array (None when it is no rectangle), made once
    per rectangle: a run's agent steps in the same one every tick. The kernel only reads it."""
    box = _float_tuple(bounds)
    return _box_array(box) if len(box) == 4 and box[0] < box[2] and box[1] < box[3] else None


def open_field_step(q: NDArray[np.float64], neighbors: ArrayLike, nav: NavigationFunction, params: FlockingParams,
                    bounds: ArrayLike, obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None,
                    ) -> FlockingStep | None:
    """:func:`flocking_step` in one kernel call (:func:`commflock.agents.flocking.kernels.open_step`)
    when no obstacle is in view and nobody yields; None leaves the step to the general
    path (which also raises on bad input). The same results as that path, bit for bit."""
    box_xy = _open_box(bounds if type(bounds) is tuple else _float_tuple(bounds))
    if q.shape != (2,) or box_xy is None:
        return None
    omap = as_obstacle_map(obstacles)
    # an empty map is far from everything (the clearance is non-negative: FlockingParams)
    if not omap.empty and not omap.dilated(params.clearance).far_from(q, 0.5 * params.r_max):
        return None
    nbrs = np.ascontiguousarray(neighbors, dtype=float).reshape(-1, 2)
    status, region_xy, shrunk_xy, mirrored, cx, cy, stayed, wx, wy, nf_q, nf_w, method = kernels.open_step(
        np.ascontiguousarray(q), nbrs, box_xy, *open_field_inputs(params, nav))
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
