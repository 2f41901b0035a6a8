"""commflock export --foxglove: Foxglove's SceneUpdate schema, JSON messages, one entity per agent per tick."""

import json
import math

import pytest
from mcap.reader import make_reader

from commflock.bus.log import LogWriter
from commflock.bus.messages import Status, WorldState, encode
from commflock.bus.scenario import parse_scenario
from common import run
from commflock.orchestrator.cli import main
from commflock.orchestrator.views.foxglove import TOPICS, export_foxglove, scene_update_schema

pytestmark = pytest.mark.integration

_TYPES = {"object": dict, "array": list, "string": str, "boolean": bool}


def check(value, schema, where="$"):
    """The subset of JSON Schema Foxglove's files use, and more strictly: every property present.

    Foxglove Studio does not fill in missing fields of JSON messages, so each object must
    carry every property its schema lists.
    """
    if "oneOf" in schema:
        consts = [option["const"] for option in schema["oneOf"]]
        assert value in consts and type(value) is int, f"{where}: {value!r} not one of {consts}"
        return
    kind = schema.get("type")
    if kind in ("number", "integer"):
        assert isinstance(value, (int, float)) and not isinstance(value, bool), f"{where}: not a number"
        if kind == "integer":
            assert isinstance(value, int), f"{where}: {value!r} is not an integer"
        assert math.isfinite(value), f"{where}: not finite"
        assert value >= schema.get("minimum", -math.inf) and value <= schema.get("maximum", math.inf), where
    elif kind is not None:
        assert isinstance(value, _TYPES[kind]), f"{where}: expected {kind}, got {type(value).__name__}"
    if kind == "object":
        props = schema["properties"]
        assert set(value) == set(props), f"{where}: keys {sorted(value)} != {sorted(props)}"
        for name, sub in props.items():
            check(value[name], sub, f"{where}.{name}")
    elif kind == "array":
        for i, item in enumerate(value):
            check(item, schema["items"], f"{where}[{i}]")


def read_scene(path):
    """(schemas, channels, [(topic, log_time, publish_time, message)]) of an exported file."""
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages = [(ch.topic, m.log_time, m.publish_time, json.loads(m.data))
                    for _, ch, m in reader.iter_messages(log_time_order=False)]
    return summary.schemas, summary.channels, messages


def stamp_ns(stamp):
    return stamp["sec"] * 1_000_000_000 + stamp["nsec"]


@pytest.fixture(scope="module")
def crossing_scene(tmp_path_factory):
    out = tmp_path_factory.mktemp("fox")
    run("crossing", out, duration_s=2.0)
    scene = out / "scene.mcap"
    assert main(["export", str(out / "log.mcap"), "--foxglove", str(scene)]) == 0
    return scene


def test_schema_is_foxgloves_and_channels_are_json(crossing_scene):
    schemas, channels, _ = read_scene(crossing_scene)
    assert [(s.name, s.encoding) for s in schemas.values()] == [("foxglove.SceneUpdate", "jsonschema")]
    schema = json.loads(next(iter(schemas.values())).data)
    assert schema == scene_update_schema() and schema["title"] == "foxglove.SceneUpdate"
    entity = schema["properties"]["entities"]["items"]
    assert entity["title"] == "foxglove.SceneEntity"
    assert list(entity["properties"]) == ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata",
                                          "arrows", "cubes", "spheres", "cylinders", "lines", "triangles",
                                          "texts", "models"]
    assert entity["properties"]["lines"]["items"]["title"] == "foxglove.LinePrimitive"
    assert sorted(c.topic for c in channels.values()) == sorted(TOPICS)
    assert {c.message_encoding for c in channels.values()} == {"json"}
    assert {c.schema_id for c in channels.values()} == set(schemas)


def test_every_message_validates_and_bodies_follow_the_ticks(crossing_scene):
    schemas, _, messages = read_scene(crossing_scene)
    schema = json.loads(next(iter(schemas.values())).data)
    for topic, log_time, publish_time, msg in messages:
        check(msg, schema, topic)
        assert log_time == publish_time
        for entity in msg["entities"]:
            assert stamp_ns(entity["timestamp"]) == log_time and entity["frame_id"] == "world"
    bodies = [(t, m) for topic, t, _, m in messages if topic == "/scene/bodies"]
    times = [t for t, _ in bodies]
    assert len(bodies) == 21 and times == sorted(set(times))  # ticks 0..20, strictly increasing
    assert times == [round(k * 0.1 * 1e9) for k in range(21)]  # simulated time k * dt
    for _, msg in bodies:
        assert [e["id"] for e in msg["entities"]] == [f"agent/{i}" for i in range(10)]
        assert all(len(e["cylinders"]) == 1 and e["texts"][0]["text"] == str(i)
                   for i, e in enumerate(msg["entities"]))
        size = msg["entities"][0]["cylinders"][0]["size"]
        assert size["x"] == pytest.approx(0.5) and size["y"] == pytest.approx(0.5)  # radius 0.25
    first = bodies[0][1]["entities"][0]["cylinders"][0]["pose"]["position"]
    assert (first["x"], first["y"]) == pytest.approx((-5.0, -2.0))
    goal = [m for topic, _, _, m in messages if topic == "/scene/goal"]
    assert len(goal) == 1 and len(goal[0]["entities"]) == 2  # the two groups' goals
    regions = [m for topic, _, _, m in messages if topic == "/scene/regions"]
    assert regions and all(len(m["entities"]) == 10 for m in regions)


