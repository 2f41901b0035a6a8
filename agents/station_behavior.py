"""The ``station`` behavior on the bus: communication-aware positioning (thesis §3.2, §3.4).

It wraps the pure state machine of :mod:`agents.station`: at every tick it hands it the
agent's pose and the RSSI its radio link measured there, and drives towards the target
it returns. Where the behavior stands is the agent's start position unless the group's
``params.station`` gives one.

Group parameters (``[groups.params]``): ``station`` [x, y] (m), ``allowed_deviation_m``
(R), ``n_samples`` or ``gain_db`` + ``probability``, ``spacing_m`` (default 0.38 λ at
2.4 GHz), ``pattern`` (``circle``/``hex``), ``strategy`` (``best``/``first-above``),
``readings_per_sample``, ``tolerance_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from agents.behavior import Action, AgentContext, Observation
from agents.station import DEFAULT_SPACING_M, StationInputs, StationParams, StationState, station_step

__all__ = ["Station", "StationMemory"]


@dataclass(frozen=True)
class StationMemory:
    """What the behavior keeps between ticks: the station point and the machine's state."""

    station: tuple[float, float] | None
    machine: StationState


class Station:
    """Sample the RSS around a station point, then go to the best point (or the first good one)."""

    name: ClassVar[str] = "station"
    needs_radio: ClassVar[bool] = True

    def __init__(self, ctx: AgentContext) -> None:
        self.ctx = ctx
        p = ctx.group.params
        self.v_max = ctx.group.v_max
        self.options: dict[str, Any] = {
            "allowed_deviation": float(p.get("allowed_deviation_m", 0.1)),
            "spacing": float(p.get("spacing_m", DEFAULT_SPACING_M)),
            "pattern": str(p.get("pattern", "circle")),
            "strategy": str(p.get("strategy", "best")),
            "readings_per_sample": int(p.get("readings_per_sample", 1)),
            "tolerance": float(p.get("tolerance_m", 0.01)),
        }
        if "n_samples" in p:
            self.options["n_samples"] = int(p["n_samples"])
        else:
            self.options["gain_db"] = float(p.get("gain_db", 3.0))
            self.options["probability"] = float(p.get("probability", 0.95))
        fixed = p.get("station")
        self.fixed_station = (float(fixed[0]), float(fixed[1])) if fixed is not None else None
        self._params: dict[tuple[float, float], StationParams] = {}

    def params_for(self, station: tuple[float, float]) -> StationParams:
        params = self._params.get(station)
        if params is None:
            params = self._params[station] = StationParams(station=station, **self.options)
        return params

    def initial_state(self) -> StationMemory:
        return StationMemory(station=self.fixed_station, machine=StationState())

    def step(self, state: StationMemory, obs: Observation) -> tuple[StationMemory, Action]:
        x, y, theta = (float(v) for v in obs.pose)
        station = state.station or (x, y)
        params = self.params_for(station)
        rssi = obs.link.rssi_dbm if obs.link is not None else None
        speed = math.hypot(float(obs.velocity[0]), float(obs.velocity[1]))
        machine, out = station_step(state.machine, StationInputs(pose=(x, y, theta), rssi_dbm=rssi, time=obs.t,
                                                                 speed=speed), params)
        dx, dy = out.target[0] - x, out.target[1] - y
        dist = math.hypot(dx, dy)
        v = min(self.v_max, dist / self.ctx.dt)
        u = (v * dx / dist, v * dy / dist) if dist > 1e-12 else (0.0, 0.0)
        extra: dict[str, Any] = {"samples": len(out.samples), "rssi_dbm": None if rssi is None else float(rssi)}
        if out.local_average_db is not None:
            extra["local_average_db"] = float(out.local_average_db)
        valued = [s.rssi_dbm for s in out.samples if s.rssi_dbm is not None]
        if valued:
            extra["best_sample_dbm"] = float(max(valued))
        return StationMemory(station, machine), Action("velocity", u, mode=out.mode, waypoint=out.target,
                                                       extra=extra)
