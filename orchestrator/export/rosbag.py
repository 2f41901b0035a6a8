"""``commflock export LOG --rosbag2 DIR``: a run as a ROS 2 bag (MCAP storage, CDR).

Topics, all in frame ``map`` (x east, y north, z up, metres):

``/clock`` (``rosgraph_msgs/msg/Clock``)
    every tick of the run's clock;
``/tf`` (``tf2_msgs/msg/TFMessage``)
    every ``world/state`` tick: ``map`` -> ``agent_<id>`` for each body;
``/agent_<id>/odom`` (``nav_msgs/msg/Odometry``)
    every ``world/state`` tick: the body's pose, and its velocity in its own frame
    ``agent_<id>`` (x forward), as ROS's odometry convention has it;
``/agent_<id>/status`` (``commflock_msgs/msg/AgentStatus``)
    each status: command, mode, buffer, lag, waypoint;
``/agent_<id>/link`` (``commflock_msgs/msg/LinkQuality``)
    each link measurement: RSSI, SNR, PRR, capacity, bytes delivered;
``/markers/obstacles``, ``/markers/goal`` (``visualization_msgs/msg/MarkerArray``)
    once at the run's start, offered transient-local (a late subscriber still gets them):
    obstacle outlines and the world bounds, each goal as a flat disc of the goal radius;
``/markers/regions`` (``visualization_msgs/msg/MarkerArray``)
    every tick with statuses: each agent's safe region as a closed line and its waypoint
    as a sphere, each living two ticks, so a dead agent's vanish.

Every message's bag time and header stamp is the log's ``publish_time`` of the message
it comes from: the simulated time of its tick. The bag's ``custom_data`` holds the log's
run metadata as ``commflock.<key>`` (the scenario as ``commflock.scenario_json``).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from commflock.bus.errors import CommflockError
from commflock.bus.keys import agent_of
from commflock.bus.log import LogRecord, read_log
from commflock.bus.messages import Clock, Link, MessageError, Status, WorldState, decode_as
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.orchestrator.export.ros_types import AGENT_STATUS, LINK_QUALITY, message_definition, typestore

__all__ = ["BagSummary", "export_rosbag2", "FRAME_ID", "agent_frame"]

FRAME_ID = "map"
ODOMETRY = "nav_msgs/msg/Odometry"
TF_MESSAGE = "tf2_msgs/msg/TFMessage"
MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
CLOCK = "rosgraph_msgs/msg/Clock"
REGION_LIFETIME_TICKS = 2
LINE_WIDTH_M = 0.03
WAYPOINT_DIAMETER_M = 0.08


def agent_frame(agent: int) -> str:
    """The TF frame of agent ``agent``'s body."""
    return f"agent_{agent}"


@dataclass(frozen=True)
class BagSummary:
    """What :func:`export_rosbag2` wrote: the bag folder, ticks, agents, messages per topic."""

    out: Path
    ticks: int
    agents: int
    messages: dict[str, int] = field(default_factory=dict)


