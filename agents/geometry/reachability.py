"""Which points a navigation function connects to its goal.

A navigation function (:class:`~commflock.agents.geometry.navigation.NavigationFunction`)
is finite exactly on the grid nodes joined to the goal node by edges of free cells; a
point whose cell has no such corner is walled off from the goal at that grid spacing.
A start beside an obstacle may sit in a cell that touches it, where NF itself is
infinite although the agent can still move off, so the test asks for one finite corner,
not a finite value at the point.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.geometry.navigation import NavigationFunction

__all__ = ["joined_to_goal", "goal_snap_m"]


def joined_to_goal(nav: NavigationFunction, points: ArrayLike) -> NDArray[np.bool_]:
    """Whether each point's grid cell has a corner of finite NF.

    Parameters
    ----------
    nav : NavigationFunction
        The navigation function towards the goal.
    points : (M, 2) array_like
        Points [m].

    Returns
    -------
    (M,) ndarray of bool
        False for a point walled off from the goal or outside the grid.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> wall = [box(1.0, -1.0, 1.5, 5.0)]  # from bottom to top: x > 1.5 is cut off
    >>> nav = NavigationFunction.build(wall, (0.0, 0.0, 4.0, 4.0), (0.5, 2.0), 0.5)
    >>> joined_to_goal(nav, [[0.2, 0.2], [3.0, 3.0], [9.0, 0.0]]).tolist()
    [True, False, False]
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    nx, ny = nav.shape
    x0, y0 = nav.origin
    gi = (p[:, 0] - x0) / nav.xi
    gj = (p[:, 1] - y0) / nav.xi
    inside = (gi >= 0) & (gi <= nx - 1) & (gj >= 0) & (gj <= ny - 1)
    i = np.clip(np.floor(np.where(inside, gi, 0.0)).astype(np.intp), 0, nx - 2)
    j = np.clip(np.floor(np.where(inside, gj, 0.0)).astype(np.intp), 0, ny - 2)
    v = nav.values
    corners = np.stack([v[i, j], v[i + 1, j], v[i, j + 1], v[i + 1, j + 1]], axis=-1)
    return inside & np.isfinite(corners).any(axis=-1)


def goal_snap_m(nav: NavigationFunction) -> float:
    """How far [m] the goal node lies from the goal asked for.

    The goal is snapped to the nearest node of a free cell: in open space within
    ξ/√2, but a goal in a pocket too narrow for a free cell lands outside the pocket.

    Examples
    --------
    >>> nav = NavigationFunction.build([], (0.0, 0.0, 4.0, 4.0), (1.2, 1.0), 0.5)
    >>> round(goal_snap_m(nav), 3)
    0.2
    """
    return float(np.hypot(*(nav.goal - nav.requested_goal)))
