"""Relaxed dynamic programming for switched linear systems (thesis §3.3.3, Algorithm 1).

The value function of the discounted switched LQ problem (3.6) is approximated by a
minimum of quadratic forms, ``V_k(x) = min_{P in Pi_k} x^T P x``, one matrix per candidate
switching sequence. Value iteration (3.7) propagates every kept matrix one step backwards
through every mode with the Riccati recursion (3.8); relaxed dynamic programming (Lincoln
and Rantzer, 2006) keeps a propagated candidate only when it is needed to represent the
value function within the relative bounds ``alpha_low <= 1 <= alpha_high`` of (3.10).

Where the discount enters
-------------------------
The thesis prints (3.7)–(3.9) without the decay factor ``lambda`` of (3.6). Here the
iteration is ``V_{k+1}(x) = min_{u, sigma} l(x, u) + lambda V_k(f(x, u, sigma))``, which for
``V_k = x^T P x`` gives

    P' = Q + lambda Phi^T P Phi
         - lambda^2 Phi^T P Gamma (R + lambda Gamma^T P Gamma)^{-1} Gamma^T P Phi,
    u  = -L x,  L = lambda (R + lambda Gamma^T P Gamma)^{-1} Gamma^T P Phi,

i.e. (3.8)–(3.9) applied to ``lambda P``. The stopping criterion (3.10) is checked with the
same discount, ``min {lambda V_k(f) + alpha_low l} <= V_k <= min {lambda V_k(f) + alpha_high l}``.

The stopping criterion (3.10), and what holds instead
-----------------------------------------------------
Algorithm 1 guarantees, every iteration, ``min {lambda V_{k-1}(f) + alpha_low l} <= V_k <=
min {lambda V_{k-1}(f) + alpha_high l}`` (recorded as ``RDPResult.bracket_ratio``); from
``V_0 = 0`` it follows by induction that ``alpha_low V*_k <= V_k <= alpha_high V*_k``, with
``V*_k`` the exact ``k``-step cost, and with the discount ``V*_k`` is within about
``lambda^k`` (3e-5 at ``k = 100``) of ``V*``. The stopping criterion (3.10), the same with
``V_k`` on the outer sides too, would extend the bound to every later ``k``; it holds once
``V_k`` has settled (``V_k = V_{k-1}`` gives it from the bracket). For the tracking problem
it does not settle: which candidates survive the trace-ordered discarding changes from one
iteration to the next (``N_k`` wanders between about 240 and 350), and ``V_k`` may lie
anywhere between the two propagations of ``V_{k-1}``, a factor ``alpha_high / alpha_low =
4`` apart. Measured over iterations 91-100 at 4000 random directions: ``V_k`` still moves by
9-29 % between iterations at some direction (``RDPResult.value_change``) and the lower
inequality of (3.10) misses by 8-15 %, the upper by 1-5 %; on the physical slice (``x_5 =
1``, ``z >= 0``, a box around the limit cycle) the upper inequality holds and the lower
misses by 3.5-7 %. Not the cause: the SDP tolerance (1e-2 instead of 1e-6 misses by as
much), the singular ``Q`` (``Q = diag(1, 0.01, 1, 5, 0.01)`` misses by as much), the
directions checked (the slice misses too). (The discount must stand in (3.10) where it
stands in the iteration; the printed form without it only makes the lower side harder,
``V(f) > lambda V(f)``.) Since the stage cost is about a tenth of ``V`` (``lambda =
0.9``), a miss of 7 % in the ratio means the lower inequality would need ``alpha_low``
near 0 (:func:`effective_alphas`): (3.10) as a certificate is out of reach for this
iterate; the per-iteration bracket is what the synthesised controller rests on.

The test of step 8 and the constant state
-----------------------------------------
A candidate ``P_upper_i`` is discarded when a convex combination of the kept matrices lies
below it, ``sum_j mu_j P_j <= P_upper_i`` with ``mu_j >= 0, sum_j mu_j = 1``: an LMI in
``mu`` (the S-procedure of the thesis) that implies ``min_j x^T P_j x <= x^T P_upper_i x``
for all ``x``. The LMI is posed over all of ``R^n``. For the tracking model, whose last
state is the constant ``x_5 = 1``, that is no extra restriction: inequalities between
quadratic forms are homogeneous of degree two and the rays through ``{x : x_5 = 1}`` are
dense in ``R^n``, so such an inequality holds on the slice iff it holds on ``R^n``. (The
constraint ``z >= 0`` of (3.6) is not imposed; that can only keep more candidates.)

Comparisons are relative (``A <= (1 + tol) B``), in the coordinates where ``P_upper_i = I``:
the matrices' eigenvalues span many decades (with ``k_v = 100`` a velocity error costs
almost nothing in stop), and an absolute tolerance settles the many near-ties arbitrarily.

Speed
-----
Most candidates are settled without an SDP (see :class:`_Pruner`): by a state where the
candidate beats ``V_k`` (keep), by a single kept matrix below it (discard; most of the
kept matrices are ruled out by a closed-form bound before any eigenvalue), or by a
discarding combination re-used from the nearest candidates discarded last iteration or
earlier in this one (discard). The rest go to a small SDP, posed for CLARABEL directly
(persistent solvers whose data are overwritten, no re-setup) or through cvxpy, over a few
kept matrices at a time (column generation on the dual certificate). None of these
shortcuts changes a decision; ``bench/rdp.py`` measures them.
"""

from __future__ import annotations

import contextlib
import ctypes
import glob
import json
import os
from dataclasses import asdict, dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Callable, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "riccati_step",
    "riccati_gain",
    "propagate",
    "value",
    "brute_force_value",
    "criterion_ratios",
    "effective_alphas",
    "RDPStats",
    "RDPResult",
    "relaxed_value_iteration",
]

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