def export_rosbag2(log_path: Path, out: Path) -> BagSummary:
    """Write the run recorded in ``log_path`` as a ROS 2 bag in the new folder ``out``.

    Parameters
    ----------
    log_path : Path
        A commflock log (``log.mcap``) carrying its scenario, as every run's does.
    out : Path
        The bag folder to create (``metadata.yaml`` and one ``.mcap``); it must not exist.

    Returns
    -------
    BagSummary
        The folder, the number of world ticks and agents, and messages per topic.

    Raises
    ------
    CommflockError
        If ``out`` exists, or the log cannot be read, is corrupt or has no scenario.
    """
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

    log_path, out = Path(log_path), Path(out)
    if out.exists():
        raise CommflockError(f"{out}: already exists; a bag is a new folder, give a name that is not taken")
    log = read_log(log_path)
    log.require_intact("no bag was written")
    text = log.metadata.get("scenario_json")
    if not text:
        raise CommflockError(f"{log_path}: the log does not carry its scenario; cannot place the obstacles")
    scenario = scenario_from_dict(json.loads(text))
    messages = sorted(_bag_messages(log.records, scenario), key=lambda m: m[1])  # stable: scenery first
    counts: dict[str, int] = {}
    out.parent.mkdir(parents=True, exist_ok=True)
    writer = Writer(out, version=9, storage_plugin=StoragePlugin.MCAP)
    # zstd chunks inside the MCAP file, which its readers decompress themselves (fig4.7: 2.8 MB, not 21)
    writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    for key, value in log.metadata.items():
        writer.set_custom_data(f"commflock.{key}", str(value))
    store = typestore()
    with writer:
        connections: dict[str, Any] = {}
        for topic, _, msgtype, _ in messages:
            if topic not in connections:
                msgdef, digest = message_definition(msgtype)
                latched = topic in ("/markers/obstacles", "/markers/goal")
                connections[topic] = writer.add_connection(topic, msgtype, msgdef=msgdef, rihs01=digest,
                                                           offered_qos_profiles=[_qos(latched)])
        for topic, t_ns, msgtype, message in messages:
            writer.write(connections[topic], t_ns, store.serialize_cdr(message, msgtype))
            counts[topic] = counts.get(topic, 0) + 1
    agents = {i for topic in counts if topic.startswith("/agent_") for i in [topic.split("/")[1]]}
    return BagSummary(out=out, ticks=counts.get("/tf", 0), agents=len(agents), messages=counts)


def _qos(latched: bool) -> Any:
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    none = QosTime(0, 0)  # unspecified: the middleware's default (no deadline, lifespan, lease)
    return Qos(QosHistory.KEEP_LAST, 1 if latched else 10, QosReliability.RELIABLE,
               QosDurability.TRANSIENT_LOCAL if latched else QosDurability.VOLATILE,
               none, none, QosLiveliness.AUTOMATIC, none, False)


# --- building the messages ------------------------------------------------------------------


def _bag_messages(records: Sequence[LogRecord], scenario: Scenario) -> list[tuple[str, int, str, Any]]:
    """(topic, time [ns], type, message) for the whole run, unsorted; malformed payloads skipped."""
    t0 = min((r.publish_time_ns for r in records), default=0)
    out: list[tuple[str, int, str, Any]] = [
        ("/markers/obstacles", t0, MARKER_ARRAY, _marker_array(_obstacle_markers(scenario, t0))),
        ("/markers/goal", t0, MARKER_ARRAY, _marker_array(_goal_markers(scenario, t0))),
    ]
    regions: dict[int, list[Any]] = {}
    region_times: dict[int, int] = {}
    lifetime_ns = int(round(REGION_LIFETIME_TICKS * scenario.dt_s * 1e9))
    for rec in records:
        family = rec.key.rsplit("/", 1)[-1]
        try:
            if rec.key.endswith("/world/state"):
                st = decode_as(rec.payload, WorldState)
                out.append(("/tf", rec.publish_time_ns, TF_MESSAGE, _tf(st, rec.publish_time_ns)))
                out += [(f"/agent_{i}/odom", rec.publish_time_ns, ODOMETRY, _odometry(i, pose, vel, rec.publish_time_ns))
                        for i, pose, vel in zip(st.ids, st.poses, st.velocities)]
            elif rec.key.endswith("/clock"):
                decode_as(rec.payload, Clock)
                out.append(("/clock", rec.publish_time_ns, CLOCK, _types()[CLOCK](clock=_time(rec.publish_time_ns))))
            elif family == "status" and "/agent/" in rec.key:
                s = decode_as(rec.payload, Status)
                out.append((f"/agent_{s.id}/status", rec.publish_time_ns, AGENT_STATUS, _status(s, rec.publish_time_ns)))
                regions.setdefault(s.k, []).extend(_region_markers(s, rec.publish_time_ns, lifetime_ns))
                region_times.setdefault(s.k, rec.publish_time_ns)
            elif family == "link" and "/agent/" in rec.key:
                ln = decode_as(rec.payload, Link)
                out.append((f"/agent_{agent_of(rec.key)}/link", rec.publish_time_ns, LINK_QUALITY,
                            _link(ln, rec.publish_time_ns)))
        except MessageError:
            continue
    out += [("/markers/regions", region_times[k], MARKER_ARRAY, _marker_array(markers))
            for k, markers in sorted(regions.items())]
    return out


