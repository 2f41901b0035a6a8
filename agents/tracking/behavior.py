"""The ``track`` behavior: communication-aware trajectory tracking on the bus (thesis §3.3).

The robot (a unicycle) follows a reference path ``v_ref``, ``ω_ref(s) = a sin(b s)`` from
its start pose, generates data at ``rate_bps`` into its buffer, offers the buffer to the
radio every tick and learns from each ``link`` how many bytes got through. It switches
between stopping and driving with a controller of relaxed dynamic programming
(:mod:`commflock.agents.tracking.model`) on the reduced state ``x = (Δ, φ, Δ_I, z, 1)`` of §3.3.2:

* Δ = s − v_ref t is the lag along the path [m] (s: arc length driven), φ = v − v_ref;
* z is the buffer in the model's data unit ``D = (ĉ_s − ĉ_d)/2 · 1 s``
  (:class:`commflock.agents.tracking.model.LinkRates`), where ĉ_d and ĉ_s are the capacities the robot
  *measures*: delivered bytes per second in the ticks where the link, not the buffer,
  limited delivery, averaged per mode over about ``rate_window_s`` (default 10 s) of that
  mode.

Before launch (:meth:`Track.prepare`) tables are synthesised and cached for a grid of
``rho = (r − c_d)/D`` around ``c_d_expected_bps``, ``c_s_expected_bps`` (``rho_tables``
grid points either side, default 2, spacing :data:`commflock.agents.tracking.model.RHO_STEP`).
After ``min_rate_samples`` (default 20) measurements in each mode the agent uses the
measured rates and the table nearest the measured ``rho``; ``table_far`` and
``rates_in_model`` in its status say when the rates leave the grid or ``c_d < r < c_s``.

``policy`` ``rdp`` (default), ``never-stop`` or ``stop-when-buffered`` (the two naive
policies of the comparison). Other group params: ``rate_bps``, ``v_ref``, ``omega_amp``,
``omega_freq``, ``controller_policy`` (default ``chosen``: the table of least simulated
closed-loop cost among the iterates 80-150 and every policy,
:func:`commflock.agents.tracking.choice.chosen_or_load`; or one policy of
:meth:`commflock.agents.tracking.model.TrackingController.from_rdp` after 100 iterations), ``k_heading``
(path-keeping gain), ``park_gain_db``, ``creep_speed`` (default 5 cm a tick),
``rssi_warmup_ticks`` and ``park_check_ticks``: on a stop the robot creeps until the RSSI
beats its running mean (of at least ``rssi_warmup_ticks`` samples) by ``park_gain_db``,
and creeps on if, parked, it has not delivered more than it generated over
``park_check_ticks`` link-limited ticks.

On a car (``kinematic-car``, ``dynamic-car``) ``track`` is the high level of
:class:`commflock.agents.vehicles.twolevel.TwoLevel` (``scenarios/track-car.toml``): every
``plan_period_s`` it decides stop or go and hands the low level a waypoint on the path
(``waypoint``: ``controller``, the default, or ``reference``) and W, a corridor of
``corridor_m`` (default 1.5) either side of the path from ``corridor_behind_m`` (1) behind
the car to ``corridor_ahead_m`` (2) beyond the waypoint (:func:`corridor`); ``min_step_m``,
``lookahead_m`` tune the waypoint. Between rounds (:meth:`Track.between_plans`) it measures
every tick, and stopped it creeps and parks tick by tick. Why: docs/behaviors.md,
Communication-aware tracking.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar, NamedTuple, Sequence

import numpy as np
import shapely
from shapely.geometry import LineString, Polygon, box

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.bus.settings import TrackSettings
from commflock.bus.vehicles import VehicleKind

__all__ = ["Track", "TrackMemory", "reference_pose", "reference_points", "corridor", "running_rate", "select_table",
           "CARS"]

POLICIES = ("rdp", "never-stop", "stop-when-buffered")
#: the vehicles for which ``track`` is a high level under the two-level control (Fig. 4.4)
CARS = (VehicleKind.KINEMATIC_CAR, VehicleKind.DYNAMIC_CAR)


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


def reference_points(start: tuple[float, float, float], s: Any, v_ref: float, amp: float, freq: float,
                     *, step: float = 0.01) -> np.ndarray:
    """Positions on the reference path at arc lengths ``s`` [m] (clipped to ``>= 0``), (n, 2).

    The midpoint rule of :func:`reference_pose` on a fixed grid of ``step`` from the start
    (prefix sums, so a point does not depend on how far the grid reaches), linearly
    interpolated between grid points.

    Examples
    --------
    >>> p = reference_points((0.0, 0.0, 0.0), [0.0, 5.0], 1.0, 1.0, 0.8)
    >>> q = reference_pose((0.0, 0.0, 0.0), 5.0, 1.0, 1.0, 0.8)
    >>> bool(np.allclose(p[1], q[:2], atol=1e-6)), p[0].tolist()
    (True, [0.0, 0.0])
    """
    s = np.clip(np.atleast_1d(np.asarray(s, dtype=float)), 0.0, None)
    n = max(1, int(math.ceil(float(s.max()) / step)) + 1)
    mid = (np.arange(n) + 0.5) * step
    th = start[2] + amp / (freq * v_ref) * (1.0 - np.cos(freq * mid / v_ref))
    xs = np.concatenate([[start[0]], start[0] + np.cumsum(step * np.cos(th))])
    ys = np.concatenate([[start[1]], start[1] + np.cumsum(step * np.sin(th))])
    grid = np.arange(n + 1) * step
    return np.column_stack([np.interp(s, grid, xs), np.interp(s, grid, ys)])


def corridor(path: np.ndarray, half_width: float, footprint: Polygon, *, bounds: Sequence[float] | None = None,
             obstacles: Sequence[Polygon] = (), waypoint: tuple[float, float] | None = None,
             position: tuple[float, float] | None = None) -> Polygon:
    """The safe region W a tracking car drives in: the reference path's next stretch buffered.

    Parameters
    ----------
    path : (n, 2) array
        Points of the stretch of reference path ahead, metres.
    half_width : float
        How far W reaches either side of the path, metres.
    footprint : shapely Polygon
        The car's footprint now: W always holds it (a car off the path keeps its ground).
    bounds : (xmin, ymin, xmax, ymax), optional
        The world: W stays inside.
    obstacles : sequence of Polygon
        Taken out of W.
    waypoint, position : (x, y), optional
        With both, the segment between them (buffered by ``half_width``) is in W too, so
        the car's way to a waypoint off the stretch is.

    Returns
    -------
    shapely Polygon
        The part that holds the footprint. An obstacle wholly inside the stretch leaves a
        hole, which a status cannot carry: the two-level wrapper then keeps the car in its
        claim (it stands) until the stretch has moved past it.

    Examples
    --------
    >>> from shapely.geometry import box
    >>> path = np.array([[0.0, 0.0], [5.0, 0.0]])
    >>> w = corridor(path, 1.0, box(-0.3, -0.4, 1.3, 0.4), bounds=(-10, -10, 10, 10))
    >>> w.contains(box(-0.3, -0.4, 1.3, 0.4)), round(w.bounds[3], 3), round(w.bounds[2], 3)
    (True, 1.0, 6.0)
    """
    pts = np.asarray(path, dtype=float).reshape(-1, 2)
    line = LineString(pts) if len(pts) >= 2 else shapely.Point(pts[0])
    parts = [line.buffer(half_width, quad_segs=2), footprint]
    if waypoint is not None and position is not None and math.dist(waypoint, position) > 1e-9:
        parts.append(LineString([position, waypoint]).buffer(half_width, quad_segs=2))
    region = shapely.union_all(parts)
    if bounds is not None:
        region = region.intersection(box(*bounds))
    if obstacles:
        region = region.difference(shapely.union_all(list(obstacles)))
    if region.geom_type != "Polygon":
        polys = [g for g in getattr(region, "geoms", []) if g.geom_type == "Polygon"]
        polys.sort(key=lambda g: (not g.intersects(footprint), -g.area))
        region = polys[0] if polys else Polygon()
    return region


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
    """The table for a measured ``rho`` (see :class:`commflock.agents.tracking.model.LinkRates`).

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
    round_s: float = 0.0  # a car's s and t at its last planning round (its speed over the period)
    round_t: float | None = None


