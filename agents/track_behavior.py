"""The ``track`` behavior: communication-aware trajectory tracking on the bus (thesis §3.3).

The robot (a unicycle) follows a reference path ``v_ref``, ``ω_ref(s) = a sin(b s)`` from
its start pose, generates data at ``rate_bps`` into its buffer, offers the buffer to the
radio every tick and learns from each ``link`` how many bytes got through. It switches
between stopping and driving with a controller of relaxed dynamic programming
(:mod:`agents.tracking`) on the reduced state ``x = (Δ, φ, Δ_I, z, 1)`` of §3.3.2:

* Δ = s − v_ref t is the lag along the path [m] (s: arc length driven), φ = v − v_ref;
* z is the buffer in the model's data unit ``D = (ĉ_s − ĉ_d)/2 · 1 s``
  (:class:`agents.tracking.LinkRates`), where ĉ_d and ĉ_s are the capacities the robot
  *measures*: delivered bytes per second in the ticks where the link, not the buffer,
  limited delivery, averaged per mode over about ``rate_window_s`` (default 10 s) of that
  mode.

Rates and tables. Before launch (:meth:`Track.prepare`) tables are synthesised for a
grid of ``rho = (r − c_d)/D`` around the scenario's expected capacities
(``c_d_expected_bps``, ``c_s_expected_bps``; ``rho_tables`` grid points either side,
default 2, spacing :data:`agents.tracking.RHO_STEP`) and cached; each agent loads the same
grid. The agent starts with the table of the expected rates; once it has
``min_rate_samples`` (default 20) measurements in each mode it uses the measured ĉ_s, ĉ_d for the unit and switches to the
table nearest the measured ``rho`` (with a little hysteresis). When the measured rates
leave the grid (``table_far``) or the model (``c_d < r < c_s`` fails: ``rates_in_model``)
it keeps the best table it has and says so in its status.

``policy`` ``rdp`` (default), ``never-stop`` or ``stop-when-buffered`` (the two naive
policies of the comparison). Other group params: ``rate_bps``, ``v_ref``, ``omega_amp``,
``omega_freq``, ``controller_policy`` (how a table is derived, see
:meth:`agents.tracking.TrackingController.from_rdp`; default ``lookahead``), ``k_heading``
(path-keeping gain), ``park_gain_db``, ``creep_speed``, ``rssi_warmup_ticks`` and
``park_check_ticks``: on a stop the robot creeps until the RSSI beats its running mean (of at
least ``rssi_warmup_ticks`` samples) by ``park_gain_db`` (the thesis
assumes a stopping robot finds a better point "instantly"; creeping a few ticks at
``creep_speed``, default 5 cm a tick, is how it does so here), and creeps on if, parked, it has not delivered more than it generated over
``park_check_ticks`` ticks in which the link limited delivery (the point is no good).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Sequence

import numpy as np

from agents.behavior import Action, AgentContext, Observation

__all__ = ["Track", "TrackMemory", "reference_pose", "running_rate", "select_table"]

POLICIES = ("rdp", "never-stop", "stop-when-buffered")


def reference_pose(start: tuple[float, float, float], s: float, v_ref: float, amp: float, freq: float,
                   *, step: float = 0.01) -> tuple[float, float, float]:
    """Pose on the reference path after arc length ``s`` [m] (heading θ = θ0 + ∫ ω/v ds)."""
    x, y, th = start
    n = max(1, int(math.ceil(s / step)))
    h = s / n
    for i in range(n):
        mid = (i + 0.5) * h
        th_mid = start[2] + amp / (freq * v_ref) * (1.0 - math.cos(freq * mid / v_ref))
        x += h * math.cos(th_mid)
        y += h * math.sin(th_mid)
    th = start[2] + amp / (freq * v_ref) * (1.0 - math.cos(freq * s / v_ref))
    return x, y, th


def running_rate(mean: float | None, count: int, sample: float, window: int) -> tuple[float, int]:
    """Average of rate samples: the plain mean of the first ``window`` samples, then an
    exponential average over about ``window`` samples (so it follows a drifting link).

    Parameters
    ----------
    mean : float or None
        Current average (None before the first sample), any rate unit.
    count : int
        Samples averaged so far.
    sample : float
        New sample, same unit.
    window : int
        Averaging length in samples, ``>= 1``.

    Returns
    -------
    mean, count : float, int

    Examples
    --------
    >>> running_rate(None, 0, 4.0, 10)
    (4.0, 1)
    >>> running_rate(4.0, 1, 2.0, 10)
    (3.0, 2)
    """
    count += 1
    if mean is None:
        return float(sample), count
    return mean + (sample - mean) / min(count, window), count


def select_table(rhos: Sequence[float], current: int, rho: float, *, step: float) -> tuple[int, bool]:
    """The table for a measured ``rho`` (see :class:`agents.tracking.LinkRates`).

    Parameters
    ----------
    rhos : sequence of float
        ``rho`` of each table, increasing.
    current : int
        Index of the table in use.
    rho : float
        Measured ``rho``.
    step : float
        Grid spacing. The nearest table replaces the current one only when it is nearer by
        more than ``step / 2``: measured rates jitter, and a table serves ``rho`` within
        about a step.

    Returns
    -------
    index : int
        Table to use.
    far : bool
        Whether that table's ``rho`` is more than ``step`` from ``rho`` (no table fits).

    Examples
    --------
    >>> select_table((0.9, 1.0, 1.1), 1, 1.07, step=0.1)
    (1, False)
    >>> select_table((0.9, 1.0, 1.1), 1, 1.12, step=0.1)
    (2, False)
    >>> select_table((0.9, 1.0, 1.1), 1, 1.5, step=0.1)
    (2, True)
    """
    grid = np.asarray(rhos, dtype=float)
    best = int(np.argmin(np.abs(grid - rho)))
    if abs(rho - grid[best]) + 0.5 * step < abs(rho - grid[current]):
        current = best
    return current, bool(abs(rho - grid[current]) > step)


@dataclass(frozen=True)
class TrackMemory:
    """Progress along the path, controller states, buffer, measured capacities, table in use."""

    start: tuple[float, float, float] | None = None
    s: float = 0.0
    delta_i: float = 0.0
    buffer_bytes: float = 0.0
    offered: int = 0
    c_d: float | None = None  # measured capacities, bytes/s
    c_s: float | None = None
    n_d: int = 0  # link-limited ticks measured in each mode
    n_s: int = 0
    mode: int = 1
    last_xy: tuple[float, float] | None = None
    lost_bytes: float = 0.0
    rssi_mean: float | None = None
    rssi_n: int = 0  # RSSI samples in the mean
    parked: bool = False
    park_ticks: int = 0  # link-limited ticks parked at this point, and bytes delivered in them
    park_bytes: float = 0.0
    table: int | None = None  # index into the bank (None: the one of the expected rates)
    unit_bytes: float | None = None  # the data unit D in use (None: from the expected rates)


class Track:
    """Communication-aware tracking of a moving reference (see the module docstring)."""

    name: ClassVar[str] = "track"
    needs_radio: ClassVar[bool] = True
    drives_itself: ClassVar[bool] = True  # it commands the unicycle directly: no low level

    def __init__(self, ctx: AgentContext) -> None:
        from agents.tracking import LinkRates

        p = ctx.group.params
        self.ctx = ctx
        self.rate = float(p.get("rate_bps", 2000.0)) / 8.0  # bytes/s
        self.v_ref = float(p.get("v_ref", 1.0))
        self.amp = float(p.get("omega_amp", 1.0))
        self.freq = float(p.get("omega_freq", 0.8))
        self.policy = str(p.get("policy", "rdp"))
        if self.policy not in POLICIES:
            raise ValueError(f"agent {ctx.agent_id}: params.policy must be one of {POLICIES}, got {self.policy!r}")
        r_bps = 8.0 * self.rate
        self.expected = LinkRates(r_bps, float(p.get("c_s_expected_bps", 1.5 * r_bps)),
                                  float(p.get("c_d_expected_bps", 0.5 * r_bps)))
        if not self.expected.in_model:
            raise ValueError(f"agent {ctx.agent_id}: params need c_d_expected_bps < rate_bps < c_s_expected_bps, "
                             f"got {self.expected}")
        self.window = max(1, int(round(float(p.get("rate_window_s", 10.0)) / ctx.dt)))
        self.min_samples = int(p.get("min_rate_samples", 20))
        self.k_heading = float(p.get("k_heading", 2.0))
        self.park_gain_db = float(p.get("park_gain_db", 3.0))
        # 5 cm a tick: a new, nearly independent fading sample every tick (the spacing of the
        # sampling of §3.4, which finds +3 dB within 9 points in 95 % of trials)
        self.creep_speed = float(p.get("creep_speed", 0.5))
        self.rssi_warmup = int(p.get("rssi_warmup_ticks", 10))
        self.park_check_ticks = int(p.get("park_check_ticks", 5))
        self.bank = self._bank() if self.policy == "rdp" else None
        self.expected_table = self.bank.nearest(self.expected.rho) if self.bank is not None else None

    def _bank(self):
        from agents.tracking import RHO_STEP, THESIS_PARAMS, ControllerBank, rho_grid

        p = self.ctx.group.params
        base = replace(THESIS_PARAMS, tau=self.ctx.dt, v_ref=self.v_ref)
        self.rho_step = RHO_STEP
        grid = rho_grid(self.expected.rho, half_width=int(p.get("rho_tables", 2)))
        return ControllerBank.build(grid, base, self.ctx.cache_dir, policy=str(p.get("controller_policy", "lookahead")))

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: synthesise (or load) the tables once, for every agent to load."""
        if ctx.group.params.get("policy", "rdp") == "rdp":
            Track(ctx)

    def initial_state(self) -> TrackMemory:
        return TrackMemory()

    def _model(self, state: TrackMemory, c_s: float | None, c_d: float | None, n_s: int, n_d: int
               ) -> tuple[int | None, float | None, dict[str, Any]]:
        """Table and data unit for the capacities measured so far (bytes/s), with what to log."""
        from agents.tracking import LinkRates

        info: dict[str, Any] = {"rho_measured": None, "rates_in_model": None, "table_far": False}
        if self.bank is None or min(n_s, n_d) < self.min_samples:
            return state.table, state.unit_bytes, info
        measured = LinkRates(8.0 * self.rate, 8.0 * c_s, 8.0 * c_d)
        info["rates_in_model"] = measured.in_model
        if measured.stopping_helps:
            info["rho_measured"] = measured.rho
        if not measured.in_model:  # outside c_d < r < c_s no table fits: keep what we have
            return state.table, state.unit_bytes, info
        current = self.expected_table if state.table is None else state.table
        current, info["table_far"] = select_table(self.bank.rhos, current, measured.rho, step=self.rho_step)
        return current, measured.unit_bits / 8.0, info

    def step(self, state: TrackMemory, obs: Observation) -> tuple[TrackMemory, Action]:
        x, y, theta = (float(v) for v in obs.pose)
        dt = self.ctx.dt
        if state.start is None:
            state = replace(state, start=(x, y, theta), last_xy=(x, y))
        # Progress along the path: the distance driven since last tick (the robot follows it).
        ds = math.hypot(x - state.last_xy[0], y - state.last_xy[1])
        s = state.s + ds
        speed = ds / dt
        # The buffer: data generated, minus what the radio says reached the base station.
        delivered = obs.link.delivered_bytes if obs.link is not None else 0
        buffer_bytes = max(0.0, state.buffer_bytes + self.rate * dt - delivered)
        # A capacity sample only when the link, not the buffer, limited what got through: a
        # tick's worth of data or more was left over (a nearly empty buffer sends it all).
        c_d, c_s, n_d, n_s = state.c_d, state.c_s, state.n_d, state.n_s
        link_limited = obs.link is not None and state.offered > 0 and delivered + self.rate * dt <= state.offered
        if link_limited:
            if state.mode == 1:
                c_d, n_d = running_rate(c_d, n_d, delivered / dt, self.window)
            else:
                c_s, n_s = running_rate(c_s, n_s, delivered / dt, self.window)
        table, unit, info = self._model(state, c_s, c_d, n_s, n_d)
        unit_bytes = unit if unit is not None else self.expected.unit_bits / 8.0
        lag = s - self.v_ref * obs.t
        delta_i = state.delta_i + lag * dt
        z = buffer_bytes / unit_bytes
        phi = speed - self.v_ref
        table_rho = None
        if self.policy == "never-stop":
            sigma, u = 1, -2.0 * phi - 1.0 * lag
        elif self.policy == "stop-when-buffered":
            sigma, u = (0, 0.0) if buffer_bytes > self.rate * dt else (1, -2.0 * phi - 1.0 * lag)
        else:
            index = self.expected_table if table is None else table
            table_rho = self.bank.rhos[index]
            sigma, u = self.bank.tables[index].act(np.array([lag, phi, delta_i, z, 1.0]))
        # Stopping means stopping at a good point (§3.3.2: "it can instantly find a point
        # with a higher signal strength"): creep until the RSSI beats its running mean by
        # park_gain_db, then stand; creep on if the point turns out not to drain the buffer.
        rssi = obs.link.rssi_dbm if obs.link is not None else None
        rssi_mean, rssi_n = state.rssi_mean, state.rssi_n
        if rssi is not None and not state.parked:  # the mean of where it drives and creeps
            rssi_mean = float(rssi) if rssi_mean is None else 0.95 * rssi_mean + 0.05 * float(rssi)
            rssi_n += 1
        park_ticks, park_bytes = state.park_ticks, state.park_bytes
        if state.parked and link_limited:
            park_ticks, park_bytes = park_ticks + 1, park_bytes + delivered
        draining = park_bytes > park_ticks * self.rate * dt  # more out than in at this point
        parked = state.parked and sigma == 0 and (park_ticks < self.park_check_ticks or draining)
        if sigma == 0 and not parked:
            parked = (rssi is not None and rssi_n >= self.rssi_warmup  # a mean to beat first
                      and rssi >= rssi_mean + self.park_gain_db)
            park_ticks, park_bytes = 0, 0.0
        if sigma == 1:
            v_cmd = max(0.0, self.v_ref + phi + u * dt)
        else:
            v_cmd = 0.0 if parked else self.creep_speed
        # Keep on the path: steer towards the reference pose a little ahead.
        rx, ry, rth = reference_pose(state.start, s + 0.3, self.v_ref, self.amp, self.freq)
        bearing = math.atan2(ry - y, rx - x)
        err = math.atan2(math.sin(bearing - theta), math.cos(bearing - theta))
        omega = self.k_heading * err if v_cmd > 0 else 0.0
        offered = int(buffer_bytes)
        new = TrackMemory(start=state.start, s=s, delta_i=delta_i, buffer_bytes=buffer_bytes, offered=offered,
                          c_d=c_d, c_s=c_s, n_d=n_d, n_s=n_s, mode=int(sigma), last_xy=(x, y),
                          lost_bytes=state.lost_bytes, rssi_mean=rssi_mean, rssi_n=rssi_n, parked=parked,
                          park_ticks=park_ticks, park_bytes=park_bytes,
                          table=table, unit_bytes=unit)
        extra: dict[str, Any] = {"delta": lag, "phi": phi, "z_units": z, "mode_sigma": int(sigma),
                                 "c_d_bps": None if c_d is None else 8 * c_d,
                                 "c_s_bps": None if c_s is None else 8 * c_s, "delivered_bytes": float(delivered),
                                 "unit_bytes": unit_bytes, "table_rho": table_rho, "parked": parked, **info}
        return new, Action("unicycle", (v_cmd, omega), mode="drive" if sigma == 1 else "stop",
                           waypoint=(rx, ry), buffer_bytes=int(buffer_bytes), lag_m=lag, extra=extra,
                           uplink_bytes=offered)
