"""Who senses whom: each agent gets the bodies within its sensing radius r_max, nothing else."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["neighbors_within", "neighbor_lists"]


def neighbors_within(positions: np.ndarray, r_max: np.ndarray) -> list[np.ndarray]:
    """Indices of the bodies within ``r_max[i]`` of body ``i``, itself excluded.

    Parameters
    ----------
    positions : (N, 2) ndarray
        Body positions [m].
    r_max : (N,) ndarray
        Sensing radius of each body [m] (the thesis's R_max, §4.1).

    Returns
    -------
    list of (M_i,) int ndarrays, sorted ascending.

    Examples
    --------
    >>> [n.tolist() for n in neighbors_within(np.array([[0., 0.], [1., 0.], [5., 0.]]), np.array([2., 2., 2.]))]
    [[1], [0], []]
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 2)
    n = len(positions)
    if n == 0:
        return []
    return [np.array(near, dtype=int) for near in neighbor_lists(cKDTree(positions), r_max)]


def neighbor_lists(tree: cKDTree, r_max: np.ndarray) -> list[list[int]]:
    """:func:`neighbors_within` as plain lists, from a k-d tree of the positions the
    caller has built already (the world builds one per tick for sensing and gaps)."""
    found = tree.query_ball_point(tree.data, np.asarray(r_max, dtype=float), return_sorted=True).tolist()
    for i, near in enumerate(found):
        try:
            near.remove(i)  # a body is in its own ball (one C call, not a filtered copy)
        except ValueError:  # not in its own ball: a negative radius
            pass
    return found
