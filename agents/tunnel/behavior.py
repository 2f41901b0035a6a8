"""The ``sensor`` and ``relay`` behaviors of the tunnel mission (thesis Fig. 1.6).

A scenario has two groups of ``sensor`` nodes (A, the first, and B) that never move: each
generates ``data_rate_Bps`` for its ``sink`` and forwards the data of others hop by hop
(:mod:`commflock.agents.tunnel.forwarding`) along the most-delivering routes it learns from
beacons (:mod:`commflock.agents.tunnel.routing`). ``relay`` robots run the same node and
place themselves in the gap between the two groups' last live nodes
(:mod:`commflock.agents.tunnel.placement`):

1. **transit** to its slot (rank r among the live relays, ordered by how far along A → B
   they start; with a ``path``, slots planned on the bore's centre line with its walls,
   driven to along it);
2. **sampling**: N points on a circle about the slot (Prop. 3.2.2 radius for spacing Δ),
   ``dwell_ticks`` at each, reading the RSSI of the beacons of its two route neighbours
   (the node or relay on each side); a point's reading is the weaker side's;
3. **hold** at the best point (the §3.2 'best' strategy).

A node or relay is failed once the robot senses its body silent; a slot that moves by
more than ``replan_m`` (a relay failed, or a node found failed) sends it back to transit.
All traffic is robot-to-robot radio (``robot_to_robot = "radio"``): beacons and data are
frames lost with their link's PRR.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Any, ClassVar

import numpy as np
import shapely

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.agents.station.sampling import circle_points, circle_radius
from commflock.agents.tunnel.forwarding import NodeCounts, NodeQueues, forward_step
from commflock.agents.tunnel.placement import (HopSnr, best_sample, gap_ends, hop_snr_db, path_slots, path_waypoint, safe_step,
                                                slots)
from commflock.agents.tunnel.routing import RoutingParams, RoutingState, beacon, beacon_due, update_routes
from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import Scenario
from commflock.bus.starts import start_positions

__all__ = ["Sensor", "Relay", "NodeMemory", "RelayMemory", "TunnelLayout", "tunnel_layout", "planned_snr"]

#: a sample point where a route neighbour was not heard reads this [dBm]
_UNHEARD_DBM = -200.0


@dataclass(frozen=True)
class TunnelLayout:
    """The mission's map: each group's node positions [m], the relays in rank order, the sinks."""

    group_a: dict[int, tuple[float, float]]
    group_b: dict[int, tuple[float, float]]
    relays: tuple[int, ...]
    destinations: tuple[int, ...]


def _members(scenario: Scenario, behavior: str) -> list[list[int]]:
    out, first = [], 0
    for g in scenario.groups:
        if g.behavior == behavior:
            out.append(list(range(first, first + g.count)))
        first += g.count
    return out


def tunnel_layout(scenario: Scenario) -> TunnelLayout:
    """The layout of a tunnel scenario (two ``sensor`` groups, any ``relay`` groups)."""
    starts = start_positions(scenario)
    sensors = _members(scenario, "sensor")
    a = {i: tuple(map(float, starts[i])) for i in (sensors[0] if sensors else [])}
    b = {i: tuple(map(float, starts[i])) for i in (sensors[1] if len(sensors) > 1 else [])}
    axis = np.subtract(np.mean(list(b.values()), axis=0), np.mean(list(a.values()), axis=0)) if a and b else np.ones(2)
    relays = [i for ids in _members(scenario, "relay") for i in ids]
    relays.sort(key=lambda i: (float(np.dot(starts[i], axis)), i))
    sinks = sorted({int(g.settings.behavior.sink) for g in scenario.groups
                    if g.behavior == "sensor" and g.settings.behavior.sink is not None})
    return TunnelLayout(a, b, tuple(relays), tuple(sinks))


def planned_snr(scenario: Scenario, *, clearance_m: float = 0.0, margin_db: float = 0.0) -> HopSnr:
    """The SNR [dB] a relay plans a hop with (:func:`~commflock.agents.tunnel.placement.hop_snr_db`):
    the scenario's path loss, ``wall_loss_db`` per wall of the map grown by ``clearance_m`` [m],
    less ``margin_db``."""
    spec = scenario.radio
    walls = tuple(tuple(map(tuple, shapely.get_coordinates(shapely.buffer(shapely.Polygon(o.polygon), clearance_m))))
                  if clearance_m > 0.0 else o.polygon for o in scenario.world.obstacles)
    return functools.partial(hop_snr_db, pl0_db=spec.pl0_db, exponent=spec.path_loss_exponent,
                             noise_floor_dbm=spec.noise_floor_dbm, margin_db=margin_db, walls=walls,
                             wall_loss_db=spec.settings.wall_loss_db)


def _check(ctx: AgentContext) -> None:
    """Refuse a scenario the tunnel nodes cannot run in (ScenarioError naming the field)."""
    index, source, scenario = ctx.group_index, ctx.scenario.source, ctx.scenario
    if not scenario.radio.r2r_by_radio:
        raise ScenarioError(source, "radio.robot_to_robot",
                            f"behavior '{ctx.group.behavior}' of groups[{index}] routes over robot-to-robot links: "
                            "set robot_to_robot = 'radio'")
    if len(_members(scenario, "sensor")) != 2:
        raise ScenarioError(source, "groups", "a tunnel needs exactly two groups of behavior 'sensor' (A and B)")
    sensors = {i for ids in _members(scenario, "sensor") for i in ids}
    for gi, g in enumerate(scenario.groups):
        if g.behavior == "sensor" and g.settings.behavior.sink is not None and g.settings.behavior.sink not in sensors:
            raise ScenarioError(source, f"groups[{gi}].params.sink",
                                f"agent {g.settings.behavior.sink} is not a 'sensor' node")


@dataclass(frozen=True)
class NodeMemory:
    """A node's routing state, queues and counts."""

    routing: RoutingState = field(default_factory=RoutingState)
    queues: NodeQueues = field(default_factory=NodeQueues)
    counts: NodeCounts = field(default_factory=NodeCounts)


