"""commflock export --foxglove: read back with the mcap reader, every channel decoded with its declared schema.

Protobuf channels (the SDK's scene and frame types) are decoded by ``mcap-protobuf-support``
from the schema in the file; JSON channels are parsed and validated against their JSON
schema by ``jsonschema``. Nothing of commflock decodes.
"""

import json
import math

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from commflock.bus.log import LogWriter
from commflock.bus.messages import Link, Status, WorldState, encode
from commflock.bus.scenario import parse_scenario
from common import run
from commflock.orchestrator.cli import main
from commflock.orchestrator.views.foxglove import export_foxglove

pytestmark = pytest.mark.integration

FIXED = {"/scene/map": "foxglove.SceneUpdate", "/scene/bodies": "foxglove.SceneUpdate",
         "/scene/regions": "foxglove.SceneUpdate", "/tf": "foxglove.FrameTransforms",
         "/plots/swarm": "commflock.SwarmPlot"}


def read_export(path):
    """(channels {topic: (schema name, schema encoding, message encoding)}, metadata,
    [(topic, log_time, decoded)]), every message decoded with its channel's schema."""
    protobuf = DecoderFactory()
    out = []
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        channels = {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                              c.message_encoding) for c in summary.channels.values()}
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            if channel.message_encoding == "protobuf":
                assert schema.encoding == "protobuf"
                decoded = protobuf.decoder_for("protobuf", schema)(message.data)
                assert type(decoded).DESCRIPTOR.full_name == schema.name
            else:
                assert (channel.message_encoding, schema.encoding) == ("json", "jsonschema")
                decoded = json.loads(message.data)
                jsonschema.validate(decoded, json.loads(schema.data))
            assert message.log_time == message.publish_time
            out.append((channel.topic, message.log_time, decoded))
    return channels, metadata, out


def stamp_ns(stamp):
    return stamp.seconds * 1_000_000_000 + stamp.nanos


@pytest.fixture(scope="module")
def crossing_export(tmp_path_factory):
    out = tmp_path_factory.mktemp("fox")
    run("crossing", out, duration_s=2.0)
    scene = out / "scene.mcap"
    assert main(["export", str(out / "log.mcap"), "--foxglove", str(scene)]) == 0
    return scene


def test_channels_carry_the_sdks_schemas_and_ours(crossing_export):
    channels, metadata, _ = read_export(crossing_export)
    for topic, name in FIXED.items():
        expected = ("jsonschema", "json") if name.startswith("commflock.") else ("protobuf", "protobuf")
        assert channels[topic] == (name, *expected)
    for i in range(10):
        assert channels[f"/plots/agent/{i}/status"] == ("commflock.AgentStatusPlot", "jsonschema", "json")
        assert f"/plots/agent/{i}/link" not in channels  # crossing has no radio (the SDK writes used channels)
    assert json.loads(metadata["run"]["scenario_json"])["name"] == "crossing"


def test_every_message_decodes_and_bodies_follow_the_ticks(crossing_export):
    _, _, messages = read_export(crossing_export)
    for topic, log_time, msg in messages:
        if topic.startswith("/scene/"):
            for entity in msg.entities:
                assert stamp_ns(entity.timestamp) == log_time and entity.frame_id == "world"
    bodies = [(t, m) for topic, t, m in messages if topic == "/scene/bodies"]
    times = [t for t, _ in bodies]
    assert times == [round(k * 0.1 * 1e9) for k in range(21)]  # ticks 0..20 at simulated time k * dt
    for _, msg in bodies:
        assert [e.id for e in msg.entities] == [f"agent/{i}" for i in range(10)]
        assert all(len(e.cylinders) == 1 and len(e.arrows) == 1 and e.texts[0].text == str(i)
                   for i, e in enumerate(msg.entities))
        size = msg.entities[0].cylinders[0].size
        assert (size.x, size.y) == pytest.approx((0.5, 0.5))  # radius 0.25
    first = bodies[0][1].entities[0].cylinders[0].pose.position
    assert (first.x, first.y) == pytest.approx((-5.0, -2.0))
    (scenery,) = [m for topic, _, m in messages if topic == "/scene/map"]
    assert [e.id for e in scenery.entities] == ["bounds", "goal/0", "goal/1"]  # the two groups' goals
    frames = [m for topic, _, m in messages if topic == "/tf"]
    assert len(frames) == 21 and [f.child_frame_id for f in frames[0].transforms] == [f"agent/{i}" for i in range(10)]
    assert frames[0].transforms[0].translation.x == pytest.approx(-5.0)
    regions = [m for topic, _, m in messages if topic == "/scene/regions"]
    assert len(regions) == 10 * 21 and all(len(m.entities) == 1 for m in regions)
    swarm = [m for topic, _, m in messages if topic == "/plots/swarm"]
    assert [m["k"] for m in swarm] == list(range(21)) and all(m["alive"] == 10 for m in swarm)
    assert all(0 < m["nearest_neighbour_min_m"] <= m["nearest_neighbour_mean_m"] for m in swarm)
    plots = [(t, m) for topic, t, m in messages if topic == "/plots/agent/3/status"]
    assert [m["k"] for _, m in plots] == list(range(21)) and all(t == round(m["k"] * 0.1 * 1e9) for t, m in plots)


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
    """Three ticks of three agents; agent 2 dies at tick 2; every agent reports a region; agent 1 a link."""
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
            link = Link(seq=k, k=k, t=k * 0.1, id=1, rssi_dbm=-60 if k != 1 else None, snr_db=20.0, prr=0.9,
                        capacity_bps=250e3, delivered_bytes=100)
            log.write("commflock/fox/agent/1/link", encode(link), log_time_ns=t_ns, publish_time_ns=t_ns)


