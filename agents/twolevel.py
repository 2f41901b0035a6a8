"""The two-level architecture of Fig. 4.4 (§4.2.4, §4.5.2).

The high level (flocking, formation, ...) replans every ``plan_period_s`` of clock time
and hands a waypoint and its safe region W to the low level, which drives the vehicle
every control tick (:mod:`agents.lowlevel`) keeping its whole footprint inside W. W is the
unshrunk region ``V_i ∩ L_i ∩ S_i``: regions of different agents are disjoint, so
footprints that stay inside them cannot touch.

The thesis found (§4.5.3) that formation stability depends on the planning period: long
periods let the cars reach their waypoints and the group behaves as in the point-agent
analysis; short ones smooth the motion but disturb the formation. Both are a parameter
away (``plan_period_s``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from shapely.geometry import Polygon

from agents.behavior import Action, AgentContext, Observation
from agents.lowlevel import ControllerState, initial_state, lowlevel_step
from agents.vehicles import DynamicCar, Holonomic, KinematicCar, PoseState, Unicycle

__all__ = ["TwoLevel", "TwoLevelMemory", "vehicle_model", "needs_two_levels", "CMD_KIND"]

#: the world's command kind for each vehicle of the scenario
CMD_KIND = {"disc": "velocity", "unicycle": "unicycle", "kinematic-car": "car", "dynamic-car": "accel"}


def vehicle_model(ctx: AgentContext) -> Any:
    """The :mod:`agents.vehicles` model of the agent's group (same numbers as the world's body)."""
    g = ctx.group
    p = g.params
    if g.vehicle == "disc":
        return Holonomic(radius=g.radius_m, v_max=g.v_max)
    if g.vehicle == "unicycle":
        return Unicycle(radius=g.radius_m, v_max=g.v_max, omega_max=float(p.get("omega_max", 2.0)))
    length = float(p.get("length_m", 4.0 * g.radius_m))
    width = float(p.get("width_m", 2.0 * g.radius_m))
    wheelbase = float(p.get("wheelbase_m", 0.6 * length))
    delta_max = float(p.get("delta_max_rad", 0.6))
    if g.vehicle == "kinematic-car":
        return KinematicCar(length=length, width=width, wheelbase=wheelbase, delta_max=delta_max, v_max=g.v_max)
    return DynamicCar(length=length, width=width, wheelbase=wheelbase, delta_max=delta_max, v_max=g.v_max,
                      a_max=float(p.get("a_max", 1.0)))


def needs_two_levels(ctx: AgentContext) -> bool:
    """Cars and unicycles always; discs when they plan less often than every tick."""
    period = float(ctx.group.params.get("plan_period_s", ctx.scenario.dt_s))
    return ctx.group.vehicle != "disc" or period > ctx.scenario.dt_s * (1 + 1e-9)


@dataclass(frozen=True)
class TwoLevelMemory:
    """High-level state, low-level state, and the plan in force."""

    high: Any
    low: ControllerState
    waypoint: tuple[float, float] | None = None
    region: tuple[tuple[float, float], ...] = ()
    status: Action | None = None


class TwoLevel:
    """Wraps a high-level behavior with the low-level vehicle controller (Fig. 4.4)."""

    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext, high: Any) -> None:
        self.ctx = ctx
        self.high = high
        self.name = high.name
        self.needs_radio = high.needs_radio
        self.vehicle = vehicle_model(ctx)
        self.kind = CMD_KIND[ctx.group.vehicle]
        period = float(ctx.group.params.get("plan_period_s", ctx.scenario.dt_s))
        self.plan_every = max(1, int(round(period / ctx.scenario.dt_s)))
        self._polygons: dict[tuple, Polygon] = {}
        self.margin = float(ctx.group.params.get("footprint_margin_m", 0.05))
        n = ctx.scenario.agent_count
        self.models = [vehicle_model(AgentContext(i, ctx.scenario, ctx.scenario.agent_group(i))) for i in range(n)]

    def initial_state(self) -> TwoLevelMemory:
        return TwoLevelMemory(high=self.high.initial_state(), low=initial_state(self.vehicle))

    def _polygon(self, coords: tuple[tuple[float, float], ...]) -> Polygon:
        poly = self._polygons.get(coords)
        if poly is None:
            if len(self._polygons) > 8:
                self._polygons.clear()
            poly = self._polygons[coords] = Polygon(coords) if len(coords) >= 3 else Polygon()
        return poly

    def _stop(self, pose: PoseState) -> tuple[float, float]:
        stop = getattr(self.vehicle, "stop_command", None)
        if stop is not None:
            return tuple(float(c) for c in stop(pose, self.ctx.dt))
        return (0.0, 0.0)

    def _own_region(self, coords: tuple[tuple[float, float], ...], obs: Observation) -> tuple:
        """The high level's W, made to hold our footprint and none of our neighbours'.

        The high level sees points (rear axles); vehicles have extent. W' = (W ∪ own
        footprint) minus every sensed neighbour's footprint grown by a margin. As all
        agents plan at the same tick from the same instant, the regions stay disjoint:
        what one adds (its own footprint) is what every neighbour removes.
        """
        if len(coords) < 3 or isinstance(self.vehicle, Holonomic):
            return coords
        from shapely import union_all

        x, y, theta = (float(v) for v in obs.pose)
        region = Polygon(coords).union(self.vehicle.footprint(PoseState(x, y, theta)).buffer(self.margin))
        others = []
        headings = obs.neighbor_headings
        for j, (nid, pos) in enumerate(zip(obs.neighbor_ids, obs.neighbor_positions)):
            th = float(headings[j]) if headings is not None and j < len(headings) else 0.0
            model = self.models[int(nid)] if 0 <= int(nid) < len(self.models) else self.vehicle
            others.append(model.footprint(PoseState(float(pos[0]), float(pos[1]), th)).buffer(self.margin))
        if others:
            region = region.difference(union_all(others))
        if region.geom_type != "Polygon":
            parts = [g for g in getattr(region, "geoms", []) if g.geom_type == "Polygon"]
            mine = Polygon(self.vehicle.footprint(PoseState(x, y, theta)))
            parts.sort(key=lambda g: (not g.intersects(mine), -g.area))
            region = parts[0] if parts else Polygon()
        if region.is_empty:
            return ()
        return tuple((float(a), float(b)) for a, b in list(region.exterior.coords)[:-1])

    def step(self, state: TwoLevelMemory, obs: Observation) -> tuple[TwoLevelMemory, Action]:
        replan = state.waypoint is None or obs.k % self.plan_every == 0
        if replan:
            high_state, plan = self.high.step(state.high, obs)
            waypoint = plan.waypoint if plan.waypoint is not None else (float(obs.pose[0]), float(obs.pose[1]))
            region = self._own_region(plan.extra_region or plan.safe_region, obs)
            state = TwoLevelMemory(high=high_state, low=state.low, waypoint=waypoint, region=region, status=plan)
        x, y, theta = (float(v) for v in obs.pose)
        speed = math.hypot(float(obs.velocity[0]), float(obs.velocity[1]))
        if math.cos(theta) * float(obs.velocity[0]) + math.sin(theta) * float(obs.velocity[1]) < 0:
            speed = -speed
        pose = PoseState(x, y, theta, speed)
        region_poly = self._polygon(state.region)
        if region_poly.is_empty or not region_poly.is_valid:
            # No region to move in (the high level found none, or neighbours' footprints
            # cover it): stand, braking as the vehicle can.
            low = state.low
            command = self._stop(pose)
        else:
            low, command = lowlevel_step(state.low, pose, state.waypoint, region_poly, self.ctx.dt)
        plan = state.status
        extra = {**(plan.extra if plan else {}), "low_mode": low.mode, "planned": replan}
        action = Action(self.kind, (float(command[0]), float(command[1])), mode=plan.mode if plan else "",
                        waypoint=state.waypoint, safe_region=state.region, extra=extra,
                        yield_until=plan.yield_until if (plan and replan) else None,
                        uplink_bytes=plan.uplink_bytes if plan else None,
                        buffer_bytes=plan.buffer_bytes if plan else 0, lag_m=plan.lag_m if plan else 0.0)
        return TwoLevelMemory(high=state.high, low=low, waypoint=state.waypoint, region=state.region,
                              status=plan), action
