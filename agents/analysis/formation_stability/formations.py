"""Formations of the thesis's analysis: x*, rows, hexagonal patches, Fig. 4.11's, an agent's six neighbours."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray

__all__ = ["fig_4_11_formations", "hexagonal_patch", "rows_formation", "six_neighbours", "thesis_x_star"]


SQRT3 = float(np.sqrt(3.0))


def thesis_x_star(d: float = 1.0) -> NDArray[np.float64]:
    """The 10-agent formation ``x*`` of Theorem 4.4.2 (Fig. 4.11b), agents 1..10 as rows.

    ``x* = ½ (1, √3, 3, √3, 5, √3, 0, 0, 2, 0, 4, 0, 6, 0, 1, -√3, 3, -√3, 5, -√3)``, in
    units of ``d`` (the proof uses ``d = 1``).
    """
    flat = 0.5 * np.array(
        [1, SQRT3, 3, SQRT3, 5, SQRT3, 0, 0, 2, 0, 4, 0, 6, 0, 1, -SQRT3, 3, -SQRT3, 5, -SQRT3]
    )
    return d * flat.reshape(10, 2)


def rows_formation(counts: Sequence[int], d: float = 1.0) -> NDArray[np.float64]:
    """A hexagonal-lattice formation given by the number of agents in each row.

    Rows are ``d·√3/2`` apart, top row first, each centred on ``x = 0`` (so rows whose
    counts differ by one interlock). ``(3, 4, 3)`` is ``x*`` up to translation, ``(5, 6,
    7, 6, 5)`` the 29 agents of Fig. 4.14.

    Raises
    ------
    ValueError
        If a count is below 1 or ``d`` is not positive.
    """
    if not d > 0:
        raise ValueError(f"d must be > 0, got {d}")
    if any(c < 1 for c in counts):
        raise ValueError(f"counts must be >= 1, got {list(counts)}")
    rows = []
    for r, c in enumerate(counts):
        xs = (np.arange(c) - (c - 1) / 2.0) * d
        rows.append(np.column_stack([xs, np.full(c, -r * d * SQRT3 / 2.0)]))
    return np.vstack(rows)


def hexagonal_patch(rings: int, d: float = 1.0) -> NDArray[np.float64]:
    """A hexagon of the lattice: the centre agent (row 0) and ``rings`` rings around it.

    ``1 + 3 rings (rings + 1)`` agents (7, 19, 37, ...); agent 0 is the centre at the
    origin. For ``rings >= 1`` it is a hexagonal lattice formation (Definition 5).

    Raises
    ------
    ValueError
        If ``rings`` is negative or ``d`` not positive.
    """
    if rings < 0:
        raise ValueError(f"rings must be >= 0, got {rings}")
    if not d > 0:
        raise ValueError(f"d must be > 0, got {d}")
    a = np.array([1.0, 0.0])
    b = np.array([0.5, SQRT3 / 2.0])
    pts = []
    for i in range(-rings, rings + 1):
        for j in range(-rings, rings + 1):
            if max(abs(i), abs(j), abs(i + j)) <= rings:
                pts.append(i * a + j * b)
    pts_arr = np.array(pts) * d
    order = np.lexsort((np.arctan2(pts_arr[:, 1], pts_arr[:, 0]), np.round(np.hypot(*pts_arr.T), 9)))
    return pts_arr[order]


def fig_4_11_formations(d: float = 1.0) -> dict[str, NDArray[np.float64]]:
    """Our reconstruction of the three formations of Fig. 4.11 (the picture is not in the text).

    ``"a"``: the hexagon of seven agents, rows ``(2, 3, 2)``; ``"b"``: ``x*`` of Theorem 4.4.2
    (rows ``(3, 4, 3)``); ``"c"``: rows ``(1, 2, 3, 2)`` — formation ``a`` with one agent on
    top, which has only two neighbours, the reason the caption gives for ``c`` failing
    Definition 5 (every other agent of ``c`` has 3, 4 or 6 neighbours at ``d``).
    """
    return {
        "a": rows_formation((2, 3, 2), d),
        "b": thesis_x_star(d),
        "c": rows_formation((1, 2, 3, 2), d),
    }


def six_neighbours(d: float = 1.0) -> NDArray[np.float64]:
    """The six neighbours ``q_1..q_6`` of the perturbed centre agent of Fig. 4.12.

    ``q1 = -q4 = (1, 0)``, ``q2 = -q5 = ½(1, √3)``, ``q3 = -q6 = ½(-1, √3)``, times ``d``.
    """
    q = np.array([[1.0, 0.0], [0.5, SQRT3 / 2.0], [-0.5, SQRT3 / 2.0]])
    return d * np.vstack([q, -q])
