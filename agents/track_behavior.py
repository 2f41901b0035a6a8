"""The ``track`` behavior: communication-aware trajectory tracking on the bus (thesis §3.3).

The robot (a unicycle) follows a reference path ``v_ref``, ``ω_ref(s) = a sin(b s)`` from
its start pose, generates data at ``rate_bps`` into its buffer, offers the buffer to the
radio every tick and learns from each ``link`` how many bytes got through. It switches
between stopping and driving with the controller of relaxed dynamic programming
(:mod:`agents.tracking`, synthesised once before launch and loaded from the cache), on the
reduced state ``x = (Δ, φ, Δ_I, z, 1)`` of §3.3.2:

* Δ = s − v_ref t is the lag along the path [m] (s: arc length driven), φ = v − v_ref;
* z is the buffer in the controller's data unit: the controller was synthesised for
  ``r − c_s = -1`` and ``r − c_d = +1`` units/s, so one unit is ``r − ĉ_d`` bytes, where
  ĉ_d and ĉ_s are the capacities the robot *measures* while driving and stopped (moving
  averages of delivered bytes per second; until measured, ``c_d_guess`` and ``c_s_guess``).

``policy`` ``rdp`` (default), ``never-stop`` or ``stop-when-buffered`` (the two naive
policies of the comparison). Group params: ``rate_bps``, ``v_ref``, ``omega_amp``,
``omega_freq``, ``policy``, ``c_d_guess``, ``c_s_guess``, ``k_heading`` (path-keeping gain),
``park_gain_db`` and ``creep_speed``: on a stop the robot creeps until the RSSI beats its
running mean by that much (the thesis assumes a stopping robot finds a better point
"instantly"; a few cm of creeping is how it does so here).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np

from agents.behavior import Action, AgentContext, Observation

__all__ = ["Track", "TrackMemory", "reference_pose"]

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


@dataclass(frozen=True)
class TrackMemory:
    """Progress along the path, controller states, buffer, and the measured capacities."""

    start: tuple[float, float, float] | None = None
    s: float = 0.0
    delta_i: float = 0.0
    buffer_bytes: float = 0.0
    offered: int = 0
    c_d: float | None = None
    c_s: float | None = None
    mode: int = 1
    last_xy: tuple[float, float] | None = None
    lost_bytes: float = 0.0
    rssi_mean: float | None = None
    parked: bool = False


class Track:
    """Communication-aware tracking of a moving reference (see the module docstring)."""

    name: ClassVar[str] = "track"
    needs_radio: ClassVar[bool] = True
    drives_itself: ClassVar[bool] = True  # it commands the unicycle directly: no low level

    def __init__(self, ctx: AgentContext) -> None:
        p = ctx.group.params
        self.ctx = ctx
        self.rate = float(p.get("rate_bps", 2000.0)) / 8.0  # bytes/s
        self.v_ref = float(p.get("v_ref", 1.0))
        self.amp = float(p.get("omega_amp", 1.0))
        self.freq = float(p.get("omega_freq", 0.8))
        self.policy = str(p.get("policy", "rdp"))
        if self.policy not in POLICIES:
            raise ValueError(f"agent {ctx.agent_id}: params.policy must be one of {POLICIES}, got {self.policy!r}")
        self.c_d_guess = float(p.get("c_d_guess", 0.5 * self.rate))
        self.c_s_guess = float(p.get("c_s_guess", 1.5 * self.rate))
        self.k_heading = float(p.get("k_heading", 2.0))
        self.park_gain_db = float(p.get("park_gain_db", 3.0))
        self.creep_speed = float(p.get("creep_speed", 0.1))
        self.controller = self._controller() if self.policy == "rdp" else None

    def _controller(self):
        from agents.tracking import THESIS_PARAMS, synthesise_or_load

        params = replace(THESIS_PARAMS, tau=self.ctx.dt, v_ref=self.v_ref)
        return synthesise_or_load(params, self.ctx.cache_dir)

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: synthesise (or load) the controller once, for every agent to load."""
        if ctx.group.params.get("policy", "rdp") == "rdp":
            Track(ctx)

    def initial_state(self) -> TrackMemory:
        return TrackMemory()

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
        measured = delivered / dt
        c_d, c_s = state.c_d, state.c_s
        if state.offered > 0 and obs.link is not None:
            if state.mode == 1:
                c_d = measured if c_d is None else 0.9 * c_d + 0.1 * measured
            else:
                c_s = measured if c_s is None else 0.9 * c_s + 0.1 * measured
        lag = s - self.v_ref * obs.t
        delta_i = state.delta_i + lag * dt
        unit = max(1.0, self.rate - (c_d if c_d is not None else self.c_d_guess))
        z = buffer_bytes / unit
        phi = speed - self.v_ref
        if self.policy == "never-stop":
            sigma, u = 1, -2.0 * phi - 1.0 * lag
        elif self.policy == "stop-when-buffered":
            sigma, u = (0, 0.0) if buffer_bytes > self.rate * dt else (1, -2.0 * phi - 1.0 * lag)
        else:
            sigma, u = self.controller.act(np.array([lag, phi, delta_i, z, 1.0]))
        # Stopping means stopping at a good point (§3.3.2: "it can instantly find a point
        # with a higher signal strength"): creep until the RSSI beats its running mean by
        # park_gain_db, then stand.
        rssi = obs.link.rssi_dbm if obs.link is not None else None
        rssi_mean = state.rssi_mean
        if rssi is not None and sigma == 1:
            rssi_mean = float(rssi) if rssi_mean is None else 0.95 * rssi_mean + 0.05 * float(rssi)
        parked = state.parked and sigma == 0
        if sigma == 0 and not parked:
            parked = rssi is None or rssi_mean is None or rssi >= rssi_mean + self.park_gain_db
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
                          c_d=c_d, c_s=c_s, mode=int(sigma), last_xy=(x, y), lost_bytes=state.lost_bytes,
                          rssi_mean=rssi_mean, parked=parked)
        extra: dict[str, Any] = {"delta": lag, "phi": phi, "z_units": z, "mode_sigma": int(sigma),
                                 "c_d_bps": None if c_d is None else 8 * c_d,
                                 "c_s_bps": None if c_s is None else 8 * c_s, "delivered_bytes": float(delivered)}
        return new, Action("unicycle", (v_cmd, omega), mode="drive" if sigma == 1 else "stop",
                           waypoint=(rx, ry), buffer_bytes=int(buffer_bytes), lag_m=lag, extra=extra,
                           uplink_bytes=offered)