@dataclass
class RDPStats:
    """How the candidates of Algorithm 1 were settled.

    Attributes
    ----------
    candidates : int
        Propagated candidates examined.
    kept_first : int
        Kept without a test (the first candidate of each iteration).
    sample_acceptances : int
        Kept because ``P_upper_i`` beats every kept matrix at a known state.
    pairwise_rejections : int
        Discarded because a single kept matrix lies below ``P_upper_i``.
    warm_rejections : int
        Discarded because a combination re-used from last iteration lies below.
    sdp_rejections : int
        Discarded by an SDP (a convex combination lies below).
    sdp_solved : int
        SDPs solved (column generation may solve several for one candidate).
    """

    candidates: int = 0
    kept_first: int = 0
    sample_acceptances: int = 0
    pairwise_rejections: int = 0
    warm_rejections: int = 0
    sdp_rejections: int = 0
    sdp_solved: int = 0


@dataclass
class RDPResult:
    """Output of :func:`relaxed_value_iteration`.

    Attributes
    ----------
    matrices : (N, n, n) ndarray
        The kept matrices ``Pi_k`` after the last iteration, in the order they were kept
        (by ``tr P_upper``); each is ``alpha_low`` times the ``k``-step cost of its
        switching sequence.
    first_modes : (N,) ndarray of int
        First mode of each kept switching sequence.
    sequences : (N, k) ndarray of int8
        The whole switching sequences, first mode first.
    gains : (N, m, n) ndarray
        Feedback gain (3.9) of the first step of each sequence, from the matrix it was
        propagated from: ``u = -gains[j] @ x``.
    n_k : (k,) ndarray of int
        ``N_k``, the number of kept matrices after iteration ``k = 1..iterations``.
    criterion : (k,) ndarray of bool
        Whether (3.10) held for ``V_k`` at the criterion states.
    criterion_ratio : (k, 2) ndarray
        :func:`criterion_ratios` of ``V_k``: (3.10) holds iff both columns are ``<= 1``.
    bracket_ratio : (k, 2) ndarray
        The same with ``V_{k-1}`` on the outer sides, ``max min{lambda V_{k-1}(f) +
        alpha_low l} / V_k`` and ``max V_k / min{lambda V_{k-1}(f) + alpha_high l}``: what
        Algorithm 1 guarantees every iteration (both ``<= 1`` up to ``tol``), and by
        induction from ``V_0 = 0``, ``alpha_low V*_k <= V_k <= alpha_high V*_k`` with
        ``V*_k`` the exact ``k``-step optimal cost.
    value_change : (k,) ndarray
        ``max_x max(V_k / V_{k-1}, V_{k-1} / V_k)`` at the criterion states (NaN at ``k = 1``,
        where ``V_0 = 0``): how much ``V_k`` still moves. (3.10) can hold only where it has
        settled; its misses are of this order (see :mod:`commflock.agents.tracking.rdp`).
    alpha_low, alpha_high, discount, tol : float
        The relaxation, decay and relative tolerance used.
    stats : RDPStats
        How the candidates were settled.
    meta : dict
        What the result was computed for (JSON-serialisable; e.g. the model parameters, so
        a cache can check it serves the problem asked for).
    """

    matrices: NDArray[np.float64]
    first_modes: NDArray[np.int64]
    sequences: NDArray[np.int8]
    gains: NDArray[np.float64]
    n_k: NDArray[np.int64]
    criterion: NDArray[np.bool_]
    criterion_ratio: NDArray[np.float64]
    bracket_ratio: NDArray[np.float64]
    value_change: NDArray[np.float64]
    alpha_low: float
    alpha_high: float
    discount: float
    tol: float
    stats: RDPStats = field(default_factory=RDPStats)
    meta: dict = field(default_factory=dict)

    @property
    def first_criterion_k(self) -> int | None:
        """Smallest ``k`` from which (3.10) held at every later iteration, or None."""
        ok = np.asarray(self.criterion, dtype=bool)
        if ok.size == 0 or not ok[-1]:
            return None
        bad = np.flatnonzero(~ok)
        return int(bad[-1] + 2) if bad.size else 1

    def save(self, path: str | Path) -> Path:
        """Write the result to an ``.npz`` file (no pickles); returns the path written."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        scalars = {
            "alpha_low": self.alpha_low,
            "alpha_high": self.alpha_high,
            "discount": self.discount,
            "tol": self.tol,
            "stats": asdict(self.stats),
            "meta": self.meta,
        }
        with open(p, "wb") as fh:
            np.savez(
                fh,
                matrices=self.matrices,
                first_modes=self.first_modes,
                sequences=self.sequences,
                gains=self.gains,
                n_k=self.n_k,
                criterion=self.criterion,
                criterion_ratio=self.criterion_ratio,
                bracket_ratio=self.bracket_ratio,
                value_change=self.value_change,
                scalars=np.array(json.dumps(scalars)),
            )
        return p

    @classmethod
    def load(cls, path: str | Path) -> "RDPResult":
        """Read a result written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as d:
            scalars = json.loads(str(d["scalars"]))
            return cls(
                matrices=np.array(d["matrices"]),
                first_modes=np.array(d["first_modes"]),
                sequences=np.array(d["sequences"]),
                gains=np.array(d["gains"]),
                n_k=np.array(d["n_k"]),
                criterion=np.array(d["criterion"]),
                criterion_ratio=np.array(d["criterion_ratio"]),
                bracket_ratio=np.array(d["bracket_ratio"]),
                value_change=np.array(d["value_change"]),
                alpha_low=float(scalars["alpha_low"]),
                alpha_high=float(scalars["alpha_high"]),
                discount=float(scalars["discount"]),
                tol=float(scalars["tol"]),
                stats=RDPStats(**scalars["stats"]),
                meta=dict(scalars.get("meta", {})),
            )


