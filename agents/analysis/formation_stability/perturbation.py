"""Perturbed formations run to rest and compared with the start up to a rigid motion (Fig. 4.13)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from commflock.agents.formation.control import formation_map, hexagonal_lattice_defects

__all__ = ["PerturbationOutcome", "largest_attenuated_perturbation", "rigid_alignment", "run_perturbation"]


def rigid_alignment(moving: ArrayLike, target: ArrayLike, *, relabel: bool = False) -> tuple[float, NDArray[np.float64]]:
    """Best rotation + translation of ``moving`` onto ``target`` (Kabsch), and its residual.

    Parameters
    ----------
    moving, target : (N, 2) array_like
        Positions, metres.
    relabel : bool
        Also search the agent correspondence (agents are anonymous, §4.1): a few rounds
        of optimal assignment and re-alignment starting from the given labels.

    Returns
    -------
    residual : float
        Largest distance between an aligned agent and its target, metres.
    aligned : (N, 2) ndarray
        ``moving`` after the rigid motion (rows in the order of ``target`` when relabelled).

    Raises
    ------
    ValueError
        If ``moving`` and ``target`` differ in shape.
    """
    a = np.asarray(moving, dtype=float)
    b = np.asarray(target, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"moving and target must have the same shape, got {a.shape} and {b.shape}")
    order = np.arange(len(a))
    best = (np.inf, a)
    for _ in range(5 if relabel else 1):
        aligned = _kabsch(a[order], b)
        resid = float(np.max(np.hypot(*(aligned - b).T)))
        if resid < best[0] - 1e-15:
            best = (resid, aligned)
        if not relabel:
            break
        cost = np.hypot(*(_kabsch(a[order], b)[:, None, :] - b[None, :, :]).transpose(2, 0, 1))
        rows, cols = linear_sum_assignment(cost)
        new = np.empty_like(order)
        new[cols] = order[rows]
        if np.array_equal(new, order):
            break
        order = new
    return best


def _kabsch(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` rotated and translated (no reflection) to best fit ``b`` in least squares."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    s = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    rot = vt.T @ s @ u.T
    return (a - ca) @ rot.T + cb


@dataclass(frozen=True)
class PerturbationOutcome:
    """What became of a formation with one agent displaced (Fig. 4.13).

    Attributes
    ----------
    r, theta : float
        Displacement, metres, and its direction, radians.
    attenuated : bool
        The formation ended as a hexagonal lattice formation (Definition 5, within
        ``tol``) congruent to the original up to a rigid motion and relabelling (agents are
        anonymous, §4.1).
    returned_to_site : bool
        Congruent without relabelling: the displaced agent came back to its own site.
    lattice : bool
        The final positions satisfy Definition 5 within ``tol``.
    outcome : str
        ``"restored"`` (near the original shape), ``"converged"`` (stopped moving),
        ``"settled"`` (the shape stopped changing while the group still moves as a rigid
        body — a travelling defect) or ``"unsettled"`` (``n_steps`` ran out).
    steps : int
        Iterations run.
    shape_residual : float
        Largest deviation from the original after the best rigid motion (relabelled), m.
    final_speed : float
        Displacement of the centroid in the last step, metres per iteration (non-zero
        for a travelling defect although ``φ ≡ 1``).
    min_separation : float
        Smallest inter-agent distance seen over the run, metres.
    defects : list of (int, str)
        Definition-5 defects of the final positions.
    trajectory : (T + 1, N, 2) ndarray or None
        Positions per iteration when recorded.
    """

    r: float
    theta: float
    attenuated: bool
    returned_to_site: bool
    lattice: bool
    outcome: str
    steps: int
    shape_residual: float
    final_speed: float
    min_separation: float
    defects: list[tuple[int, str]] = field(default_factory=list)
    trajectory: NDArray[np.float64] | None = None


def run_perturbation(
    base: ArrayLike,
    index: int,
    r: float,
    theta: float,
    d: float = 1.0,
    *,
    n_steps: int = 300,
    tol: float = 1e-3,
    settle: float = 1e-4,
    check_every: int = 5,
    record: bool = False,
    full_run: bool = False,
    rules: str = "extended",
) -> PerturbationOutcome:
    """Displace agent ``index`` of a stationary formation by ``r`` in direction ``theta`` and run.

    Iterates :func:`commflock.agents.formation.control.formation_map` with ``φ ≡ 1`` (``k_φ = 0``) and
    everybody sensing everybody. Stops when no agent moves more than ``1e-9 d``; or,
    every ``check_every`` steps, when the shape is within ``settle · d`` of the original
    (restored) or has changed less than ``1e-7 d`` since the last check (settled
    elsewhere); or after ``n_steps``.

    Parameters
    ----------
    base : (N, 2) array_like
        The unperturbed formation (a fixed point of the map), metres.
    index : int
        Agent to displace.
    r : float
        Displacement, metres.
    theta : float
        Direction, radians.
    d : float
        Inter-agent distance, metres.
    n_steps : int
        Iteration limit.
    tol : float
        Tolerance, metres, for Definition 5 and the congruence test of the verdict.
    settle : float
        Early-out shape tolerance, in units of ``d``.
    check_every : int
        Steps between early-out checks.
    record : bool
        Keep the trajectory.
    full_run : bool
        Run all ``n_steps`` (no early out), e.g. for plotting.
    rules : {"extended", "literal"}
        Rule set of :func:`commflock.agents.formation.control.formation_step`.

    Raises
    ------
    ValueError
        If ``index`` is out of range, ``r`` negative, ``n_steps`` or ``check_every`` < 1.
    """
    x0 = np.asarray(base, dtype=float)
    if not 0 <= index < len(x0):
        raise ValueError(f"index must be in [0, {len(x0)}), got {index}")
    if r < 0:
        raise ValueError(f"r must be >= 0, got {r}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    x = x0.copy()
    x[index] += r * np.array([np.cos(theta), np.sin(theta)])
    traj = [x.copy()] if record else None
    min_sep = _min_separation(x)
    outcome = "unsettled"
    last_check = x.copy()
    speed = 0.0
    steps = 0
    for steps in range(1, n_steps + 1):
        nxt = formation_map(x, d, rules=rules)
        move = float(np.max(np.hypot(*(nxt - x).T)))
        speed = float(np.hypot(*(nxt.mean(axis=0) - x.mean(axis=0))))
        x = nxt
        min_sep = min(min_sep, _min_separation(x))
        if traj is not None:
            traj.append(x.copy())
        if move <= 1e-9 * d and not full_run:
            outcome = "converged"
            break
        if full_run or steps % check_every:
            continue
        if move < settle * d and rigid_alignment(x, x0, relabel=True)[0] <= settle * d:
            outcome = "restored"
            break
        if rigid_alignment(x, last_check)[0] <= 1e-7 * d:
            outcome = "settled"
            break
        last_check = x.copy()
    defects = hexagonal_lattice_defects(x, d, tol)
    own, _ = rigid_alignment(x, x0)
    shape, _ = rigid_alignment(x, x0, relabel=True)
    lattice = not defects
    return PerturbationOutcome(
        r=float(r),
        theta=float(theta),
        attenuated=bool(lattice and shape <= tol),
        returned_to_site=bool(lattice and own <= tol),
        lattice=lattice,
        outcome=outcome,
        steps=steps,
        shape_residual=shape,
        final_speed=speed,
        min_separation=min_sep,
        defects=defects,
        trajectory=None if traj is None else np.array(traj),
    )


def largest_attenuated_perturbation(
    base: ArrayLike,
    index: int,
    theta: float,
    d: float = 1.0,
    *,
    r_lo: float = 0.3,
    r_hi: float = 1.5,
    scan_step: float = 0.1,
    iterations: int = 5,
    **run_params,
) -> tuple[float, float]:
    """Largest displacement in direction ``theta`` below which every displacement is attenuated.

    Scans ``r = r_lo, r_lo + scan_step, ...`` (in units of ``d``) up to ``r_hi`` for the first
    displacement that is not attenuated, then bisects between it and the last attenuated
    one. (A scan first, because attenuation need not be monotone in ``r``: beyond the first
    failure a larger displacement can be attenuated again, e.g. when the displaced agent
    swaps places with a neighbour.)

    Parameters
    ----------
    base, index, theta, d
        As in :func:`run_perturbation`.
    r_lo, r_hi, scan_step : float
        Scan range and step, units of ``d``.
    iterations : int
        Bisection steps after the scan (bracket width ``scan_step / 2**iterations``).
    **run_params
        Passed to :func:`run_perturbation`.

    Returns
    -------
    (float, float)
        ``(r_ok, r_fail)``, metres: attenuated at ``r_ok`` (and at all scanned ``r`` below),
        not at ``r_fail``. ``r_fail`` is ``inf`` when the whole scan is attenuated.

    Raises
    ------
    ValueError
        If ``r_lo·d`` is not attenuated, or the range or step is invalid.
    """
    if not 0 <= r_lo < r_hi:
        raise ValueError(f"need 0 <= r_lo < r_hi, got r_lo={r_lo}, r_hi={r_hi}")
    if not scan_step > 0:
        raise ValueError(f"scan_step must be > 0, got {scan_step}")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")

    def ok(r: float) -> bool:
        return run_perturbation(base, index, r, theta, d, **run_params).attenuated

    if not ok(r_lo * d):
        raise ValueError(f"r_lo={r_lo} d is not attenuated in direction {theta}")
    lo, hi = r_lo * d, float("inf")
    for r in np.arange(r_lo + scan_step, r_hi + 1e-9, scan_step) * d:
        if ok(float(r)):
            lo = float(r)
        else:
            hi = float(r)
            break
    if not np.isfinite(hi):
        return lo, hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _min_separation(x: NDArray[np.float64]) -> float:
    diff = x[:, None, :] - x[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    np.fill_diagonal(dist, np.inf)
    return float(dist.min())
