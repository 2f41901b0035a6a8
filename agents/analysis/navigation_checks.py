"""Checks of the navigation function's one property that matters (thesis §4.2.3, Fig. 4.3).

NF must have a single local minimum, at the goal: from every other free point some
nearby point is lower. On the grid this is a node property (each free node but the goal
has an edge neighbour one ξ lower, along the side of a usable cell); between nodes it is
checked by probing sample points inside every usable cell.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from commflock.agents.geometry.navigation import NavigationFunction, local_minima_mask

__all__ = ["DescentCheck", "check_descent", "nodes_without_descent"]


def nodes_without_descent(nav: NavigationFunction) -> NDArray[np.intp]:
    """Grid nodes of finite NF, other than the goal, with no edge neighbour one ξ lower.

    An edge counts only when it borders a usable cell (where NF is interpolated), as the
    agents never see an edge that borders none.

    Parameters
    ----------
    nav : NavigationFunction

    Returns
    -------
    (K, 2) ndarray of int
        Node indices ``(i, j)`` (node ``i, j`` is at ``origin + (i, j) ξ``); empty when NF
        has no local minimum on the grid besides the goal.

    Examples
    --------
    >>> nav = NavigationFunction.build([], (0.0, 0.0, 4.0, 4.0), (1.0, 1.0), 1.0)
    >>> nodes_without_descent(nav).shape
    (0, 2)
    """
    v = nav.values
    ok = nav.cell_ok
    nx, ny = v.shape
    tol = 1e-9 * nav.xi
    # usable[e] for the horizontal edges (i, j)-(i+1, j): the cell below (i, j-1) or above (i, j)
    h_ok = np.zeros((nx - 1, ny), dtype=bool)
    h_ok[:, :-1] |= ok
    h_ok[:, 1:] |= ok
    # vertical edges (i, j)-(i, j+1): the cell left (i-1, j) or right (i, j)
    v_ok = np.zeros((nx, ny - 1), dtype=bool)
    v_ok[:-1, :] |= ok
    v_ok[1:, :] |= ok
    lower = np.zeros_like(v, dtype=bool)
    with np.errstate(invalid="ignore"):
        h_down_right = h_ok & (np.abs(v[1:, :] - (v[:-1, :] - nav.xi)) <= tol)  # from (i, j) to (i+1, j)
        h_down_left = h_ok & (np.abs(v[:-1, :] - (v[1:, :] - nav.xi)) <= tol)  # from (i+1, j) to (i, j)
        v_down_up = v_ok & (np.abs(v[:, 1:] - (v[:, :-1] - nav.xi)) <= tol)
        v_down_down = v_ok & (np.abs(v[:, :-1] - (v[:, 1:] - nav.xi)) <= tol)
    lower[:-1, :] |= h_down_right
    lower[1:, :] |= h_down_left
    lower[:, :-1] |= v_down_up
    lower[:, 1:] |= v_down_down
    free = np.isfinite(v) & (v > tol)
    return np.argwhere(free & ~lower)


@dataclass(frozen=True)
class DescentCheck:
    """What :func:`check_descent` found.

    Attributes
    ----------
    free_nodes : int
        Grid nodes of finite NF (the goal included).
    nodes_without_descent : int
        Of those, nodes other than the goal with no lower edge neighbour.
    samples : int
        Points probed inside the usable cells.
    sample_minima : int
        Of those, points with no lower point on a probe circle around them.
    """

    free_nodes: int
    nodes_without_descent: int
    samples: int
    sample_minima: int


def check_descent(nav: NavigationFunction, *, per_side: int = 3) -> DescentCheck:
    """Look for local minima of NF other than the goal, on the nodes and between them.

    Parameters
    ----------
    nav : NavigationFunction
    per_side : int
        Sample points per cell side: ``per_side²`` points inside every usable cell, away
        from its edges, each probed in 16 directions at ξ/20.

    Returns
    -------
    DescentCheck

    Examples
    --------
    >>> from shapely.geometry import box
    >>> nav = NavigationFunction.build([box(1.2, 1.2, 2.8, 2.8)], (0.0, 0.0, 4.0, 4.0), (3.5, 3.5), 0.25)
    >>> c = check_descent(nav)
    >>> c.nodes_without_descent, c.sample_minima
    (0, 0)
    """
    if per_side < 1:
        raise ValueError(f"per_side: must be at least 1, got {per_side!r}")
    cells = np.argwhere(nav.cell_ok)
    offsets = (np.arange(per_side) + 0.5) / per_side
    su, sv = np.meshgrid(offsets, offsets, indexing="ij")
    local = np.stack([su.ravel(), sv.ravel()], axis=1)
    pts = nav.origin + nav.xi * (cells[:, None, :] + local[None, :, :]).reshape(-1, 2)
    probe = nav.xi / 20.0
    minima = local_minima_mask(nav, pts, probe_radius=probe, goal_radius=2.0 * nav.xi) if len(pts) else np.zeros(0, bool)
    return DescentCheck(
        free_nodes=int(np.isfinite(nav.values).sum()),
        nodes_without_descent=int(nodes_without_descent(nav).shape[0]),
        samples=int(len(pts)),
        sample_minima=int(minima.sum()),
    )
