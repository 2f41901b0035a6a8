"""The ``formation`` behavior: Voronoi formation control (Algorithm 3) on the bus.

Every tick the agent runs :func:`commflock.agents.formation.control.formation_step` on what it senses,
with the weight of the scenario: ``constant`` (k_φ = 0, a formation that holds still),
``navigation`` (φ = exp(-k_φ NF) towards the goal), or ``linear`` (eq. 4.14, φ =
exp(x cos α + y sin α)) whose heading α follows either ``heading_schedule`` (``[[t_s,
alpha], ...]``, piecewise constant in time) or ``heading_legs`` (a route of legs, each car
switching legs when it has passed a leg's finish line: :mod:`commflock.agents.formation.legs`), and can be
changed live by an operator on ``commflock/<run>/formation/heading`` (``commflock steer
RUN ALPHA``), which overrides both. Control noise (4.15) is drawn from the agent's own
seeded generator.

Bodies have size, so the step is kept inside the agent's safe region
``V_i ∩ L_i ∩ S_i`` shrunk by body radius plus margin (Theorem 4.4.1's convexity argument
for points, extended to discs): the agent goes as far as it can along the segment to the
formation's waypoint without leaving it (``step_clip = "segment"``, the default). With
``step_clip = "nearest"`` it goes to the point of the shrunk region nearest the waypoint
instead: a car whose step points into a wall then slides along it rather than standing.
This departs from the thesis, which has point agents and no walls this close: in fig4.16
the non-zero-mean noise (4.15) tilts every step 0.075 m towards the north-east, so cars
pushed against the underside of a wall were cut to a zero step along the segment and
stood there for the rest of the run (3 of 13 cars from 260 s on). Any point of the
region is as safe as the segment's end (Theorem 4.4.1 needs only that the step stays in
the region), and for the region's star shape the low level reaches it inside W.

Group parameters: ``d`` (m), ``weight`` (``constant``/``navigation``/``linear``),
``k_phi``, ``xi``, ``heading_schedule`` or ``heading_legs`` (not both), ``slope`` (1/m),
``noise`` ([low, high] m, the thesis's [0, 0.15]), ``u_max`` (m; default v_max · dt),
``margin_m``, ``rules`` (``extended``/``literal``), ``step_clip``
(``segment``/``nearest``). Bad values raise before launch (:meth:`Formation.prepare`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar, Sequence

import numpy as np
from shapely import contains_xy
from shapely.geometry import Point, Polygon
from shapely.ops import nearest_points

from commflock.agents.behavior import Action, AgentContext, Observation, require_reachable_goal
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.region import safe_region
from commflock.agents.flocking.behavior import polygon_vertices
from commflock.agents.formation.control import constant_weight, formation_step, linear_weight, navigation_weight
from commflock.agents.formation.legs import Leg, leg_after, parse_legs, parse_schedule
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.bus.errors import ScenarioError
from commflock.bus.params import param_info
from commflock.bus.settings import FormationSettings

__all__ = ["Formation", "FormationMemory", "heading_at", "farthest_inside", "nearest_inside", "steering"]

WEIGHTS = param_info(FormationSettings, "weight").choices
STEP_CLIPS = param_info(FormationSettings, "step_clip").choices


@dataclass
class FormationMemory:
    """The agent's noise generator (advanced in place, so a replay from the start matches)
    and, with ``heading_legs``, the leg it is on (it only advances)."""

    rng: np.random.Generator
    leg: int = 0


def steering(settings: FormationSettings) -> tuple[tuple[tuple[float, float], ...], tuple[Leg, ...] | None]:
    """The heading schedule and route legs of a formation group's settings, validated.

    The record has checked the rest (``heading_legs`` with ``heading_schedule``, or with a
    weight other than ``linear``; ``step_clip``): what is left is each entry's content.

    Returns
    -------
    schedule : tuple of (t_s, alpha)
        Seconds, radians (``[(0, 0)]`` when not given).
    legs : tuple of Leg or None
        None when the group steers by ``heading_schedule`` (or not by a linear weight).

    Raises
    ------
    ValueError
        On malformed entries (a leg without its finish line, times that go back).
    """
    if settings.heading_legs is not None:
        return ((0.0, 0.0),), parse_legs(settings.heading_legs)
    schedule = settings.heading_schedule if settings.heading_schedule is not None else [[0.0, 0.0]]
    return parse_schedule(schedule), None


def _first_of_group(ctx: AgentContext) -> int:
    """The id of the first agent of ``ctx``'s group."""
    return sum(g.count for g in ctx.scenario.groups[:ctx.group_index])


