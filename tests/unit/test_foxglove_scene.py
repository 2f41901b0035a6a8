"""The Foxglove transcription without a process: items of each bus message, plot schemas, addresses."""

import json
import math

import jsonschema
import msgspec
import pytest

from commflock.bus.errors import CommflockError
from commflock.bus.messages import Link, Status, WorldState, encode
from commflock.orchestrator.views.foxglove_live import parse_address
from commflock.orchestrator.views.foxglove_plots import PLOT_TYPES, AgentLinkPlot, SwarmPlot, plot_schema
from commflock.orchestrator.views.foxglove_scene import SceneBuilder, channel_topics
from common import small_scenario

RUN = "fox-unit"


def _state(k, poses, alive):
    n = len(poses)
    return WorldState(seq=k, k=k, t=k * 0.1, ids=tuple(range(n)), poses=tuple(poses), velocities=((0.0,) * 3,) * n,
                      alive=tuple(alive), contacts_agent_agent=1, contacts_agent_obstacle=0, min_gap_m=0.5,
                      deadline_misses=0)


def _status(k, agent):
    return Status(seq=k, k=k, t=k * 0.1, id=agent, cmd_kind="velocity", u=(0.0, 0.0), yield_until=-1,
                  offered_bytes=7, behavior="hold", mode="holding", waypoint=(1.0, 2.0),
                  safe_region=((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)), buffer_bytes=123, lag_m=0.25)


def test_every_plot_schema_is_an_object_schema_its_messages_satisfy():
    for cls in PLOT_TYPES:
        schema = plot_schema(cls)
        assert schema["type"] == "object" and schema["title"] == f"commflock.{cls.__name__}"
        assert set(schema["required"]) == set(cls.__struct_fields__)
        jsonschema.Draft202012Validator.check_schema(schema)
    example = SwarmPlot(t=0.1, k=1, alive=2, nearest_neighbour_mean_m=None, nearest_neighbour_min_m=None,
                        min_gap_m=0.5, contacts_agent_agent=0, contacts_agent_obstacle=0)
    jsonschema.validate(json.loads(msgspec.json.encode(example)), plot_schema(SwarmPlot))
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"t": 0.1, "k": 1}, plot_schema(AgentLinkPlot))


def test_world_state_gives_bodies_frames_swarm_and_deletes_a_killed_agents_region():
    builder = SceneBuilder(small_scenario(agents=3))
    poses = [(0.0, 0.0, 0.0), (3.0, 4.0, math.pi / 2), (0.0, 1.0, 0.0)]
    items = builder.message(f"commflock/{RUN}/world/state", encode(_state(2, poses, [True] * 3)))
    assert [(i.topic, i.t_ns) for i in items] == [("/scene/bodies", 200_000_000), ("/tf", 200_000_000),
                                                  ("/plots/swarm", 200_000_000)]
    swarm = items[2].message
    assert swarm.nearest_neighbour_min_m == pytest.approx(1.0)
    assert swarm.nearest_neighbour_mean_m == pytest.approx((1.0 + math.hypot(3.0, 3.0) + 1.0) / 3)  # 1 nearest to 2
    items = builder.message(f"commflock/{RUN}/world/state", encode(_state(3, poses, [True, False, True])))
    assert [i.topic for i in items][-1] == "/scene/regions"  # the deletion of region/1
    items = builder.message(f"commflock/{RUN}/world/state", encode(_state(4, poses, [True, False, True])))
    assert "/scene/regions" not in [i.topic for i in items]  # deleted once


def test_status_and_link_give_region_and_plots_and_a_forged_id_is_refused():
    builder = SceneBuilder(small_scenario(agents=3))
    items = builder.message(f"commflock/{RUN}/agent/1/status", encode(_status(5, 1)))
    assert [i.topic for i in items] == ["/scene/regions", "/plots/agent/1/status"]
    plot = items[1].message
    assert (plot.k, plot.buffer_bytes, plot.lag_m, plot.mode) == (5, 123, 0.25, "holding")
    link = Link(seq=0, k=5, t=0.5, id=2, rssi_dbm=None, snr_db=3.0, prr=0.5, capacity_bps=1e3, delivered_bytes=0)
    (item,) = builder.message(f"commflock/{RUN}/agent/2/link", encode(link))
    assert item.topic == "/plots/agent/2/link" and item.message.rssi_dbm is None
    assert builder.message(f"commflock/{RUN}/agent/0/status", encode(_status(5, 1))) == []  # agent 0 naming 1
    assert builder.message(f"commflock/{RUN}/agent/0/status", b"\x00garbage") == []
    assert builder.rejects.total == 2
    assert builder.message(f"commflock/{RUN}/agent/0/sense", b"") == []  # not drawn, not counted
    assert set(channel_topics(builder.scenario)) >= {"/plots/agent/2/link", "/plots/agent/0/status", "/tf"}


def test_addresses_are_loopback_unless_allowed():
    assert parse_address("") == ("127.0.0.1", 8765)
    assert parse_address(":0") == ("127.0.0.1", 0)
    assert parse_address("[::1]:9000") == ("::1", 9000)
    assert parse_address("localhost") == ("localhost", 8765)
    assert parse_address("0.0.0.0:9000", allow_remote=True) == ("0.0.0.0", 9000)
    with pytest.raises(CommflockError, match="--foxglove-allow-remote"):
        parse_address("0.0.0.0:9000")
    with pytest.raises(CommflockError, match="0..65535"):
        parse_address("127.0.0.1:http")