def _types() -> Any:
    return typestore().types


def _time(t_ns: int) -> Any:
    return _types()["builtin_interfaces/msg/Time"](sec=t_ns // 1_000_000_000, nanosec=t_ns % 1_000_000_000)


def _header(t_ns: int, frame: str = FRAME_ID) -> Any:
    return _types()["std_msgs/msg/Header"](stamp=_time(t_ns), frame_id=frame)


def _quaternion(yaw: float) -> Any:
    return _types()["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))


def _point(x: float, y: float, z: float = 0.0) -> Any:
    return _types()["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=float(z))


def _vector(x: float, y: float, z: float) -> Any:
    return _types()["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def _pose(x: float, y: float, yaw: float) -> Any:
    return _types()["geometry_msgs/msg/Pose"](position=_point(x, y), orientation=_quaternion(yaw))


def _tf(state: WorldState, t_ns: int) -> Any:
    types = _types()
    transforms = [types["geometry_msgs/msg/TransformStamped"](
        header=_header(t_ns), child_frame_id=agent_frame(i),
        transform=types["geometry_msgs/msg/Transform"](translation=_vector(x, y, 0.0), rotation=_quaternion(th)))
        for i, (x, y, th) in zip(state.ids, state.poses)]
    return types[TF_MESSAGE](transforms=transforms)


def _odometry(agent: int, pose: Sequence[float], velocity: Sequence[float], t_ns: int) -> Any:
    types = _types()
    x, y, th = pose
    vx, vy, omega = velocity
    # REP 105: an odometry's twist is in its child frame, the body's (x forward, y left)
    forward = math.cos(th) * vx + math.sin(th) * vy
    left = -math.sin(th) * vx + math.cos(th) * vy
    twist = types["geometry_msgs/msg/Twist"](linear=_vector(forward, left, 0.0), angular=_vector(0.0, 0.0, omega))
    return types[ODOMETRY](
        header=_header(t_ns), child_frame_id=agent_frame(agent),
        pose=types["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(x, y, th), covariance=np.zeros(36)),
        twist=types["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)))


def _status(s: Status, t_ns: int) -> Any:
    wx, wy = s.waypoint if s.waypoint is not None else (0.0, 0.0)
    return _types()[AGENT_STATUS](
        header=_header(t_ns), agent=s.id, k=s.k, behavior=s.behavior, mode=s.mode, cmd_kind=s.cmd_kind,
        u=np.array(s.u, dtype=np.float64), yield_until_k=s.yield_until, offered_bytes=s.offered_bytes,
        buffer_bytes=s.buffer_bytes, lag_m=float(s.lag_m), has_waypoint=s.waypoint is not None,
        waypoint=_point(wx, wy))


def _link(ln: Link, t_ns: int) -> Any:
    return _types()[LINK_QUALITY](
        header=_header(t_ns), agent=ln.id, k=ln.k, connected=ln.rssi_dbm is not None,
        rssi_dbm=0 if ln.rssi_dbm is None else ln.rssi_dbm, snr_db=float(ln.snr_db), prr=float(ln.prr),
        capacity_bit_per_s=float(ln.capacity_bps), delivered_bytes=ln.delivered_bytes)


# --- markers ------------------------------------------------------------------------------


def _marker_array(markers: list[Any]) -> Any:
    return _types()[MARKER_ARRAY](markers=markers)


def _color(i: int | None, alpha: float = 1.0) -> Any:
    # matplotlib's "tab10" cycle, so agent i has the colour it has in 'commflock render'; None: grey
    tab10 = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74),
             (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.5, 0.5, 0.5), (0.74, 0.74, 0.13), (0.09, 0.75, 0.81))
    r, g, b = (0.3, 0.3, 0.3) if i is None else tab10[i % len(tab10)]
    return _types()["std_msgs/msg/ColorRGBA"](r=r, g=g, b=b, a=alpha)


def _marker(ns: str, ident: int, kind: str, t_ns: int, *, points: Sequence[tuple[float, float]] = (),
            pose: tuple[float, float, float] = (0.0, 0.0, 0.0), scale: tuple[float, float, float],
            color: Any, lifetime_ns: int = 0) -> Any:
    """A ``visualization_msgs/Marker``; ``lifetime_ns`` 0 is forever, as in RViz."""
    types = _types()
    marker = types["visualization_msgs/msg/Marker"]
    return marker(
        header=_header(t_ns), ns=ns, id=ident, type=getattr(marker, kind), action=marker.ADD,
        pose=_pose(*pose), scale=_vector(*scale), color=color,
        lifetime=types["builtin_interfaces/msg/Duration"](sec=lifetime_ns // 1_000_000_000,
                                                          nanosec=lifetime_ns % 1_000_000_000),
        frame_locked=False, points=[_point(x, y) for x, y in points], colors=[],
        texture_resource="", texture=types["sensor_msgs/msg/CompressedImage"](
            header=_header(0, ""), format="", data=np.zeros(0, dtype=np.uint8)),
        uv_coordinates=[], text="", mesh_resource="",
        mesh_file=types["visualization_msgs/msg/MeshFile"](filename="", data=np.zeros(0, dtype=np.uint8)),
        mesh_use_embedded_materials=False)


def _closed(points: Sequence[Sequence[float]]) -> list[tuple[float, float]]:
    loop = [(float(x), float(y)) for x, y in points]
    return loop + loop[:1]


def _obstacle_markers(scenario: Scenario, t_ns: int) -> list[Any]:
    xmin, ymin, xmax, ymax = scenario.world.bounds
    bounds = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    out = [_marker("bounds", 0, "LINE_STRIP", t_ns, points=_closed(bounds), scale=(LINE_WIDTH_M, 0, 0),
                   color=_color(None))]
    out += [_marker("obstacles", n, "LINE_STRIP", t_ns, points=_closed(o.polygon), scale=(LINE_WIDTH_M, 0, 0),
                    color=_color(None)) for n, o in enumerate(scenario.world.obstacles)]
    return out


def _goal_markers(scenario: Scenario, t_ns: int) -> list[Any]:
    goals = sorted({scenario.agent_goal(i) for i in range(scenario.agent_count)} - {None})
    d = 2 * scenario.goal.radius_m
    green = _types()["std_msgs/msg/ColorRGBA"](r=0.17, g=0.63, b=0.17, a=0.4)
    return [_marker("goal", n, "CYLINDER", t_ns, pose=(gx, gy, 0.0), scale=(d, d, 0.01), color=green)
            for n, (gx, gy) in enumerate(goals)]


def _region_markers(s: Status, t_ns: int, lifetime_ns: int) -> list[Any]:
    out = []
    if s.safe_region:
        out.append(_marker("regions", s.id, "LINE_STRIP", t_ns, points=_closed(s.safe_region),
                           scale=(LINE_WIDTH_M, 0, 0), color=_color(s.id), lifetime_ns=lifetime_ns))
    if s.waypoint is not None:
        d = WAYPOINT_DIAMETER_M
        out.append(_marker("waypoints", s.id, "SPHERE", t_ns, pose=(s.waypoint[0], s.waypoint[1], 0.0),
                           scale=(d, d, d), color=_color(s.id), lifetime_ns=lifetime_ns))
    return out
