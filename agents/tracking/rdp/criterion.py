"""The stopping criterion (3.10), decided with a certificate either way, and Algorithm 1 run until it holds.

With ``V(x) = min_j x^T P_j x`` over ``Pi = {P_j}`` and the propagations of ``Pi`` through
every mode, ``A = {P_low_{s,j}}`` (stage cost ``alpha_low l``) and ``B = {P_up_{s,j}}``
(``alpha_high l``), both with the discount where the iteration has it, (3.10) reads
``min_i x^T A_i x <= V(x) <= min_i x^T B_i x`` for all ``x``. Both sides are statements
"``C`` is covered by ``S``", ``min_{M in S} x^T M x <= x^T C x`` for all ``x``: the lower
one for every ``C = P_j`` with ``S = A``, the upper one for every ``C = B_i`` with ``S = Pi``.
Each is decided by one of two certificates:

* **fails**: a state ``x`` with ``x^T M x > x^T C x`` for every ``M`` in ``S``. Such an ``x``
  is a state where ``min A > V`` (or ``V > min B``); it is looked for at random directions
  and at the eigenvectors of the matrices, and accepted when the margin exceeds
  :data:`MARGIN` (relative), far above the rounding of a 5x5 quadratic form;
* **holds**: weights ``mu >= 0``, ``sum mu = 1`` with ``sum_M mu_M M <= C`` (a linear matrix
  inequality, the S-procedure of step 8), found by an SDP and then verified by the
  eigenvalues of ``C - sum mu_M M`` (``>= -MARGIN ||C||``).

The second is sufficient, not necessary, for more than one ``M``; when neither is found the
answer is "undecided" and says so.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.tracking.rdp.iteration import relaxed_value_iterates
from commflock.agents.tracking.rdp.riccati import Mode, _as_r, _check_discount, _check_mode, _outer, _prop

__all__ = ["MARGIN", "CriterionCheck", "check_criterion", "UntilCriterion", "run_until_criterion"]

MARGIN = 1e-8
"""Relative margin by which a witness must violate (3.10), or a certificate may miss it."""


@dataclass(frozen=True)
class CriterionCheck:
    """The outcome of :func:`check_criterion`.

    Attributes
    ----------
    holds : bool or None
        True: certified for every matrix; False: a witness state; None: undecided.
    lower_ratio, upper_ratio : float
        ``max min_i x^T A_i x / V(x)`` and ``max V(x) / min_i x^T B_i x`` over the states
        tried (a value above ``1 + MARGIN`` is a witness).
    witness : (n,) ndarray or None
        A state where (3.10) fails, unit length.
    side : str or None
        ``"lower"`` or ``"upper"``: the inequality the witness breaks.
    certified : int
        Matrices ``C`` with a verified covering combination (computed only without a witness).
    """

    holds: bool | None
    lower_ratio: float
    upper_ratio: float
    witness: NDArray[np.float64] | None = None
    side: str | None = None
    certified: int = 0


def _directions(matrices: NDArray[np.float64], count: int, rng: np.random.Generator) -> NDArray[np.float64]:
    """Random unit directions (half with log-scaled axes) and every matrix's eigenvectors."""
    n = matrices.shape[1]
    x = rng.standard_normal((count, n))
    x[count // 2 :] *= 10.0 ** rng.uniform(-2.0, 2.0, size=(count - count // 2, n))
    eig = np.linalg.eigh(matrices)[1].transpose(0, 2, 1).reshape(-1, n)
    x = np.concatenate([x, eig])
    return x / np.linalg.norm(x, axis=1, keepdims=True)


def _forms(matrices: NDArray[np.float64], x: NDArray[np.float64]) -> NDArray[np.float64]:
    """``x^T M x`` for every matrix (rows) and state (columns)."""
    return matrices.reshape(matrices.shape[0], -1) @ _outer(x).T


def _covering_weights(c: NDArray[np.float64], s: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Weights ``mu`` on the simplex with ``sum mu_M M <= C`` verified by eigenvalues, or None."""
    import cvxpy as cp

    mu = cp.Variable(s.shape[0], nonneg=True)
    t = cp.Variable()
    gap = c - sum(mu[i] * s[i] for i in range(s.shape[0]))
    prob = cp.Problem(cp.Maximize(t), [0.5 * (gap + gap.T) >> t * np.eye(c.shape[0]), cp.sum(mu) == 1, t <= 1.0])
    try:
        prob.solve(solver="CLARABEL")
    except cp.error.SolverError:
        return None
    if mu.value is None:
        return None
    w = np.clip(np.asarray(mu.value, dtype=float), 0.0, None)
    w /= w.sum()
    scale = max(float(np.max(np.abs(np.linalg.eigvalsh(c)))), 1e-300)
    if np.linalg.eigvalsh(c - np.einsum("k,kij->ij", w, s)).min() >= -MARGIN * scale:
        return w
    return None


def check_criterion(
    matrices: ArrayLike,
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    *,
    alpha_low: float,
    alpha_high: float,
    discount: float,
    n_directions: int = 4000,
    certify: bool = True,
    seed: int = 0,
) -> CriterionCheck:
    """Decide (3.10) for ``V(x) = min_j x^T P_j x`` (see the module docstring).

    Parameters
    ----------
    matrices : (N, n, n) array_like
        ``Pi``, the matrices of ``V``.
    modes : sequence of (Phi, Gamma)
        The discrete modes.
    Q, R : array_like
        Weights of (3.6).
    alpha_low, alpha_high : float
        Relaxation bounds of (3.10).
    discount : float
        Decay factor ``lambda``, applied to ``V(f)`` as in the iteration.
    n_directions : int, optional
        Random directions tried for a witness (besides the matrices' eigenvectors).
    certify : bool, optional
        Without a witness, look for the covering certificates (one SDP per matrix of ``Pi``
        and of ``B``; slow for hundreds of matrices). False: stop at "undecided".
    seed : int, optional
        Seed of the directions.

    Returns
    -------
    CriterionCheck

    Examples
    --------
    A single mode at its discounted Riccati fixed point satisfies (3.10) for any
    ``alpha_low < 1 < alpha_high``; the zero matrix does not:

    >>> from commflock.agents.tracking.rdp.riccati import riccati_step
    >>> phi, gamma, q = np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.0], [0.1]]), np.eye(2)
    >>> p = np.zeros((2, 2))
    >>> for _ in range(500):
    ...     p = riccati_step(p, phi, gamma, q, 1.0, 0.9)
    >>> check_criterion([p], [(phi, gamma)], q, 1.0, alpha_low=0.5, alpha_high=2.0, discount=0.9).holds
    True
    >>> check_criterion([0 * p], [(phi, gamma)], q, 1.0, alpha_low=0.5, alpha_high=2.0, discount=0.9).holds
    False
    """
    p = np.asarray(matrices, dtype=float)
    if p.ndim != 3 or p.shape[1] != p.shape[2] or p.shape[0] < 1:
        raise ValueError(f"matrices must be (N, n, n) with N >= 1, got shape {p.shape}")
    if not 0.0 < alpha_low <= 1.0 <= alpha_high:
        raise ValueError(f"need 0 < alpha_low <= 1 <= alpha_high, got {alpha_low}, {alpha_high}")
    checked = [_check_mode(phi, gamma) for phi, gamma in modes]
    q = np.asarray(Q, dtype=float)
    r = _as_r(R, checked[0][1].shape[1])
    lam = _check_discount(discount)
    n = p.shape[1]
    low = _prop(p, checked, q, r, lam, alpha_low)[0].reshape(-1, n, n)
    up = _prop(p, checked, q, r, lam, alpha_high)[0].reshape(-1, n, n)
    x = _directions(np.concatenate([p, low, up]), n_directions, np.random.default_rng(seed))
    v = _forms(p, x).min(axis=0)
    lo = _forms(low, x).min(axis=0)
    hi = _forms(up, x).min(axis=0)
    # ratios where both sides are positive; a side equal to zero where the other is not is a
    # violation too, counted as an infinite ratio
    with np.errstate(divide="ignore", invalid="ignore"):
        lower = np.where(v > 0.0, lo / v, np.where(lo > 0.0, np.inf, 0.0))
        upper = np.where(hi > 0.0, v / hi, np.where(v > 0.0, np.inf, 0.0))
    lower_ratio, upper_ratio = float(lower.max()), float(upper.max())
    if lower_ratio > 1.0 + MARGIN or upper_ratio > 1.0 + MARGIN:
        side = "lower" if lower_ratio - 1.0 >= upper_ratio - 1.0 else "upper"
        at = int(np.argmax(lower if side == "lower" else upper))
        return CriterionCheck(False, lower_ratio, upper_ratio, x[at].copy(), side)
    if not certify:
        return CriterionCheck(None, lower_ratio, upper_ratio)
    certified = 0
    for c_set, s_set in ((p, low), (up, p)):
        for c in c_set:
            if _covering_weights(c, s_set) is None:
                return CriterionCheck(None, lower_ratio, upper_ratio, certified=certified)
            certified += 1
    return CriterionCheck(True, lower_ratio, upper_ratio, certified=certified)


@dataclass(frozen=True)
class UntilCriterion:
    """What :func:`run_until_criterion` found.

    Attributes
    ----------
    held_at : int or None
        The first ``k`` at which (3.10) was certified, or None up to ``cap``.
    iterations : int
        Iterations run.
    checks : tuple of CriterionCheck
        The check of ``V_k`` for ``k = 1..iterations``.
    """

    held_at: int | None
    iterations: int
    checks: tuple[CriterionCheck, ...] = field(repr=False)

    @property
    def outcomes(self) -> dict[str, int]:
        """How many iterations failed (a witness), held, or stayed undecided."""
        holds = [c.holds for c in self.checks]
        return {"failed": holds.count(False), "held": holds.count(True), "undecided": holds.count(None)}


def run_until_criterion(
    modes: Sequence[Mode],
    Q: ArrayLike,
    R: ArrayLike,
    *,
    alpha_low: float,
    alpha_high: float,
    discount: float,
    cap: int,
    tol: float = 1e-6,
    certify: bool = True,
) -> UntilCriterion:
    """Algorithm 1 as printed: iterate while (3.10) is not fulfilled, checked by :func:`check_criterion`.

    Parameters
    ----------
    modes, Q, R, alpha_low, alpha_high, discount, tol
        As for :func:`~commflock.agents.tracking.rdp.iteration.relaxed_value_iteration`.
    cap : int
        Most iterations to run, ``>= 1``.
    certify : bool, optional
        Passed to :func:`check_criterion`.
    """
    checks: list[CriterionCheck] = []
    for k, result in enumerate(
        relaxed_value_iterates(modes, Q, R, alpha_low=alpha_low, alpha_high=alpha_high, discount=discount,
                               iterations=cap, tol=tol),
        start=1,
    ):
        check = check_criterion(result.matrices, modes, Q, R, alpha_low=alpha_low, alpha_high=alpha_high,
                                discount=discount, certify=certify, seed=k)
        checks.append(check)
        if check.holds:
            return UntilCriterion(k, k, tuple(checks))
    return UntilCriterion(None, len(checks), tuple(checks))
