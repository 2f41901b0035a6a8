"""The navigation function of a map with a few obstacles added, computed from the map's.

A flocking agent treats silent bodies as disc obstacles (:mod:`commflock.agents.flocking.behavior`),
so each new set of them needs the navigation function of the map plus those discs.
:meth:`AddedObstacles.build` gives exactly what ``NavigationFunction.build(map + added, ...)``
gives (values, usable cells and goal equal to the bit, inf included), for a fraction of its
time and memory:

- The free-cell mask is the map's with the cells whose square meets an added obstacle
  removed; only the cells in each added obstacle's bounding box are tested, with the
  predicate of the full build (:func:`~commflock.agents.geometry.navigation.cells_hit`).
  The map's mask itself is read off the map's function (see :meth:`AddedObstacles.map_free`).
- The goal is the map's snapped goal while that node keeps an edge: removing candidates
  cannot make another one nearer. Otherwise it is snapped again as the full build does.
- The grid values are breadth-first hop counts times ξ, computed in a compiled loop
  (:func:`commflock.agents.flocking.kernels.nf_grid`) without the sparse matrix of the
  full build's Dijkstra; hop counts are integers, so the products are the same doubles.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

from commflock.agents.geometry.navigation import NavigationFunction, cells_hit, obstacle_parts, snap_goal
from commflock.agents.lazy import lazy_module

kernels = lazy_module("commflock.agents.flocking.kernels")

__all__ = ["AddedObstacles"]


class AddedObstacles:
    """Navigation functions of one map plus added obstacles, built from the map's function.

    Parameters
    ----------
    nav : NavigationFunction
        ``NavigationFunction.build(obstacles, bounds, goal, xi)`` (or its cache entry).
    obstacles : Polygon, MultiPolygon, sequence of them, or None
        The map's obstacles that ``nav`` was built with, metres.
    bounds : (4,) array_like
        The bounds ``nav`` was built with, ``(xmin, ymin, xmax, ymax)``, metres.

    Raises
    ------
    ValueError
        When ``nav``'s grid is not the one ``bounds`` and its ξ give.

    Examples
    --------
    >>> from shapely.geometry import Point, box
    >>> walls, bounds = [box(2.0, 0.0, 3.0, 3.0)], (0.0, 0.0, 6.0, 6.0)
    >>> nav = NavigationFunction.build(walls, bounds, (5.0, 1.0), 0.5)
    >>> disc = Point(4.0, 4.5).buffer(0.6)
    >>> fast = AddedObstacles(nav, walls, bounds).build([disc])
    >>> full = NavigationFunction.build(walls + [disc], bounds, (5.0, 1.0), 0.5)
    >>> bool(np.array_equal(fast.values, full.values) and np.array_equal(fast.cell_ok, full.cell_ok))
    True
    """

    def __init__(self, nav: NavigationFunction, obstacles: BaseGeometry | Iterable[BaseGeometry] | None,
                 bounds: ArrayLike) -> None:
        b = np.asarray(bounds, dtype=float).reshape(-1)
        if b.shape != (4,):
            raise ValueError(f"bounds: expected (xmin, ymin, xmax, ymax), got {bounds!r}")
        nx = int(np.floor((b[2] - b[0]) / nav.xi + 1e-9)) + 1
        ny = int(np.floor((b[3] - b[1]) / nav.xi + 1e-9)) + 1
        if (nx, ny) != nav.shape or not np.array_equal(nav.origin, b[:2]):
            raise ValueError(f"nav: its grid {nav.shape} at {nav.origin.tolist()} is not that of bounds "
                             f"{tuple(b.tolist())} at xi {nav.xi}")
        self.nav = nav
        self.parts = obstacle_parts(obstacles)
        self._free: NDArray[np.bool_] | None = None

    def map_free(self) -> NDArray[np.bool_]:
        """The map's free-cell mask, ``(nx-1, ny-1)`` bool (computed on first use, then kept).

        A free cell's four sides are edges, so its corners are all reachable or all not:
        a usable cell is free, and a cell with a finite corner that is not usable is not.
        Only the rest (unusable, every corner inf: inside obstacles or walled off) is
        tested against the map's obstacles.
        """
        if self._free is None:
            nav = self.nav
            free = nav.cell_ok.copy()
            if self.parts:
                v = np.isinf(nav.values)
                dark = ~free & v[:-1, :-1] & v[1:, :-1] & v[:-1, 1:] & v[1:, 1:]
                ii, jj = np.nonzero(dark)
                if ii.size:
                    free[ii, jj] = ~cells_hit(self.parts, nav.origin, nav.xi, ii, jj)
            else:
                free[:] = True
            self._free = free
        return self._free

    def build(self, added: BaseGeometry | Iterable[BaseGeometry]) -> NavigationFunction:
        """The navigation function of the map plus ``added``.

        Parameters
        ----------
        added : Polygon, MultiPolygon or sequence of them
            Obstacles added to the map's, metres.

        Returns
        -------
        NavigationFunction
            Equal to ``NavigationFunction.build(map + added, bounds, goal, xi)``: values,
            usable cells, corner table and goal, to the bit.

        Raises
        ------
        ValueError
            When no grid cell is left free (as the full build).
        """
        nav = self.nav
        free = self.map_free().copy()
        parts = obstacle_parts(added)
        if parts:
            ii, jj = _cells_near(parts, nav.origin, nav.xi, free.shape)
            if ii.size:
                hit = cells_hit(parts, nav.origin, nav.xi, ii, jj)
                free[ii[hit], jj[hit]] = False
        if not free.any():
            raise ValueError("obstacles: no free grid cell; the workspace is blocked at this xi")
        nx, ny = nav.shape
        gnode = self._goal_node(free, nx, ny)
        values, ok, cells = kernels.nf_grid(free, gnode, nav.xi)
        goal = nav.origin + nav.xi * np.array([gnode // ny, gnode % ny], dtype=float)
        return NavigationFunction.from_cache_arrays(values, ok, cells, origin=nav.origin, xi=nav.xi, goal=goal,
                                                    requested_goal=nav.requested_goal)

    def _goal_node(self, free: NDArray[np.bool_], nx: int, ny: int) -> int:
        """The snapped goal of ``NavigationFunction.build`` for the free cells ``free``."""
        nav = self.nav
        gi, gj = (int(k) for k in np.rint((nav.goal - nav.origin) / nav.xi))
        if 0 <= gi < nx and 0 <= gj < ny and np.array_equal(
                nav.origin + nav.xi * np.array([gi, gj], dtype=float), nav.goal):
            # The map's goal is the first nearest of a superset of the candidates: while
            # it is a candidate (a corner of a free cell) it stays the first nearest.
            if free[max(gi - 1, 0):gi + 1, max(gj - 1, 0):gj + 1].any():
                return gi * ny + gj
        corner = np.zeros((nx, ny), dtype=bool)
        corner[:-1, :-1] |= free
        corner[1:, :-1] |= free
        corner[:-1, 1:] |= free
        corner[1:, 1:] |= free
        return snap_goal(corner.reshape(-1), nav.origin, ny, nav.xi, nav.requested_goal)


def _cells_near(parts: list[BaseGeometry], origin: NDArray[np.float64], xi: float,
                shape: tuple[int, int]) -> tuple[NDArray[np.intp], NDArray[np.intp]]:
    """The cells within one cell of each obstacle's bounding box (a superset of those it
    meets, with room for round-off), as index arrays, each cell at most once."""
    mx, my = shape
    pick = np.zeros(shape, dtype=bool)
    for part in parts:
        x0, y0, x1, y1 = part.bounds
        i0 = max(int(np.floor((x0 - origin[0]) / xi)) - 1, 0)
        j0 = max(int(np.floor((y0 - origin[1]) / xi)) - 1, 0)
        i1 = min(int(np.floor((x1 - origin[0]) / xi)) + 2, mx)
        j1 = min(int(np.floor((y1 - origin[1]) / xi)) + 2, my)
        if i0 < i1 and j0 < j1:
            pick[i0:i1, j0:j1] = True
    return np.nonzero(pick)