def test_cars_obstacles_regions_links_and_a_death(tmp_path):
    scenario = _car_scenario()
    _synthetic_log(tmp_path / "log.mcap", scenario)
    result = export_foxglove(tmp_path / "log.mcap", tmp_path / "scene.mcap")
    assert result.ticks == 3 and result.agents == 3
    _, _, messages = read_export(tmp_path / "scene.mcap")
    by_topic = {}
    for topic, t, msg in messages:
        by_topic.setdefault(topic, []).append((t, msg))

    (t0, scenery), = by_topic["/scene/map"]
    assert t0 == 0
    bounds, ell, goal = scenery.entities
    assert bounds.id == "bounds" and bounds.lines[0].type == 1  # LINE_LOOP
    assert [(p.x, p.y) for p in bounds.lines[0].points] == [(-5, -5), (5, -5), (5, 5), (-5, 5)]
    assert [(m.key, m.value) for m in ell.metadata] == [("name", "ell")]
    points = ell.triangles[0].points
    # the L (area 3) is 4 triangles on top and 2 per each of its 6 sides, all within its outline
    assert len(points) == 3 * (4 + 12)
    assert all(1 <= p.x <= 3 and 1 <= p.y <= 3 for p in points)
    assert goal.cylinders[0].size.x == pytest.approx(1.0)

    last_t, last = by_topic["/scene/bodies"][-1]
    assert last_t == 200_000_000
    car, disc, dead = last.entities
    assert car.cubes and not car.cylinders
    assert (car.cubes[0].size.x, car.cubes[0].size.y) == pytest.approx((0.8, 0.4))
    q = car.cubes[0].pose.orientation
    assert 2 * math.atan2(q.z, q.w) == pytest.approx(math.pi / 2)  # yaw, about z only
    assert 2 * math.atan2(car.arrows[0].pose.orientation.z, car.arrows[0].pose.orientation.w) == pytest.approx(
        math.pi / 2)  # the heading arrow points the same way
    assert disc.cylinders[0].size.x == pytest.approx(0.2)
    grey = dead.cylinders[0].color
    assert (grey.r, grey.g, grey.b, grey.a) == (0.5, 0.5, 0.5, 1.0)
    assert ("alive", "false") in [(m.key, m.value) for m in dead.metadata]
    assert disc.cylinders[0].color != dead.cylinders[0].color

    regions = by_topic["/scene/regions"]
    added = [m.entities[0] for _, m in regions if m.entities]
    assert len(added) == 3 + 3 + 2
    first = added[0]
    assert first.id == "region/0" and first.lines[0].type == 1 and len(first.lines[0].points) == 4
    assert first.spheres[0].pose.position.x == pytest.approx(-1.8)
    (deletion,) = [d for _, m in regions for d in m.deletions]
    assert deletion.id == "region/2" and deletion.type == 0  # MATCHING_ID
    assert stamp_ns(deletion.timestamp) == 200_000_000

    links = by_topic["/plots/agent/1/link"]
    assert [m["k"] for _, m in links] == [0, 1, 2]
    assert links[0][1]["rssi_dbm"] == -60.0 and links[1][1]["rssi_dbm"] is None
    assert by_topic["/plots/swarm"][-1][1]["alive"] == 2
