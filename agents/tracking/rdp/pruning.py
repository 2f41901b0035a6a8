"""Step 8 of Algorithm 1: which propagated candidates the value function needs, settled without an SDP where possible."""

from __future__ import annotations

from typing import Sequence

import numpy as np
from numpy.typing import NDArray

from commflock.agents.tracking.rdp.result import RDPStats
from commflock.agents.tracking.rdp.riccati import _outer
from commflock.agents.tracking.rdp.sdp import _SDP

__all__: list[str] = []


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
