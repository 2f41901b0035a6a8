"""The fall-back search of the constrained waypoint: the feasible point of lowest NF among samples of the region."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.polygons import _PolygonDiscSet, _PolygonSet, _part_near
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.voronoi import regular_polygon

__all__: list[str] = []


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