def _svec_index(n: int) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Rows, columns and weights of Clarabel's ``svec``: upper triangle by columns, off-diagonal
    entries scaled by sqrt(2)."""
    rows, cols = [], []
    for j in range(n):
        for i in range(j + 1):
            rows.append(i)
            cols.append(j)
    r = np.asarray(rows)
    c = np.asarray(cols)
    return r, c, np.where(r == c, 1.0, np.sqrt(2.0))


class _SDP:
    """Convex-combination test in the coordinates where ``P_bar = I``.

    With ``P_bar = C C^T`` (Cholesky) and ``T = C^{-1}``, the test ``sum_j mu_j P_j <= P_bar``
    becomes ``sum_j mu_j S_j <= I`` with ``S_j = T P_j T^T``; this class solves

        maximise t  s.t.  (1 - t) I - sum_j mu_j S_j >= 0,  mu >= 0,  sum mu = 1,  t <= 1.

    The candidate is dominated when ``t >= -tol`` (a relative tolerance:
    ``sum mu_j P_j <= (1 + tol) P_bar``); otherwise the dual variable ``X >= 0, tr X = 1`` of
    the matrix inequality certifies ``1 - min_j <S_j, X> <= t < 0``.

    Interchangeable back ends, all with the interior-point solver CLARABEL:
    ``"clarabel"`` assembles the conic form directly and keeps one solver per number of
    matrices, overwriting only the values of ``A`` for each new problem (CLARABEL's data
    update: no new symbolic factorisation; the default); ``"clarabel-rebuild"`` builds a new
    solver with default settings for every problem (the earlier path, kept to measure the
    difference); ``"cvxpy"`` states the problem in cvxpy (one compiled DPP problem per size
    bucket, a power of two, unused slots padded with copies of a used matrix) and serves as
    the reference implementation.
    """

    BACKENDS = ("clarabel", "clarabel-rebuild", "cvxpy")

    def __init__(self, n: int, backend: str = "clarabel") -> None:
        if backend not in self.BACKENDS:
            raise ValueError(f"sdp_backend must be one of {self.BACKENDS}, got {backend!r}")
        self.n = n
        self.backend = backend
        self._problems: dict[int, tuple] = {}
        self._solvers: dict[int, object] = {}  # one persistent CLARABEL solver per size k
        self._compiled: dict[int, tuple] = {}
        self._svec = _svec_index(n)

    def solve(
        self, transformed: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64] | None, NDArray[np.float64]]:
        """Optimal ``t``, dual ``X`` and weights ``mu`` for the stack ``S_j`` (K, n, n).

        On solver failure ``t = -inf`` and ``X`` is None.
        """
        if self.backend == "cvxpy":
            return self._solve_cvxpy(transformed)
        return self._solve_clarabel(transformed)

    def _structure(self, k: int) -> tuple:
        """Cached sparsity pattern and constant data of the conic form for ``k`` matrices."""
        if k not in self._problems:
            import clarabel
            from scipy import sparse

            n = self.n
            r, c, _ = self._svec
            d = r.size
            diag = np.flatnonzero(r == c)
            # variables (mu_1..mu_k, t); rows: [sum mu = 1] [mu >= 0 (k rows), t <= 1]
            # [svec((1 - t) I - sum_j mu_j S_j) in the PSD cone (d rows)]
            rows_mu = np.concatenate(
                [np.zeros((k, 1), dtype=np.int64), 1 + np.arange(k)[:, None],
                 np.broadcast_to(k + 2 + np.arange(d), (k, d))], axis=1
            )
            rows_t = np.concatenate([[k + 1], k + 2 + diag])
            indices = np.concatenate([rows_mu.reshape(-1), rows_t]).astype(np.int64)
            indptr = np.concatenate([np.arange(k + 1) * (d + 2), [k * (d + 2) + rows_t.size]])
            b = np.zeros(k + 2 + d)
            b[0] = b[k + 1] = 1.0
            b[k + 2 + diag] = 1.0
            q = np.zeros(k + 1)
            q[k] = -1.0
            cones = [clarabel.ZeroConeT(1), clarabel.NonnegativeConeT(k + 1),
                     clarabel.PSDTriangleConeT(n)]
            p = sparse.csc_matrix((k + 1, k + 1))
            data = np.ones(indices.size)
            a = sparse.csc_matrix((data, indices, indptr), shape=(k + 2 + d, k + 1))
            a.data[: k * (d + 2)].reshape(k, d + 2)[:, 1] = -1.0  # the -I block (mu >= 0)
            self._problems[k] = (a, b, q, cones, p)
        return self._problems[k]

    @staticmethod
    def _clarabel_settings():
        """Settings of the persistent solvers.

        Presolve and chordal decomposition off: CLARABEL refuses data updates otherwise.
        Equilibration off: in the coordinates where ``P_upper = I`` the problem is already
        well scaled, and a persistent solver would keep the scaling computed from the first
        problem of its size for all later ones. Iterative refinement off: these KKT systems
        are tiny and well conditioned. Measured on 1500 SDPs of the thesis's synthesis: the
        same decisions, ``t`` within 3e-7 of the default settings' (the tolerance is 1e-6),
        about half the time per solve.
        """
        import clarabel

        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.max_threads = 1  # tiny problems: threads only cost
        settings.presolve_enable = False
        settings.chordal_decomposition_enable = False
        settings.equilibrate_enable = False
        settings.iterative_refinement_enable = False
        return settings

    def _solve_clarabel(
        self, s: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64] | None, NDArray[np.float64]]:
        import clarabel

        k, n = s.shape[0], self.n
        r, c, wgt = self._svec
        d = r.size
        a, b, q, cones, p = self._structure(k)
        a.data[: k * (d + 2)].reshape(k, d + 2)[:, 2:] = s[:, r, c] * wgt  # in place
        if self.backend == "clarabel-rebuild":
            settings = clarabel.DefaultSettings()
            settings.verbose = False
            settings.max_threads = 1
            sol = clarabel.DefaultSolver(p, q, a, b, cones, settings).solve()
        elif k not in self._solvers:
            self._solvers[k] = clarabel.DefaultSolver(p, q, a, b, cones, self._clarabel_settings())
            sol = self._solvers[k].solve()
        else:  # same sparsity: overwrite the values, keep the symbolic factorisation
            self._solvers[k].update(A=a.data)
            sol = self._solvers[k].solve()
        if str(sol.status) not in ("Solved", "AlmostSolved"):
            return -np.inf, None, np.zeros(k)
        sx = np.asarray(sol.x)
        z = np.asarray(sol.z)[k + 2 :] / wgt
        x = np.zeros((n, n))
        x[r, c] = z
        x[c, r] = z
        return float(sx[k]), x, np.clip(sx[:k], 0.0, None)

    def _solve_cvxpy(
        self, s: NDArray[np.float64]
    ) -> tuple[float, NDArray[np.float64] | None, NDArray[np.float64]]:
        k = s.shape[0]
        size = max(8, 1 << int(np.ceil(np.log2(k))))
        if size not in self._compiled:
            import cvxpy as cp

            n = self.n
            stack = cp.Parameter((n * n, size))
            mu = cp.Variable(size, nonneg=True)
            t = cp.Variable()
            combo = cp.reshape(stack @ mu, (n, n), order="F")
            lhs = (1.0 - t) * np.eye(n) - combo
            lmi = 0.5 * (lhs + lhs.T) >> 0
            prob = cp.Problem(cp.Maximize(t), [lmi, cp.sum(mu) == 1, t <= 1.0])
            self._compiled[size] = (prob, stack, t, lmi, mu)
        prob, stack, t, lmi, mu = self._compiled[size]
        cols = s.reshape(k, -1).T  # column j = vec(S_j)
        if size > k:
            cols = np.concatenate([cols, np.repeat(cols[:, :1], size - k, axis=1)], axis=1)
        stack.value = cols
        try:
            prob.solve(solver="CLARABEL")
        except Exception:  # solver failure: treated as "not shown to be dominated"
            return -np.inf, None, np.zeros(k)
        if t.value is None or mu.value is None:
            return -np.inf, None, np.zeros(k)
        x = lmi.dual_value
        weights = np.clip(np.asarray(mu.value, dtype=float), 0.0, None)
        folded = weights[:k].copy()
        folded[0] += weights[k:].sum()  # the padding slots copy matrix 0
        return float(t.value), (None if x is None else np.asarray(x, dtype=float)), folded


def _sample_states(n: int, count: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Random unit directions in R^n: standard normal, half with log-uniformly scaled axes."""
    x = rng.standard_normal((count, n))
    x[count // 2 :] *= 10.0 ** rng.uniform(-2.0, 2.0, size=(count - count // 2, n))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _outer(x: NDArray[np.float64]) -> NDArray[np.float64]:
    """Row-wise ``vec(x x^T)``: (M, n) -> (M, n*n)."""
    return (x[:, :, None] * x[:, None, :]).reshape(x.shape[0], -1)


class _Pruner:
    """Steps 5–12 of Algorithm 1 for one iteration, with cheap pre-tests before any SDP.

    All comparisons are relative, ``A <= (1 + tol) B`` rather than ``A <= B + tol``: the
    matrices' eigenvalues span many decades (with ``k_v = 100`` a velocity error costs
    almost nothing in stop) and an absolute tolerance would settle near-ties arbitrarily.

    The tests, in order, for a candidate ``(P_lower_i, P_upper_i)``:

    1. sample acceptance: ``P_upper_i`` beats ``V_k`` at a direction of the pool (a fixed
       random set, witnesses of earlier SDPs, and the pre-images of last iteration's
       witnesses under each candidate's closed loop) — keep;
    2. pairwise rejection: one kept ``P_j <= P_upper_i`` — discard (kept matrices failing
       the necessary conditions at the pool directions, or whose 2x2 principal blocks in
       the coordinates of ``P_upper_i`` already have an eigenvalue above ``1 + tol``, are
       skipped without an eigenvalue decomposition);
    3. warm start: the ``MATCHES`` discarded candidates of last iteration nearest to this
       one (by ``P_upper / tr P_upper``) had a combination ``mu`` of kept matrices below
       them; the same weights on this iteration's nearest kept matrices are tried, and so
       are the combinations that discarded the ``MATCHES`` nearest candidates earlier in
       this iteration (one eigenvalue decomposition for all) — discard if one lies below
       ``P_upper_i``;
    4. the SDP, by column generation over the kept matrices — decides.

    Tests 1–3 only ever settle a candidate the way the SDP would, so ``N_k`` is that of
    the plain algorithm (up to the SDP's own tolerance).
    """

    PREFILTER = 48  # pool directions used, with the diagonals, to short-list pairwise tests
    SUBSET = 20  # initial number of kept matrices in the SDP (column generation)
    GROW = 12  # kept matrices added per column-generation round
    MATCHES = 3  # last iteration's discarded candidates whose combinations are re-checked

    def __init__(
        self,
        n: int,
        base: NDArray[np.float64],
        tol: float,
        pairwise: bool,
        warm: bool,
        backend: str,
        sample_test: bool = True,
        max_witnesses: int = 512,
    ) -> None:
        self.n = n
        self.base = base
        self.witnesses = np.zeros((0, n))
        self.max_witnesses = max_witnesses
        self.tol = tol
        self.pairwise = pairwise
        self.warm = warm
        self.sample_test = sample_test
        self.sdp = _SDP(n, backend)
        self._pi, self._pj = np.triu_indices(n, 1)
        self.stats = RDPStats()
        self.prev_up = np.zeros((0, n * n))
        self.prev_comb: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []

    def _top_lower_bound(self, s: NDArray[np.float64]) -> NDArray[np.float64]:
        """Largest eigenvalue of every 2x2 principal submatrix of each of ``s`` (K, n, n):
        a lower bound on its largest eigenvalue (Cauchy interlacing), in closed form, so
        most matrices of the pairwise test need no eigenvalue decomposition."""
        a = s[:, self._pi, self._pi]
        c = s[:, self._pj, self._pj]
        b = s[:, self._pi, self._pj]
        half = 0.5 * (a - c)
        return (0.5 * (a + c) + np.sqrt(half * half + b * b)).max(axis=1)

    def _add_witness(self, x: NDArray[np.float64]) -> None:
        x = x / np.linalg.norm(x)
        self.witnesses = np.concatenate([self.witnesses, x[None]])[-self.max_witnesses :]

    def prune(
        self,
        low: NDArray[np.float64],
        up: NDArray[np.float64],
        hints: NDArray[np.float64],
    ) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Run steps 5–12 on the candidates ``low``/``up`` (C, n, n).

        Parameters
        ----------
        low, up : (C, n, n) ndarray
            ``P_lower`` and ``P_upper`` of every candidate.
        hints : (M, n) ndarray
            Extra directions for this iteration's pool.

        Returns
        -------
        kept : (N,) ndarray of int
            Indices of the kept candidates, in the order they were added (by ``tr up``).
        witnesses : (N, n) ndarray
            For each, a direction where it is (or nearly is) the minimiser.
        """
        tol, st, n = self.tol, self.stats, self.n
        grow = 1.0 + tol
        c = low.shape[0]
        low_v = low.reshape(c, -1)
        pool = np.concatenate([hints, self.witnesses, self.base])
        w = _outer(pool)
        q_up = up.reshape(c, -1) @ w.T  # (C, S)
        q_low = low_v @ w.T
        pre = min(self.PREFILTER, pool.shape[0])
        low_d = np.concatenate([np.diagonal(low, axis1=1, axis2=2), q_low[:, :pre]], axis=1)
        up_d = np.concatenate([np.diagonal(up, axis1=1, axis2=2), q_up[:, :pre]], axis=1)
        order = np.argsort(np.trace(up, axis1=1, axis2=2), kind="stable")
        # the kept set, stored contiguously in the order of addition
        kept = np.empty(c, dtype=np.int64)
        k_low = np.empty((c, n, n))
        k_d = np.empty((c, low_d.shape[1]))
        k_v = k_low.reshape(c, -1)  # a view: row j is vec of kept matrix j
        k_v2 = np.empty(c)
        whiten = _whiteners(up)
        # row m of axes[i] is vec(t t^T) for row t of T_i: axes[i] @ vec(P) = diag(T_i P T_i^T),
        # whose largest entry bounds the top eigenvalue from below (the cheapest pairwise filter)
        axes = (whiten[:, :, :, None] * whiten[:, :, None, :]).reshape(c, n, n * n)
        found = np.empty((c, n))
        rec_up: list[NDArray[np.float64]] = []
        rec_comb: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
        match = np.full((c, 0), -1)
        if self.warm and self.prev_up.shape[0]:
            un = up.reshape(c, -1) / np.trace(up, axis1=1, axis2=2)[:, None]
            pn = self.prev_up
            d2 = (un**2).sum(1)[:, None] - 2.0 * un @ pn.T + (pn**2).sum(1)[None, :]
            m = min(self.MATCHES, pn.shape[0])
            match = np.argsort(d2, axis=1)[:, :m]
        nk = 0
        v = np.full(pool.shape[0], np.inf)
        v_arg = np.zeros(pool.shape[0], dtype=np.int64)  # position in `kept` of the minimiser

        def add(i: int, witness: NDArray[np.float64]) -> None:
            nonlocal nk
            better = q_low[i] < v
            v[better] = q_low[i][better]
            v_arg[better] = nk
            kept[nk] = i
            k_low[nk] = low[i]
            k_d[nk] = low_d[i]
            k_v2[nk] = low_v[i] @ low_v[i]
            found[nk] = witness
            nk += 1

        cur_un = np.empty((c, n * n))
        cur_pos: list[NDArray[np.int64]] = []
        cur_mu: list[NDArray[np.float64]] = []
        ncur = 0

        def record(i: int, pos: NDArray[np.int64], mu: NDArray[np.float64]) -> None:
            nonlocal ncur
            un_i = up[i].reshape(-1) / np.trace(up[i])
            rec_up.append(un_i)
            rec_comb.append((k_low[pos].copy(), mu))
            cur_un[ncur] = un_i
            cur_pos.append(np.asarray(pos))
            cur_mu.append(mu)
            ncur += 1

        for i in order:
            st.candidates += 1
            if nk == 0:
                st.kept_first += 1
                add(i, pool[int(np.argmin(q_low[i]))])
                continue
            ratio = q_up[i] * grow / v
            best = int(np.argmin(ratio))
            if self.sample_test and ratio[best] < 1.0:  # 1. beaten somewhere: not dominated
                st.sample_acceptances += 1
                add(i, pool[best])
                continue
            to_unit = whiten[i]
            hint = np.zeros(0, dtype=np.int64)
            if self.pairwise:  # 2. a single kept matrix below P_upper_i
                near = np.flatnonzero((axes[i] @ k_v[:nk].T).max(axis=0) <= grow)
                near = near[np.all(k_d[near] <= up_d[i] * grow, axis=1)]
                if near.size:
                    unit = to_unit @ k_low[near] @ to_unit.T
                    bound = self._top_lower_bound(unit)
                    maybe = bound <= grow  # only these can pass; the eigenvalues decide
                    if maybe.any() and np.linalg.eigvalsh(unit[maybe])[:, -1].min() <= grow:
                        st.pairwise_rejections += 1
                        continue
                    hint = near[np.argsort(bound)[: self.SUBSET // 2]]
            positions, weights = [], []
            if match.shape[1]:  # 3. combinations that discarded the nearest ones last time,
                # on this iteration's kept matrices nearest to theirs
                mats = [self.prev_comb[r][0] for r in match[i]]
                dist = k_v2[:nk][None, :] - 2.0 * np.concatenate(mats).reshape(-1, n * n) @ k_v[:nk].T
                nearest = np.argmin(dist, axis=1)
                ends = np.cumsum([len(m) for m in mats])
                starts = np.concatenate([[0], ends[:-1]])
                for r, lo, hi in zip(match[i], starts, ends):
                    positions.append(nearest[lo:hi])
                    weights.append(self.prev_comb[r][1])
            if self.warm and ncur:  # ... and the nearest ones this iteration
                un_i = up[i].reshape(-1) / np.trace(up[i])
                d2 = ((cur_un[:ncur] - un_i) ** 2).sum(axis=1)
                m = min(self.MATCHES, ncur)
                for r in np.argpartition(d2, m - 1)[:m]:
                    positions.append(cur_pos[r])
                    weights.append(cur_mu[r])
            if positions:
                combos = _combinations(k_low, positions, weights)
                tops = np.linalg.eigvalsh(to_unit @ combos @ to_unit.T)[:, -1]
                hit = int(np.argmin(tops))
                if tops[hit] <= grow:
                    st.warm_rejections += 1
                    record(i, positions[hit], weights[hit])
                    continue
                hint = np.concatenate([hint, *positions])
            # 4. SDP on the kept matrices that are smallest where P_upper_i comes closest
            tight = np.argpartition(ratio, min(self.SUBSET, ratio.size - 1))[: self.SUBSET]
            subset = _sorted_union(nk, v_arg[tight], hint)
            witness, support, mu = self._sdp_keeps(nk, subset, k_low, to_unit)
            if witness is not None:
                add(i, witness)
            else:
                st.sdp_rejections += 1
                record(i, support, mu)
        self.prev_up = np.asarray(rec_up).reshape(-1, n * n)
        self.prev_comb = rec_comb
        return kept[:nk].copy(), found[:nk].copy()

    def _sdp_keeps(
        self,
        nk: int,
        subset: NDArray[np.int64],
        k_low: NDArray[np.float64],
        to_unit: NDArray[np.float64],
    ) -> tuple[NDArray[np.float64] | None, NDArray[np.int64], NDArray[np.float64]]:
        """Column generation: SDP on a few kept matrices, grown until the dual decides.

        Returns ``(witness, support, mu)``: ``witness`` is None when the convex combination
        of kept positions ``support`` with weights ``mu`` lies below ``P_upper``; otherwise
        it is a direction from the dual certificate (its principal axis, original
        coordinates) and ``support``, ``mu`` are empty.
        """
        tol = self.tol
        none = np.zeros(0, dtype=np.int64), np.zeros(0)
        every = np.arange(nk)
        kept_v = k_low[:nk].reshape(nk, -1)
        while True:
            self.stats.sdp_solved += 1
            t, x, mu = self.sdp.solve(to_unit @ k_low[subset] @ to_unit.T)
            if t >= -tol:
                on = mu > 1e-6 * max(float(mu.max()), 1e-300)
                return None, subset[on], mu[on] / mu[on].sum()
            if x is None:  # solver trouble: retry with everything, else keep (safe)
                if subset.size == nk:
                    return to_unit.T @ np.eye(self.n)[0], *none
                subset = every
                continue
            y = to_unit.T @ x @ to_unit  # the dual in the original coordinates
            g = 1.0 - kept_v @ y.reshape(-1)  # 1 - <S_j, X> for every kept j
            if np.max(g) < -tol:  # X certifies: no convex combination of all kept lies below
                _, evecs = np.linalg.eigh(x)
                witness = to_unit.T @ evecs[:, -1]
                self._add_witness(witness)
                return witness, *none
            cand = g >= -tol
            cand[subset] = False
            if not cand.any():
                if subset.size == nk:
                    return to_unit.T @ np.eye(self.n)[0], *none
                subset = every
                continue
            idx = np.flatnonzero(cand)
            extra = idx[np.argsort(g[idx])[::-1][: self.GROW]]
            subset = _sorted_union(nk, subset, extra)


def _combinations(
    mats: NDArray[np.float64],
    positions: Sequence[NDArray[np.int64]],
    weights: Sequence[NDArray[np.float64]],
) -> NDArray[np.float64]:
    """``sum_j weights[m][j] mats[positions[m][j]]`` for every ``m``, in one product (the
    lists are padded with weight 0): (M, n, n)."""
    width = max(len(w) for w in weights)
    idx = np.zeros((len(weights), width), dtype=np.int64)
    mu = np.zeros((len(weights), width))
    for m, (pos, w) in enumerate(zip(positions, weights)):
        idx[m, : len(w)] = pos
        mu[m, : len(w)] = w
    return np.einsum("ml,mlab->mab", mu, mats[idx])


def _sorted_union(size: int, *parts: NDArray[np.int64]) -> NDArray[np.int64]:
    """Sorted distinct values of index arrays into ``range(size)`` (``np.unique`` of their
    concatenation, without its sort: a mask is cheaper for these short lists)."""
    mask = np.zeros(size, dtype=bool)
    for part in parts:
        mask[part] = True
    return np.flatnonzero(mask)


def _whiteners(p: NDArray[np.float64]) -> NDArray[np.float64]:
    """``T_i`` with ``T_i P_i T_i^T = I`` for a stack (C, n, n): inverse Cholesky factors
    (of ``P_i`` regularised by ``1e-12 tr P_i`` where it is singular)."""
    try:
        c = np.linalg.cholesky(p)
    except np.linalg.LinAlgError:
        n = p.shape[1]
        reg = 1e-12 * np.maximum(np.trace(p, axis1=1, axis2=2), 1e-300)
        c = np.linalg.cholesky(p + reg[:, None, None] * np.eye(n))
    return np.linalg.inv(c)


@lru_cache(maxsize=1)
def _openblas_threads_setter():
    """numpy's OpenBLAS ``openblas_set_num_threads_local`` (None when unavailable)."""
    libdir = os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs")
    for path in sorted(glob.glob(os.path.join(libdir, "*openblas*.so*"))):
        try:
            fn = ctypes.CDLL(path).openblas_set_num_threads_local
        except (OSError, AttributeError):
            continue
        fn.restype = ctypes.c_int
        fn.argtypes = [ctypes.c_int]
        return fn
    return None


@contextlib.contextmanager
def _single_threaded_blas() -> Iterator[None]:
    """Run BLAS single-threaded in this thread for a while: the algorithm's many small
    products only lose time to thread hand-offs (about a factor two on a busy two-core
    machine). A no-op when numpy's OpenBLAS does not offer a per-thread setting."""
    setter = _openblas_threads_setter()
    if setter is None:
        yield
        return
    previous = setter(1)
    try:
        yield
    finally:
        setter(max(int(previous), 1))


def relaxed_value_iteration(
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    *,
    alpha_low: float,
    alpha_high: float,
    discount: float,
    iterations: int,
    tol: float = 1e-6,
    criterion_states: ArrayLike | None = None,
    n_samples: int = 512,
    pairwise: bool = True,
    warm: bool = True,
    sample_test: bool = True,
    sdp_backend: str = "clarabel",
    seed: int = 0,
    progress: Callable[[int, int, int], None] | None = None,
) -> RDPResult:
    """Relaxed value iteration, Algorithm 1 of the thesis (Lincoln and Rantzer, 2006).

    Iteration ``k`` propagates every matrix of ``Pi_{k-1}`` through every mode with the
    stage cost scaled by ``alpha_low`` (giving ``P_lower``) and by ``alpha_high`` (giving
    ``P_upper``), sorts the candidates by ``tr P_upper``, and adds ``P_lower_i`` to ``Pi_k``
    unless a convex combination of matrices already in ``Pi_k`` lies below ``P_upper_i``.
    ``V_k = min_{P in Pi_k} x^T P x`` then satisfies by construction
    ``min {lambda V_{k-1}(f) + alpha_low l} <= V_k <= min {lambda V_{k-1}(f) + alpha_high l}``;
    the stopping criterion (3.10), the same with ``V_k`` on both sides, is evaluated at the
    criterion states for every ``k`` and recorded. All ``iterations`` are run (the thesis
    used the result after 100) whether or not it holds.

    Parameters
    ----------
    modes : sequence of (Phi, Gamma)
        The discrete modes, e.g. :func:`commflock.agents.tracking.model.hybrid_model`.
    Q : (n, n) array_like
        State weight of (3.6), symmetric positive semidefinite.
    R : (m, m) array_like or float
        Input weight of (3.6), positive definite.
    alpha_low, alpha_high : float
        Relaxation bounds, ``0 < alpha_low <= 1 <= alpha_high`` (thesis: 1/2 and 2).
    discount : float
        Decay factor ``lambda`` in (0, 1] (thesis: 0.9).
    iterations : int
        Number of iterations ``k`` to run, ``>= 1``.
    tol : float, optional
        Relative tolerance: a candidate is discarded when a convex combination lies below
        ``(1 + tol) P_upper``. 1e-6 is about the SDP solver's accuracy. ``N_k`` depends on
        it, because many candidates lie within a per cent of each other.
    criterion_states : (M, n) array_like, optional
        States at which (3.10) is checked; default 400 random directions in ``R^n``.
    n_samples : int, optional
        Random directions in the pool of the sample-acceptance pre-test.
    pairwise : bool, optional
        Use the pairwise rejection pre-test (switch off only to measure its benefit).
    warm : bool, optional
        Re-use last iteration's discarding combinations before solving an SDP.
    sample_test : bool, optional
        Keep candidates that beat ``V_k`` at a known direction without an SDP. With
        ``pairwise``, ``warm`` and this all off, every candidate but the first goes to the SDP
        (the plain algorithm; for benchmarks).
    sdp_backend : {"clarabel", "clarabel-rebuild", "cvxpy"}, optional
        Pose the SDP for CLARABEL directly in conic form with persistent solvers (default),
        the same with a new solver per SDP (the earlier path; for benchmarks), or through
        cvxpy (the reference; same answers).
    seed : int, optional
        Seed of the random directions.
    progress : callable, optional
        Called as ``progress(k, total, kept)`` at the start of each iteration (a display).

    Returns
    -------
    RDPResult
    """
    if not modes:
        raise ValueError("modes must contain at least one (Phi, Gamma) pair")
    if not 0.0 < alpha_low <= 1.0:
        raise ValueError(f"alpha_low must be in (0, 1], got {alpha_low}")
    if not alpha_high >= 1.0:
        raise ValueError(f"alpha_high must be >= 1, got {alpha_high}")
    if iterations < 1:
        raise ValueError(f"iterations must be >= 1, got {iterations}")
    if n_samples < 1:
        raise ValueError(f"n_samples must be >= 1, got {n_samples}")
    if not tol >= 0.0:
        raise ValueError(f"tol must be non-negative, got {tol}")
    lam = _check_discount(discount)
    checked = [_check_mode(phi, gamma) for phi, gamma in modes]
    n = checked[0][0].shape[0]
    m = checked[0][1].shape[1]
    if any(phi.shape[0] != n or gamma.shape[1] != m for phi, gamma in checked):
        raise ValueError("modes must all have the same state and input dimensions")
    q = _as_square("Q", Q, n)
    r = _as_r(R, m)
    rng = np.random.default_rng(seed)
    if criterion_states is None:
        crit_x = _sample_states(n, 400, rng)
    else:
        crit_x = np.asarray(criterion_states, dtype=float)
        if crit_x.ndim != 2 or crit_x.shape[1] != n:
            raise ValueError(f"criterion_states must be (M, {n}), got shape {crit_x.shape}")
    crit_w = _outer(crit_x).T
    pruner = _Pruner(n, _sample_states(n, n_samples, rng), tol, pairwise, warm, sdp_backend, sample_test)

    with _single_threaded_blas():
        return _iterate(checked, q, r, lam, alpha_low, alpha_high, iterations, tol, crit_w, pruner, progress)


def _iterate(
    checked: Sequence[Mode],
    q: NDArray[np.float64],
    r: NDArray[np.float64],
    lam: float,
    alpha_low: float,
    alpha_high: float,
    iterations: int,
    tol: float,
    crit_w: NDArray[np.float64],
    pruner: "_Pruner",
    progress: Callable[[int, int, int], None] | None = None,
) -> RDPResult:
    """The loop of Algorithm 1 (arguments validated by :func:`relaxed_value_iteration`)."""
    n = checked[0][0].shape[0]
    m = checked[0][1].shape[1]
    n_modes = len(checked)
    kept = np.zeros((1, n, n))
    kept_seq = np.zeros((1, 0), dtype=np.int8)
    kept_gain = np.zeros((1, m, n))
    witnesses = np.zeros((0, n))
    n_k: list[int] = []
    crit_ratio: list[tuple[float, float]] = []
    bracket: list[tuple[float, float]] = []
    change: list[float] = []
    n2 = n * n

    for k in range(1, iterations + 2):
        if progress is not None:
            progress(k, iterations + 1, len(kept))
        low, gains = _prop(kept, checked, q, r, lam, alpha_low)  # step 4
        up, _ = _prop(kept, checked, q, r, lam, alpha_high)
        if k > 1:  # (3.10) for V_{k-1}: its own propagations bracket it
            crit_ratio.append(_criterion_ratios(kept, low, up, crit_w))
        if k == iterations + 1:
            break
        low_f = low.reshape(-1, n, n)
        up_f = up.reshape(-1, n, n)
        src_mode = np.repeat(np.arange(n_modes), kept.shape[0])
        src_idx = np.tile(np.arange(kept.shape[0]), n_modes)
        hints = _preimages(checked, gains, witnesses)
        sel, witnesses = pruner.prune(low_f, up_f, hints)  # steps 5-12
        v_prev = (kept.reshape(-1, n2) @ crit_w).min(axis=0)
        kept = low_f[sel]
        # what the construction guarantees: V_k between the propagations of V_{k-1}
        bracket.append(_criterion_ratios(kept, low, up, crit_w))
        v_new = (kept.reshape(-1, n2) @ crit_w).min(axis=0)
        moved = (v_prev > 0.0) & (v_new > 0.0)
        change.append(float(np.max(np.maximum(v_new[moved] / v_prev[moved], v_prev[moved] / v_new[moved])))
                      if moved.any() else float("nan"))
        kept_seq = np.concatenate([src_mode[sel, None].astype(np.int8), kept_seq[src_idx[sel]]], axis=1)
        kept_gain = gains.reshape(-1, m, n)[sel]
        n_k.append(len(sel))

    ratios = np.asarray(crit_ratio, dtype=float).reshape(-1, 2)
    return RDPResult(
        matrices=kept,
        first_modes=kept_seq[:, 0].astype(np.int64),
        sequences=kept_seq,
        gains=kept_gain,
        n_k=np.asarray(n_k, dtype=np.int64),
        criterion=np.all(ratios <= 1.0 + 1e-9, axis=1),
        criterion_ratio=ratios,
        bracket_ratio=np.asarray(bracket, dtype=float).reshape(-1, 2),
        value_change=np.asarray(change, dtype=float),
        alpha_low=float(alpha_low),
        alpha_high=float(alpha_high),
        discount=lam,
        tol=float(tol),
        stats=pruner.stats,
    )


def _preimages(
    modes: Sequence[Mode],
    gains: NDArray[np.float64],
    witnesses: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Directions ``y`` with ``(Phi_s - Gamma_s L_sj) y = w_j``: where candidate ``(s, j)``,
    which steers ``y`` to the witness ``w_j`` of its parent, is likely to be the minimiser."""
    if witnesses.shape[0] == 0:
        return witnesses
    out = []
    for s, (phi, gamma) in enumerate(modes):
        a_cl = phi[None] - gamma[None] @ gains[s]  # (K, n, n)
        try:
            y = np.linalg.solve(a_cl, witnesses[:, :, None])[:, :, 0]
        except np.linalg.LinAlgError:
            continue
        out.append(y)
    if not out:
        return np.zeros((0, witnesses.shape[1]))
    y = np.concatenate(out)
    norm = np.linalg.norm(y, axis=1)
    ok = np.isfinite(norm) & (norm > 0.0)
    return y[ok] / norm[ok, None]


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
