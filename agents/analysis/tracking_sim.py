"""Closed-loop simulation of communication-aware tracking (thesis §3.3.4).

The controller acts every ``tau`` seconds on the sampled state; between samples the
continuous dynamics of :mod:`commflock.agents.tracking.model` are integrated exactly over ``substeps``
sub-intervals (zero-order hold), with the buffer clamped at ``z >= 0`` after every
sub-interval (the model of §3.3.3 lets ``z`` go negative; a real buffer cannot). The
disturbances of §3.3.4 are available: data dropped into the buffer at given times, and
white Gaussian noise on the stop-mode capacity ``c_s`` (one draw per controller sample,
held over it).

A kinematic unicycle can be driven along a reference path with the time scaling
(3.4)–(3.5), ``ds/dt = gamma = 1 + phi / v_ref``, ``v = gamma v_ref``,
``omega = gamma omega_ref(s)``, to place the simulated robot in the plane (Fig. 3.11).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.tracking.rdp.riccati import riccati_gain, riccati_step
from commflock.agents.tracking.model import DRIVE, N_STATES, STOP, TrackingParams, continuous_model, discretise

__all__ = [
    "Policy",
    "Disturbances",
    "SimResult",
    "simulate",
    "drive_lqr_gain",
    "never_stop_policy",
    "stop_when_buffered_policy",
    "Path2D",
    "unicycle_path",
    "limit_cycle",
    "summarise",
]

Policy = Callable[[NDArray[np.float64]], tuple[int, float]]
"""A controller: ``policy(x) -> (sigma, u)`` for the sampled state ``x`` (5,)."""


@dataclass(frozen=True)
class Disturbances:
    """Disturbances of §3.3.4.

    Attributes
    ----------
    extra_data : tuple of (float, float)
        ``(t, amount)`` pairs: at time ``t`` (s) ``amount`` data units are added to the
        buffer.
    cs_noise_std : float
        Standard deviation of zero-mean white Gaussian noise added to ``c_s`` while stopped,
        data units/s; one draw per controller sample.
    seed : int
        Seed of the noise.
    """

    extra_data: tuple[tuple[float, float], ...] = ()
    cs_noise_std: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.cs_noise_std < 0.0:
            raise ValueError(f"cs_noise_std must be non-negative, got {self.cs_noise_std}")
        for t, amount in self.extra_data:
            if t < 0.0 or amount < 0.0:
                raise ValueError(f"extra_data entries must be non-negative, got {(t, amount)}")


@dataclass
class SimResult:
    """A simulated trajectory.

    Attributes
    ----------
    t : (M + 1,) ndarray
        Sample times, s (``M`` controller steps).
    x : (M + 1, 5) ndarray
        States at the sample times.
    mode : (M,) ndarray of int
        Mode applied over each sample interval.
    u : (M,) ndarray
        Input applied over each sample interval, m/s^2.
    t_fine, x_fine, mode_fine : ndarray
        The same on the integration grid (``substeps`` points per sample interval).
    params : TrackingParams
        Parameters simulated.
    """

    t: NDArray[np.float64]
    x: NDArray[np.float64]
    mode: NDArray[np.int64]
    u: NDArray[np.float64]
    t_fine: NDArray[np.float64]
    x_fine: NDArray[np.float64]
    mode_fine: NDArray[np.int64]
    params: TrackingParams = field(repr=False)

    @property
    def delta(self) -> NDArray[np.float64]:
        """Lag ``Delta`` at the fine grid, m."""
        return self.x_fine[:, 0]

    @property
    def z(self) -> NDArray[np.float64]:
        """Buffer size at the fine grid, data units."""
        return self.x_fine[:, 3]


def simulate(
    policy: Policy,
    params: TrackingParams,
    duration: float,
    *,
    x0: ArrayLike | None = None,
    disturbances: Disturbances | None = None,
    substeps: int = 100,
) -> SimResult:
    """Simulate the sampled-data closed loop.

    Parameters
    ----------
    policy : callable
        ``policy(x) -> (sigma, u)``, evaluated every ``params.tau`` seconds.
    params : TrackingParams
        Model parameters (``tau``, ``k_v``, ``v_ref``, buffer rates).
    duration : float
        Simulated time, s; rounded down to whole samples.
    x0 : (5,) array_like, optional
        Initial state; default ``(0, 0, 0, 0, 1)``: perfect tracking, empty buffer. The last
        entry must be 1.
    disturbances : Disturbances, optional
        Extra data and capacity noise; default none.
    substeps : int, optional
        Integration sub-intervals per sample, ``>= 1``.

    Returns
    -------
    SimResult
    """
    if not duration > 0.0:
        raise ValueError(f"duration must be positive, got {duration}")
    if substeps < 1:
        raise ValueError(f"substeps must be >= 1, got {substeps}")
    dist = disturbances or Disturbances()
    x = np.array([0.0, 0.0, 0.0, 0.0, 1.0]) if x0 is None else np.asarray(x0, dtype=float).copy()
    if x.shape != (N_STATES,) or x[4] != 1.0:
        raise ValueError(f"x0 must be 5 numbers ending in 1, got {x}")
    tau = params.tau
    steps = int(np.floor(duration / tau + 1e-9))
    if steps < 1:
        raise ValueError(f"duration must cover at least one sample of tau={tau}, got {duration}")
    h = tau / substeps
    cont = continuous_model(params.k_v, params.v_ref, params.r_minus_cs, params.r_minus_cd)
    sub = [discretise(a, b, h) for a, b in cont]
    # transition over j = 1..substeps sub-intervals: x_j = F_j x_0 + G_j u
    powers = []
    for phi_h, gamma_h in sub:
        f = np.empty((substeps, N_STATES, N_STATES))
        g = np.empty((substeps, N_STATES))
        f_j, g_j = np.eye(N_STATES), np.zeros(N_STATES)
        for j in range(substeps):
            f_j, g_j = phi_h @ f_j, phi_h @ g_j + gamma_h[:, 0]
            f[j], g[j] = f_j, g_j
        powers.append((f, g))
    rates = (params.r_minus_cs, params.r_minus_cd)
    rng = np.random.default_rng(dist.seed)
    events = sorted(dist.extra_data)
    next_event = 0
    offsets = h * np.arange(1, substeps + 1)

    t_s = np.arange(steps + 1) * tau
    xs = np.empty((steps + 1, N_STATES))
    modes = np.empty(steps, dtype=np.int64)
    us = np.empty(steps)
    x_fine = np.empty((steps * substeps + 1, N_STATES))
    mode_fine = np.empty(steps * substeps + 1, dtype=np.int64)
    t_fine = np.arange(steps * substeps + 1) * h
    x_fine[0] = x
    xs[0] = x
    for n in range(steps):
        sigma, u = policy(x.copy())
        sigma = int(sigma)
        if sigma not in (STOP, DRIVE):
            raise ValueError(f"policy returned mode {sigma}, expected 0 or 1")
        u = float(u) if sigma == DRIVE else 0.0
        modes[n] = sigma
        us[n] = u
        f, g = powers[sigma]
        block = f @ x + g * u  # (substeps, 5); the buffer column is redone below
        rate = rates[sigma]
        if sigma == STOP and dist.cs_noise_std > 0.0:
            rate -= rng.normal(0.0, dist.cs_noise_std)  # c_s + noise drains that much more
        t0 = t_s[n]
        if next_event < len(events) and events[next_event][0] <= t0 + tau + 1e-12:
            z = x[3]  # an event inside this interval: step the buffer one sub-interval at a time
            for j in range(substeps):
                z = max(z + rate * h, 0.0)
                while next_event < len(events) and events[next_event][0] <= t0 + offsets[j] + 1e-12:
                    z += events[next_event][1]
                    next_event += 1
                block[j, 3] = z
        else:  # linear in time, so clamping each sub-interval = clamping the line
            block[:, 3] = np.maximum(x[3] + rate * offsets, 0.0)
        block[:, 4] = 1.0
        x_fine[n * substeps + 1 : (n + 1) * substeps + 1] = block
        mode_fine[n * substeps : (n + 1) * substeps] = sigma
        x = block[-1].copy()
        xs[n + 1] = x
    mode_fine[-1] = modes[-1]
    return SimResult(t_s, xs, modes, us, t_fine, x_fine, mode_fine, params)


def drive_lqr_gain(params: TrackingParams, *, iterations: int = 2000) -> NDArray[np.float64]:
    """Discounted LQ gain of the drive mode alone (never stopping), shape (5,).

    Iterates the discounted Riccati step (3.8) with ``sigma = 1`` from ``P = 0``. In drive
    the buffer and the constant do not affect the motion, so the gain acts on
    ``(Delta, phi, Delta_I)`` only.
    """
    (phi, gamma) = params.modes()[DRIVE]
    p = np.zeros((N_STATES, N_STATES))
    for _ in range(iterations):
        p_next = riccati_step(p, phi, gamma, params.Q, params.R, params.discount)
        if np.max(np.abs(p_next - p)) <= 1e-12 * max(1.0, float(np.max(np.abs(p_next)))):
            p = p_next
            break
        p = p_next
    return riccati_gain(p, phi, gamma, params.R, params.discount)[0]


def never_stop_policy(params: TrackingParams) -> Policy:
    """Naive policy: always drive, tracking the reference with :func:`drive_lqr_gain`."""
    gain = drive_lqr_gain(params)

    def policy(x: NDArray[np.float64]) -> tuple[int, float]:
        return DRIVE, float(-gain @ x)

    return policy


def stop_when_buffered_policy(params: TrackingParams, *, threshold: float = 0.0) -> Policy:
    """Naive policy: stop whenever the buffer holds more than ``threshold``, else drive with
    :func:`drive_lqr_gain`."""
    if threshold < 0.0:
        raise ValueError(f"threshold must be non-negative, got {threshold}")
    gain = drive_lqr_gain(params)

    def policy(x: NDArray[np.float64]) -> tuple[int, float]:
        if x[3] > threshold:
            return STOP, 0.0
        return DRIVE, float(-gain @ x)

    return policy


@dataclass(frozen=True)
class Path2D:
    """A robot's planar trajectory with its reference (Fig. 3.11).

    Attributes
    ----------
    t : (M,) ndarray
        Time, s.
    q : (M, 2) ndarray
        Robot position ``(q1, q2)``, m.
    theta : (M,) ndarray
        Heading, rad (``dq1/ds = v sin theta``, ``dq2/ds = v cos theta`` as in §3.3.2).
    s : (M,) ndarray
        Path parameter reached, s (the reference time the robot is at).
    q_ref : (M, 2) ndarray
        Reference position at time ``t``, m.
    """

    t: NDArray[np.float64]
    q: NDArray[np.float64]
    theta: NDArray[np.float64]
    s: NDArray[np.float64]
    q_ref: NDArray[np.float64]


def _along_path(
    s: NDArray[np.float64], v_ref: float, omega_ref: Callable[[NDArray[np.float64]], NDArray[np.float64]]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Integrate ``dq1 = v_ref sin(theta) ds``, ``dq2 = v_ref cos(theta) ds``,
    ``dtheta = omega_ref(s) ds`` over the path-parameter samples ``s`` (midpoint rule)."""
    q = np.zeros((s.size, 2))
    theta = np.zeros(s.size)
    ds = np.diff(s)
    s_mid = s[:-1] + 0.5 * ds
    om = np.asarray(omega_ref(s), dtype=float) * np.ones_like(s)
    om_mid = np.asarray(omega_ref(s_mid), dtype=float) * np.ones_like(s_mid)
    theta[1:] = np.cumsum(om_mid * ds)
    th_mid = theta[:-1] + 0.5 * ds * om[:-1]
    q[1:, 0] = np.cumsum(v_ref * np.sin(th_mid) * ds)
    q[1:, 1] = np.cumsum(v_ref * np.cos(th_mid) * ds)
    return q, theta