class _Node:
    """The network part every tunnel node runs (sensor or relay)."""

    def __init__(self, ctx: AgentContext) -> None:
        s = ctx.settings
        self.me, self.dt = ctx.agent_id, ctx.dt
        self.layout = tunnel_layout(ctx.scenario)
        self.params = RoutingParams(destinations=self.layout.destinations, beacon_period_ticks=s.beacon_period_ticks,
                                    window_ticks=s.window_ticks, min_prr=s.min_prr, max_metric=s.max_metric,
                                    hop_cost=s.hop_cost)
        radio = ctx.scenario.radio.settings
        self.frame_bytes = radio.frame_bytes
        self.air_frames = max(1, math.floor(ctx.dt / (8.0 * radio.frame_bytes / radio.nominal_bps)))
        self.capacity = s.queue_bytes
        sink = getattr(s, "sink", None)
        rate = float(getattr(s, "data_rate_Bps", 0.0))
        self.sink, self.per_tick = (int(sink), rate * ctx.dt) if sink is not None and sink != self.me else (None, 0.0)

    def tick(self, mem: NodeMemory, obs: Observation, *, silent: bool = False) -> tuple[NodeMemory, dict[str, Any]]:
        """The routing and data plane of tick k: the next memory and the status fields to send.

        ``silent``: the node keeps no route (it hears beacons, advertises none, holds its data)
        and forgets its feasibility distances, so that it starts afresh once it speaks again."""
        k = obs.k
        routing = update_routes(mem.routing, k, self.me, obs.beacons, self.params)
        if silent:
            routing = replace(routing, routes={d: routing.routes[d] for d in routing.routes if d == self.me},
                              fd={}, lost_since={})
        made = None
        if self.sink is not None:
            made = (self.sink, math.floor(self.per_tick * (k + 1)) - math.floor(self.per_tick * k))
        due = beacon_due(k, self.params)
        frames = self.air_frames - (len(self.params.destinations) if due else 0)
        queues, counts, out = forward_step(mem.queues, mem.counts, k=k, me=self.me, arrived=obs.data_in,
                                           generated=made, routes=routing.routes, air_frames=max(0, frames),
                                           frame_bytes=self.frame_bytes, capacity=self.capacity)
        extra: dict[str, Any] = {"generated_bytes": counts.generated, "delivered_bytes": counts.delivered,
                                 "forwarded_bytes": counts.forwarded, "received_bytes": counts.received,
                                 "dropped_queue_bytes": counts.dropped_queue,
                                 "first_delivery_k": counts.first_delivery_k, "neighbours": len(routing.heard)}
        for d in self.params.destinations:
            metric, hop = routing.routes.get(d, (-1.0, -1))
            extra[f"metric_to_{d}"] = float(metric)
            extra[f"next_hop_to_{d}"] = int(hop)
        told = {"beacon": beacon(routing, self.params) if due else None, "data_out": out or None,
                "buffer_bytes": queues.total, "extra": extra}
        return NodeMemory(routing, queues, counts), told


