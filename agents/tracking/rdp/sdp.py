"""The small semidefinite programs of step 8: is a convex combination of kept matrices below a candidate."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__: list[str] = []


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
