"""The route a navigation function leads along: steepest descent from a start, and its length.

A scenario's "route" (how far its robots must travel, e.g. fig4.16's labyrinth from start
to exit) is measured on the map's own navigation function NF (thesis §4.2.3), not drawn
by hand: from the start the path repeatedly steps a fixed distance to the point of least
NF on a circle around it, until it reaches the goal. NF is the grid's Manhattan distance,
so the value at the start overestimates any straight stretch that is not axis-aligned; the
descent's Euclidean length does not (it runs diagonally across planar cells).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.geometry.navigation import NavigationFunction

__all__ = ["descent_path", "route_length"]

#: directions sampled on each step's circle (2.5° apart)
_DIRECTIONS = 144


def descent_path(nav: NavigationFunction, start: ArrayLike, *, step_m: float | None = None,
                 max_steps: int = 100_000) -> NDArray[np.float64]:
    """The steepest-descent path of NF from ``start`` to its goal.

    Parameters
    ----------
    nav : NavigationFunction
        The map's navigation function; its goal ends the path.
    start : (2,) array_like
        Start point, metres; NF must be finite there.
    step_m : float, optional
        Distance of each step, metres; default half the grid spacing ξ.
    max_steps : int
        Give up after this many steps.

    Returns
    -------
    (K, 2) ndarray
        The path's points, metres: ``start`` first, ``nav.goal`` last.

    Raises
    ------
    ValueError
        When NF is infinite at ``start`` (inside an obstacle, or walled off from the goal),
        or when the descent stalls or does not reach the goal within ``max_steps``.

    Examples
    --------
    >>> nav = NavigationFunction.build([], (0.0, 0.0, 10.0, 10.0), (10.0, 10.0), 1.0)
    >>> round(route_length(nav, (0.0, 0.0)), 1)  # the diagonal, sqrt(200)
    14.1
    """
    h = 0.5 * nav.xi if step_m is None else float(step_m)
    if not h > 0.0:
        raise ValueError(f"step_m: must be positive, got {step_m!r}")
    p = np.asarray(start, dtype=float).reshape(2)
    value = float(nav(p))
    if not math.isfinite(value):
        raise ValueError(f"start {tuple(p.tolist())}: NF is infinite there (an obstacle, or no way to the goal)")
    angles = np.linspace(0.0, 2.0 * math.pi, _DIRECTIONS, endpoint=False)
    ring = h * np.column_stack([np.cos(angles), np.sin(angles)])
    goal = nav.goal
    points = [p]
    for _ in range(max_steps):
        if math.hypot(*(goal - p)) <= h:
            points.append(goal.copy())
            return np.array(points)
        candidates = p + ring
        values = nav(candidates)
        best = int(np.argmin(values))
        # a descent that cannot lower NF by a tenth of the step has met a ridge it cannot leave
        if not values[best] < value - 0.1 * h:
            raise ValueError(f"NF descent stalled at {tuple(np.round(p, 3).tolist())} (NF {value:.2f} m)")
        p, value = candidates[best], float(values[best])
        points.append(p)
    raise ValueError(f"NF descent from {tuple(points[0].tolist())} did not reach the goal in {max_steps} steps")


def route_length(nav: NavigationFunction, start: ArrayLike, *, step_m: float | None = None) -> float:
    """Length of :func:`descent_path` from ``start`` to NF's goal, metres.

    Raises
    ------
    ValueError
        As :func:`descent_path`.
    """
    path = descent_path(nav, start, step_m=step_m)
    return float(np.sum(np.hypot(*np.diff(path, axis=0).T)))