def heading_at(schedule: Sequence[tuple[float, float]], t: float) -> float:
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


def nearest_inside(region: Polygon, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """The point of ``region`` nearest ``end`` (metres); ``start`` when ``start`` is outside it.

    Unlike :func:`farthest_inside` a step that leaves the region keeps its component along
    the region's boundary (a car pushed against a wall slides along it). For a convex
    region the step is no longer than ``end - start``.
    """
    if region.is_empty or not contains_xy(region, start[0], start[1]):
        return start
    if contains_xy(region, end[0], end[1]):
        return end
    p = nearest_points(region, Point(float(end[0]), float(end[1])))[0]
    return np.array([p.x, p.y])


class Formation:
    """Algorithm 3 of the thesis as an agent behavior (see the module docstring)."""

    name: ClassVar[str] = "formation"
    needs_radio: ClassVar[bool] = False
    steerable: ClassVar[bool] = True  # obs.heading overrides the heading schedule

    def __init__(self, ctx: AgentContext) -> None:
        p: FormationSettings = ctx.group.settings.behavior
        g = ctx.group
        self.ctx = ctx
        self.d = p.d
        self.kind = p.weight
        self.slope = p.slope
        try:
            self.schedule, self.legs = steering(p)
        except ValueError as exc:
            raise ValueError(f"agent {ctx.agent_id}: params: {exc}") from None
        self.step_clip = p.step_clip
        self.noise = p.noise
        self.u_max = p.u_max if p.u_max is not None else g.v_max * ctx.plan_period
        self.rules = p.rules
        self.weight_nf = None
        if self.kind == "navigation":
            from commflock.agents.geometry.navigation_cache import scenario_navigation

            if ctx.goal is None:
                raise ValueError(f"agent {ctx.agent_id}: weight 'navigation' needs a goal")
            nav = scenario_navigation(ctx.scenario, ctx.goal, p.xi_m, ctx.cache_dir)
            self.weight_nf = navigation_weight(nav, p.k_phi)
        margin = p.margin_m if p.margin_m is not None else 0.05 * self.d
        self.safety = FlockingParams(d=self.d, r_max=g.r_max_m, k_phi=0.0, epsilon=0.0, u_max=self.u_max,
                                     body_radius=g.radius_m, margin=margin)
        self.obstacles = ObstacleMap.from_geometries([Polygon(o.polygon) for o in ctx.scenario.world.obstacles])
        self.bounds = ctx.scenario.world.bounds
        # With robot-to-robot radio a scheduled linear heading is the leader's (the group's
        # first agent) to know; the others steer by what they hear and tell it on.
        told = ctx.scenario.radio.r2r_by_radio and self.kind == "linear" and self.legs is None
        self.relays_heading = told
        self.leads = told and ctx.agent_id == _first_of_group(ctx)

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: check the steering params; build the navigation function once when the weight uses it.

        Raises
        ------
        ScenarioError
            Naming the group's ``params`` field when its steering is malformed; naming the
            goal when the weight ``navigation`` has none or cannot reach it.
        """
        p: FormationSettings = ctx.group.settings.behavior
        index = ctx.group_index
        try:
            steering(p)
        except ValueError as exc:
            raise ScenarioError(ctx.scenario.source, f"groups[{index}].params", str(exc)) from None
        if p.weight == "navigation":
            from commflock.agents.geometry.navigation_cache import scenario_navigation

            if ctx.goal is None:
                raise ScenarioError(ctx.scenario.source, "goal.position",
                                    f"groups[{index}]'s weight 'navigation' needs a goal: give [goal] position = "
                                    f"[x, y] or groups[{index}].goal")
            require_reachable_goal(ctx, scenario_navigation(ctx.scenario, ctx.goal, p.xi_m, ctx.cache_dir))

    def initial_state(self) -> FormationMemory:
        return FormationMemory(rng=self.ctx.rng(stream=45))

    def _weight(self, obs: Observation, leg: int) -> tuple[Any, float | None]:
        if self.kind == "constant":
            return constant_weight(), None
        if self.kind == "navigation":
            return self.weight_nf, None
        if obs.heading is not None:     # the operator overrides any schedule
            alpha = obs.heading
        elif self.relays_heading and not self.leads:  # the leader's heading as last heard (its first before)
            alpha = obs.told_heading[0] if obs.told_heading is not None else heading_at(self.schedule, 0.0)
        elif self.legs is not None:
            alpha = self.legs[leg].alpha
            if alpha is None:           # a hold leg: φ ≡ 1
                return constant_weight(), None
        else:
            alpha = heading_at(self.schedule, obs.t)
        return linear_weight(alpha, self.slope), alpha

    def step(self, state: FormationMemory, obs: Observation) -> tuple[FormationMemory, Action]:
        q = obs.pose[:2]
        if self.legs is not None:
            state = replace(state, leg=leg_after(self.legs, state.leg, q))
        weight, alpha = self._weight(obs, state.leg)
        noise = self.noise
        if noise is not None and self.legs is not None and self.legs[state.leg].alpha is None and obs.heading is None:
            # holding: (4.15) as printed is not zero-mean, and a standing formation would
            # drift with its mean (0.075 m per iteration on each axis) out of the exit; the
            # same draws, centred
            mean = 0.5 * (noise[0] + noise[1])
            noise = (noise[0] - mean, noise[1] - mean)
        res = formation_step(q, obs.neighbor_positions, self.d, weight=weight, noise=noise, rng=state.rng,
                             u_max=self.u_max, rules=self.rules)
        target = np.asarray(res.waypoint, dtype=float)
        sr = safe_region(q, obs.neighbor_positions, self.safety, bounds=self.bounds, obstacles=self.obstacles)
        clip = nearest_inside if self.step_clip == "nearest" else farthest_inside
        waypoint = clip(sr.shrunk, q, target)
        step = (waypoint - q) / self.ctx.dt
        speed = math.hypot(step[0], step[1])
        v_max = self.ctx.group.v_max
        if speed > v_max:
            step *= v_max / speed
        clipped = bool(np.hypot(*(waypoint - target)) > 1e-9)
        extra: dict[str, Any] = {"mirror_rule": str(res.mirror_rule), "n_delaunay": int(res.n_delaunay),
                                 "clipped_to_safe_region": clipped}
        if alpha is not None:
            extra["alpha"] = float(alpha)
        if self.legs is not None:
            extra["leg"] = int(state.leg)
        return state, Action("velocity", (float(step[0]), float(step[1])), mode=str(res.mirror_rule),
                             waypoint=(float(waypoint[0]), float(waypoint[1])),
                             safe_region=polygon_vertices(sr.shrunk), extra=extra,
                             extra_region=polygon_vertices(sr.region), tell_heading=self._told(obs, alpha))

    def _told(self, obs: Observation, alpha: float | None) -> tuple[float, int] | None:
        """The heading this robot tells its neighbours: the leader its own, stamped now; the
        others the newest they heard, with its stamp (None: nothing to tell)."""
        if not self.relays_heading:
            return None
        if self.leads:
            return None if alpha is None else (float(alpha), int(obs.k))
        return obs.told_heading
