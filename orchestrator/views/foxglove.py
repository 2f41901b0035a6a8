"""``commflock export LOG --foxglove OUT.mcap``: a run as a Foxglove 3D/2D scene.

The output is an MCAP file with JSON message encoding whose channels carry
``foxglove.SceneUpdate`` messages, each channel registered with Foxglove's published JSON
schema (encoding ``jsonschema``), so Foxglove Studio's 3D panel draws it with no plugin:

``/scene/obstacles``
    once, at t = 0: each obstacle extruded to a prism (triangles) with its outline, and
    the world bounds as a line loop;
``/scene/goal``
    once, at t = 0: each distinct goal as a flat disc of the goal radius;
``/scene/bodies``
    every ``world/state`` tick: each agent as a cylinder (disc, unicycle) or a box (car,
    length and width from :func:`commflock.world.physics.body_specs`) at its pose, in its colour
    (killed agents grey), with a text label of its id;
``/scene/regions``
    every tick with ``status`` messages: each agent's safe region as a line loop and its
    waypoint as a small sphere; a killed agent's region is deleted.

Every message's ``log_time`` and ``publish_time`` and every entity's ``timestamp`` is the
simulated time of its tick (k * dt); everything is in frame ``world`` (x east, y north,
z up, metres). The source log's metadata (with the scenario) is copied.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from commflock.bus.errors import CommflockError
from commflock.bus.scenario import Scenario
from commflock.bus.vehicles import CARS
from commflock.orchestrator.views.render import RunFrames, load_frames

__all__ = [
    "ExportSummary",
    "export_foxglove",
    "scene_update_schema",
    "SCENE_UPDATE",
    "TOPICS",
    "FRAME_ID",
]

SCENE_UPDATE = "foxglove.SceneUpdate"
FRAME_ID = "world"
TOPICS = ("/scene/obstacles", "/scene/goal", "/scene/bodies", "/scene/regions")

BODY_HEIGHT_M = 0.2
OBSTACLE_HEIGHT_M = 0.5
WAYPOINT_DIAMETER_M = 0.08
# matplotlib's "tab10" cycle, so agent i has the colour it has in 'commflock render'
_TAB10 = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd",
          "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")
_GREY = {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0}


@dataclass(frozen=True)
class ExportSummary:
    """What :func:`export_foxglove` wrote: the file, ticks, agents, messages per topic."""

    out: Path
    ticks: int
    agents: int
    messages: dict[str, int] = field(default_factory=dict)


def export_foxglove(log_path: Path, out: Path) -> ExportSummary:
    """Write the scene of the run recorded in ``log_path`` to ``out`` for Foxglove.

    Parameters
    ----------
    log_path : Path
        A commflock log (``log.mcap``); it must carry its scenario, as every run's does.
    out : Path
        The ``.mcap`` file to write (overwritten).

    Returns
    -------
    ExportSummary
        The output path and how many messages each topic got.

    Raises
    ------
    CommflockError
        If ``out`` is not an ``.mcap`` path or is the log itself, or the log cannot be
        read, has no scenario or no ``world/state`` messages.
    """
    from mcap.writer import CompressionType, Writer

    log_path, out = Path(log_path), Path(out)
    if out.suffix.lower() != ".mcap":
        raise CommflockError(f"{out}: the Foxglove export is an MCAP file; give a name ending in .mcap")
    if out.exists() and log_path.exists() and out.resolve() == log_path.resolve():
        raise CommflockError(f"{out}: that is the log being exported; choose another output file")
    frames = load_frames(log_path)
    from commflock.bus.log import read_log

    metadata = read_log(log_path).metadata
    messages = sorted(_scene_messages(frames), key=lambda m: m[1])  # stable: t = 0 scenery first
    counts = {topic: 0 for topic in TOPICS}
    out.parent.mkdir(parents=True, exist_ok=True)
    with open(out, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.LZ4)
        writer.start(profile="", library="commflock")
        schema_id = writer.register_schema(SCENE_UPDATE, "jsonschema", json.dumps(scene_update_schema()).encode())
        channels = {topic: writer.register_channel(topic, "json", schema_id) for topic in TOPICS}
        if metadata:
            writer.add_metadata("run", dict(metadata))
        for topic, t_ns, message in messages:
            data = json.dumps(message, allow_nan=False, separators=(",", ":")).encode()
            writer.add_message(channels[topic], t_ns, data, t_ns, sequence=counts[topic])
            counts[topic] += 1
        writer.finish()
    return ExportSummary(out=out, ticks=len(frames.ticks), agents=int(frames.poses.shape[1]), messages=counts)


# --- building the scene ------------------------------------------------------------------


def _scene_messages(frames: RunFrames) -> list[tuple[str, int, dict]]:
    """(topic, time [ns], SceneUpdate) for the whole run, unsorted."""
    from commflock.world.physics import body_specs

    scenario = frames.scenario
    specs = body_specs(scenario)
    out: list[tuple[str, int, dict]] = [
        ("/scene/obstacles", 0, _update(_obstacle_entities(scenario, 0))),
        ("/scene/goal", 0, _update(_goal_entities(scenario, 0))),
    ]
    deaths: dict[int, list[int]] = {}
    for j, k in enumerate(frames.ticks):
        k = int(k)
        t_ns = _tick_ns(k, scenario.dt_s)
        entities = [_body_entity(i, pose, bool(frames.alive[j, i]), specs[i], t_ns)
                    for i, pose in enumerate(frames.poses[j])]
        out.append(("/scene/bodies", t_ns, _update(entities)))
        if j > 0:
            died = np.flatnonzero(frames.alive[j - 1] & ~frames.alive[j])
            if died.size:
                deaths[k] = [int(i) for i in died]
    by_k: dict[int, list] = {}
    for agent, statuses in frames.statuses.items():
        for k, status in statuses.items():
            by_k.setdefault(k, []).append(status)
    for k in sorted(set(by_k) | set(deaths)):
        t_ns = _tick_ns(k, scenario.dt_s)
        entities = [_region_entity(s, t_ns) for s in sorted(by_k.get(k, []), key=lambda s: s.id)]
        deletions = [{"timestamp": _stamp(t_ns), "type": 0, "id": f"region/{i}"} for i in deaths.get(k, [])]
        out.append(("/scene/regions", t_ns, _update(entities, deletions)))
    return out


def _tick_ns(k: int, dt_s: float) -> int:
    return int(round(k * dt_s * 1e9))


def _stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def _update(entities: list[dict], deletions: list[dict] | None = None) -> dict:
    return {"deletions": deletions or [], "entities": entities}


def _entity(ident: str, t_ns: int, metadata: dict[str, str] | None = None, **primitives: list) -> dict:
    entity: dict[str, Any] = {
        "timestamp": _stamp(t_ns),
        "frame_id": FRAME_ID,
        "id": ident,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [{"key": k, "value": v} for k, v in (metadata or {}).items()],
    }
    for kind in ("arrows", "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"):
        entity[kind] = primitives.get(kind, [])
    return entity


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> dict:
    return {"position": {"x": float(x), "y": float(y), "z": float(z)},
            "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}


def _vec(x: float, y: float, z: float) -> dict[str, float]:
    return {"x": float(x), "y": float(y), "z": float(z)}


def _color(i: int, alpha: float = 1.0) -> dict[str, float]:
    hexcode = _TAB10[i % len(_TAB10)]
    r, g, b = (int(hexcode[n:n + 2], 16) / 255 for n in (1, 3, 5))
    return {"r": r, "g": g, "b": b, "a": alpha}


def _rgba(r: float, g: float, b: float, a: float) -> dict[str, float]:
    return {"r": r, "g": g, "b": b, "a": a}


def _line_loop(points: Sequence[Sequence[float]], z: float, color: dict, thickness: float = 2.0) -> dict:
    return {"type": 1, "pose": _pose(), "thickness": thickness, "scale_invariant": True,
            "points": [_vec(p[0], p[1], z) for p in points], "color": color, "colors": [], "indices": []}


def _text(text: str, x: float, y: float, z: float, color: dict, size: float = 14.0) -> dict:
    return {"pose": _pose(x, y, z), "billboard": True, "font_size": size, "scale_invariant": True,
            "color": color, "text": text}


def _body_entity(i: int, pose: Sequence[float], alive: bool, spec: Any, t_ns: int) -> dict:
    x, y, theta = (float(v) for v in pose)
    color = _color(i, 0.9) if alive else _GREY
    at = _pose(x, y, BODY_HEIGHT_M / 2, theta)
    label = str(i) if alive else f"{i} (killed)"
    text = _text(label, x, y, BODY_HEIGHT_M + 0.15, _rgba(1.0, 1.0, 1.0, 1.0))
    meta = {"agent": str(i), "alive": "true" if alive else "false", "vehicle": spec.vehicle}
    if spec.vehicle in CARS:
        cube = {"pose": at, "size": _vec(spec.length, spec.width, BODY_HEIGHT_M), "color": color}
        return _entity(f"agent/{i}", t_ns, meta, cubes=[cube], texts=[text])
    d = 2 * spec.radius
    cylinder = {"pose": at, "size": _vec(d, d, BODY_HEIGHT_M), "bottom_scale": 1.0, "top_scale": 1.0,
                "color": color}
    return _entity(f"agent/{i}", t_ns, meta, cylinders=[cylinder], texts=[text])


def _region_entity(status: Any, t_ns: int) -> dict:
    color = _color(status.id, 0.9)
    lines = [_line_loop(status.safe_region, 0.01, color, 1.5)] if len(status.safe_region) >= 3 else []
    spheres = []
    if status.waypoint is not None:
        wx, wy = status.waypoint
        spheres.append({"pose": _pose(wx, wy, WAYPOINT_DIAMETER_M / 2),
                        "size": _vec(WAYPOINT_DIAMETER_M, WAYPOINT_DIAMETER_M, WAYPOINT_DIAMETER_M),
                        "color": color})
    meta = {"agent": str(status.id), "behavior": status.behavior, "mode": status.mode}
    return _entity(f"region/{status.id}", t_ns, meta, lines=lines, spheres=spheres)


def _obstacle_entities(scenario: Scenario, t_ns: int) -> list[dict]:
    wall = _rgba(0.35, 0.35, 0.35, 1.0)
    edge = _rgba(0.1, 0.1, 0.1, 1.0)
    xmin, ymin, xmax, ymax = scenario.world.bounds
    corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    entities = [_entity("bounds", t_ns, {"kind": "world bounds"},
                        lines=[_line_loop(corners, 0.0, _rgba(0.9, 0.9, 0.9, 1.0))])]
    for n, obstacle in enumerate(scenario.world.obstacles):
        points = _prism(obstacle.polygon, OBSTACLE_HEIGHT_M)
        triangles = [{"pose": _pose(), "points": points, "color": wall, "colors": [], "indices": []}]
        lines = [_line_loop(obstacle.polygon, OBSTACLE_HEIGHT_M, edge), _line_loop(obstacle.polygon, 0.0, edge)]
        entities.append(_entity(f"obstacle/{n}", t_ns, {"name": obstacle.name or f"obstacle {n}"},
                                triangles=triangles, lines=lines))
    return entities


def _prism(polygon: Sequence[Sequence[float]], height: float) -> list[dict]:
    """Triangle vertices (triples) of ``polygon`` extruded from z = 0 to ``height``."""
    import shapely
    from shapely.geometry import Polygon

    shape = Polygon(polygon)
    points: list[dict] = []
    for tri in shapely.get_parts(shapely.constrained_delaunay_triangles(shape)):
        points.extend(_vec(x, y, height) for x, y in list(tri.exterior.coords)[:3])
    ring = [tuple(map(float, p)) for p in polygon]
    for (ax, ay), (bx, by) in zip(ring, ring[1:] + ring[:1]):
        points += [_vec(ax, ay, 0), _vec(bx, by, 0), _vec(bx, by, height)]
        points += [_vec(ax, ay, 0), _vec(bx, by, height), _vec(ax, ay, height)]
    return points


def _goal_entities(scenario: Scenario, t_ns: int) -> list[dict]:
    goals = sorted({scenario.agent_goal(i) for i in range(scenario.agent_count)} - {None})
    red = _rgba(0.84, 0.15, 0.16, 0.35)
    out = []
    for n, (gx, gy) in enumerate(goals):
        d = 2 * scenario.goal.radius_m
        disc = {"pose": _pose(gx, gy, 0.005), "size": _vec(d, d, 0.01), "bottom_scale": 1.0, "top_scale": 1.0,
                "color": red}
        out.append(_entity(f"goal/{n}", t_ns, {"radius_m": str(scenario.goal.radius_m)}, cylinders=[disc],
                           texts=[_text("goal", gx, gy, 0.2, _rgba(0.84, 0.15, 0.16, 1.0), 12.0)]))
    return out


# --- Foxglove's JSON schema --------------------------------------------------------------
#
# foxglove.SceneUpdate exactly as Foxglove publishes it (schemas/jsonschema/SceneUpdate.json
# in github.com/foxglove/schemas): every nested type inlined, each use carrying its own
# description. It is data, assembled from its repeated parts to keep it readable.


def _described(schema: dict, description: str) -> dict:
    """``schema`` with the description of one use (placed where Foxglove's files put it)."""
    items = list(schema.items())
    at = 1 if items and items[0][0] == "title" else len(items)
    return dict(items[:at] + [("description", description)] + items[at:])


def _obj(title: str, **properties: dict) -> dict:
    return {"title": title, "type": "object", "properties": properties}


def _typed(kind: str, description: str) -> dict:
    return {"type": kind, "description": description}


def _array(items: dict, description: str) -> dict:
    return {"type": "array", "items": items, "description": description}


def _enum(title: str, *values: tuple[str, int, str]) -> dict:
    return {"title": title, "oneOf": [{"title": n, "const": c, "description": d} for n, c, d in values]}


_TIME = {"type": "object", "title": "time", "properties": {
    "sec": {"type": "integer", "minimum": 0},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_DURATION = {"type": "object", "title": "duration", "properties": {
    "sec": {"type": "integer"},
    "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999}}}
_VECTOR3 = _obj("foxglove.Vector3", x=_typed("number", "x coordinate length"),
                y=_typed("number", "y coordinate length"), z=_typed("number", "z coordinate length"))
_POINT3 = _obj("foxglove.Point3", x=_typed("number", "x coordinate position"),
               y=_typed("number", "y coordinate position"), z=_typed("number", "z coordinate position"))
_QUATERNION = _obj("foxglove.Quaternion", x=_typed("number", "x value"), y=_typed("number", "y value"),
                   z=_typed("number", "z value"), w=_typed("number", "w value"))
_POSE = _obj("foxglove.Pose",
             position=_described(_VECTOR3, "Point denoting position in 3D space"),
             orientation=_described(_QUATERNION, "Quaternion denoting orientation in 3D space"))
_COLOR = _obj("foxglove.Color", r=_typed("number", "Red value between 0 and 1"),
              g=_typed("number", "Green value between 0 and 1"), b=_typed("number", "Blue value between 0 and 1"),
              a=_typed("number", "Alpha value between 0 and 1"))
_KEY_VALUE = _obj("foxglove.KeyValuePair", key=_typed("string", "Key"), value=_typed("string", "Value"))
_INDICES = ("Indices into the `points` and `colors` attribute arrays, which can be used to avoid duplicating "
            "attribute data.\n\nIf omitted or empty, indexing will not be used. This default behavior is "
            "equivalent to specifying [0, 1, ..., N-1] for the indices (where N is the number of `points` "
            "provided).")
_INDEX_ITEMS = {"type": "integer", "minimum": 0}
_A_POINT = "A point representing a position in 3D space"
_A_COLOR = "A color in RGBA format"

_ARROW = _obj(
    "foxglove.ArrowPrimitive",
    pose=_described(_POSE, "Position of the arrow's tail and orientation of the arrow. Identity orientation "
                           "means the arrow points in the +x direction."),
    shaft_length=_typed("number", "Length of the arrow shaft"),
    shaft_diameter=_typed("number", "Diameter of the arrow shaft"),
    head_length=_typed("number", "Length of the arrow head"),
    head_diameter=_typed("number", "Diameter of the arrow head"),
    color=_described(_COLOR, "Color of the arrow"),
)
_CUBE = _obj(
    "foxglove.CubePrimitive",
    pose=_described(_POSE, "Position of the center of the cube and orientation of the cube"),
    size=_described(_VECTOR3, "Size of the cube along each axis"),
    color=_described(_COLOR, "Color of the cube"),
)
_SPHERE = _obj(
    "foxglove.SpherePrimitive",
    pose=_described(_POSE, "Position of the center of the sphere and orientation of the sphere"),
    size=_described(_VECTOR3, "Size (diameter) of the sphere along each axis"),
    color=_described(_COLOR, "Color of the sphere"),
)
_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    pose=_described(_POSE, "Position of the center of the cylinder and orientation of the cylinder. The flat "
                           "face(s) are perpendicular to the z-axis."),
    size=_described(_VECTOR3, "Size of the cylinder's bounding box"),
    bottom_scale=_typed("number", "0-1, ratio of the diameter of the cylinder's bottom face (min z) to the "
                                  "bottom of the bounding box"),
    top_scale=_typed("number", "0-1, ratio of the diameter of the cylinder's top face (max z) to the top of "
                               "the bounding box"),
    color=_described(_COLOR, "Color of the cylinder"),
)
_LINE_TYPE = _enum(
    "foxglove.LineType",
    ("LINE_STRIP", 0, "Connected line segments: 0-1, 1-2, ..., (n-1)-n"),
    ("LINE_LOOP", 1, "Closed polygon: 0-1, 1-2, ..., (n-1)-n, n-0"),
    ("LINE_LIST", 2, "Individual line segments: 0-1, 2-3, 4-5, ..."),
)
_LINE = _obj(
    "foxglove.LinePrimitive",
    type=_described(_LINE_TYPE, "Drawing primitive to use for lines"),
    pose=_described(_POSE, "Origin of lines relative to reference frame"),
    thickness=_typed("number", "Line thickness"),
    scale_invariant=_typed("boolean", "Indicates whether `thickness` is a fixed size in screen pixels (true), "
                                      "or specified in world coordinates and scales with distance from the "
                                      "camera (false)"),
    points=_array(_described(_POINT3, _A_POINT), "Points along the line"),
    color=_described(_COLOR, "Solid color to use for the whole line. One of `color` or `colors` must be "
                             "provided."),
    colors=_array(_described(_COLOR, _A_COLOR), "Per-point colors (if specified, must have the same length as "
                                                "`points`). One of `color` or `colors` must be provided."),
    indices=_array(_INDEX_ITEMS, _INDICES),
)
_TRIANGLES = _obj(
    "foxglove.TriangleListPrimitive",
    pose=_described(_POSE, "Origin of triangles relative to reference frame"),
    points=_array(_described(_POINT3, _A_POINT), "Vertices to use for triangles, interpreted as a list of "
                                                 "triples (0-1-2, 3-4-5, ...)"),
    color=_described(_COLOR, "Solid color to use for the whole shape. One of `color` or `colors` must be "
                             "provided."),
    colors=_array(_described(_COLOR, _A_COLOR), "Per-vertex colors (if specified, must have the same length "
                                                "as `points`). One of `color` or `colors` must be provided."),
    indices=_array(_INDEX_ITEMS, _INDICES),
)
_TEXT = _obj(
    "foxglove.TextPrimitive",
    pose=_described(_POSE, "Position of the center of the text box and orientation of the text. Identity "
                           "orientation means the text is oriented in the xy-plane and flows from -x to +x."),
    billboard=_typed("boolean", "Whether the text should respect `pose.orientation` (false) or always face "
                                "the camera (true)"),
    font_size=_typed("number", "Font size (height of one line of text)"),
    scale_invariant=_typed("boolean", "Indicates whether `font_size` is a fixed size in screen pixels (true), "
                                      "or specified in world coordinates and scales with distance from the "
                                      "camera (false)"),
    color=_described(_COLOR, "Color of the text"),
    text=_typed("string", "Text"),
)
_MODEL = _obj(
    "foxglove.ModelPrimitive",
    pose=_described(_POSE, "Origin of model relative to reference frame"),
    scale=_described(_VECTOR3, "Scale factor to apply to the model along each axis"),
    color=_described(_COLOR, "Solid color to use for the whole model if `override_color` is true."),
    override_color=_typed("boolean", "Whether to use the color specified in `color` instead of any materials "
                                     "embedded in the original model."),
    url=_typed("string", "URL pointing to model file. One of `url` or `data` should be provided."),
    media_type=_typed("string", "[Media type](https://developer.mozilla.org/en-US/docs/Web/HTTP/Basics_of_HTTP/"
                                "MIME_types) of embedded model (e.g. `model/gltf-binary`). Required if `data` is "
                                "provided instead of `url`. Overrides the inferred media type if `url` is "
                                "provided."),
    data={"type": "string", "contentEncoding": "base64",
          "description": "Embedded model. One of `url` or `data` should be provided. If `data` is provided, "
                         "`media_type` must be set to indicate the type of the data."},
)
_SCENE_ENTITY = _obj(
    "foxglove.SceneEntity",
    timestamp=_described(_TIME, "Timestamp of the entity"),
    frame_id=_typed("string", "Frame of reference"),
    id=_typed("string", "Identifier for the entity. A entity will replace any prior entity on the same topic "
                        "with the same `id`."),
    lifetime=_described(_DURATION, "Length of time (relative to `timestamp`) after which the entity should be "
                                   "automatically removed. Zero value indicates the entity should remain "
                                   "visible until it is replaced or deleted."),
    frame_locked=_typed("boolean", "Whether the entity should keep its location in the fixed frame (false) or "
                                   "follow the frame specified in `frame_id` as it moves relative to the fixed "
                                   "frame (true)"),
    metadata=_array(_described(_KEY_VALUE, "A key with its associated value"),
                    "Additional user-provided metadata associated with the entity. Keys must be unique."),
    arrows=_array(_described(_ARROW, "A primitive representing an arrow"), "Arrow primitives"),
    cubes=_array(_described(_CUBE, "A primitive representing a cube or rectangular prism"), "Cube primitives"),
    spheres=_array(_described(_SPHERE, "A primitive representing a sphere or ellipsoid"), "Sphere primitives"),
    cylinders=_array(_described(_CYLINDER, "A primitive representing a cylinder, elliptic cylinder, or "
                                           "truncated cone"), "Cylinder primitives"),
    lines=_array(_described(_LINE, "A primitive representing a series of points connected by lines"),
                 "Line primitives"),
    triangles=_array(_described(_TRIANGLES, "A primitive representing a set of triangles or a surface tiled by "
                                            "triangles"), "Triangle list primitives"),
    texts=_array(_described(_TEXT, "A primitive representing a text label"), "Text primitives"),
    models=_array(_described(_MODEL, "A primitive representing a 3D model file loaded from an external URL or "
                                     "embedded data"), "Model primitives"),
)
_DELETION_TYPE = _enum(
    "foxglove.SceneEntityDeletionType",
    ("MATCHING_ID", 0, "Delete the existing entity on the same topic that has the provided `id`"),
    ("ALL", 1, "Delete all existing entities on the same topic"),
)
_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    timestamp=_described(_TIME, "Timestamp of the deletion. Only matching entities earlier than this timestamp "
                                "will be deleted."),
    type=_described(_DELETION_TYPE, "Type of deletion action to perform"),
    id=_typed("string", "Identifier which must match if `type` is `MATCHING_ID`."),
)
_SCENE_UPDATE = {
    "title": SCENE_UPDATE,
    "description": "An update to the entities displayed in a 3D scene",
    "$comment": "Generated by https://github.com/foxglove/foxglove-sdk",
    "type": "object",
    "properties": {
        "deletions": _array(_described(_DELETION, "Command to remove previously published entities"),
                            "Scene entities to delete"),
        "entities": _array(_described(_SCENE_ENTITY, "A visual element in a 3D scene. An entity may be composed "
                                                     "of multiple primitives which all share the same frame of "
                                                     "reference."), "Scene entities to add or replace"),
    },
}


def scene_update_schema() -> dict:
    """Foxglove's JSON schema of ``foxglove.SceneUpdate`` (a fresh copy)."""
    return json.loads(json.dumps(_SCENE_UPDATE))