def unicycle_path(
    sim: SimResult,
    omega_ref: Callable[[NDArray[np.float64]], NDArray[np.float64]] = lambda s: np.sin(0.8 * s),
    *,
    every: int = 1,
) -> Path2D:
    """Place the simulated robot in the plane: a kinematic unicycle under the time scaling.

    With (3.4)–(3.5) the controls are ``v = gamma v_ref`` and ``omega = gamma omega_ref(s)``
    where ``ds/dt = gamma = 1 + phi / v_ref``; so ``dq/dt = gamma v_ref (sin theta, cos
    theta)`` and ``dtheta/dt = gamma omega_ref(s)`` are integrated here in the path parameter,
    ``ds = gamma dt``, using ``s(t) = t + Delta(t) / v_ref`` from the simulated lag (exact
    for the reduced model, whose ``Delta`` integrates ``phi``). The unicycle starts at the
    origin heading along ``q2``; the reference is the same with ``gamma = 1`` (``s = t``).

    Parameters
    ----------
    sim : SimResult
        Closed-loop simulation.
    omega_ref : callable, optional
        Reference turn rate as a function of the path parameter, rad/s (thesis:
        ``sin 0.8 s``); vectorised.
    every : int, optional
        Use every ``every``-th point of the fine grid.

    Returns
    -------
    Path2D
    """
    if every < 1:
        raise ValueError(f"every must be >= 1, got {every}")
    v_ref = sim.params.v_ref
    t = sim.t_fine[::every]
    s = t + sim.x_fine[::every, 0] / v_ref
    q, theta = _along_path(s, v_ref, omega_ref)
    q_ref, _ = _along_path(t, v_ref, omega_ref)
    return Path2D(t, q, theta, s, q_ref)


