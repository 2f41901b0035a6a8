"""What relaxed value iteration returns: the kept matrices, their gains and diagnostics, saved as ``.npz``."""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

__all__ = ["RDPStats", "RDPResult"]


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