def _car_scenario():
    return parse_scenario({
        "name": "fox-mixed", "seed": 1, "duration_s": 0.3, "dt_s": 0.1,
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0],
                  "obstacles": [{"name": "ell", "polygon": [[1, 1], [3, 1], [3, 2], [2, 2], [2, 3], [1, 3]]}]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "groups": [
            {"count": 1, "vehicle": "kinematic-car", "radius_m": 0.2,
             "params": {"length_m": 0.8, "width_m": 0.4},
             "start": {"kind": "explicit", "positions": [[-2.0, 0.0]]}},
            {"count": 2, "radius_m": 0.1, "start": {"kind": "explicit", "positions": [[0.0, -2.0], [0.0, -3.0]]}},
        ],
    }, source="test:fox-mixed")


def _synthetic_log(path, scenario):
    """Three ticks of three agents; agent 2 dies at tick 2; every agent reports a region."""
    square = ((-0.5, -0.5), (0.5, -0.5), (0.5, 0.5), (-0.5, 0.5))
    with LogWriter(path, metadata={"scenario_json": json.dumps(scenario.to_dict())}) as log:
        for k in range(3):
            t_ns = k * 100_000_000
            alive = (True, True, k < 2)
            poses = ((-2.0 + 0.1 * k, 0.0, math.pi / 2), (0.0, -2.0, 0.0), (0.0, -3.0, 0.0))
            state = WorldState(seq=k, k=k, t=k * 0.1, ids=(0, 1, 2), poses=poses, velocities=((0.0,) * 3,) * 3,
                               alive=alive, contacts_agent_agent=0, contacts_agent_obstacle=0, min_gap_m=1.0,
                               deadline_misses=0)
            log.write("commflock/fox/world/state", encode(state), log_time_ns=t_ns, publish_time_ns=t_ns)
            for i in range(3):
                if not alive[i]:
                    continue
                x, y, _ = poses[i]
                status = Status(seq=k, k=k, t=k * 0.1, id=i, cmd_kind="car", u=(1.0, 0.0), yield_until=-1,
                                offered_bytes=0, behavior="test", mode="driving", waypoint=(x + 0.2, y),
                                safe_region=tuple((x + a, y + b) for a, b in square), buffer_bytes=0, lag_m=0.0)
                log.write(f"commflock/fox/agent/{i}/status", encode(status), log_time_ns=t_ns,
                          publish_time_ns=t_ns)


def test_cars_obstacles_regions_and_a_death(tmp_path):
    scenario = _car_scenario()
    _synthetic_log(tmp_path / "log.mcap", scenario)
    result = export_foxglove(tmp_path / "log.mcap", tmp_path / "scene.mcap")
    assert result.ticks == 3 and result.agents == 3
    schemas, _, messages = read_scene(tmp_path / "scene.mcap")
    schema = json.loads(next(iter(schemas.values())).data)
    for topic, _, _, msg in messages:
        check(msg, schema, topic)
    by_topic = {}
    for topic, t, _, msg in messages:
        by_topic.setdefault(topic, []).append((t, msg))

    (t0, obstacles), = by_topic["/scene/obstacles"]
    assert t0 == 0
    bounds, ell = obstacles["entities"]
    assert bounds["id"] == "bounds" and bounds["lines"][0]["type"] == 1  # LINE_LOOP
    assert [(p["x"], p["y"]) for p in bounds["lines"][0]["points"]] == [(-5, -5), (5, -5), (5, 5), (-5, 5)]
    assert ell["metadata"] == [{"key": "name", "value": "ell"}]
    points = ell["triangles"][0]["points"]
    # the L (area 3) is 4 triangles on top and 2 per each of its 6 sides, all within its outline
    assert len(points) == 3 * (4 + 12)
    assert all(1 <= p["x"] <= 3 and 1 <= p["y"] <= 3 for p in points)

    last_t, last = by_topic["/scene/bodies"][-1]
    assert last_t == 200_000_000
    car, disc, dead = last["entities"]
    assert car["cubes"] and not car["cylinders"]
    assert car["cubes"][0]["size"]["x"] == pytest.approx(0.8) and car["cubes"][0]["size"]["y"] == pytest.approx(0.4)
    q = car["cubes"][0]["pose"]["orientation"]
    assert 2 * math.atan2(q["z"], q["w"]) == pytest.approx(math.pi / 2)  # yaw, about z only
    assert disc["cylinders"][0]["size"]["x"] == pytest.approx(0.2)
    assert dead["cylinders"][0]["color"] == {"r": 0.5, "g": 0.5, "b": 0.5, "a": 1.0}
    assert {"key": "alive", "value": "false"} in dead["metadata"]
    assert disc["cylinders"][0]["color"] != dead["cylinders"][0]["color"]

    regions = by_topic["/scene/regions"]
    assert [len(m["entities"]) for _, m in regions] == [3, 3, 2]
    first = regions[0][1]["entities"][0]
    assert first["id"] == "region/0" and first["lines"][0]["type"] == 1 and len(first["lines"][0]["points"]) == 4
    assert first["spheres"][0]["pose"]["position"]["x"] == pytest.approx(-1.8)
    assert [d["id"] for d in regions[2][1]["deletions"]] == ["region/2"]
    assert regions[2][1]["deletions"][0]["type"] == 0  # MATCHING_ID

    (_, goal), = by_topic["/scene/goal"]
    assert goal["entities"][0]["cylinders"][0]["size"]["x"] == pytest.approx(1.0)
