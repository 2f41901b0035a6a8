"""The closed-form formation map of (4.12)-(4.13), with the vertex triples as printed and as corrected."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CORRECTED_TRIPLES", "PRINTED_TRIPLES", "closed_form_map", "thesis_vertex"]


# Vertex triples (k, i, j) of eq. (4.12), 1-based; a negative index is a mirror agent
# (the bar of the thesis): -i is M_d(i, k), agent i mirrored in agent k.
PRINTED_TRIPLES: tuple[tuple[tuple[int, int, int], ...], ...] = (
    ((1, 2, 5), (1, 4, 5), (1, 2, -4), (1, 4, -2), (1, -2, -5), (1, -5, -4)),
    ((2, 1, 5), (2, 5, 6), (2, 3, 6), (2, 1, -6), (2, 3, -5), (2, -5, -6)),
    ((3, 2, 6), (1, 6, 7), (3, 2, -7), (3, -2, 7), (3, -6, -7), (3, -2, -6)),
    ((4, 1, 5), (4, 5, 8), (4, 1, -8), (4, -1, -8), (4, -1, -5), (4, -5, -8)),
    ((5, 1, 2), (5, 2, 6), (5, 6, 9), (5, 8, 9), (5, 4, 8), (5, 1, 4)),
    ((6, 2, 3), (6, 3, 7), (6, 7, 10), (6, 9, 10), (6, 5, 9), (6, 2, 5)),
    ((7, 3, 6), (7, 6, 10), (7, 3, -10), (7, -3, 10), (7, -3, -6), (7, -6, -10)),
    ((8, 4, 5), (8, 5, 9), (8, 4, -9), (8, -4, 9), (8, -4, -5), (8, -5, -9)),
    ((9, 5, 8), (9, 5, 6), (9, 6, 10), (9, 5, 10), (9, -6, 8), (9, -5, -6)),
    ((10, 6, 9), (10, 6, 7), (10, 7, -9), (10, -7, 9), (10, -6, -9), (10, -6, -7)),
)

#: :data:`PRINTED_TRIPLES` with the three misprints corrected: agent 3's ``v(1, 6, 7)`` is
#: ``v(3, 6, 7)``, agent 4's ``v(4, 1̄, 8̄)`` is ``v(4, 1̄, 8)`` and agent 9's ``v(9, 5, 10)``
#: is ``v(9, 5̄, 10)`` (each agent's six vertices must be the corners between angularly
#: consecutive members of its mirrored hexagon).
CORRECTED_TRIPLES: tuple[tuple[tuple[int, int, int], ...], ...] = tuple(
    tuple(
        {(1, 6, 7): (3, 6, 7), (4, -1, -8): (4, -1, 8), (9, 5, 10): (9, -5, 10)}.get(t, t)
        for t in row
    )
    for row in PRINTED_TRIPLES
)


def thesis_vertex(qk: NDArray, qi: NDArray, qj: NDArray) -> NDArray:
    """The shared vertex ``v(k, i, j)`` of eq. (4.13), written as printed.

    Works on real or complex arrays of shape ``(..., 2)`` (complex for complex-step
    differentiation).
    """
    xk, yk = qk[..., 0], qk[..., 1]
    xi, yi = qi[..., 0], qi[..., 1]
    xj, yj = qj[..., 0], qj[..., 1]
    si = xi**2 + yi**2 - (xk**2 + yk**2)
    sj = xj**2 + yj**2 - (xk**2 + yk**2)
    den = (xi - xk) * (yj - yk) - (yi - yk) * (xj - xk)
    vx = 0.5 * ((yj - yk) * si + (yk - yi) * sj) / den
    vy = 0.5 * ((xk - xj) * si + (xi - xk) * sj) / den
    return np.stack([vx, vy], axis=-1)


def _mirror_analytic(qi: NDArray, qk: NDArray, d: float) -> NDArray:
    """``M_d(i, k)`` of eq. (4.2) with an analytic norm (valid for complex steps)."""
    diff = qk - qi
    return qk + d * diff / np.sqrt(diff[0] ** 2 + diff[1] ** 2)


def closed_form_map(
    x: ArrayLike,
    d: float = 1.0,
    triples: Sequence[Sequence[tuple[int, int, int]]] = CORRECTED_TRIPLES,
) -> NDArray:
    """The closed-loop map (4.12): each agent to the mean of its six listed vertices.

    Parameters
    ----------
    x : (20,) array_like
        Stacked state ``[x_1, y_1, ..., x_10, y_10]``, metres; may be complex.
    d : float
        Mirror distance, metres.
    triples : sequence
        Vertex triples per agent (:data:`CORRECTED_TRIPLES` or :data:`PRINTED_TRIPLES`).

    Returns
    -------
    (20,) ndarray
        ``f(x)``, metres.

    Raises
    ------
    ValueError
        If ``x`` does not have ``2 * len(triples)`` entries.
    """
    xa = np.asarray(x)
    if xa.size != 2 * len(triples):
        raise ValueError(f"x must have {2 * len(triples)} entries, got {xa.size}")
    q = xa.reshape(-1, 2)
    out = []
    for row in triples:
        acc = 0
        for k, i, j in row:
            qk = q[k - 1]
            qi = q[abs(i) - 1] if i > 0 else _mirror_analytic(q[-i - 1], qk, d)
            qj = q[abs(j) - 1] if j > 0 else _mirror_analytic(q[-j - 1], qk, d)
            acc = acc + thesis_vertex(qk, qi, qj)
        out.append(acc / len(row))
    return np.concatenate(out)
