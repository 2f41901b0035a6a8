"""Relaxed value iteration (Algorithm 1): propagate, prune, and record the bracket of (3.10) every iteration."""

from __future__ import annotations

import contextlib
import ctypes
import glob
import os
from collections import deque
from dataclasses import replace
from functools import lru_cache
from typing import Callable, Iterator, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.tracking.rdp.pruning import _Pruner
from commflock.agents.tracking.rdp.result import RDPResult
from commflock.agents.tracking.rdp.riccati import (
    Mode,
    _as_r,
    _as_square,
    _check_discount,
    _check_mode,
    _criterion_ratios,
    _outer,
    _prop,
)

__all__ = ["relaxed_value_iteration", "relaxed_value_iterates"]


def _sample_states(n: int, count: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Random unit directions in R^n: standard normal, half with log-uniformly scaled axes."""
    x = rng.standard_normal((count, n))
    x[count // 2 :] *= 10.0 ** rng.uniform(-2.0, 2.0, size=(count - count // 2, n))
    return x / np.linalg.norm(x, axis=1, keepdims=True)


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
    iterates = relaxed_value_iterates(
        modes, Q, R, alpha_low=alpha_low, alpha_high=alpha_high, discount=discount,
        iterations=iterations, tol=tol, criterion_states=criterion_states, n_samples=n_samples,
        pairwise=pairwise, warm=warm, sample_test=sample_test, sdp_backend=sdp_backend, seed=seed,
        progress=progress,
    )
    return deque(iterates, maxlen=1)[0]


def relaxed_value_iterates(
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
) -> Iterator[RDPResult]:
    """Relaxed value iteration, Algorithm 1 of the thesis, yielding the result after every iteration.

    The ``k``-th item (``k = 1..iterations``) is what :func:`relaxed_value_iteration` returns
    for ``iterations = k``, bit for bit: the loop does not depend on where it will stop. So
    one run serves every iteration count up to ``iterations``, and a caller that stops
    consuming stops the loop (the thesis's "while (3.10) is not fulfilled"). The arguments
    are those of :func:`relaxed_value_iteration`.

    Yields
    ------
    RDPResult
        ``Pi_k`` and the diagnostics of iterations ``1..k``.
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
) -> Iterator[RDPResult]:
    """The loop of Algorithm 1 (arguments validated by :func:`relaxed_value_iterates`)."""
    with _single_threaded_blas():
        yield from _loop(checked, q, r, lam, alpha_low, alpha_high, iterations, tol, crit_w, pruner, progress)


def _loop(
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
    progress: Callable[[int, int, int], None] | None,
) -> Iterator[RDPResult]:
    """Steps 2-12, yielding ``Pi_{k-1}`` once its own propagations have given its (3.10) ratios."""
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
            yield _snapshot(kept, kept_seq, kept_gain, n_k, crit_ratio, bracket, change,
                            alpha_low, alpha_high, lam, tol, pruner)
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


def _snapshot(
    kept: NDArray[np.float64],
    kept_seq: NDArray[np.int8],
    kept_gain: NDArray[np.float64],
    n_k: list[int],
    crit_ratio: list[tuple[float, float]],
    bracket: list[tuple[float, float]],
    change: list[float],
    alpha_low: float,
    alpha_high: float,
    lam: float,
    tol: float,
    pruner: "_Pruner",
) -> RDPResult:
    """The result after the iterations recorded so far (copies: the loop goes on)."""
    ratios = np.asarray(crit_ratio, dtype=float).reshape(-1, 2)
    return RDPResult(
        matrices=kept.copy(),
        first_modes=kept_seq[:, 0].astype(np.int64),
        sequences=kept_seq.copy(),
        gains=kept_gain.copy(),
        n_k=np.asarray(n_k, dtype=np.int64),
        criterion=np.all(ratios <= 1.0 + 1e-9, axis=1),
        criterion_ratio=ratios,
        bracket_ratio=np.asarray(bracket, dtype=float).reshape(-1, 2),
        value_change=np.asarray(change, dtype=float),
        alpha_low=float(alpha_low),
        alpha_high=float(alpha_high),
        discount=lam,
        tol=float(tol),
        stats=replace(pruner.stats),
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