class Sensor:
    """A static node: generates data for its sink, forwards the rest, never moves."""

    name: ClassVar[str] = "sensor"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        self.node = _Node(ctx)
        self.is_sink = ctx.agent_id in self.node.layout.destinations

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: refuse a scenario without radio frames or without two sensor groups (ScenarioError)."""
        _check(ctx)

    def initial_state(self) -> NodeMemory:
        return NodeMemory()

    def step(self, state: NodeMemory, obs: Observation) -> tuple[NodeMemory, Action]:
        mem, told = self.node.tick(state, obs)
        x, y = float(obs.pose[0]), float(obs.pose[1])
        return mem, Action("velocity", (0.0, 0.0), mode="sink" if self.is_sink else "sensor", waypoint=(x, y),
                           buffer_bytes=told["buffer_bytes"], extra=told["extra"], beacon=told["beacon"],
                           data_out=told["data_out"])


@dataclass(frozen=True)
class RelayMemory:
    """A relay's node memory and placement: mode (transit, sampling, hold), the failed ids it
    sensed, its slot [m], the sample points [m], the point it is at, ticks there, the best
    RSSI per route neighbour heard there [dBm], the readings so far [dBm], its target [m] and
    the tick it last left its slot (it routes once holding and a routing window after that)."""

    node: NodeMemory = field(default_factory=NodeMemory)
    mode: str = "transit"
    failed: frozenset[int] = frozenset()
    slot: tuple[float, float] | None = None
    points: tuple[tuple[float, float], ...] = ()
    index: int = 0
    dwell: int = 0
    heard: tuple[float, float] = (_UNHEARD_DBM, _UNHEARD_DBM)
    readings: tuple[float, ...] = ()
    target: tuple[float, float] | None = None
    quiet_from: int = 0


class Relay:
    """Place itself in the tunnel's gap (slot, §3.2 sampling, hold) and forward the nodes' data."""

    name: ClassVar[str] = "relay"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        self.ctx, self.s = ctx, ctx.settings
        self.node = _Node(ctx)
        self.layout = self.node.layout
        self.radius = circle_radius(self.s.n_samples, self.s.spacing_m) if self.s.n_samples > 1 else 0.0
        self.snr_db = (planned_snr(ctx.scenario, clearance_m=self.s.plan_clearance_m, margin_db=self.s.plan_margin_db)
                       if self.s.path else None)
        self._plans: dict[tuple[int, int, int], np.ndarray] = {}

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: refuse a scenario without radio frames or without two sensor groups (ScenarioError)."""
        _check(ctx)

    def initial_state(self) -> RelayMemory:
        return RelayMemory()

    def _plan(self, failed: frozenset[int]) -> tuple[tuple[float, float] | None, int, int]:
        """This relay's slot [m] and its two route neighbours' ids (-1 if none)."""
        ends = gap_ends(self.layout.group_a, self.layout.group_b, set(failed))
        live = [r for r in self.layout.relays if r not in failed]
        if ends is None or self.ctx.agent_id not in live:
            return None, -1, -1
        a, b = np.array(self.layout.group_a[ends[0]]), np.array(self.layout.group_b[ends[1]])
        rank, m = live.index(self.ctx.agent_id), len(live)
        if self.s.path:
            key = (ends[0], ends[1], m)
            if key not in self._plans:  # the plan depends only on the ends and the count: every relay finds the same
                self._plans[key] = path_slots(self.s.path, a, b, m, snr_db=self.snr_db, step_m=self.s.plan_step_m)
            slot = self._plans[key][rank]
        else:
            axis = (b - a) / max(float(np.hypot(*(b - a))), 1e-12)
            lane = np.array([-axis[1], axis[0]]) * self.s.lane_offset_m
            slot = slots(a + lane, b + lane, m)[rank]
        left = ends[0] if rank == 0 else live[rank - 1]
        right = ends[1] if rank == m - 1 else live[rank + 1]
        return (float(slot[0]), float(slot[1])), left, right

    def step(self, state: RelayMemory, obs: Observation) -> tuple[RelayMemory, Action]:
        s, dt = self.s, self.ctx.dt
        failed = state.failed | {int(i) for i, silent in zip(obs.neighbor_ids, obs.neighbor_silent) if silent}
        # a moving relay does not route: its adverts from elsewhere would outlive the links they
        # describe, and its feasibility distances from a lucky spot would refuse the routes of its slot
        silent = state.mode != "hold" or obs.k - state.quiet_from < self.node.params.window_ticks
        node, told = self.node.tick(state.node, obs, silent=silent)
        mem = replace(state, node=node, failed=failed)
        slot, left, right = self._plan(failed)
        pos = obs.pose[:2]
        if slot is None:
            mem = replace(mem, mode="hold", target=(float(pos[0]), float(pos[1])))
        elif mem.slot is None or math.dist(slot, mem.slot) > s.replan_m:
            mem = replace(mem, mode="transit", slot=slot, target=slot, points=(), readings=(), quiet_from=obs.k)
        mem = self._advance(mem, obs, pos, left, right)
        aim = mem.target
        if self.s.path and mem.mode == "transit":  # along the bore, not through its walls
            aim = path_waypoint(self.s.path, pos, mem.target, tolerance_m=s.tolerance_m)
        step = np.subtract(aim, pos)
        reach = self.ctx.group.v_max * dt
        dist = float(np.hypot(*step))
        if dist > reach:
            step = step * (reach / dist)
        step = safe_step(pos, step, obs.neighbor_positions, radius_m=self.ctx.group.radius_m, margin_m=s.margin_m)
        extra = dict(told["extra"], slot_x=mem.slot[0] if mem.slot else None, slot_y=mem.slot[1] if mem.slot else None,
                     left=left, right=right, samples_done=len(mem.readings),
                     best_reading_dbm=max(mem.readings) if mem.readings else None, failed_known=len(failed))
        return mem, Action("velocity", (float(step[0] / dt), float(step[1] / dt)), mode=mem.mode,
                           waypoint=mem.target, buffer_bytes=told["buffer_bytes"], extra=extra,
                           beacon=told["beacon"], data_out=told["data_out"])

    def _advance(self, mem: RelayMemory, obs: Observation, pos: np.ndarray, left: int, right: int) -> RelayMemory:
        """The placement state machine of one tick (transit -> sampling -> hold)."""
        s = self.s
        there = mem.target is not None and math.dist(pos, mem.target) <= s.tolerance_m
        if mem.mode == "transit" and there:
            pts = circle_points(s.n_samples, self.radius, center=mem.slot) if s.n_samples > 1 else np.array([mem.slot])
            points = tuple((float(x), float(y)) for x, y in pts)
            return replace(mem, mode="sampling", points=points, index=0, dwell=0, readings=(),
                           heard=(_UNHEARD_DBM, _UNHEARD_DBM), target=points[0])
        if mem.mode != "sampling" or not there:
            return mem
        levels = {j: r for j, _, _, r in obs.beacons}
        heard = (max(mem.heard[0], levels.get(left, _UNHEARD_DBM)), max(mem.heard[1], levels.get(right, _UNHEARD_DBM)))
        dwell = mem.dwell + 1
        if dwell < s.dwell_ticks:
            return replace(mem, dwell=dwell, heard=heard)
        readings = mem.readings + (min(heard),)
        if len(readings) < len(mem.points):
            nxt = mem.points[len(readings)]
            return replace(mem, readings=readings, index=len(readings), dwell=0,
                           heard=(_UNHEARD_DBM, _UNHEARD_DBM), target=nxt)
        best = mem.points[best_sample(list(readings))]
        return replace(mem, mode="hold", readings=readings, dwell=0, target=best)
