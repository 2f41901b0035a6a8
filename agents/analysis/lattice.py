"""How hexagonal a group of agents is: hexatic order, six-neighbour share, and their best.

Neighbours are the agents within a cut-off of ``(1 + sqrt(3)) / 2 · d``, midway between
the first (``d``) and second (``sqrt(3) d``) shells of a hexagonal lattice of spacing
``d``. The bond-orientational (hexatic) order of agent ``j`` with neighbours ``k`` is

    psi6_j = (1 / n_j) sum_k exp(6 i theta_jk),

``theta_jk`` the bond's direction: ``|psi6_j| = 1`` on a perfect lattice, about 0 on a
square grid or a disordered group. A compact group of ``N`` agents cannot give every agent
six neighbours; :func:`best_six_neighbour_count` is the most a set of ``N`` lattice points
can have (Harborth's bound on the edges of ``N`` triangular-lattice points), and
:func:`compact_hexagonal_patch` builds a patch that attains it.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

__all__ = [
    "NEIGHBOUR_CUTOFF",
    "best_six_neighbour_count",
    "compact_hexagonal_patch",
    "hexatic_order",
    "lattice_neighbour_counts",
    "six_neighbour_share",
]

#: neighbour cut-off as a multiple of d: midway between the lattice's first two shells
NEIGHBOUR_CUTOFF = (1.0 + math.sqrt(3.0)) / 2.0


def _neighbours(points: NDArray[np.float64], d: float) -> list[list[int]]:
    tree = cKDTree(points)
    return [[k for k in tree.query_ball_point(p, NEIGHBOUR_CUTOFF * d) if k != j] for j, p in enumerate(points)]


def lattice_neighbour_counts(points: ArrayLike, d: float) -> NDArray[np.int64]:
    """Neighbours of each agent within ``NEIGHBOUR_CUTOFF · d``.

    Parameters
    ----------
    points : (N, 2) array_like
        Agent positions, metres.
    d : float
        Preferred inter-agent distance, metres.
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    return np.array([len(nb) for nb in _neighbours(p, d)], dtype=np.int64)


def hexatic_order(points: ArrayLike, d: float) -> float:
    """Mean ``|psi6|`` over the agents with at least two neighbours (module docstring).

    Parameters
    ----------
    points : (N, 2) array_like
        Agent positions, metres.
    d : float
        Preferred inter-agent distance, metres (fixes the neighbour cut-off).

    Returns
    -------
    float
        In [0, 1]; ``nan`` when no agent has two neighbours.

    Examples
    --------
    >>> round(hexatic_order(compact_hexagonal_patch(19, 1.0), 1.0), 12)
    1.0
    """
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    values = []
    for j, nb in enumerate(_neighbours(p, d)):
        if len(nb) < 2:
            continue
        bonds = p[nb] - p[j]
        theta = np.arctan2(bonds[:, 1], bonds[:, 0])
        values.append(abs(np.mean(np.exp(6j * theta))))
    return float(np.mean(values)) if values else float("nan")


def six_neighbour_share(points: ArrayLike, d: float) -> float:
    """Share of agents with exactly six neighbours within ``NEIGHBOUR_CUTOFF · d``."""
    counts = lattice_neighbour_counts(points, d)
    return float(np.mean(counts == 6)) if counts.size else float("nan")


def best_six_neighbour_count(n: int) -> int:
    """The most agents with six neighbours among ``n`` points of a hexagonal lattice.

    A set of ``n`` triangular-lattice points has at most ``floor(3n - sqrt(12n - 3))``
    unit bonds (Harborth 1974), and a compact patch (a triangulated disc with ``b``
    boundary points) has ``3n - 3 - b`` bonds, so at least ``ceil(sqrt(12n - 3)) - 3``
    points lie on its boundary; the others have six neighbours.

    >>> [best_six_neighbour_count(n) for n in (1, 3, 7, 12, 19, 20)]
    [0, 0, 1, 3, 7, 7]
    """
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n!r}")
    if n < 3:
        return 0
    return max(0, n - math.ceil(math.sqrt(12 * n - 3) - 1e-12) + 3)


_AXIAL_STEPS = ((1, 0), (0, 1), (-1, 1), (-1, 0), (0, -1), (1, -1))


def compact_hexagonal_patch(n: int, d: float) -> NDArray[np.float64]:
    """``n`` hexagonal-lattice points (spacing ``d``) grown to the most six-neighboured patch.

    From one site, the patch grows one lattice point at a time, always the free point
    with the most neighbours already in the patch (ties: nearest the first site, then
    by angle). Its six-neighbour count equals :func:`best_six_neighbour_count` (checked
    for n <= 100 in the tests).

    Parameters
    ----------
    n : int
        Number of points.
    d : float
        Lattice spacing, metres.

    Returns
    -------
    (n, 2) ndarray
        Positions, metres, in the order they were added.
    """
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n!r}")

    def xy(site: tuple[int, int]) -> tuple[float, float]:
        return site[0] + 0.5 * site[1], site[1] * math.sqrt(3.0) / 2.0

    def rank(site: tuple[int, int]) -> tuple[int, float, float]:
        bonds = sum((site[0] + a, site[1] + b) in taken for a, b in _AXIAL_STEPS)
        x, y = xy(site)
        return -bonds, round(math.hypot(x, y), 9), round(math.atan2(y, x) % (2.0 * math.pi), 9)

    taken = {(0, 0)}
    order = [(0, 0)]
    frontier = {(a, b) for a, b in _AXIAL_STEPS}
    while len(order) < n:
        site = min(frontier, key=rank)
        frontier.discard(site)
        taken.add(site)
        order.append(site)
        frontier |= {(site[0] + a, site[1] + b) for a, b in _AXIAL_STEPS} - taken
    return d * np.array([xy(s) for s in order])
