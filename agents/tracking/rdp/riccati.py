"""The discounted Riccati step (3.8)-(3.9), batched over many matrices and modes, and the value of a minimum of quadratic forms."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["riccati_step", "riccati_gain", "propagate", "value"]


Mode = tuple[NDArray[np.float64], NDArray[np.float64]]


def _as_square(name: str, a: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    m = np.asarray(a, dtype=float)
    if m.ndim != 2 or m.shape[0] != m.shape[1] or (n is not None and m.shape[0] != n):
        want = f"({n}, {n})" if n is not None else "square"
        raise ValueError(f"{name} must be {want}, got shape {m.shape}")
    return m


def _check_discount(discount: float) -> float:
    if not 0.0 < discount <= 1.0:
        raise ValueError(f"discount must be in (0, 1], got {discount}")
    return float(discount)


def _check_mode(phi: ArrayLike, gamma: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    phi_a = _as_square("Phi", phi)
    gamma_a = np.asarray(gamma, dtype=float)
    if gamma_a.ndim == 1:
        gamma_a = gamma_a[:, None]
    if gamma_a.ndim != 2 or gamma_a.shape[0] != phi_a.shape[0]:
        raise ValueError(f"Gamma must be ({phi_a.shape[0]}, m), got shape {gamma_a.shape}")
    return phi_a, gamma_a


def _as_r(r: ArrayLike, m: int) -> NDArray[np.float64]:
    r_a = np.atleast_2d(np.asarray(r, dtype=float))
    if r_a.shape == (1, 1) and m != 1:
        r_a = r_a[0, 0] * np.eye(m)
    if r_a.shape != (m, m):
        raise ValueError(f"R must be ({m}, {m}) or a scalar, got shape {r_a.shape}")
    if np.any(np.linalg.eigvalsh(0.5 * (r_a + r_a.T)) <= 0.0):
        raise ValueError("R must be positive definite")
    return r_a


def _batched(
    p: NDArray[np.float64],
    phi: NDArray[np.float64],
    gamma: NDArray[np.float64],
    q: NDArray[np.float64],
    r: NDArray[np.float64],
    discount: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Riccati step and gain for a stack ``p`` of shape (K, n, n); returns (P', L)."""
    lp = discount * p
    pg = lp @ gamma  # (K, n, m)
    pphi = lp @ phi  # (K, n, n)
    s = r + gamma.T @ pg  # (K, m, m)
    gt_p_phi = gamma.T @ pphi  # (K, m, n)
    if s.shape[-1] == 1:
        gain = gt_p_phi / s
    else:
        gain = np.linalg.solve(s, gt_p_phi)
    p_new = q + phi.T @ pphi - np.swapaxes(gt_p_phi, -1, -2) @ gain
    p_new = 0.5 * (p_new + np.swapaxes(p_new, -1, -2))
    return p_new, gain


def riccati_step(
    P: ArrayLike,
    Phi: ArrayLike,
    Gamma: ArrayLike,
    Q: ArrayLike,
    R: ArrayLike,
    discount: float = 1.0,
) -> NDArray[np.float64]:
    """One backward step of the discounted Riccati recursion, eq. (3.8).

    ``P' = Q + lambda Phi^T P Phi - lambda^2 Phi^T P Gamma (R + lambda Gamma^T P Gamma)^{-1}
    Gamma^T P Phi``: the cost matrix at time ``n`` when ``x^T P x`` is the cost-to-go at
    ``n + 1`` and the stage cost ``x^T Q x + u^T R u`` is followed by a discount ``lambda``.

    Parameters
    ----------
    P : (n, n) array_like
        Cost-to-go matrix at ``n + 1`` (symmetric, positive semidefinite).
    Phi : (n, n) array_like
        Discrete state matrix of the mode.
    Gamma : (n, m) array_like
        Discrete input matrix of the mode (may be zero: the step is then a Lyapunov step).
    Q : (n, n) array_like
        State weight, symmetric positive semidefinite.
    R : (m, m) array_like or float
        Input weight, positive definite.
    discount : float, optional
        Decay factor ``lambda`` in (0, 1]; 1 gives the printed (3.8).

    Returns
    -------
    (n, n) ndarray
        ``P'``, symmetrised.
    """
    phi, gamma = _check_mode(Phi, Gamma)
    n, m = gamma.shape
    p = _as_square("P", P, n)
    q = _as_square("Q", Q, n)
    r = _as_r(R, m)
    p_new, _ = _batched(p[None], phi, gamma, q, r, _check_discount(discount))
    return p_new[0]