class _Tick(NamedTuple):
    """One tick's measurements (:meth:`Track._measure`)."""

    state: TrackMemory
    x: float
    y: float
    theta: float
    s: float
    delivered: float
    buffer_bytes: float
    link_limited: bool
    c_d: float | None
    c_s: float | None
    n_d: int
    n_s: int
    table: int | None
    unit: float | None
    info: dict
    unit_bytes: float
    lag: float
    delta_i: float
    z: float
    phi: float
    rssi: float | None
    rssi_mean: float | None
    rssi_n: int
    park_ticks: int
    park_bytes: float


class Track:
    """Communication-aware tracking of a moving reference (see the module docstring)."""

    name: ClassVar[str] = "track"
    needs_radio: ClassVar[bool] = True

    @property
    def drives_itself(self) -> bool:
        """The unicycle (and a disc) is commanded directly, (v, ω) every tick; a car runs
        under the two levels (:class:`commflock.agents.vehicles.twolevel.TwoLevel`), this being its high level."""
        return not self.car

    def __init__(self, ctx: AgentContext) -> None:
        from commflock.agents.tracking.model import LinkRates

        p: TrackSettings = ctx.group.settings.behavior
        self.ctx = ctx
        self.settings = p
        self.rate = p.rate_bps / 8.0  # bytes/s
        self.v_ref = p.v_ref
        self.amp = p.omega_amp
        self.freq = p.omega_freq
        self.policy = p.policy
        r_bps = 8.0 * self.rate
        # the record checked c_d < rate < c_s (TrackSettings)
        self.expected = LinkRates(r_bps, p.c_s_bps, p.c_d_bps)
        self.window = max(1, int(round(p.rate_window_s / ctx.dt)))
        self.min_samples = p.min_rate_samples
        self.k_heading = p.k_heading
        self.park_gain_db = p.park_gain_db
        # 5 cm a tick: a new, nearly independent fading sample every tick (the spacing of the
        # sampling of §3.4, which finds +3 dB within 9 points in 95 % of trials)
        self.creep_speed = p.creep_speed
        self.rssi_warmup = p.rssi_warmup_ticks
        self.park_check_ticks = p.park_check_ticks
        self.bank = self._bank() if self.policy == "rdp" else None
        self.expected_table = self.bank.nearest(self.expected.rho) if self.bank is not None else None
        self.car = ctx.group.vehicle in CARS
        if self.car:
            self._car_setup(ctx)

    def _car_setup(self, ctx: AgentContext) -> None:
        """A car's high level: the planning period, the corridor's shape, the car model."""
        from commflock.agents.vehicles.twolevel import plan_period, vehicle_model

        p = self.settings
        self.period = max(ctx.dt, plan_period(ctx.group, ctx.dt))
        self.half_width = p.corridor_m
        self.behind = p.corridor_behind_m
        self.beyond = p.corridor_ahead_m
        # the waypoint is where the reference will be at the next round; one nearer than
        # this (the car is ahead of it) is not worth driving to: the car waits
        self.min_step = p.min_step_m if p.min_step_m is not None else 0.5 * self.v_ref * self.period
        # creeping: a waypoint this far ahead every tick; the low level drives a waypoint
        # nearer than a tick's travel in one tick, so the car creeps at creep_speed (but
        # beyond the low level's goal_tol, 5 cm, or it would count as there: 0.6 m/s at least)
        from commflock.agents.vehicles.lowlevel.state import LowLevelParams

        self.creep_step = max(self.creep_speed * ctx.dt, 1.2 * LowLevelParams.goal_tol)
        self.lookahead = p.lookahead_m
        self.waypoint_rule = p.waypoint
        self.model = vehicle_model(ctx)
        self.kappa_ok = 0.9 * self.model.kappa_max
        w = ctx.scenario.world
        self.bounds = tuple(w.bounds)
        self.obstacles = [Polygon(o.polygon) for o in w.obstacles]
        self.kind = "accel" if ctx.group.vehicle == VehicleKind.DYNAMIC_CAR else "car"
        self._grid: tuple[tuple, float, np.ndarray] | None = None

    def _bank(self):
        from commflock.agents.tracking.model import RHO_STEP, THESIS_PARAMS, ControllerBank, rho_grid

        p = self.settings
        base = replace(THESIS_PARAMS, tau=self.ctx.dt, v_ref=self.v_ref)
        self.rho_step = RHO_STEP
        grid = rho_grid(self.expected.rho, half_width=p.rho_tables)
        return ControllerBank.build(grid, base, self.ctx.cache_dir, policy=p.controller_policy)

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: synthesise (or load) the tables once, for every agent to load."""
        if ctx.group.settings.behavior.policy == "rdp":
            Track(ctx)

    def initial_state(self) -> TrackMemory:
        return TrackMemory()

    def _model(self, state: TrackMemory, c_s: float | None, c_d: float | None, n_s: int, n_d: int
               ) -> tuple[int | None, float | None, dict[str, Any]]:
        """Table and data unit for the capacities measured so far (bytes/s), with what to log."""
        from commflock.agents.tracking.model import LinkRates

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

    def _measure(self, state: TrackMemory, obs: Observation) -> "_Tick":
        """This tick's bookkeeping: progress ``s`` from the pose (the unicycle: the distance
        driven; a car: its projection on the path, :meth:`_project`), the buffer, the
        capacity samples, the table and unit, the controller's state ``x`` and the RSSI."""
        x, y, theta = (float(v) for v in obs.pose)
        dt = self.ctx.dt
        if state.start is None:
            state = replace(state, start=(x, y, theta), last_xy=(x, y))
        # Progress along the path: the distance driven since last tick (the robot follows it).
        ds = math.hypot(x - state.last_xy[0], y - state.last_xy[1])
        if self.car:
            s = self._project(state.start, state.s, x, y, ds)
            speed = (s - state.s) / dt
        else:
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
        # RSSI: the mean of where it drives and creeps, and what a parked point delivers
        rssi = obs.link.rssi_dbm if obs.link is not None else None
        rssi_mean, rssi_n = state.rssi_mean, state.rssi_n
        if rssi is not None and not state.parked:  # the mean of where it drives and creeps
            rssi_mean = float(rssi) if rssi_mean is None else 0.95 * rssi_mean + 0.05 * float(rssi)
            rssi_n += 1
        park_ticks, park_bytes = state.park_ticks, state.park_bytes
        if state.parked and link_limited:
            park_ticks, park_bytes = park_ticks + 1, park_bytes + delivered
        return _Tick(state, x, y, theta, s, delivered, buffer_bytes, link_limited, c_d, c_s, n_d, n_s, table, unit,
                     info, unit_bytes, lag, delta_i, z, phi, rssi, rssi_mean, rssi_n, park_ticks, park_bytes)

    def _decide(self, m: "_Tick", phi: float) -> tuple[int, float, float | None]:
        """Stop (0) or drive (1), the acceleration input, and the table's ``rho`` (RDP)."""
        lag = m.lag
        if self.policy == "never-stop":
            return 1, -2.0 * phi - 1.0 * lag, None
        if self.policy == "stop-when-buffered":
            sigma, u = (0, 0.0) if m.buffer_bytes > self.rate * self.ctx.dt else (1, -2.0 * phi - 1.0 * lag)
            return sigma, u, None
        index = self.expected_table if m.table is None else m.table
        sigma, u = self.bank.tables[index].act(np.array([lag, phi, m.delta_i, m.z, 1.0]))
        return sigma, u, self.bank.rhos[index]

    def _park(self, state: TrackMemory, m: "_Tick", sigma: int) -> tuple[bool, int, float]:
        """Parked or not after this decision, with the parked point's counters.

        Stopping means stopping at a good point (§3.3.2: "it can instantly find a point
        with a higher signal strength"): creep until the RSSI beats its running mean by
        park_gain_db, then stand; creep on if the point turns out not to drain the buffer.
        """
        park_ticks, park_bytes = m.park_ticks, m.park_bytes
        draining = park_bytes > park_ticks * self.rate * self.ctx.dt  # more out than in at this point
        parked = state.parked and sigma == 0 and (park_ticks < self.park_check_ticks or draining)
        if sigma == 0 and not parked:
            parked = (m.rssi is not None and m.rssi_n >= self.rssi_warmup  # a mean to beat first
                      and m.rssi >= m.rssi_mean + self.park_gain_db)
            park_ticks, park_bytes = 0, 0.0
        return parked, park_ticks, park_bytes

    def _memory(self, m: "_Tick", sigma: int, parked: bool, park_ticks: int, park_bytes: float,
                **more: Any) -> TrackMemory:
        return TrackMemory(start=m.state.start, s=m.s, delta_i=m.delta_i, buffer_bytes=m.buffer_bytes,
                           offered=int(m.buffer_bytes), c_d=m.c_d, c_s=m.c_s, n_d=m.n_d, n_s=m.n_s, mode=int(sigma),
                           last_xy=(m.x, m.y), lost_bytes=m.state.lost_bytes, rssi_mean=m.rssi_mean,
                           rssi_n=m.rssi_n, parked=parked, park_ticks=park_ticks, park_bytes=park_bytes,
                           table=m.table, unit_bytes=m.unit, **more)

    def _extra(self, m: "_Tick", phi: float, sigma: int, table_rho: float | None, parked: bool) -> dict[str, Any]:
        return {"delta": m.lag, "phi": phi, "z_units": m.z, "mode_sigma": int(sigma),
                "c_d_bps": None if m.c_d is None else 8 * m.c_d,
                "c_s_bps": None if m.c_s is None else 8 * m.c_s, "delivered_bytes": float(m.delivered),
                "unit_bytes": m.unit_bytes, "table_rho": table_rho, "parked": parked, **m.info}

    def step(self, state: TrackMemory, obs: Observation) -> tuple[TrackMemory, Action]:
        if self.car:
            return self._plan_car(state, obs)
        m = self._measure(state, obs)
        sigma, u, table_rho = self._decide(m, m.phi)
        parked, park_ticks, park_bytes = self._park(state, m, sigma)
        if sigma == 1:
            v_cmd = max(0.0, self.v_ref + m.phi + u * self.ctx.dt)
        else:
            v_cmd = 0.0 if parked else self.creep_speed
        # Keep on the path: steer towards the reference pose a little ahead.
        rx, ry, rth = reference_pose(m.state.start, m.s + 0.3, self.v_ref, self.amp, self.freq)
        bearing = math.atan2(ry - m.y, rx - m.x)
        err = math.atan2(math.sin(bearing - m.theta), math.cos(bearing - m.theta))
        omega = self.k_heading * err if v_cmd > 0 else 0.0
        new = self._memory(m, sigma, parked, park_ticks, park_bytes)
        return new, Action("unicycle", (v_cmd, omega), mode="drive" if sigma == 1 else "stop",
                           waypoint=(rx, ry), buffer_bytes=int(m.buffer_bytes), lag_m=m.lag,
                           extra=self._extra(m, m.phi, sigma, table_rho, parked), uplink_bytes=new.offered)

    # ---- a car's high level (under commflock.agents.vehicles.twolevel.TwoLevel, Fig. 4.4) -------------------

    def _path(self, start: tuple[float, float, float], s: Any) -> np.ndarray:
        """Points of the reference path at arc lengths ``s`` (a grid kept per start)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        top = float(s.max())
        if self._grid is None or self._grid[0] != start or self._grid[1] < top:
            reach = max(top, (self.v_ref + self.ctx.group.v_max) * self.ctx.scenario.duration_s + 10.0)
            grid = np.arange(0.0, reach + 0.05, 0.05)
            self._grid = (start, reach, reference_points(start, grid, self.v_ref, self.amp, self.freq))
        pts = self._grid[2]
        knots = np.arange(len(pts)) * 0.05
        return np.column_stack([np.interp(s, knots, pts[:, 0]), np.interp(s, knots, pts[:, 1])])

    def _project(self, start: tuple[float, float, float], s_prev: float, x: float, y: float, ds: float) -> float:
        """A car's arc length along the path: that of the path point nearest its position,
        searched within the distance it drove this tick (plus 0.1 m) of last tick's, at 1 cm.

        The unicycle follows the path within centimetres, so the distance it drives is its
        arc length; a car's low level drives arcs between waypoints and cuts corners when
        it catches up (the distance driven fell 1.4 m short of the path over a 60 s run,
        which read as a lag it could never close), so its progress is measured where it is.
        """
        lo, hi = max(0.0, s_prev - ds - 0.1), s_prev + 2.0 * ds + 0.1
        s = np.linspace(lo, hi, max(2, int(math.ceil((hi - lo) / 0.01)) + 1))
        pts = self._path(start, s)
        return float(s[int(np.argmin(np.hypot(pts[:, 0] - x, pts[:, 1] - y)))])

    def _arc_point(self, m: _Tick, target: tuple[float, float], length: float) -> tuple[float, float]:
        """The point ``length`` metres along the arc from the car towards ``target``, its
        curvature (pure pursuit's, ``2 sin β / d``) clipped to 0.9 κ_max: always a direct
        arc for the low level."""
        from commflock.agents.vehicles.models.poses import arc_displacement

        d = max(math.dist(target, (m.x, m.y)), 1e-9)
        beta = math.atan2(target[1] - m.y, target[0] - m.x) - m.theta
        kappa = float(np.clip(2.0 * math.sin(beta) / d, -self.kappa_ok, self.kappa_ok))
        dx, dy = arc_displacement(m.theta, np.array([length]), np.array([kappa * length]))
        return (m.x + float(dx[0]), m.y + float(dy[0]))

    def _car_waypoint(self, m: _Tick, obs: Observation, sigma: int, u: float, phi: float, parked: bool
                      ) -> tuple[tuple[float, float], float]:
        """The waypoint handed to the low level, and the path's arc length it reaches.

        Driving: where the reference will be at the next planning round (arc length
        ``v_ref (t + T)``), on the path; the low level stops at its waypoint, so a car
        that keeps up drives there at up to ``v_max``, waits for the round and never runs
        ahead of the reference, and a car that lags drives on at ``v_max`` until it has
        caught up. When the car is ahead (nearer than ``min_step_m``) it waits where it is.
        A path point whose direct arc the car cannot steer (pose error after a manoeuvre)
        is replaced by the point as far along the steerable arc towards it. Stopped:
        :meth:`_stopped_waypoint`.
        """
        here = (m.x, m.y)
        start = m.state.start
        if sigma == 0:
            return self._stopped_waypoint(m, parked), m.s + self.lookahead
        if self.waypoint_rule == "reference":
            s_w = self.v_ref * (obs.t + self.period)
        else:   # the controller's speed for the period, as the unicycle's v_cmd
            s_w = m.s + self.period * min(max(self.v_ref + phi + u * self.period, 0.0), self.ctx.group.v_max)
        if s_w - m.s < self.min_step:
            return here, m.s
        wp = tuple(float(c) for c in self._path(start, s_w)[0])
        d = math.dist(wp, here)
        beta = math.atan2(wp[1] - m.y, wp[0] - m.x) - m.theta
        if math.cos(beta) <= 0.0 or abs(2.0 * math.sin(beta) / max(d, 1e-9)) > self.kappa_ok:
            wp = self._arc_point(m, tuple(self._path(start, max(s_w, m.s + self.lookahead))[0]), d)
        return wp, s_w

    def _stopped_waypoint(self, m: _Tick, parked: bool) -> tuple[float, float]:
        """Stopped: parked, stand; else creep a tick's ``creep_step`` along the steerable arc
        towards the path ahead (a new point to sample the RSSI at every tick, as the
        unicycle creeps). Set every tick (:meth:`between_plans`), inside the W in force."""
        if parked:
            return (m.x, m.y)
        target = tuple(self._path(m.state.start, m.s + self.lookahead)[0])
        return self._arc_point(m, target, self.creep_step)

    def _car_region(self, m: _Tick, waypoint: tuple[float, float], s_w: float) -> tuple[tuple[float, float], ...]:
        """W: the path from ``corridor_behind_m`` behind the car to ``corridor_ahead_m``
        beyond the waypoint, buffered by ``corridor_m``, with the car's footprint and its
        way to the waypoint, inside the world and clear of obstacles (:func:`corridor`)."""
        lo, hi = m.s - self.behind, max(s_w, m.s) + self.beyond
        s = np.linspace(lo, hi, max(2, int(math.ceil((hi - lo) / 0.25)) + 1))
        path = self._path(m.state.start, s)
        footprint = self.model.footprint(np.array([m.x, m.y, m.theta]))
        region = corridor(path, self.half_width, footprint, bounds=self.bounds, obstacles=self.obstacles,
                          waypoint=waypoint, position=(m.x, m.y))
        if region.is_empty:
            return ()
        return tuple((float(a), float(b)) for a, b in list(region.exterior.coords)[:-1])

    def _plan_car(self, state: TrackMemory, obs: Observation) -> tuple[TrackMemory, Action]:
        """A planning round: stop or go (the same controller), a waypoint and W."""
        m = self._measure(state, obs)
        # the table's speed: the mean over the period (the low level drives at v_max and
        # waits at its waypoint, so the speed of the tick says little)
        if state.round_t is not None and obs.t > state.round_t + 1e-9:
            phi = (m.s - state.round_s) / (obs.t - state.round_t) - self.v_ref
        else:
            phi = m.phi
        sigma, u, table_rho = self._decide(m, phi)
        parked, park_ticks, park_bytes = self._park(state, m, sigma)
        waypoint, s_w = self._car_waypoint(m, obs, sigma, u, phi, parked)
        region = self._car_region(m, waypoint, s_w)
        new = self._memory(m, sigma, parked, park_ticks, park_bytes, round_s=m.s, round_t=float(obs.t))
        return new, Action(self.kind, (0.0, 0.0), mode="drive" if sigma == 1 else "stop", waypoint=waypoint,
                           safe_region=region, buffer_bytes=int(m.buffer_bytes), lag_m=m.lag,
                           extra=self._extra(m, phi, sigma, table_rho, parked), uplink_bytes=new.offered)

    def between_plans(self, state: TrackMemory, obs: Observation) -> tuple[TrackMemory, Action]:
        """A tick between planning rounds (:class:`commflock.agents.vehicles.twolevel.TwoLevel` calls it):
        the buffer, the rates, Δ and s go on being measured every tick; stop or go holds
        until the next round. Stopped, the waypoint moves every tick (creep, or park where
        the RSSI is good); driving, the round's waypoint stands (``waypoint`` None)."""
        m = self._measure(state, obs)
        sigma = state.mode
        # stopped, it parks the tick its RSSI is good (or creeps on), as the unicycle does
        parked, park_ticks, park_bytes = self._park(state, m, sigma)
        waypoint = self._stopped_waypoint(m, parked) if sigma == 0 else None
        new = self._memory(m, sigma, parked, park_ticks, park_bytes, round_s=state.round_s, round_t=state.round_t)
        table_rho = self.bank.rhos[self.expected_table if m.table is None else m.table] if self.bank else None
        return new, Action(self.kind, (0.0, 0.0), mode="drive" if sigma == 1 else "stop", waypoint=waypoint,
                           buffer_bytes=int(m.buffer_bytes), lag_m=m.lag,
                           extra=self._extra(m, m.phi, sigma, table_rho, parked), uplink_bytes=new.offered)
