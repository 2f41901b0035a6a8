"""The ``flocking`` behavior: Voronoi flocking with obstacles towards a goal (Algorithm 2).

Every tick the agent computes its safe region ``W = V_i ∩ L_i ∩ S_i`` from the bodies it
senses (shrunk by its body radius plus a margin), the navigation-function-weighted
centroid of W and the constrained waypoint of (4.4)–(4.9) (:mod:`agents.flocking`), and
drives to the waypoint within the tick. With ``yielding = true`` it runs the variant of
§4.3.3: constraint (4.5) is dropped, and an agent whose step raised NF while a neighbour
with a lower id is in sensing range announces on the bus that it stands still for
``yield_ticks`` ticks; meanwhile its neighbours take 95 % of the distance towards it.

Group parameters (``[groups.params]``): ``d`` (m), ``k_phi`` (1/m), ``epsilon`` (m),
``u_max`` (m per tick; default ``v_max · dt``), ``margin_m`` (default 0.05 d), ``xi``
(navigation grid spacing, m; default d/4), ``yielding`` (bool), ``yield_share`` (0.95),
``yield_ticks`` (1). R_max is the group's ``r_max_m``, the body radius its ``radius_m``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from shapely.geometry import Polygon

from agents.behavior import Action, AgentContext, Observation
from agents.flocking import FlockingParams, flocking_step
from agents.navcache import scenario_navigation
from agents.visibility import ObstacleMap
from agents.yielding import YieldState, next_yield_state, should_yield

__all__ = ["Flocking", "FlockingMemory", "polygon_vertices"]


@dataclass(frozen=True)
class FlockingMemory:
    """What the agent remembers: only its yielding timer (Algorithm 2 is memoryless)."""

    yield_state: YieldState = YieldState()


def polygon_vertices(poly: Polygon, *, limit: int = 96) -> tuple[tuple[float, float], ...]:
    """Exterior vertices of ``poly`` for a status message (simplified past ``limit``)."""
    if poly.is_empty:
        return ()
    if poly.geom_type != "Polygon":
        poly = max(poly.geoms, key=lambda g: g.area)
    coords = list(poly.exterior.coords)[:-1]
    tolerance = 1e-3
    while len(coords) > limit:
        coords = list(poly.exterior.simplify(tolerance).coords)[:-1]
        tolerance *= 2
    return tuple((float(x), float(y)) for x, y in coords)


class Flocking:
    """Algorithm 2 of the thesis as an agent behavior (see the module docstring)."""

    name: ClassVar[str] = "flocking"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        if ctx.goal is None:
            raise ValueError(f"agent {ctx.agent_id}: behavior 'flocking' needs a goal")
        p = ctx.group.params
        g = ctx.group
        d = float(p.get("d", 1.0))
        self.ctx = ctx
        self.params = FlockingParams(
            d=d,
            r_max=g.r_max_m,
            k_phi=float(p.get("k_phi", 1.0)),
            epsilon=float(p.get("epsilon", 0.01 * d)),
            u_max=float(p.get("u_max", g.v_max * ctx.plan_period)),
            body_radius=g.radius_m,
            margin=float(p.get("margin_m", 0.05 * d)),
            yielding=bool(p.get("yielding", False)),
            yield_share=float(p.get("yield_share", 0.95)),
        )
        self.yield_ticks = int(p.get("yield_ticks", 1))
        xi = float(p.get("xi", d / 4))
        self.nav = scenario_navigation(ctx.scenario, ctx.goal, xi, ctx.cache_dir)
        self.obstacles = ObstacleMap.from_geometries([Polygon(o.polygon) for o in ctx.scenario.world.obstacles])
        self.bounds = ctx.scenario.world.bounds
        self.v_max = g.v_max

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: build the navigation function once, so every agent loads it."""
        p = ctx.group.params
        scenario_navigation(ctx.scenario, ctx.goal, float(p.get("xi", float(p.get("d", 1.0)) / 4)), ctx.cache_dir)

    def initial_state(self) -> FlockingMemory:
        return FlockingMemory()

    def step(self, state: FlockingMemory, obs: Observation) -> tuple[FlockingMemory, Action]:
        q = obs.pose[:2]
        if state.yield_state.yielding:
            nxt = next_yield_state(state.yield_state, decided=False, period=self.yield_ticks)
            nf = float(self.nav(q.reshape(1, 2))[0])
            return FlockingMemory(nxt), Action("velocity", (0.0, 0.0), mode="yielding",
                                               waypoint=(float(q[0]), float(q[1])), extra={"nf": nf})
        yielding_mask = None
        if self.params.yielding and obs.yielding:
            yielding_mask = np.array([int(i) in obs.yielding for i in obs.neighbor_ids], dtype=bool)
        res = flocking_step(q, obs.neighbor_positions, self.nav, self.params, obstacles=self.obstacles,
                            bounds=self.bounds, yielding_neighbors=yielding_mask)
        decided = self.params.yielding and should_yield(self.ctx.agent_id, obs.neighbor_ids, res.nf_before,
                                                        res.nf_after)
        nxt = next_yield_state(state.yield_state, decided=decided, period=self.yield_ticks)
        step = (res.waypoint - q) / self.ctx.dt
        speed = math.hypot(step[0], step[1])
        if speed > self.v_max:
            step *= self.v_max / speed
        mode = "stayed" if res.stayed else ("mirrored" if res.mirrored else "moving")
        extra: dict[str, Any] = {"nf": float(res.nf_before), "nf_next": float(res.nf_after),
                                 "method": res.method}
        return FlockingMemory(nxt), Action(
            "velocity", (float(step[0]), float(step[1])), mode=mode,
            waypoint=(float(res.waypoint[0]), float(res.waypoint[1])),
            safe_region=polygon_vertices(res.safe_region), extra=extra,
            extra_region=polygon_vertices(res.region),
            yield_until=obs.k + self.yield_ticks if decided else None,
        )
