"""The ``flocking`` behavior: Voronoi flocking with obstacles towards a goal (Algorithm 2).

Every tick the agent computes its safe region ``W = V_i ∩ L_i ∩ S_i`` from the bodies it
senses (shrunk by its body radius plus a margin), the navigation-function-weighted
centroid of W and the constrained waypoint of (4.4)–(4.9) (:mod:`commflock.agents.flocking.step`), and
drives to the waypoint within the tick. With ``yielding = true`` it runs the variant of
§4.3.3: constraint (4.5) is dropped, and an agent whose step raised NF while a neighbour
with a lower id is in sensing range announces on the bus that it stands still for
``yield_ticks`` ticks; meanwhile its neighbours take 95 % of the distance towards it.

Group parameters (``[groups.params]``): ``d`` (m), ``k_phi`` (1/m), ``epsilon`` (m),
``u_max`` (m per tick; default ``v_max · dt``), ``margin_m`` (default 0.05 d), ``xi``
(navigation grid spacing, m; default d/4), ``yielding`` (bool), ``yield_share`` (0.95),
``yield_ticks`` (1), ``yield_on_stall`` (true: a blocked agent yields too, stepping
back first, see :func:`commflock.agents.flocking.yielding.should_yield` and :func:`commflock.agents.flocking.step.waypoint.retreat_step`), ``silent_as_obstacles`` (true). R_max is the group's ``r_max_m``,
the body radius its ``radius_m``.

Silent neighbours (the world reports a body *silent* when its robot's liveliness token
is gone) are obstacles, not flockmates: a disc of the body's radius for the line of sight
and the region, and of its radius plus the agent's clearance in a navigation function of
the map plus the silent bodies, rebuilt from the map's whenever the set changes
(:mod:`commflock.agents.geometry.navigation_added`) and cached on disk by content.
``silent_as_obstacles = false`` keeps the thesis's plain Algorithm 2 (the dead stay
neighbours). Why, and why it is safe: docs/architecture.md, Silent robots.

``los_pairs`` (agent ids of the group) name partners that keep line of sight: each
partner it senses alive and sees cuts the agent's safe region to the convex region the
two share (:func:`commflock.agents.geometry.pair_sight.shared_sight_region`, computed
from the map and the two sensed positions, so both get the same set); see
docs/behaviors.md, Line of sight between pairs.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import shapely
from shapely.geometry import Point, Polygon

from commflock.agents.behavior import Action, AgentContext, Observation, require_reachable_goal
from commflock.agents.flocking.step.params import FlockingParams, SafeRegion
from commflock.agents.flocking.step.waypoint import flocking_step, yield_decision
from commflock.agents.geometry.navigation_cache import cached_navigation, scenario_navigation
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.navigation_added import AddedObstacles
from commflock.agents.geometry.pair_sight import shared_sight_region
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.agents.flocking.yielding import YieldState, next_yield_state
from commflock.agents.geometry.voronoi import clip_convex
from commflock.agents.flocking.step.polygons import _edge_halfplanes
from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import GroupSpec
from commflock.bus.settings import FlockingSettings

__all__ = ["Flocking", "FlockingMemory", "group_flocking_params", "polygon_vertices", "region_vertices", "remembered_silent",
           "SURROUNDINGS_KEPT"]

SURROUNDINGS_KEPT = 8
"""How many sets of silent bodies an agent keeps the navigation function of (the latest
used). Each is a grid over the whole field (1-2.5 MB kept at N = 1000's 228 m field): a
set that only grows, tick by tick, as neighbours are taken for frozen would otherwise keep
one per tick."""


@dataclass(frozen=True)
class FlockingMemory:
    """What the agent remembers: its yielding timer and the silent bodies it has sensed.

    Algorithm 2 itself is memoryless; ``silent`` holds ``(id, x [m], y [m], radius [m])``
    of each body last reported silent, sorted by id.
    """

    yield_state: YieldState = YieldState()
    silent: tuple[tuple[int, float, float, float], ...] = ()


def remembered_silent(known: tuple[tuple[int, float, float, float], ...],
                      obs: Observation) -> tuple[tuple[int, float, float, float], ...]:
    """Update the silent bodies remembered with what tick ``obs.k`` senses.

    A neighbour reported silent is added (positions rounded to a millimetre, so agents
    that see the same body agree on it exactly); one reported alive is removed; bodies out
    of range are kept, as a dead body does not move.
    """
    if not known and not obs.neighbor_silent.any():
        return ()
    table = {entry[0]: entry for entry in known}
    for j, pos, radius, silent in zip(obs.neighbor_ids.tolist(), obs.neighbor_positions.tolist(),
                                      obs.neighbor_radii.tolist(), obs.neighbor_silent.tolist()):
        if silent:
            table[j] = (j, round(pos[0], 3), round(pos[1], 3), float(radius))
        else:
            table.pop(j, None)
    return tuple(table[j] for j in sorted(table))


def polygon_vertices(poly: Polygon, *, limit: int = 96) -> tuple[tuple[float, float], ...]:
    """Exterior vertices of ``poly`` for a status message (simplified past ``limit``)."""
    if poly.is_empty:
        return ()
    if poly.geom_type != "Polygon":
        poly = max(poly.geoms, key=lambda g: g.area)
    coords = shapely.get_coordinates(poly.exterior)[:-1]
    tolerance = 1e-3
    while len(coords) > limit:
        coords = shapely.get_coordinates(poly.exterior.simplify(tolerance))[:-1]
        tolerance *= 2
    return tuple(map(tuple, coords.tolist()))


def region_vertices(sr: SafeRegion, *, shrunk: bool, limit: int = 96) -> tuple[tuple[float, float], ...]:
    """:func:`polygon_vertices` of ``sr.shrunk`` (or ``sr.region``) for a status message.

    A convex region gives its vertex array as it is: the same tuples as the polygon
    built from it, without building that polygon. Past ``limit`` vertices, or with
    obstacles in view, the polygon is simplified as :func:`polygon_vertices` does.
    """
    xy = sr.shrunk_xy if shrunk else sr.region_xy
    if sr.convex and xy.shape[0] <= limit:
        return tuple(map(tuple, xy.tolist())) if xy.shape[0] >= 3 else ()
    return polygon_vertices(sr.shrunk if shrunk else sr.region, limit=limit)


def group_flocking_params(group: GroupSpec, plan_period: float) -> FlockingParams:
    """The step parameters of a ``flocking`` group, its defaults resolved.

    Parameters
    ----------
    group : GroupSpec
        The group; its ``params`` table is read as :class:`~commflock.bus.settings.FlockingSettings`.
    plan_period : float
        How often the agent plans [s]; the default step bound is ``v_max · plan_period``.

    Returns
    -------
    FlockingParams
        ε defaults to 0.01 d, ``u_max`` to ``v_max · plan_period`` [m], the margin to 0.05 d.
    """
    p: FlockingSettings = group.settings.behavior
    d = p.d
    return FlockingParams(
        d=d,
        r_max=group.r_max_m,
        k_phi=p.k_phi,
        epsilon=p.epsilon if p.epsilon is not None else 0.01 * d,
        u_max=p.u_max if p.u_max is not None else group.v_max * plan_period,
        body_radius=group.radius_m,
        margin=p.margin_m if p.margin_m is not None else 0.05 * d,
        yielding=p.yielding,
        yield_share=p.yield_share,
        yield_on_stall=p.yield_on_stall,
    )


class Flocking:
    """Algorithm 2 of the thesis as an agent behavior (see the module docstring)."""

    name: ClassVar[str] = "flocking"
    needs_radio: ClassVar[bool] = False
    needs_goal: ClassVar[bool] = True

    def __init__(self, ctx: AgentContext) -> None:
        if ctx.goal is None:
            raise ValueError(f"agent {ctx.agent_id}: behavior 'flocking' needs a goal")
        p: FlockingSettings = ctx.group.settings.behavior
        g = ctx.group
        self.ctx = ctx
        self.params = group_flocking_params(g, ctx.plan_period)
        self.yield_ticks = p.yield_ticks
        self.xi = p.xi_m
        self.nav = scenario_navigation(ctx.scenario, ctx.goal, self.xi, ctx.cache_dir)
        self.silent_as_obstacles = p.silent_as_obstacles
        self.map_obstacles = [Polygon(o.polygon) for o in ctx.scenario.world.obstacles]
        self.obstacles = ObstacleMap.from_geometries(self.map_obstacles)
        self.bounds = ctx.scenario.world.bounds
        self.added = AddedObstacles(self.nav, self.map_obstacles, self.bounds)
        self._surroundings: OrderedDict[tuple, tuple[NavigationFunction, ObstacleMap]] = OrderedDict()
        self.v_max = g.v_max
        self.partners = p.los_partners.get(ctx.agent_id, ())
        # whether a step without silent neighbours reads their ids (yielding, line-of-sight partners)
        self.reads_ids = self.params.yielding or bool(self.partners)

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: build the navigation function once, so every agent loads it,
        and check on it that the goal is reachable from every start.

        Raises
        ------
        ScenarioError
            Naming the goal, when obstacles wall it off (:func:`~commflock.agents.behavior.require_reachable_goal`).
        """
        nav = scenario_navigation(ctx.scenario, ctx.goal, ctx.group.settings.behavior.xi_m, ctx.cache_dir)
        require_reachable_goal(ctx, nav)
        first, last = ctx.agent_id, ctx.agent_id + ctx.group.count - 1
        for n, pair in enumerate(ctx.group.settings.behavior.los_pairs or ()):
            outside = [int(i) for i in pair if not first <= i <= last]
            if outside:
                raise ScenarioError(ctx.scenario.source, f"groups[{ctx.group_index}].params.los_pairs[{n}]",
                                    f"agent {outside[0]} is not in this group (its agents are {first} to {last})")

    def initial_state(self) -> FlockingMemory:
        return FlockingMemory()

    def surroundings(self, silent: tuple[tuple[int, float, float, float], ...],
                     q: np.ndarray) -> tuple[NavigationFunction, ObstacleMap]:
        """Navigation function and obstacles of the map plus the silent bodies.

        Each silent body is a disc obstacle of its own radius for the line of sight and
        the body-shrunk region, and a disc of its radius plus this agent's clearance for
        the navigation function (the centres this agent cannot take). If the silent bodies
        wall the agent off from the goal (NF infinite at ``q``), the map's navigation
        function is used: standing still behind them would be no better.
        """
        discs = tuple((x, y, r) for _, x, y, r in silent) if self.silent_as_obstacles else ()
        if not discs:
            return self.nav, self.obstacles
        hit = self._surroundings.get(discs)
        if hit is not None:
            self._surroundings.move_to_end(discs)
        else:
            bodies = [Point(x, y).buffer(r, quad_segs=8) for x, y, r in discs]
            grown = [Point(x, y).buffer(r + self.params.clearance, quad_segs=8) for x, y, r in discs]
            # Built from the map's function (the full build's function, 60-80x cheaper);
            # stored as a cache entry so the kept functions are mapped file pages, not
            # private arrays (bench/README.md, silent_nf.py).
            nav = cached_navigation(self.map_obstacles + grown, self.bounds, self.ctx.goal, self.xi,
                                    self.ctx.cache_dir, build=lambda: self.added.build(grown))
            hit = (nav, ObstacleMap.from_geometries(self.map_obstacles + bodies))
            self._surroundings[discs] = hit
            if len(self._surroundings) > SURROUNDINGS_KEPT:
                self._surroundings.popitem(last=False)
        nav, omap = hit
        if not np.isfinite(nav(q.reshape(1, 2))[0]):
            return self.nav, omap
        return nav, omap

    def sight_region(self, q: np.ndarray, ids: np.ndarray,
                     positions: np.ndarray) -> tuple[np.ndarray | None, int, int]:
        """The convex region this agent's step is kept in to keep sight of its partners.

        For each partner among the live neighbours ``ids`` (at ``positions`` [m]) that it
        sees, the region the two share (computed from the map's obstacles alone, which
        both know); their intersection. Returns it (None when no partner constrains the
        step), how many partners it holds and how many are sensed but out of sight.
        """
        region, held, blocked = None, 0, 0
        for j, pos in zip(ids.tolist(), positions):
            if j not in self.partners:
                continue
            shared = shared_sight_region(q, pos, self.obstacles, clearance=self.params.clearance,
                                         radius=0.5 * self.params.r_max, segments=int(self.params.disc_segments))
            if shared is None:
                blocked += 1
                continue
            held += 1
            region = shared if region is None else clip_convex(region, *_edge_halfplanes(shared))
        return region, held, blocked

    def step(self, state: FlockingMemory, obs: Observation) -> tuple[FlockingMemory, Action]:
        q = obs.pose[:2]
        any_silent = obs.any_silent
        silent = remembered_silent(state.silent, obs) if state.silent or any_silent else ()
        nav, obstacles = self.surroundings(silent, q)
        if state.yield_state.yielding:
            nxt = next_yield_state(state.yield_state, decided=False, period=self.yield_ticks)
            nf = float(nav(q.reshape(1, 2))[0])
            return FlockingMemory(nxt, silent), Action("velocity", (0.0, 0.0), mode="yielding",
                                               waypoint=(float(q[0]), float(q[1])), extra={"nf": nf})
        # Silent bodies are obstacles now, not flockmates: no Voronoi share, no mirror
        # cohesion towards them, and nobody yields to the dead.
        # the ids are read only by what uses them (the open field's plain step does not)
        ids = obs.neighbor_ids if self.reads_ids or any_silent else None
        positions = obs.neighbor_positions
        if self.silent_as_obstacles and any_silent:
            live = ~obs.neighbor_silent
            ids, positions = ids[live], positions[live]
        yielding_mask = None
        if self.params.yielding and obs.yielding:
            yielding_mask = np.array([int(i) in obs.yielding for i in ids], dtype=bool)
        keep_in, held, blocked = self.sight_region(q, ids, positions) if self.partners else (None, 0, 0)
        res = flocking_step(q, positions, nav, self.params, obstacles=obstacles,
                            bounds=self.bounds, yielding_neighbors=yielding_mask, keep_in=keep_in)
        decided, res = yield_decision(self.ctx.agent_id, ids, q, res, nav, self.params)
        nxt = next_yield_state(state.yield_state, decided=decided, period=self.yield_ticks)
        # in Python floats (the same IEEE operations numpy does on the 2-vectors, without
        # four small arrays per step)
        (wx, wy), (qx, qy), dt = res.waypoint.tolist(), q.tolist(), self.ctx.dt
        vx, vy = (wx - qx) / dt, (wy - qy) / dt
        speed = math.hypot(vx, vy)
        if speed > self.v_max:
            scale = self.v_max / speed
            vx, vy = vx * scale, vy * scale
        mode = "stayed" if res.stayed else ("mirrored" if res.mirrored else "moving")
        sr = res.regions
        extra: dict[str, Any] = {"nf": float(res.nf_before), "nf_next": float(res.nf_after),
                                 "method": res.method, "silent": len(silent)}
        if self.partners:
            extra |= {"los_held": held, "los_blocked": blocked}
        # the same memory when nothing in it changed (most ticks: no new record)
        memory = state if nxt is state.yield_state and silent == state.silent else FlockingMemory(nxt, silent)
        return memory, Action(
            "velocity", (vx, vy), mode=mode,
            waypoint=(wx, wy),
            safe_region=region_vertices(sr, shrunk=True), extra=extra,
            extra_region=region_vertices(sr, shrunk=False),
            yield_until=obs.k + self.yield_ticks if decided else None,
        )
