"""The ``station`` behavior on the bus: communication-aware positioning (thesis §3.2, §3.4).

It wraps the pure state machine of :mod:`commflock.agents.station.positioning`: at every tick it hands it the
agent's pose and the RSSI its radio link measured there, and drives towards the target
it returns. Where the behavior stands is the agent's start position unless the group's
``params.station`` gives one.

Group parameters (``[groups.params]``): ``station`` [x, y] (m), ``allowed_deviation_m``
(R), ``n_samples`` or ``gain_db`` + ``probability``, ``spacing_m`` (default 0.38 λ at
2.4 GHz), ``pattern`` (``circle``/``hex``), ``strategy`` (``best``/``first-above``),
``readings_per_sample``, ``tolerance_m``, ``point_timeout_s`` (give up a sample point
after that long; default: never, or see below).

Under two levels (Fig. 4.4), for a car, a unicycle or a disc that plans less often than
every tick, each sample point is a waypoint of
:class:`commflock.agents.vehicles.twolevel.TwoLevel` and the safe region is

    W = D(station, R + ρ) ∩ V_i ∩ S_i ∩ bounds, minus the obstacles,

with ρ = :func:`commflock.agents.vehicles.twolevel.claim_reach` (how far the vehicle's claim
reaches from its reference point) and ``V_i ∩ S_i ∩ bounds`` the unshrunk flocking region
of :func:`commflock.agents.flocking.step.region.safe_region`. ``tolerance_m`` then defaults to the
low level's ``goal_tol_m`` plus :data:`RUN_ON_SLACK_M` (``spacing_m`` must exceed twice it:
checked before launch), the way back goes to where the best sample was taken
(``return_to = "position"``), and ``point_timeout_s`` defaults to
:func:`default_point_timeout`. One-level discs: no region, tolerance 1 cm, no timeout
unless the group sets one. Why W is this set: docs/behaviors.md, Station under two levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from shapely.geometry import Point, Polygon

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.bus.settings import StationSettings
from commflock.agents.station.positioning import StationInputs, StationParams, StationState, station_step

__all__ = ["Station", "StationMemory", "RUN_ON_SLACK_M", "default_point_timeout", "station_region"]

#: under two levels ``tolerance_m`` defaults to the low level's ``goal_tol_m`` plus this:
#: the centimetre a stopping car's body may run on past where its wheels stopped, metres
RUN_ON_SLACK_M = 0.01


def default_point_timeout(ctx: AgentContext, allowed_deviation: float) -> float:
    """Default ``point_timeout_s`` under two levels, seconds.

    The time to drive across the allowed disc and a full turn at its minimum radius
    (``2 R + 2 π r_min``) at the low level's slowest speed, reversing
    (``reverse_speed · v_max``), doubled: a leg that takes longer is not getting there.
    """
    from commflock.agents.vehicles.lowlevel.state import LowLevelParams
    from commflock.agents.vehicles.twolevel import vehicle_model

    r_min = float(getattr(vehicle_model(ctx), "r_min", 0.0))
    slowest = LowLevelParams.reverse_speed * ctx.group.v_max
    return 2.0 * (2.0 * allowed_deviation + 2.0 * math.pi * r_min) / slowest


def station_region(position: Any, neighbors: Any, station: tuple[float, float], reach_m: float,
                   cell: Any) -> Polygon:
    """The safe region W of a station agent under two levels (see the module docstring).

    Parameters
    ----------
    position : (2,) array_like
        The agent's reference point q, metres.
    neighbors : (M, 2) array_like
        Sensed neighbours' positions, metres.
    station : (x, y)
        The station point, metres.
    reach_m : float
        R + ρ: the allowed deviation plus the claim's reach, metres.
    cell : callable
        ``cell(position, neighbors)``: the unshrunk flocking region ``V_i ∩ S_i ∩
        bounds`` minus the obstacles (:func:`commflock.agents.flocking.step.region.safe_region`'s ``region``).

    Returns
    -------
    shapely Polygon
        W; of several parts, the one holding q (else the largest); empty if none.
    """
    # the 64-gon circumscribes the disc of reach_m (its edges' midpoints on the circle)
    disc = Point(station).buffer(reach_m / math.cos(math.pi / 64), quad_segs=16)
    w = cell(position, neighbors).intersection(disc)
    parts = [w] if w.geom_type == "Polygon" else [g for g in getattr(w, "geoms", ()) if g.geom_type == "Polygon"]
    parts = [g for g in parts if not g.is_empty]
    if not parts:
        return Polygon()
    q = Point(float(position[0]), float(position[1]))
    return max(parts, key=lambda g: (g.intersects(q), g.area))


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
        from commflock.agents.vehicles.twolevel import needs_two_levels

        self.ctx = ctx
        p: StationSettings = ctx.group.settings.behavior
        self.v_max = ctx.group.v_max
        self.two_level = needs_two_levels(ctx)
        self.options: dict[str, Any] = {
            "allowed_deviation": p.allowed_deviation_m,
            "spacing": p.spacing_m,
            "pattern": p.pattern,
            "strategy": p.strategy,
            "readings_per_sample": p.readings_per_sample,
            "tolerance": p.tolerance_m if p.tolerance_m is not None else 0.01,
        }
        if self.two_level:
            from commflock.agents.vehicles.twolevel import goal_tolerance

            if p.tolerance_m is None:
                self.options["tolerance"] = goal_tolerance(ctx.group.two_level) + RUN_ON_SLACK_M
            self.options["return_to"] = "position"
        if p.n_samples is not None:
            self.options["n_samples"] = p.n_samples
        else:
            self.options["gain_db"] = p.gain_db
            self.options["probability"] = p.probability
        timeout = p.point_timeout_s
        if timeout is None and self.two_level:
            timeout = default_point_timeout(ctx, self.options["allowed_deviation"])
        if timeout is not None:
            self.options["point_timeout"] = float(timeout)
        self.fixed_station = p.station
        self._params: dict[tuple[float, float], StationParams] = {}
        self._cell = None
        if self.two_level:
            self._setup_region(ctx)

    def _setup_region(self, ctx: AgentContext) -> None:
        from commflock.agents.flocking.step.params import FlockingParams
        from commflock.agents.flocking.step.region import safe_region
        from commflock.agents.vehicles.twolevel import claim_reach
        from commflock.agents.geometry.visibility import ObstacleMap

        deviation = self.options["allowed_deviation"]
        self.reach_m = deviation + claim_reach(ctx)
        # only the unshrunk region is used: no body radius, margin, step or weight; mirror
        # neighbours (q outside their hull) at d = r_max_m cut no more than S_i does
        flock = FlockingParams(d=ctx.group.r_max_m, r_max=ctx.group.r_max_m, k_phi=0.0, epsilon=0.0,
                               u_max=max(deviation, 1e-3), body_radius=0.0, margin=0.0)
        obstacles = ObstacleMap.from_geometries([Polygon(o.polygon) for o in ctx.scenario.world.obstacles])
        bounds = ctx.scenario.world.bounds
        self._cell = lambda q, nbrs: safe_region(q, nbrs, flock, bounds=bounds, obstacles=obstacles).region

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch, under two levels: check the params make a valid station.

        Raises
        ------
        ScenarioError
            Naming the group's ``params`` when they do not (e.g. a ``spacing_m`` of at
            most twice the cars' arrival tolerance).
        """
        from commflock.agents.vehicles.twolevel import needs_two_levels
        from commflock.bus.errors import ScenarioError

        if not needs_two_levels(ctx):
            return
        try:
            Station(ctx).params_for((0.0, 0.0))
        except ValueError as exc:
            raise ScenarioError(ctx.scenario.source, f"groups[{ctx.group_index}].params",
                                f"{exc} (under two levels a vehicle stops within goal_tol_m, 0.05 m by "
                                f"default, of a sample point; tolerance_m defaults to that plus "
                                f"{RUN_ON_SLACK_M} m)") from None

    def params_for(self, station: tuple[float, float]) -> StationParams:
        params = self._params.get(station)
        if params is None:
            params = self._params[station] = StationParams(station=station, **self.options)
        return params

    def initial_state(self) -> StationMemory:
        return StationMemory(station=self.fixed_station, machine=StationState())

    def step(self, state: StationMemory, obs: Observation) -> tuple[StationMemory, Action]:
        from commflock.agents.flocking.behavior import polygon_vertices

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
        region: tuple[tuple[float, float], ...] = ()
        if self._cell is not None:
            extra["skipped"] = len(out.skipped)
            region = polygon_vertices(station_region((x, y), obs.neighbor_positions, station, self.reach_m,
                                                     self._cell))
        return StationMemory(station, machine), Action("velocity", u, mode=out.mode, waypoint=out.target,
                                                       safe_region=region, extra=extra)
