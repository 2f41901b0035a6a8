"""Walls crossed by straight paths across the map: the obstruction count of the multi-wall model.

Shared by the radio's robot-to-robot links (:mod:`commflock.radio.robot_links`) and the relays'
planning (:mod:`commflock.agents.tunnel.placement`), so that both count a path's walls alike.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

__all__ = ["walls_crossed"]


def walls_crossed(a: ArrayLike, b: ArrayLike, polygons: Sequence[Sequence[tuple[float, float]]]) -> NDArray[np.int64]:
    """n_w: the polygons' boundary crossings of the segments a[i]–b[i] [m], row by row (symmetric in a and b).

    A path through one solid polygon crosses two walls; a path along a wall counts its two ends.

    >>> walls_crossed([[0.0, 0.5]], [[3.0, 0.5]], [((1.0, 0.0), (2.0, 0.0), (2.0, 1.0), (1.0, 1.0))]).tolist()
    [2]
    """
    pa = np.asarray(a, dtype=float).reshape(-1, 2)
    pb = np.asarray(b, dtype=float).reshape(-1, 2)
    if not polygons or len(pa) == 0:
        return np.zeros(len(pa), dtype=np.int64)
    # each segment from its lexicographically smaller end, so that a–b and b–a are the same geometry
    swap = (pb[:, 0] < pa[:, 0]) | ((pb[:, 0] == pa[:, 0]) & (pb[:, 1] < pa[:, 1]))
    lo, hi = np.where(swap[:, None], pb, pa), np.where(swap[:, None], pa, pb)
    paths = shapely.linestrings(np.stack([lo, hi], axis=1))
    rings = shapely.boundary(shapely.polygons([list(w) for w in polygons]))
    crossings = shapely.intersection(paths[:, None], rings[None, :])
    return shapely.get_num_coordinates(crossings).sum(axis=1).astype(np.int64)
