"""A real run's log exported as a ROS 2 bag and as tables; its summary's memory figures."""

import math

import pandas as pd
import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from commflock.bus.log import read_log
from commflock.bus.messages import Link, WorldState, decode_as
from commflock.orchestrator.cli import main
from common import run, small_scenario

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def radio_run(tmp_path_factory):
    """Six goto agents and a base station for 30 ticks: world states, statuses, senses and links."""
    out = tmp_path_factory.mktemp("run")
    scenario = small_scenario("exported", ticks=30, behavior="goto",
                              extra={"radio": {"environment": "lab", "base_stations": [{"position": [0.0, 0.0]}]}})
    result = run(scenario, out)
    assert result.exit_status == 0, result.summary["ended"]
    return out, result.summary


def test_summary_memory_is_pss_below_the_rss_sum(radio_run):
    _, summary = radio_run
    # the RSS sum counts every shared page once per process; the total PSS splits them
    assert summary["agents_pss_mb"] is not None and summary["peak_memory_mb"] is not None
    assert 0 < summary["agents_pss_mb"] < summary["peak_memory_mb"] < summary["rss_sum_mb"]


def test_bag_of_a_real_run_has_the_logs_poses_and_times(radio_run, tmp_path):
    out, _ = radio_run
    assert main(["export", str(out / "log.mcap"), "--rosbag2", str(tmp_path / "bag"),
                 "--parquet", str(tmp_path / "tables")]) == 0
    log = read_log(out / "log.mcap")
    states = [(r.publish_time_ns, decode_as(r.payload, WorldState)) for r in log.iter_messages("commflock/*/world/state")]
    expected = {(i, t): pose for t, st in states for i, pose in zip(st.ids, st.poses)}
    assert len(states) >= 30

    with AnyReader([tmp_path / "bag"]) as reader:
        odom = [c for c in reader.connections if c.topic.endswith("/odom")]
        assert len(odom) == 6
        got = {}
        for c, t, raw in reader.messages(connections=odom):
            m = reader.deserialize(raw, c.msgtype)
            got[(int(c.topic.split("_")[1].split("/")[0]), t)] = m
    assert set(got) == set(expected)
    for (i, t), m in got.items():
        x, y, th = expected[(i, t)]
        p = m.pose.pose
        assert (p.position.x, p.position.y) == (x, y)
        assert 2 * math.atan2(p.orientation.z, p.orientation.w) == pytest.approx(th, abs=1e-12)
        assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t

    (mcap_file,) = (tmp_path / "bag").glob("*.mcap")
    links = {}
    with open(mcap_file, "rb") as fh:
        for _, channel, message, ros in make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                topics=[f"/agent_{i}/link" for i in range(6)] + ["/agent_3/odom"]):
            if channel.topic.endswith("/odom"):
                assert (ros.pose.pose.position.x, ros.pose.pose.position.y) == expected[(3, message.log_time)][:2]
            else:
                links[(ros.agent, ros.k)] = (message.log_time, ros)
    logged = [(r.publish_time_ns, decode_as(r.payload, Link)) for r in log.iter_messages("commflock/*/agent/*/link")]
    assert logged and len(links) == len(logged)
    for t, ln in logged:
        t_bag, m = links[(ln.id, ln.k)]
        assert t_bag == t and m.connected == (ln.rssi_dbm is not None) and m.prr == ln.prr

    frames = {name: pd.read_parquet(tmp_path / "tables" / f"{name}.parquet")
              for name in ("poses", "statuses", "senses", "links", "events")}
    assert len(frames["poses"]) == 6 * len(states) and len(frames["links"]) == len(logged)
    assert len(frames["statuses"]) == len(list(log.iter_messages("commflock/*/agent/*/status")))
    assert {"launch", "end"} <= set(frames["events"]["kind"])
