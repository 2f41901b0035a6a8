"""Offline checks of relaxed dynamic programming: the exact value by enumeration, and how far (3.10) holds."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.tracking.rdp.riccati import (
    Mode,
    _as_r,
    _check_discount,
    _check_mode,
    _criterion_ratios,
    _outer,
    _prop,
    propagate,
)

__all__ = ["brute_force_value", "criterion_ratios", "effective_alphas"]


def brute_force_value(
    modes: Sequence[Mode], Q: ArrayLike, R: ArrayLike, discount: float, horizon: int
) -> NDArray[np.float64]:
    """All ``len(modes)**horizon`` cost matrices of exact value iteration (no relaxation).

    ``V_k(x) = min_j x^T P_j x`` over the returned stack is the exact ``k``-step optimal
    cost of (3.7) from ``V_0 = 0``. Meant for testing: the stack grows exponentially.

    Parameters
    ----------
    modes : sequence of (Phi, Gamma)
        The discrete modes.
    Q, R : array_like
        Weights of (3.6).
    discount : float
        Decay factor ``lambda``.
    horizon : int
        ``k``, in ``[0, 16]``.

    Returns
    -------
    (len(modes)**horizon, n, n) ndarray
    """
    if not 0 <= horizon <= 16:
        raise ValueError(f"horizon must be in [0, 16], got {horizon}")
    q = np.asarray(Q, dtype=float)
    n = q.shape[0]
    p = np.zeros((1, n, n))
    for _ in range(horizon):
        p_new, _ = propagate(p, modes, q, R, discount)
        p = p_new.reshape(-1, n, n)
    return p


def criterion_ratios(
    matrices: ArrayLike,
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    *,
    alpha_low: float,
    alpha_high: float,
    discount: float,
    states: ArrayLike,
) -> tuple[float, float]:
    """How far ``V(x) = min_j x^T P_j x`` is from satisfying the stopping criterion (3.10).

    Parameters
    ----------
    matrices : (K, n, n) array_like
        The matrices of ``V``.
    modes : sequence of (Phi, Gamma)
        The discrete modes.
    Q, R : array_like
        Weights of (3.6).
    alpha_low, alpha_high : float
        Relaxation bounds.
    discount : float
        Decay factor ``lambda``.
    states : (M, n) array_like
        Where to check.

    Returns
    -------
    lower : float
        ``max_x min {lambda V(f) + alpha_low l} / V(x)``.
    upper : float
        ``max_x V(x) / min {lambda V(f) + alpha_high l}``.
        (3.10) holds at the states iff both are ``<= 1``.
    """
    p = np.asarray(matrices, dtype=float)
    checked = [_check_mode(phi, gamma) for phi, gamma in modes]
    low, _ = _prop(p, checked, np.asarray(Q, dtype=float), _as_r(R, checked[0][1].shape[1]),
                   _check_discount(discount), alpha_low)
    up, _ = _prop(p, checked, np.asarray(Q, dtype=float), _as_r(R, checked[0][1].shape[1]),
                  _check_discount(discount), alpha_high)
    return _criterion_ratios(p, low, up, _outer(np.asarray(states, dtype=float)).T)


def effective_alphas(
    matrices: ArrayLike,
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    *,
    discount: float,
    states: ArrayLike,
    alpha_max: float = 1e3,
) -> tuple[float, float]:
    """The tightest bounds with which ``V`` satisfies (3.10) at ``states``.

    Both sides of (3.10) grow with ``alpha``, so bisection finds the largest
    ``alpha_low <= 1`` and the smallest ``alpha_high >= 1`` for which the inequalities hold
    at every state; then ``alpha_low V* <= V <= alpha_high V*`` there (Lincoln and Rantzer).

    Returns
    -------
    alpha_low : float
        0 if the lower inequality fails even for ``alpha_low -> 0``.
    alpha_high : float
        ``inf`` if the upper inequality fails even for ``alpha_high = alpha_max``.
    """
    p = np.asarray(matrices, dtype=float)
    checked = [_check_mode(phi, gamma) for phi, gamma in modes]
    q = np.asarray(Q, dtype=float)
    r = _as_r(R, checked[0][1].shape[1])
    lam = _check_discount(discount)
    w = _outer(np.asarray(states, dtype=float)).T
    v = (p.reshape(p.shape[0], -1) @ w).min(axis=0)
    pos = v > 0.0

    def side(alpha: float) -> NDArray[np.float64]:
        m, _ = _prop(p, checked, q, r, lam, alpha)
        return (m.reshape(-1, p.shape[1] ** 2) @ w).min(axis=0)[pos]

    def lower_ok(alpha: float) -> bool:
        return bool(np.all(side(alpha) <= v[pos] * (1.0 + 1e-12)))

    def upper_ok(alpha: float) -> bool:
        return bool(np.all(v[pos] <= side(alpha) * (1.0 + 1e-12)))

    if lower_ok(1.0):
        a_low = 1.0
    elif not lower_ok(1e-9):
        a_low = 0.0
    else:
        lo, hi = 1e-9, 1.0
        for _ in range(40):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if lower_ok(mid) else (lo, mid)
        a_low = lo
    if upper_ok(1.0):
        a_high = 1.0
    elif not upper_ok(alpha_max):
        a_high = float("inf")
    else:
        lo, hi = 1.0, alpha_max
        for _ in range(40):
            mid = np.sqrt(lo * hi)
            lo, hi = (lo, mid) if upper_ok(mid) else (mid, hi)
        a_high = hi
    return float(a_low), float(a_high)