def limit_cycle(sim: SimResult, t_from: float, t_to: float) -> dict:
    """Period and mode shares of the stop-and-go oscillation in ``[t_from, t_to)``.

    The period is the median time between consecutive switches from drive to stop; the
    shares are taken over the whole cycles between the first and last such switch.

    Returns
    -------
    dict
        ``period_s`` (None if fewer than two cycles), ``drive_share``, ``stop_share``,
        ``cycles``, ``delta_mean``, ``delta_min``, ``delta_max``, ``z_mean``, ``z_max``.
    """
    if not t_to > t_from:
        raise ValueError(f"t_to must exceed t_from, got {t_from}, {t_to}")
    tt = sim.t[:-1]
    sel = (tt >= t_from) & (tt < t_to)
    modes = sim.mode[sel]
    ts = tt[sel]
    onsets = ts[1:][(modes[1:] == STOP) & (modes[:-1] == DRIVE)]
    out: dict = {"cycles": max(0, onsets.size - 1)}
    if onsets.size >= 2:
        full = (ts >= onsets[0]) & (ts < onsets[-1])
        out["period_s"] = float(np.median(np.diff(onsets)))
        out["drive_share"] = float(np.mean(modes[full] == DRIVE))
    else:
        out["period_s"] = None
        out["drive_share"] = float(np.mean(modes == DRIVE)) if modes.size else None
    out["stop_share"] = None if out["drive_share"] is None else 1.0 - out["drive_share"]
    fine = (sim.t_fine >= t_from) & (sim.t_fine < t_to)
    d = sim.x_fine[fine, 0]
    z = sim.x_fine[fine, 3]
    out.update(
        delta_mean=float(d.mean()),
        delta_min=float(d.min()),
        delta_max=float(d.max()),
        z_mean=float(z.mean()),
        z_max=float(z.max()),
    )
    return out


def summarise(sim: SimResult) -> dict:
    """Buffer size, tracking error and time stopped over a whole simulation.

    Returns
    -------
    dict
        ``z_mean``, ``z_max``, ``z_final`` (data units); ``delta_rms``, ``delta_max_abs``,
        ``delta_final`` (m); ``stop_share`` (fraction of samples stopped).
    """
    d = sim.x_fine[:, 0]
    z = sim.x_fine[:, 3]
    return {
        "z_mean": float(z.mean()),
        "z_max": float(z.max()),
        "z_final": float(z[-1]),
        "delta_rms": float(np.sqrt(np.mean(d**2))),
        "delta_max_abs": float(np.max(np.abs(d))),
        "delta_final": float(d[-1]),
        "stop_share": float(np.mean(sim.mode == STOP)),
    }
