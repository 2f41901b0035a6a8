"""The ``formation`` behavior: Voronoi formation control (Algorithm 3) on the bus.

Every tick the agent runs :func:`agents.formation.formation_step` on what it senses,
with the weight of the scenario: ``constant`` (k_φ = 0, a formation that holds still),
``navigation`` (φ = exp(-k_φ NF) towards the goal), or ``linear`` (eq. 4.14, φ =
exp(x cos α + y sin α)) whose heading α follows ``heading_schedule`` (``[[t_s, alpha],
...]``, piecewise constant) and can be changed live by an operator on
``commflock/<run>/formation/heading`` (``commflock steer RUN ALPHA``). Control noise
(4.15) is drawn from the agent's own seeded generator.

Bodies have size, so the step is kept inside the agent's safe region
``V_i ∩ L_i ∩ S_i`` shrunk by body radius plus margin (Theorem 4.4.1's convexity argument
for points, extended to discs): the agent goes as far as it can along the segment to the
formation's waypoint without leaving it.

Group parameters: ``d`` (m), ``weight`` (``constant``/``navigation``/``linear``),
``k_phi``, ``xi``, ``heading_schedule``, ``slope`` (1/m), ``noise`` ([low, high] m, the
thesis's [0, 0.15]), ``u_max`` (m; default v_max · dt), ``margin_m``, ``rules``
(``extended``/``literal``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from shapely import contains_xy
from shapely.geometry import Polygon

from agents.behavior import Action, AgentContext, Observation
from agents.flocking import FlockingParams, safe_region
from agents.flocking_behavior import polygon_vertices
from agents.formation import constant_weight, formation_step, linear_weight, navigation_weight
from agents.visibility import ObstacleMap

__all__ = ["Formation", "FormationMemory", "heading_at", "farthest_inside"]

WEIGHTS = ("constant", "navigation", "linear")


@dataclass
class FormationMemory:
    """The agent's noise generator (advanced in place, so a replay from the start matches)."""

    rng: np.random.Generator


def heading_at(schedule: list[tuple[float, float]], t: float) -> float:
    """The heading α [rad] of a piecewise-constant schedule ``[(t_s, alpha), ...]`` at time t."""
    alpha = schedule[0][1] if schedule else 0.0
    for t_s, a in schedule:
        if t >= t_s:
            alpha = a
    return float(alpha)


def farthest_inside(region: Polygon, start: np.ndarray, end: np.ndarray, *, iterations: int = 30) -> np.ndarray:
    """The point of segment start–end farthest from ``start`` still inside ``region``.

    ``region`` is star-shaped from ``start`` (a convex cell cut by a visibility polygon),
    so bisection on the segment finds the exit point; ``start`` is returned when it is
    itself outside (the agent then stays).
    """
    if region.is_empty or not contains_xy(region, start[0], start[1]):
        return start
    if contains_xy(region, end[0], end[1]):
        return end
    lo, hi = 0.0, 1.0
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        p = start + mid * (end - start)
        if contains_xy(region, p[0], p[1]):
            lo = mid
        else:
            hi = mid
    return start + lo * (end - start)


class Formation:
    """Algorithm 3 of the thesis as an agent behavior (see the module docstring)."""

    name: ClassVar[str] = "formation"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        p = ctx.group.params
        g = ctx.group
        self.ctx = ctx
        self.d = float(p.get("d", 1.0))
        self.kind = str(p.get("weight", "linear"))
        if self.kind not in WEIGHTS:
            raise ValueError(f"agent {ctx.agent_id}: params.weight must be one of {WEIGHTS}, got {self.kind!r}")
        self.slope = float(p.get("slope", 1.0))
        self.schedule = [(float(t), float(a)) for t, a in p.get("heading_schedule", [[0.0, 0.0]])]
        noise = p.get("noise")
        self.noise = (float(noise[0]), float(noise[1])) if noise is not None else None
        self.u_max = float(p.get("u_max", g.v_max * ctx.plan_period))
        self.rules = str(p.get("rules", "extended"))
        self.weight_nf = None
        if self.kind == "navigation":
            from agents.navcache import scenario_navigation

            if ctx.goal is None:
                raise ValueError(f"agent {ctx.agent_id}: weight 'navigation' needs a goal")
            nav = scenario_navigation(ctx.scenario, ctx.goal, float(p.get("xi", self.d / 4)), ctx.cache_dir)
            self.weight_nf = navigation_weight(nav, float(p.get("k_phi", 1.0)))
        self.safety = FlockingParams(d=self.d, r_max=g.r_max_m, k_phi=0.0, epsilon=0.0, u_max=self.u_max,
                                     body_radius=g.radius_m, margin=float(p.get("margin_m", 0.05 * self.d)))
        self.obstacles = ObstacleMap.from_geometries([Polygon(o.polygon) for o in ctx.scenario.world.obstacles])
        self.bounds = ctx.scenario.world.bounds

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: build the navigation function once when the weight uses it."""
        p = ctx.group.params
        if p.get("weight") == "navigation" and ctx.goal is not None:
            from agents.navcache import scenario_navigation

            scenario_navigation(ctx.scenario, ctx.goal, float(p.get("xi", float(p.get("d", 1.0)) / 4)),
                                ctx.cache_dir)

    def initial_state(self) -> FormationMemory:
        return FormationMemory(rng=self.ctx.rng(stream=45))

    def _weight(self, obs: Observation) -> tuple[Any, float | None]:
        if self.kind == "constant":
            return constant_weight(), None
        if self.kind == "navigation":
            return self.weight_nf, None
        alpha = obs.heading if obs.heading is not None else heading_at(self.schedule, obs.t)
        return linear_weight(alpha, self.slope), alpha

    def step(self, state: FormationMemory, obs: Observation) -> tuple[FormationMemory, Action]:
        q = obs.pose[:2]
        weight, alpha = self._weight(obs)
        res = formation_step(q, obs.neighbor_positions, self.d, weight=weight, noise=self.noise, rng=state.rng,
                             u_max=self.u_max, rules=self.rules)
        sr = safe_region(q, obs.neighbor_positions, self.safety, bounds=self.bounds, obstacles=self.obstacles)
        waypoint = farthest_inside(sr.shrunk, q, np.asarray(res.waypoint, dtype=float))
        step = (waypoint - q) / self.ctx.dt
        speed = math.hypot(step[0], step[1])
        v_max = self.ctx.group.v_max
        if speed > v_max:
            step *= v_max / speed
        clipped = bool(np.hypot(*(waypoint - np.asarray(res.waypoint))) > 1e-9)
        extra: dict[str, Any] = {"mirror_rule": str(res.mirror_rule), "n_delaunay": int(res.n_delaunay),
                                 "clipped_to_safe_region": clipped}
        if alpha is not None:
            extra["alpha"] = float(alpha)
        return state, Action("velocity", (float(step[0]), float(step[1])), mode=str(res.mirror_rule),
                             waypoint=(float(waypoint[0]), float(waypoint[1])),
                             safe_region=polygon_vertices(sr.shrunk), extra=extra,
                             extra_region=polygon_vertices(sr.region))