def riccati_gain(
    P: ArrayLike,
    Phi: ArrayLike,
    Gamma: ArrayLike,
    R: ArrayLike,
    discount: float = 1.0,
) -> NDArray[np.float64]:
    """Optimal feedback gain of one step, eq. (3.9): ``u = -L x``.

    ``L = lambda (R + lambda Gamma^T P Gamma)^{-1} Gamma^T P Phi`` with ``P`` the cost-to-go
    matrix at ``n + 1``.

    Parameters
    ----------
    P : (n, n) array_like
        Cost-to-go matrix at ``n + 1``.
    Phi : (n, n) array_like
        Discrete state matrix.
    Gamma : (n, m) array_like
        Discrete input matrix.
    R : (m, m) array_like or float
        Input weight, positive definite.
    discount : float, optional
        Decay factor ``lambda`` in (0, 1].

    Returns
    -------
    (m, n) ndarray
        The gain ``L``.
    """
    phi, gamma = _check_mode(Phi, Gamma)
    n, m = gamma.shape
    p = _as_square("P", P, n)
    r = _as_r(R, m)
    _, gain = _batched(p[None], phi, gamma, np.zeros((n, n)), r, _check_discount(discount))
    return gain[0]


def propagate(
    matrices: ArrayLike,
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    discount: float,
    scale: float = 1.0,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Propagate a stack of cost matrices one step backwards through every mode.

    Parameters
    ----------
    matrices : (K, n, n) array_like
        Cost-to-go matrices.
    modes : sequence of (Phi, Gamma)
        The discrete modes.
    Q : (n, n) array_like
        State weight.
    R : (m, m) array_like or float
        Input weight.
    discount : float
        Decay factor ``lambda``.
    scale : float, optional
        Factor ``alpha`` on the stage cost (``alpha l``), as in the sets of Algorithm 1.

    Returns
    -------
    P : (len(modes), K, n, n) ndarray
        ``P[s, j]`` is matrix ``j`` propagated through mode ``s``.
    L : (len(modes), K, m, n) ndarray
        The corresponding gains (3.9).
    """
    p = np.asarray(matrices, dtype=float)
    if p.ndim != 3 or p.shape[1] != p.shape[2]:
        raise ValueError(f"matrices must be (K, n, n), got shape {p.shape}")
    if not scale > 0.0:
        raise ValueError(f"scale must be positive, got {scale}")
    n = p.shape[1]
    q = _as_square("Q", Q, n)
    lam = _check_discount(discount)
    out_p, out_l = [], []
    for phi, gamma in modes:
        phi_a, gamma_a = _check_mode(phi, gamma)
        r = _as_r(R, gamma_a.shape[1])
        pn, ln = _batched(p, phi_a, gamma_a, scale * q, scale * r, lam)
        out_p.append(pn)
        out_l.append(ln)
    return np.stack(out_p), np.stack(out_l)


def value(matrices: ArrayLike, states: ArrayLike) -> NDArray[np.float64]:
    """``V(x) = min_j x^T P_j x`` at many states.

    Parameters
    ----------
    matrices : (K, n, n) array_like
        The quadratic forms.
    states : (M, n) array_like
        The states.

    Returns
    -------
    (M,) ndarray
    """
    p = np.asarray(matrices, dtype=float)
    x = np.asarray(states, dtype=float)
    if p.ndim != 3 or x.ndim != 2 or x.shape[1] != p.shape[1]:
        raise ValueError(f"matrices (K, n, n) and states (M, n) do not match: {p.shape}, {x.shape}")
    return (p.reshape(p.shape[0], -1) @ _outer(x).T).min(axis=0)


def _outer(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise ``vec(x x^T)``: (M, n) -> (M, n*n)."""
    return (x[:, :, None] * x[:, None, :]).reshape(x.shape[0], -1)


def _criterion_ratios(
    current: NDArray[np.float64],
    low: NDArray[np.float64],
    up: NDArray[np.float64],
    w: NDArray[np.float64],
) -> tuple[float, float]:
    """``max lower/V`` and ``max V/upper`` over the states with outer products ``w`` (n*n, M)."""
    n2 = current.shape[1] * current.shape[2]
    v = (current.reshape(-1, n2) @ w).min(axis=0)
    lo = (low.reshape(-1, n2) @ w).min(axis=0)
    hi = (up.reshape(-1, n2) @ w).min(axis=0)
    pos = (v > 0.0) & (hi > 0.0)
    if not pos.any():
        return 0.0, 0.0
    return float(np.max(lo[pos] / v[pos])), float(np.max(v[pos] / hi[pos]))


def _prop(
    kept: NDArray[np.float64],
    modes: Sequence[Mode],
    q: NDArray[np.float64],
    r: NDArray[np.float64],
    lam: float,
    alpha: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Propagate through every mode with stage cost ``alpha l``: ((S, K, n, n), (S, K, m, n))."""
    out_p, out_l = [], []
    for phi, gamma in modes:
        pn, ln = _batched(kept, phi, gamma, alpha * q, alpha * r, lam)
        out_p.append(pn)
        out_l.append(ln)
    return np.stack(out_p), np.stack(out_l)
