"""Reduced hybrid model of communication-aware trajectory tracking (thesis §3.3.2–§3.3.3).

A robot follows a reference trajectory ``q_ref(s)`` while collecting data at a rate ``r``
into a buffer of size ``z`` that it empties over a fading radio link. Along the path the
motion is reduced to one dimension: ``Delta`` is the position relative to the reference
(``Delta < 0`` means lagging behind) and ``phi = dDelta/dt`` the relative velocity. The
robot is slowed down or sped up by the time scaling ``ds/dt = gamma = 1 + phi / v_ref``
(eqs. 3.4–3.5).

The robot has two modes, ``sigma = 0`` (**stop**) and ``sigma = 1`` (**drive**)::

    stop : dDelta/dt = phi,  dphi/dt = -k_v (phi + v_ref),  dz/dt = r - c_s
    drive: dDelta/dt = phi,  dphi/dt = u,                   dz/dt = r - c_d

with the integral state ``dDelta_I/dt = Delta`` and the constant state ``x_5 = 1``, so that
``dx/dt = A_sigma x + B_sigma u`` with ``x = (Delta, phi, Delta_I, z, 1)`` (§3.3.3). The
signs follow the matrices of §3.3.3, not the text of §3.3.2, and the default rates are
``r - c_s = -1``, ``r - c_d = +1`` (``c_d < r < c_s``); why: docs/behaviors.md, Readings
of the thesis.

:class:`TrackingController` is the look-up table of §3.3.3 ("Resulting Controller"):
quadratic forms, modes and feedback gains derived from the matrices kept by relaxed
dynamic programming (:mod:`commflock.agents.tracking.rdp`), saved to and loaded from ``.npz`` so that an
agent process does not synthesise at start-up. :func:`synthesise_or_load` caches the
synthesis on disk under a hash of every parameter. ``policy`` chooses how the table is
derived: the thesis's (3.9), or the one-step look-ahead on ``V_k`` (``"lookahead"``);
which table a robot uses is chosen in :mod:`commflock.agents.tracking.choice`. The discount
enters as in (3.6), ``V_{k+1} = min l + lambda V_k(f)``: the printed (3.8) applied to
``lambda P``, not ``R_eff = lambda R`` (tests/unit/test_tracking_rule.py).
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from commflock.agents.tracking.rdp.iteration import relaxed_value_iterates, relaxed_value_iteration
from commflock.agents.tracking.rdp.result import RDPResult
from commflock.agents.tracking.rdp.riccati import propagate

__all__ = [
    "STOP",
    "DRIVE",
    "N_STATES",
    "TrackingParams",
    "THESIS_PARAMS",
    "continuous_model",
    "discretise",
    "hybrid_model",
    "TrackingController",
    "POLICIES",
    "synthesise",
    "controller_from_result",
    "rdp_or_load",
    "rdp_iterates_or_load",
    "SDP_TOL",
    "synthesise_or_load",
    "cache_key",
    "default_cache_dir",
    "RHO_STEP",
    "LinkRates",
    "params_for_rho",
    "rho_grid",
    "ControllerBank",
]

STOP = 0
"""Mode index of **stop** (standing still at a good point, capacity ``c_s``)."""
DRIVE = 1
"""Mode index of **drive** (following the reference, capacity ``c_d``)."""
N_STATES = 5
"""Length of the state ``x = (Delta, phi, Delta_I, z, 1)``."""


@dataclass(frozen=True)
class TrackingParams:
    """Parameters of the tracking problem of §3.3.4.

    Attributes
    ----------
    tau : float
        Controller sampling time, s.
    k_v : float
        Rate at which ``phi`` settles to ``-v_ref`` in stop, 1/s.
    v_ref : float
        Speed of the reference along the path, m/s.
    r_minus_cs : float
        Net buffer inflow when stopped, ``r - c_s``, data units/s (negative: drains).
    r_minus_cd : float
        Net buffer inflow when driving, ``r - c_d``, data units/s (positive: fills).
    q_diag : tuple of float
        Diagonal of the state weight ``Q`` in (3.6), for ``(Delta, phi, Delta_I, z, 1)``.
    r_weight : float
        Input weight ``R`` in (3.6).
    discount : float
        Decay factor ``lambda`` of (3.6), ``0 < lambda < 1``.
    alpha : float
        Relaxation ``alpha_high = 1 / alpha_low`` of (3.10), ``> 1``.
    iterations : int
        Number of relaxed value iterations (Algorithm 1).
    """

    tau: float = 0.1
    k_v: float = 100.0
    v_ref: float = 1.0
    r_minus_cs: float = -1.0
    r_minus_cd: float = 1.0
    q_diag: tuple[float, ...] = (1.0, 0.0, 1.0, 5.0, 0.0)
    r_weight: float = 1.0
    discount: float = 0.9
    alpha: float = 2.0
    iterations: int = 100

    def __post_init__(self) -> None:
        if not self.tau > 0.0:
            raise ValueError(f"tau must be positive, got {self.tau}")
        if not self.k_v > 0.0:
            raise ValueError(f"k_v must be positive, got {self.k_v}")
        if not self.v_ref > 0.0:
            raise ValueError(f"v_ref must be positive, got {self.v_ref}")
        if len(self.q_diag) != N_STATES or min(self.q_diag) < 0.0:
            raise ValueError(f"q_diag must be {N_STATES} non-negative numbers, got {self.q_diag}")
        if not self.r_weight > 0.0:
            raise ValueError(f"r_weight must be positive, got {self.r_weight}")
        if not 0.0 < self.discount <= 1.0:
            raise ValueError(f"discount must be in (0, 1], got {self.discount}")
        if not self.alpha > 1.0:
            raise ValueError(f"alpha must be > 1, got {self.alpha}")
        if self.iterations < 1:
            raise ValueError(f"iterations must be >= 1, got {self.iterations}")

    @property
    def Q(self) -> NDArray[np.float64]:
        """State weight ``Q = diag(q_diag)``, (5, 5)."""
        return np.diag(np.asarray(self.q_diag, dtype=float))

    @property
    def R(self) -> NDArray[np.float64]:
        """Input weight ``R``, (1, 1)."""
        return np.array([[float(self.r_weight)]])

    def modes(self) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
        """The discrete modes ``[(Phi_0, Gamma_0), (Phi_1, Gamma_1)]`` of these parameters."""
        return hybrid_model(self.tau, self.k_v, self.v_ref, self.r_minus_cs, self.r_minus_cd)

    def as_dict(self) -> dict:
        """The parameters as a JSON-serialisable dict (used for cache keys)."""
        d = asdict(self)
        d["q_diag"] = [float(q) for q in self.q_diag]
        return d


THESIS_PARAMS = TrackingParams()
"""The parameters of §3.3.4 (with the buffer rates' signs corrected, see module docstring)."""


def continuous_model(
    k_v: float, v_ref: float, r_minus_cs: float, r_minus_cd: float
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Continuous-time matrices ``[(A_0, B_0), (A_1, B_1)]`` of §3.3.3.

    Parameters
    ----------
    k_v : float
        Stop-mode velocity settling rate, 1/s, positive.
    v_ref : float
        Reference speed, m/s, positive.
    r_minus_cs, r_minus_cd : float
        Net buffer inflow ``r - c`` in stop and drive, data units/s.

    Returns
    -------
    list of (A, B)
        ``A`` is (5, 5), ``B`` is (5, 1); index 0 is stop, 1 is drive.
    """
    if not k_v > 0.0:
        raise ValueError(f"k_v must be positive, got {k_v}")
    if not v_ref > 0.0:
        raise ValueError(f"v_ref must be positive, got {v_ref}")
    a0 = np.zeros((N_STATES, N_STATES))
    a0[0, 1] = 1.0  # dDelta/dt = phi
    a0[1, 1] = -k_v  # dphi/dt = -k_v (phi + v_ref)
    a0[1, 4] = -k_v * v_ref
    a0[2, 0] = 1.0  # dDelta_I/dt = Delta
    a0[3, 4] = r_minus_cs  # dz/dt = r - c_s
    b0 = np.zeros((N_STATES, 1))
    a1 = np.zeros((N_STATES, N_STATES))
    a1[0, 1] = 1.0
    a1[2, 0] = 1.0
    a1[3, 4] = r_minus_cd  # dz/dt = r - c_d
    b1 = np.zeros((N_STATES, 1))
    b1[1, 0] = 1.0  # dphi/dt = u
    return [(a0, b0), (a1, b1)]


def discretise(
    a: NDArray[np.float64], b: NDArray[np.float64], tau: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-order-hold discretisation ``Phi = e^{A tau}``, ``Gamma = int_0^tau e^{A s} ds B``.

    Both come from one exponential of the augmented matrix ``[[A, B], [0, 0]] tau``, whose
    top-left block is ``Phi`` and top-right block is ``Gamma`` (exact, no quadrature).

    Parameters
    ----------
    a : (n, n) ndarray
        Continuous state matrix, 1/s.
    b : (n, m) ndarray
        Continuous input matrix.
    tau : float
        Sampling time, s, positive.

    Returns
    -------
    Phi : (n, n) ndarray
    Gamma : (n, m) ndarray
    """
    if not tau > 0.0:
        raise ValueError(f"tau must be positive, got {tau}")
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = b.shape
    if a.shape != (n, n):
        raise ValueError(f"a must be ({n}, {n}) to match b {b.shape}, got {a.shape}")
    aug = np.zeros((n + m, n + m))
    aug[:n, :n] = a
    aug[:n, n:] = b
    e = expm(aug * tau)
    return e[:n, :n].copy(), e[:n, n:].copy()


def hybrid_model(
    tau: float, k_v: float, v_ref: float, r_minus_cs: float, r_minus_cd: float
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """Discrete switched linear model ``x[n+1] = Phi_sigma x[n] + Gamma_sigma u[n]`` (§3.3.3).

    Parameters
    ----------
    tau : float
        Sampling time, s (thesis: 0.1).
    k_v : float
        Stop-mode velocity settling rate, 1/s (thesis: 100).
    v_ref : float
        Reference speed, m/s (thesis: 1).
    r_minus_cs : float
        Net buffer inflow when stopped, data units/s (negative: the buffer drains).
    r_minus_cd : float
        Net buffer inflow when driving, data units/s (positive: the buffer fills).

    Returns
    -------
    list of (Phi, Gamma)
        ``[(Phi_0, Gamma_0), (Phi_1, Gamma_1)]``, index 0 = stop, 1 = drive; ``Phi`` is
        (5, 5) and ``Gamma`` is (5, 1).

    Examples
    --------
    >>> (phi0, g0), (phi1, g1) = hybrid_model(0.1, 100.0, 1.0, -1.0, 1.0)
    >>> float(phi1[3, 4]), float(g1[1, 0])
    (0.1, 0.1)
    """
    return [discretise(a, b, tau) for a, b in continuous_model(k_v, v_ref, r_minus_cs, r_minus_cd)]


# ---------------------------------------------------------------------------------------
# The controller: a table of quadratic forms, modes and feedback gains (§3.3.3, "Resulting
# Controller").
# ---------------------------------------------------------------------------------------

CONTROLLER_FORMAT = 1
"""Version of the ``.npz`` layout written by :meth:`TrackingController.save`."""

POLICIES = ("thesis", "sequence", "lookahead")
"""How a controller table is derived from the kept matrices (see :meth:`TrackingController.from_rdp`)."""


@dataclass(frozen=True)
class TrackingController:
    """Communication-aware tracking controller as a look-up table (§3.3.3).

    At state ``x`` the entry ``kappa* = argmin_kappa x^T M_kappa x`` is selected; the mode
    is ``sigma_kappa*`` and the input ``u = -L_kappa* x``.

    Attributes
    ----------
    matrices : (N, 5, 5) ndarray
        The quadratic forms ``M_kappa`` compared at ``x``.
    modes : (N,) ndarray of int
        Mode of each entry, 0 = stop, 1 = drive.
    gains : (N, 5) ndarray
        Feedback gain of each entry (zero for stop entries, where the input has no effect).
    meta : dict
        What the table was made from (parameters, policy), JSON-serialisable.
    """

    matrices: NDArray[np.float64]
    modes: NDArray[np.int64]
    gains: NDArray[np.float64]
    meta: dict

    def __post_init__(self) -> None:
        m = np.asarray(self.matrices, dtype=float)
        if m.ndim != 3 or m.shape[1:] != (N_STATES, N_STATES) or m.shape[0] < 1:
            raise ValueError(f"matrices must be (N, {N_STATES}, {N_STATES}), got {m.shape}")
        modes = np.asarray(self.modes, dtype=np.int64)
        gains = np.asarray(self.gains, dtype=float).reshape(m.shape[0], N_STATES)
        if modes.shape != (m.shape[0],) or not np.isin(modes, (STOP, DRIVE)).all():
            raise ValueError(f"modes must be {m.shape[0]} values in {{0, 1}}")
        object.__setattr__(self, "matrices", m)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "gains", gains)
        object.__setattr__(self, "_flat", m.reshape(m.shape[0], -1))

    def __len__(self) -> int:
        return int(self.matrices.shape[0])

    def select(self, x: ArrayLike) -> int:
        """Index ``kappa*`` of the table entry that is smallest at ``x``, shape (5,)."""
        xa = np.asarray(x, dtype=float).reshape(N_STATES)
        return int(np.argmin(self._flat @ np.outer(xa, xa).reshape(-1)))  # type: ignore[attr-defined]

    def value(self, x: ArrayLike) -> float:
        """``min_kappa x^T M_kappa x`` at a state ``x``, shape (5,)."""
        xa = np.asarray(x, dtype=float).reshape(N_STATES)
        return float(np.min(self._flat @ np.outer(xa, xa).reshape(-1)))  # type: ignore[attr-defined]

    def act(self, x: ArrayLike) -> tuple[int, float]:
        """Mode and input at state ``x = (Delta, phi, Delta_I, z, 1)``.

        Parameters
        ----------
        x : (5,) array_like
            Lag (m), relative velocity (m/s), integral of the lag (m s), buffer (data units)
            and the constant 1.

        Returns
        -------
        sigma : int
            0 = stop, 1 = drive.
        u : float
            Relative acceleration, m/s^2 (0 in stop).
        """
        xa = np.asarray(x, dtype=float).reshape(N_STATES)
        i = self.select(xa)
        return int(self.modes[i]), float(-self.gains[i] @ xa)

    def act_many(self, x: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        """Vectorised :meth:`act` for states ``x`` of shape (M, 5)."""
        xa = np.asarray(x, dtype=float).reshape(-1, N_STATES)
        w = (xa[:, :, None] * xa[:, None, :]).reshape(xa.shape[0], -1)
        i = np.argmin(w @ self._flat.T, axis=1)  # type: ignore[attr-defined]
        return self.modes[i], -np.einsum("mi,mi->m", self.gains[i], xa)

    def save(self, path: str | Path) -> Path:
        """Write the table to an ``.npz`` file (no pickles); returns the path written."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        with open(p, "wb") as fh:
            np.savez(
                fh,
                format=np.array(CONTROLLER_FORMAT),
                matrices=self.matrices,
                modes=self.modes,
                gains=self.gains,
                meta=np.array(json.dumps(self.meta, sort_keys=True)),
            )
        return p

    @classmethod
    def load(cls, path: str | Path) -> "TrackingController":
        """Read a table written by :meth:`save`."""
        with np.load(Path(path), allow_pickle=False) as data:
            fmt = int(data["format"])
            if fmt != CONTROLLER_FORMAT:
                raise ValueError(f"path holds controller format {fmt}, expected {CONTROLLER_FORMAT}")
            return cls(
                matrices=np.array(data["matrices"]),
                modes=np.array(data["modes"]),
                gains=np.array(data["gains"]),
                meta=json.loads(str(data["meta"])),
            )

    @classmethod
    def from_rdp(
        cls,
        result: RDPResult,
        modes: Sequence[tuple[NDArray[np.float64], NDArray[np.float64]]],
        Q: ArrayLike,
        R: ArrayLike,
        *,
        policy: str = "thesis",
        meta: dict | None = None,
    ) -> "TrackingController":
        """Build the table from the kept matrices of relaxed value iteration.

        The value function is used as computed, ``V_k(x) = min_kappa x^T P_kappa x`` over the
        kept matrices ``P_kappa`` (which are ``alpha_low`` times the costs of their switching
        sequences, since Algorithm 1 keeps the lower versions; ``V_k`` approximates ``V*``
        within ``[alpha_low, alpha_high]``).

        Parameters
        ----------
        result : RDPResult
            Output of :func:`commflock.agents.tracking.rdp.iteration.relaxed_value_iteration`.
        modes : sequence of (Phi, Gamma)
            The discrete modes the result was computed for.
        Q : (5, 5) array_like
            State weight of (3.6) (used by ``"lookahead"``).
        R : array_like or float
            Input weight of (3.6).
        policy : {"thesis", "sequence", "lookahead"}
            ``"thesis"``: the entries are the ``P_kappa``, ``sigma`` is the first mode of the
            sequence and ``L`` comes from (3.9) with ``P_kappa`` substituted for ``P[n+1]``
            (as in §3.3.3, with the discount: ``L = lambda (R + lambda Gamma^T P Gamma)^{-1}
            Gamma^T P Phi``). ``"sequence"``: same entries and modes, but ``L`` is the gain that
            sequence itself applies at its first step (from the matrix it was propagated
            from). ``"lookahead"``: one step of (3.7) on ``V_k``, i.e. ``argmin_{sigma, u}
            l(x, u) + lambda V_k(f(x, u, sigma))``; the table has an entry for every pair of a
            kept matrix and a mode.
        meta : dict, optional
            Extra JSON-serialisable information stored with the table.
        """
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
        lam = result.discount
        costs = np.asarray(result.matrices, dtype=float)
        checked = [(np.asarray(p, dtype=float), np.asarray(g, dtype=float).reshape(-1, 1)) for p, g in modes]
        info = {"policy": policy, "n_kept": int(costs.shape[0]), **(meta or {})}
        if policy == "lookahead":
            mats, gains = propagate(costs, checked, Q, R, lam)
            n_modes = len(checked)
            mode_idx = np.repeat(np.arange(n_modes), costs.shape[0])
            return cls(mats.reshape(-1, N_STATES, N_STATES), mode_idx, gains.reshape(-1, N_STATES), info)
        first = np.asarray(result.first_modes, dtype=np.int64)
        if policy == "sequence":
            gains = np.asarray(result.gains, dtype=float).reshape(-1, N_STATES)
        else:
            gains = np.zeros((costs.shape[0], N_STATES))
            for s, (phi, gamma) in enumerate(checked):
                sel = first == s
                if sel.any():
                    _, g = propagate(costs[sel], [(phi, gamma)], np.zeros((N_STATES, N_STATES)), R, lam)
                    gains[sel] = g[0].reshape(-1, N_STATES)
        return cls(costs, first, gains, info)


def synthesise(
    params: TrackingParams = THESIS_PARAMS, *, policy: str = "thesis"
) -> tuple[TrackingController, RDPResult]:
    """Run relaxed value iteration for ``params`` and build the controller table.

    Parameters
    ----------
    params : TrackingParams
        Model, cost and relaxation parameters (default: those of §3.3.4).
    policy : str
        See :meth:`TrackingController.from_rdp`.

    Returns
    -------
    controller : TrackingController
    result : RDPResult
        The full output of Algorithm 1 (``N_k`` history, criterion, counters).
    """
    result = _run_rdp(params)
    return controller_from_result(result, params, policy=policy), result


def _run_rdp(params: TrackingParams) -> RDPResult:
    """Algorithm 1 for ``params``; the result remembers what it was computed for."""
    result = relaxed_value_iteration(
        params.modes(),
        params.Q,
        params.R,
        alpha_low=1.0 / params.alpha,
        alpha_high=params.alpha,
        discount=params.discount,
        iterations=params.iterations,
        progress=_synthesis_progress(),
    )
    result.meta = _cache_meta(params)
    return result


SDP_TOL = 1e-6
"""Relative tolerance of the discarding test (the default of :func:`relaxed_value_iteration`)."""


def _cache_meta(params: TrackingParams, tol: float = SDP_TOL) -> dict:
    meta = {"params": params.as_dict(), "rdp": RDP_CACHE_VERSION}
    if tol != SDP_TOL:  # the default stays out of the key: caches made before remain valid
        meta["tol"] = float(tol)
    return meta


def controller_from_result(
    result: RDPResult, params: TrackingParams, *, policy: str = "thesis"
) -> TrackingController:
    """The controller table of ``policy`` for a result computed with ``params``."""
    meta = {"params": params.as_dict(), "n_k_final": int(result.n_k[-1])}
    return TrackingController.from_rdp(
        result, params.modes(), params.Q, params.R, policy=policy, meta=meta
    )


def default_cache_dir() -> Path:
    """``$COMMFLOCK_CACHE_DIR/tracking`` if set, else ``~/.cache/commflock/tracking``."""
    root = os.environ.get("COMMFLOCK_CACHE_DIR")
    base = Path(root) if root else Path.home() / ".cache" / "commflock"
    return base / "tracking"


RDP_CACHE_VERSION = 2
"""Bumped whenever a change to :mod:`commflock.agents.tracking.rdp` changes its results (invalidates caches)."""


def cache_key(params: TrackingParams, tol: float = SDP_TOL) -> str:
    """Hash of every parameter that affects the synthesis (16 hex digits)."""
    blob = json.dumps(_cache_meta(params, tol), sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _synthesis_progress():
    """A progress line on a terminal while relaxed DP runs (it takes seconds; cached after)."""
    import sys

    if not sys.stderr.isatty():
        return None

    def show(k: int, total: int, kept: int) -> None:
        end = "\n" if k >= total else ""
        sys.stderr.write(f"\rsynthesising the tracking controller (relaxed DP): iteration {k}/{total}{end}")
        sys.stderr.flush()

    return show


def rdp_or_load(params: TrackingParams = THESIS_PARAMS, cache_dir: str | Path | None = None) -> RDPResult:
    """The relaxed-value-iteration result for ``params``: from ``cache_dir`` when computed
    before (file ``rdp-<hash>.npz`` whose stored parameters equal ``params``), otherwise
    computed now and saved there.

    Parameters
    ----------
    params : TrackingParams
        Model, cost and relaxation parameters.
    cache_dir : path, optional
        Directory of cached results; default :func:`default_cache_dir`.
    """
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    cached = _cached(params, directory)
    if cached is not None:
        return cached
    result = _run_rdp(params)
    _store(result, params, directory)
    return result


def _cached(params: TrackingParams, directory: Path, tol: float = SDP_TOL) -> RDPResult | None:
    """The cached result for ``params``, or None."""
    path = directory / f"rdp-{cache_key(params, tol)}.npz"
    if not path.exists():
        return None
    try:
        cached = RDPResult.load(path)
    except (OSError, ValueError, KeyError):
        return None  # unreadable: compute again
    # the file name is a hash: serve the file only if it says it was made for these
    # parameters (rates, tau, Q, R, lambda, alpha, iterations, tolerance)
    same = json.dumps(cached.meta, sort_keys=True) == json.dumps(_cache_meta(params, tol), sort_keys=True)
    return cached if same else None


def _store(result: RDPResult, params: TrackingParams, directory: Path, tol: float = SDP_TOL) -> None:
    """Save ``result`` as the cache entry of ``params`` (written whole, then renamed)."""
    directory.mkdir(parents=True, exist_ok=True)
    key = cache_key(params, tol)
    tmp = directory / f".rdp-{key}.{os.getpid()}.tmp"
    result.save(tmp)
    os.replace(tmp, directory / f"rdp-{key}.npz")


def rdp_iterates_or_load(
    params: TrackingParams,
    counts: Sequence[int],
    cache_dir: str | Path | None = None,
    *,
    tol: float = SDP_TOL,
) -> dict[int, RDPResult]:
    """The relaxed-value-iteration results for ``params`` after each of ``counts`` iterations.

    ``params.iterations`` is ignored. Missing counts are computed by one run of
    :func:`~commflock.agents.tracking.rdp.iteration.relaxed_value_iterates` to the largest
    (the result after ``k`` iterations of a longer run is the result of a run of ``k``),
    and each is cached as :func:`rdp_or_load` would cache it, so either serves the other.

    Parameters
    ----------
    params : TrackingParams
        Model, cost and relaxation parameters.
    counts : sequence of int
        Iteration counts, each ``>= 1``.
    cache_dir : path, optional
        Directory of cached results; default :func:`default_cache_dir`.
    tol : float, optional
        Relative tolerance of the discarding test.

    Returns
    -------
    dict
        ``{k: RDPResult}`` for every ``k`` in ``counts``.
    """
    wanted = sorted({int(k) for k in counts})
    if not wanted or wanted[0] < 1:
        raise ValueError(f"counts must be iteration counts >= 1, got {list(counts)}")
    directory = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    out = {k: _cached(replace(params, iterations=k), directory, tol) for k in wanted}
    missing = {k for k, r in out.items() if r is None}
    if missing:
        last = max(missing)
        for k, result in enumerate(
            relaxed_value_iterates(
                params.modes(), params.Q, params.R, alpha_low=1.0 / params.alpha, alpha_high=params.alpha,
                discount=params.discount, iterations=last, tol=tol, progress=_synthesis_progress(),
            ),
            start=1,
        ):
            if k in missing:
                p_k = replace(params, iterations=k)
                result.meta = _cache_meta(p_k, tol)
                _store(result, p_k, directory, tol)
                out[k] = result
    return out


def synthesise_or_load(
    params: TrackingParams = THESIS_PARAMS,
    cache_dir: str | Path | None = None,
    *,
    policy: str = "thesis",
) -> TrackingController:
    """The controller for ``params``, synthesised or loaded via :func:`rdp_or_load`.

    An agent process calls this (or :meth:`TrackingController.load` on a table saved
    beforehand) instead of running Algorithm 1 at start-up.

    Parameters
    ----------
    params : TrackingParams
        Model, cost and relaxation parameters.
    cache_dir : path, optional
        Directory of cached results; default :func:`default_cache_dir`.
    policy : str
        See :meth:`TrackingController.from_rdp`.
    """
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    return controller_from_result(rdp_or_load(params, cache_dir), params, policy=policy)


# ---------------------------------------------------------------------------------------
# Measured rates: the model's data unit, and one controller table per rate ratio.
# ---------------------------------------------------------------------------------------

RHO_STEP = 0.1
"""Spacing of the grid of ``rho`` (see :class:`LinkRates`) on which tables are synthesised."""


@dataclass(frozen=True)
class LinkRates:
    """The data rate ``r`` and the link capacities ``c_s`` (stopped) and ``c_d`` (driving).

    The data unit of the model
    --------------------------
    The thesis gives the rates only normalised (``r - c_s = -1``, ``r - c_d = +1`` with the
    signs corrected) and weights the buffer by ``Q_zz = 5`` in that unit. For a real link the
    buffer is counted in units of ``D = (c_s - c_d) / 2 * 1 s``, half the extra data one
    second stopped delivers compared with one second driving. Then

        r - c_d = rho,   r - c_s = rho - 2   (units/s),   rho = (r - c_d) / D,

    so the thesis's rates are ``rho = 1``, ``c_s - c_d`` is always the thesis's 2 units/s,
    and only ``rho`` (how the gain of stopping splits into fill while driving and drain while
    stopped) is left to change the problem; ``Q`` stays the thesis's. Why this unit: the
    trade-off ``Q_zz`` sets, lag in metres against data waiting, is then measured in the
    data that stopping clears, as in the thesis; multiplying every rate by the same factor
    changes nothing; and the rates in the model stay O(1) (measured over the radio, about
    +1.1 and -0.9). In a fixed unit (say kbit) the same problem has rates ``(r - c) /
    D_kbit`` times ``D_kbit`` and buffer weight ``Q_zz / D_kbit^2``.

    Attributes
    ----------
    r_bps, c_s_bps, c_d_bps : float
        Data rate, capacity when stopped, capacity when driving; bit/s, non-negative.
    """

    r_bps: float
    c_s_bps: float
    c_d_bps: float

    def __post_init__(self) -> None:
        for name in ("r_bps", "c_s_bps", "c_d_bps"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be a finite non-negative rate in bit/s, got {value}")

    @property
    def stopping_helps(self) -> bool:
        """``c_s > c_d``: the unit ``D`` exists."""
        return self.c_s_bps > self.c_d_bps

    @property
    def in_model(self) -> bool:
        """``c_d < r < c_s``, the regime of §3.3.2 (``0 < rho < 2``)."""
        return self.c_d_bps < self.r_bps < self.c_s_bps

    @property
    def unit_bits(self) -> float:
        """The data unit ``D = (c_s - c_d) / 2 * 1 s``, bits."""
        if not self.stopping_helps:
            raise ValueError(f"no data unit: c_s = {self.c_s_bps} bit/s is not above c_d = {self.c_d_bps} bit/s")
        return 0.5 * (self.c_s_bps - self.c_d_bps)

    @property
    def rho(self) -> float:
        """``(r - c_d) / D``, the fill rate while driving in the model's units/s."""
        return (self.r_bps - self.c_d_bps) / self.unit_bits


def params_for_rho(rho: float, base: TrackingParams = THESIS_PARAMS) -> TrackingParams:
    """``base`` with the buffer rates ``r - c_d = rho`` and ``r - c_s = rho - 2`` units/s.

    Parameters
    ----------
    rho : float
        Normalised fill rate while driving, in (0, 2) (see :class:`LinkRates`); rounded to
        1e-6 so that rates measured to noise share one cache entry per grid point.
    base : TrackingParams
        Everything else (``tau``, ``Q``, ``R``, ``lambda``, ``alpha``, iterations).
    """
    if not 0.0 < rho < 2.0:
        raise ValueError(f"rho must be in (0, 2) (c_d < r < c_s), got {rho}")
    rho = round(float(rho), 6)
    return replace(base, r_minus_cd=rho, r_minus_cs=round(rho - 2.0, 6))


def rho_grid(centre: float, *, half_width: int = 2, step: float = RHO_STEP) -> tuple[float, ...]:
    """Grid points ``k * step`` nearest ``centre`` and ``half_width`` either side, in (0, 2).

    Examples
    --------
    >>> rho_grid(1.07, half_width=1)
    (1.0, 1.1, 1.2)
    """
    if half_width < 0 or not step > 0.0:
        raise ValueError(f"half_width must be >= 0 and step > 0, got {half_width}, {step}")
    k0 = int(round(centre / step))
    points = (round((k0 + k) * step, 6) for k in range(-half_width, half_width + 1))
    return tuple(p for p in points if 0.0 < p < 2.0)


@dataclass(frozen=True)
class ControllerBank:
    """Controller tables synthesised for several ``rho`` (see :class:`LinkRates`).

    Built before launch (synthesis takes seconds); an agent then picks the table nearest the
    ``rho`` of the rates it measured, instead of synthesising inside a control tick.

    Attributes
    ----------
    rhos : tuple of float
        The grid, increasing.
    tables : tuple of TrackingController
        One table per grid point.
    """

    rhos: tuple[float, ...]
    tables: tuple[TrackingController, ...]

    def __post_init__(self) -> None:
        if not self.rhos or len(self.rhos) != len(self.tables):
            raise ValueError("a ControllerBank needs one table per rho, and at least one")
        if list(self.rhos) != sorted(set(self.rhos)):
            raise ValueError(f"rhos must be distinct and increasing, got {self.rhos}")

    @classmethod
    def build(
        cls,
        rhos: Sequence[float],
        base: TrackingParams = THESIS_PARAMS,
        cache_dir: str | Path | None = None,
        *,
        policy: str = "lookahead",
    ) -> "ControllerBank":
        """Synthesise (or load from the cache) a table for each of ``rhos``.

        ``policy`` is a table policy of :data:`POLICIES` (read from ``Pi_k`` after
        ``base.iterations``), or ``"chosen"``: the table the rule of
        :mod:`commflock.agents.tracking.choice` picks (``base.iterations`` ignored).
        """
        from commflock.agents.tracking.choice import CHOSEN, chosen_or_load

        grid = tuple(sorted({round(float(r), 6) for r in rhos}))
        if policy == CHOSEN:
            return cls(grid, tuple(chosen_or_load(params_for_rho(r, base), cache_dir) for r in grid))
        return cls(grid, tuple(synthesise_or_load(params_for_rho(r, base), cache_dir, policy=policy) for r in grid))

    def nearest(self, rho: float) -> int:
        """Index of the table whose ``rho`` is nearest ``rho`` (ties: the lower)."""
        return int(np.argmin(np.abs(np.asarray(self.rhos) - rho)))
