"""A run's messages as Foxglove messages: the one transcription the file export and the live server share.

:class:`SceneBuilder` turns the bus's messages (``world/state``, ``agent/*/status``,
``agent/*/link``) into objects of the Foxglove SDK's schema classes and into the plot
structs of :mod:`commflock.orchestrator.views.foxglove_plots`, each an :class:`Item` with
its topic and time. The channels (:data:`CHANNELS`, and two per agent):

``/scene/map`` (``foxglove.SceneUpdate``)
    the world bounds, each obstacle as a prism with its outline, each distinct goal as a
    flat disc of the goal radius and each base station; from :meth:`SceneBuilder.static`.
``/scene/bodies`` (``foxglove.SceneUpdate``)
    every ``world/state``: each agent as a cylinder (disc, unicycle) or a box (car, length
    and width from :func:`commflock.world.physics.body_specs`) at its pose, an arrow along
    its heading and a label of its id; killed agents grey.
``/scene/regions`` (``foxglove.SceneUpdate``)
    every ``status``: the agent's safe region as a line loop and its waypoint as a small
    sphere; deleted when the agent dies.
``/tf`` (``foxglove.FrameTransforms``)
    every ``world/state``: frame ``agent/<i>`` in frame ``world`` at the agent's pose.
``/plots/swarm`` (``commflock.SwarmPlot``, JSON)
    every ``world/state``: agents alive, nearest-neighbour distances, contacts.
``/plots/agent/<i>/status`` (``commflock.AgentStatusPlot``, JSON)
    every ``status``: buffer, lag, mode.
``/plots/agent/<i>/link`` (``commflock.AgentLinkPlot``, JSON)
    every ``link``: RSSI, SNR, PRR.

Every item's time is the simulated time of its tick, k * dt [ns], as are the entities'
timestamps; everything is in frame ``world`` (x east, y north, z up, metres).
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from commflock.bus import keys
from commflock.bus.messages import Link, MessageError, RejectCounter, Status, WorldState
from commflock.bus.scenario import Scenario
from commflock.bus.vehicles import CARS
from commflock.orchestrator.views.foxglove_plots import AgentLinkPlot, AgentStatusPlot, SwarmPlot

__all__ = ["Item", "SceneBuilder", "CHANNELS", "FRAME_ID", "agent_status_topic", "agent_link_topic",
           "channel_topics", "tick_ns"]

FRAME_ID = "world"
MAP, BODIES, REGIONS, TF, SWARM = "/scene/map", "/scene/bodies", "/scene/regions", "/tf", "/plots/swarm"
#: the run's fixed channels and their schema names (plus two per agent: :func:`channel_topics`)
CHANNELS = {MAP: "foxglove.SceneUpdate", BODIES: "foxglove.SceneUpdate", REGIONS: "foxglove.SceneUpdate",
            TF: "foxglove.FrameTransforms", SWARM: "commflock.SwarmPlot"}

BODY_HEIGHT_M = 0.2
OBSTACLE_HEIGHT_M = 0.5
WAYPOINT_DIAMETER_M = 0.08
# matplotlib's "tab10" cycle, so agent i has the colour it has in 'commflock render'
_TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
          "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def agent_status_topic(agent: int) -> str:
    return f"/plots/agent/{int(agent)}/status"


def agent_link_topic(agent: int) -> str:
    return f"/plots/agent/{int(agent)}/link"


def channel_topics(scenario: Scenario) -> dict[str, str]:
    """``{topic: schema name}`` of every channel of a run of ``scenario``."""
    out = dict(CHANNELS)
    for i in range(scenario.agent_count):
        out[agent_status_topic(i)] = "commflock.AgentStatusPlot"
        out[agent_link_topic(i)] = "commflock.AgentLinkPlot"
    return out


def tick_ns(k: int, dt_s: float) -> int:
    """Simulated time of tick ``k`` [ns]."""
    return int(round(k * dt_s * 1e9))


@dataclass(frozen=True)
class Item:
    """One message for a channel: its topic, time [ns] and the SDK message or plot struct."""

    topic: str
    t_ns: int
    message: Any


class SceneBuilder:
    """Foxglove messages of one run, built message by message as the bus delivers them.

    The builder remembers which agents were alive (to delete a killed agent's region);
    its methods may be called from several threads (zenoh's callbacks).

    Parameters
    ----------
    scenario : Scenario
        The run's scenario: the map, the goals, each body's shape, dt.
    """

    def __init__(self, scenario: Scenario) -> None:
        from commflock.world.physics import body_specs

        self.scenario = scenario
        self.specs = body_specs(scenario)
        self._alive: dict[int, bool] = {}
        self.rejects = RejectCounter()
        self._lock = threading.Lock()

    def message(self, key: str, payload: bytes) -> list[Item]:
        """The items of one bus message (by its key); [] for keys not drawn or a payload that
        does not decode, which is counted in :attr:`rejects`.

        An agent's message whose ``id`` is not the agent of its key is refused: the key is
        what the router's access control checked.
        """
        kind = key.rsplit("/", 1)[-1]
        if key.endswith("/world/state"):
            state = self.rejects.decode(payload, WorldState)
            return [] if state is None else self.world_state(state)
        if kind not in ("status", "link") or "/agent/" not in key:
            return []
        msg = self.rejects.decode(payload, Status if kind == "status" else Link)
        if msg is None:
            return []
        try:
            sender = keys.agent_of(key)
        except ValueError:
            sender = -1
        if sender != msg.id:
            self.rejects.reject(MessageError(f"{kind}: id {msg.id} on the key of agent {sender}"))
            return []
        return self.status(msg) if kind == "status" else self.link(msg)

    def static(self) -> list[Item]:
        """The map: bounds, obstacles, goals, base stations (at t = 0)."""
        from foxglove.messages import SceneUpdate

        entities = _map_entities(self.scenario) + _goal_entities(self.scenario) + _base_entities(self.scenario)
        return [Item(MAP, 0, SceneUpdate(entities=entities))]

    def world_state(self, state: WorldState) -> list[Item]:
        """Bodies, frames and the swarm's plot of one tick; deletions of newly killed agents' regions."""
        from foxglove.messages import (FrameTransform, FrameTransforms, SceneEntityDeletion,
                                       SceneEntityDeletionType, SceneUpdate)

        t_ns = tick_ns(state.k, self.scenario.dt_s)
        stamp = _stamp(t_ns)
        entities, transforms = [], []
        for i, pose, alive in zip(state.ids, state.poses, state.alive):
            spec = self.specs[i] if 0 <= i < len(self.specs) else None
            entities.append(_body_entity(i, pose, bool(alive), spec, t_ns))
            x, y, theta = (float(v) for v in pose)
            transforms.append(FrameTransform(timestamp=stamp, parent_frame_id=FRAME_ID, child_frame_id=f"agent/{i}",
                                             translation=_vec(x, y, 0.0), rotation=_yaw(theta)))
        with self._lock:
            died = [i for i, a in zip(state.ids, state.alive) if not a and self._alive.get(i, False)]
            self._alive.update(zip(state.ids, (bool(a) for a in state.alive)))
        items = [Item(BODIES, t_ns, SceneUpdate(entities=entities)),
                 Item(TF, t_ns, FrameTransforms(transforms=transforms)),
                 Item(SWARM, t_ns, _swarm_plot(state))]
        if died:
            deletions = [SceneEntityDeletion(timestamp=stamp, type=SceneEntityDeletionType.MatchingId,
                                             id=f"region/{i}") for i in died]
            items.append(Item(REGIONS, t_ns, SceneUpdate(deletions=deletions)))
        return items

    def status(self, status: Status) -> list[Item]:
        """The agent's safe region and waypoint, and its status plot."""
        from foxglove.messages import SceneUpdate

        t_ns = tick_ns(status.k, self.scenario.dt_s)
        plot = AgentStatusPlot(t=status.k * self.scenario.dt_s, k=status.k, buffer_bytes=status.buffer_bytes,
                               lag_m=status.lag_m, mode=status.mode, behavior=status.behavior,
                               offered_bytes=status.offered_bytes)
        return [Item(REGIONS, t_ns, SceneUpdate(entities=[_region_entity(status, t_ns)])),
                Item(agent_status_topic(status.id), t_ns, plot)]

    def link(self, link: Link) -> list[Item]:
        """The agent's link plot."""
        t_ns = tick_ns(link.k, self.scenario.dt_s)
        plot = AgentLinkPlot(t=link.k * self.scenario.dt_s, k=link.k,
                             rssi_dbm=None if link.rssi_dbm is None else float(link.rssi_dbm),
                             snr_db=link.snr_db, prr=link.prr, capacity_bps=link.capacity_bps,
                             delivered_bytes=link.delivered_bytes)
        return [Item(agent_link_topic(link.id), t_ns, plot)]


# --- plots ---------------------------------------------------------------------------------


def _swarm_plot(state: WorldState) -> SwarmPlot:
    xy = np.array([p[:2] for p, a in zip(state.poses, state.alive) if a], dtype=float).reshape(-1, 2)
    mean = low = None
    if len(xy) >= 2:
        from scipy.spatial import cKDTree

        nearest = cKDTree(xy).query(xy, k=2)[0][:, 1]  # column 0 is each point itself
        mean, low = float(nearest.mean()), float(nearest.min())
    return SwarmPlot(t=float(state.t), k=state.k, alive=int(sum(state.alive)), nearest_neighbour_mean_m=mean,
                     nearest_neighbour_min_m=low, min_gap_m=float(state.min_gap_m),
                     contacts_agent_agent=state.contacts_agent_agent,
                     contacts_agent_obstacle=state.contacts_agent_obstacle)


# --- scene entities ------------------------------------------------------------------------


def _stamp(t_ns: int) -> Any:
    from foxglove.messages import Timestamp

    return Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _vec(x: float, y: float, z: float) -> Any:
    from foxglove.messages import Vector3

    return Vector3(x=float(x), y=float(y), z=float(z))


def _point(x: float, y: float, z: float) -> Any:
    from foxglove.messages import Point3

    return Point3(x=float(x), y=float(y), z=float(z))


def _yaw(theta: float) -> Any:
    """The rotation by ``theta`` [rad] about z."""
    from foxglove.messages import Quaternion

    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Any:
    from foxglove.messages import Pose

    return Pose(position=_vec(x, y, z), orientation=_yaw(yaw))


def _rgba(r: float, g: float, b: float, a: float = 1.0) -> Any:
    from foxglove.messages import Color

    return Color(r=r, g=g, b=b, a=a)


def _agent_color(i: int, alpha: float = 1.0) -> Any:
    hexcode = _TAB10[i % len(_TAB10)]
    r, g, b = (int(hexcode[n:n + 2], 16) / 255 for n in (1, 3, 5))
    return _rgba(r, g, b, alpha)


def _entity(ident: str, t_ns: int, metadata: dict[str, str] | None = None, **primitives: list) -> Any:
    from foxglove.messages import KeyValuePair, SceneEntity

    meta = [KeyValuePair(key=k, value=v) for k, v in (metadata or {}).items()]
    return SceneEntity(timestamp=_stamp(t_ns), frame_id=FRAME_ID, id=ident, metadata=meta, **primitives)


def _line_loop(points: Sequence[Sequence[float]], z: float, color: Any, thickness: float = 2.0) -> Any:
    from foxglove.messages import LinePrimitive, LinePrimitiveLineType

    return LinePrimitive(type=LinePrimitiveLineType.LineLoop, pose=_pose(), thickness=thickness,
                         scale_invariant=True, points=[_point(p[0], p[1], z) for p in points], color=color)


def _text(text: str, x: float, y: float, z: float, color: Any, size: float = 14.0) -> Any:
    from foxglove.messages import TextPrimitive

    return TextPrimitive(pose=_pose(x, y, z), billboard=True, font_size=size, scale_invariant=True, color=color,
                         text=text)


def _body_entity(i: int, pose: Sequence[float], alive: bool, spec: Any, t_ns: int) -> Any:
    from foxglove.messages import ArrowPrimitive, CubePrimitive, CylinderPrimitive

    x, y, theta = (float(v) for v in pose)
    color = _agent_color(i, 0.9) if alive else _rgba(0.5, 0.5, 0.5)
    at = _pose(x, y, BODY_HEIGHT_M / 2, theta)
    label = _text(str(i) if alive else f"{i} (killed)", x, y, BODY_HEIGHT_M + 0.15, _rgba(1.0, 1.0, 1.0))
    vehicle = spec.vehicle if spec is not None else "unknown"
    meta = {"agent": str(i), "alive": "true" if alive else "false", "vehicle": vehicle}
    if spec is not None and spec.vehicle in CARS:
        reach = spec.length / 2
        shape = {"cubes": [CubePrimitive(pose=at, size=_vec(spec.length, spec.width, BODY_HEIGHT_M), color=color)]}
    else:
        d = 2 * spec.radius if spec is not None else 0.2
        reach = d / 2
        shape = {"cylinders": [CylinderPrimitive(pose=at, size=_vec(d, d, BODY_HEIGHT_M), bottom_scale=1.0,
                                                 top_scale=1.0, color=color)]}
    # the heading, from the body's centre to a little past its front, on top of it
    arrow = ArrowPrimitive(pose=_pose(x, y, BODY_HEIGHT_M + 0.01, theta), shaft_length=0.75 * reach,
                           shaft_diameter=0.25 * reach, head_length=0.5 * reach, head_diameter=0.5 * reach,
                           color=_rgba(1.0, 1.0, 1.0, 0.9))
    return _entity(f"agent/{i}", t_ns, meta, arrows=[arrow], texts=[label], **shape)


def _region_entity(status: Status, t_ns: int) -> Any:
    from foxglove.messages import SpherePrimitive

    color = _agent_color(status.id, 0.9)
    lines = [_line_loop(status.safe_region, 0.01, color, 1.5)] if len(status.safe_region) >= 3 else []
    spheres = []
    if status.waypoint is not None:
        wx, wy = status.waypoint
        d = WAYPOINT_DIAMETER_M
        spheres.append(SpherePrimitive(pose=_pose(wx, wy, d / 2), size=_vec(d, d, d), color=color))
    meta = {"agent": str(status.id), "behavior": status.behavior, "mode": status.mode}
    return _entity(f"region/{status.id}", t_ns, meta, lines=lines, spheres=spheres)


def _map_entities(scenario: Scenario) -> list[Any]:
    from foxglove.messages import TriangleListPrimitive

    wall, edge = _rgba(0.35, 0.35, 0.35), _rgba(0.1, 0.1, 0.1)
    xmin, ymin, xmax, ymax = scenario.world.bounds
    corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    entities = [_entity("bounds", 0, {"kind": "world bounds"}, lines=[_line_loop(corners, 0.0, _rgba(0.9, 0.9, 0.9))])]
    for n, obstacle in enumerate(scenario.world.obstacles):
        triangles = [TriangleListPrimitive(pose=_pose(), points=_prism(obstacle.polygon, OBSTACLE_HEIGHT_M),
                                           color=wall)]
        lines = [_line_loop(obstacle.polygon, OBSTACLE_HEIGHT_M, edge), _line_loop(obstacle.polygon, 0.0, edge)]
        entities.append(_entity(f"obstacle/{n}", 0, {"name": obstacle.name or f"obstacle {n}"},
                                triangles=triangles, lines=lines))
    return entities


def _prism(polygon: Sequence[Sequence[float]], height: float) -> list[Any]:
    """Triangle vertices (triples) of ``polygon`` extruded from z = 0 to ``height``."""
    import shapely
    from shapely.geometry import Polygon

    points: list[Any] = []
    for tri in shapely.get_parts(shapely.constrained_delaunay_triangles(Polygon(polygon))):
        points.extend(_point(x, y, height) for x, y in list(tri.exterior.coords)[:3])
    ring = [tuple(map(float, p)) for p in polygon]
    for (ax, ay), (bx, by) in zip(ring, ring[1:] + ring[:1]):
        points += [_point(ax, ay, 0), _point(bx, by, 0), _point(bx, by, height)]
        points += [_point(ax, ay, 0), _point(bx, by, height), _point(ax, ay, height)]
    return points


def _goal_entities(scenario: Scenario) -> list[Any]:
    from foxglove.messages import CylinderPrimitive

    goals = sorted({scenario.agent_goal(i) for i in range(scenario.agent_count)} - {None})
    d = 2 * scenario.goal.radius_m
    out = []
    for n, (gx, gy) in enumerate(goals):
        disc = CylinderPrimitive(pose=_pose(gx, gy, 0.005), size=_vec(d, d, 0.01), bottom_scale=1.0, top_scale=1.0,
                                 color=_rgba(0.84, 0.15, 0.16, 0.35))
        out.append(_entity(f"goal/{n}", 0, {"radius_m": str(scenario.goal.radius_m)}, cylinders=[disc],
                           texts=[_text("goal", gx, gy, 0.2, _rgba(0.84, 0.15, 0.16), 12.0)]))
    return out


def _base_entities(scenario: Scenario) -> list[Any]:
    from foxglove.messages import CylinderPrimitive

    if not scenario.radio.enabled:
        return []
    out = []
    for n, base in enumerate(scenario.radio.base_stations):
        bx, by = base.position
        mast = CylinderPrimitive(pose=_pose(bx, by, 0.3), size=_vec(0.15, 0.15, 0.6), bottom_scale=1.0,
                                 top_scale=0.2, color=_rgba(0.1, 0.1, 0.1))
        out.append(_entity(f"base/{n}", 0, {"tx_power_dbm": str(base.tx_power_dbm)}, cylinders=[mast],
                           texts=[_text("base", bx, by, 0.8, _rgba(0.1, 0.1, 0.1), 12.0)]))
    return out
