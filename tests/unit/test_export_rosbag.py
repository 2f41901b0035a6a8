"""commflock export --rosbag2: a ROS 2 bag that two independent readers decode to the log's poses and times."""

import math

import pytest
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader

from commflock.bus.errors import CommflockError
from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import Link, Status, WorldState, decode_as
from commflock.orchestrator.cli import main
from commflock.orchestrator.export.ros_types import AGENT_STATUS, CUSTOM_MSGS, LINK_QUALITY
from commflock.orchestrator.export.rosbag import export_rosbag2
from common import write_synthetic_log


@pytest.fixture
def exported(tmp_path):
    """A synthetic log of 3 agents and 4 ticks, its bag folder, and the log's contents."""
    write_synthetic_log(tmp_path / "log.mcap")
    summary = export_rosbag2(tmp_path / "log.mcap", tmp_path / "bag")
    assert summary.ticks == 4 and summary.agents == 3
    return tmp_path / "bag", read_log(tmp_path / "log.mcap")


def _yaw(q) -> float:
    return 2 * math.atan2(q.z, q.w)


def _stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


def _logged_states(log):
    """(publish time [ns], world state) of every logged tick."""
    return [(r.publish_time_ns, decode_as(r.payload, WorldState)) for r in log.iter_messages("commflock/*/world/state")]


def test_rosbags_reads_back_the_logs_poses_and_times(exported):
    bag, log = exported
    states = _logged_states(log)
    with AnyReader([bag]) as reader:
        topics = {c.topic: c.msgtype for c in reader.connections}
        assert topics["/agent_2/odom"] == "nav_msgs/msg/Odometry"
        assert topics["/tf"] == "tf2_msgs/msg/TFMessage"
        assert topics["/clock"] == "rosgraph_msgs/msg/Clock"
        assert topics["/markers/obstacles"] == topics["/markers/regions"] == "visualization_msgs/msg/MarkerArray"
        assert topics["/agent_0/status"] == AGENT_STATUS and topics["/agent_1/link"] == LINK_QUALITY
        odom = [(c, t, reader.deserialize(raw, c.msgtype)) for c, t, raw in
                reader.messages(connections=[c for c in reader.connections if c.topic == "/agent_2/odom"])]
        tfs = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in
               reader.messages(connections=[c for c in reader.connections if c.topic == "/tf"])]
        clock = [(t, reader.deserialize(raw, c.msgtype)) for c, t, raw in
                 reader.messages(connections=[c for c in reader.connections if c.topic == "/clock"])]
    assert [t for _, t, _ in odom] == [t for t, _ in states]
    for (_, t, msg), (t_log, st) in zip(odom, states):
        x, y, th = st.poses[2]
        p = msg.pose.pose
        assert (p.position.x, p.position.y) == (x, y) and _yaw(p.orientation) == pytest.approx(th, abs=1e-12)
        assert _stamp_ns(msg.header) == t_log == int(round(st.t * 1e9))
        assert msg.child_frame_id == "agent_2" and msg.header.frame_id == "map"
        # the world's velocity (0.5, 0) m/s seen from a body turned by theta
        assert msg.twist.twist.linear.x == pytest.approx(0.5 * math.cos(th))
        assert msg.twist.twist.linear.y == pytest.approx(-0.5 * math.sin(th))
    assert len(tfs) == 4 and [tr.child_frame_id for tr in tfs[-1][1].transforms] == ["agent_0", "agent_1", "agent_2"]
    assert tfs[-1][1].transforms[1].transform.translation.y == states[-1][1].poses[1][1]
    assert [(t, m.clock.sec * 1_000_000_000 + m.clock.nanosec) for t, m in clock] == [(t, t) for t, _ in states]


def test_mcap_ros2_decodes_the_bag_from_its_own_schemas(exported):
    """mcap-ros2-support knows no commflock type: it decodes from the .msg text in the bag."""
    bag, log = exported
    (mcap_file,) = bag.glob("*.mcap")
    with open(mcap_file, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        schemas = {s.name: s for s in reader.get_summary().schemas.values()}
        decoded = [(channel.topic, message.log_time, ros) for _, channel, message, ros in reader.iter_decoded_messages()]
    for name, text in CUSTOM_MSGS.items():
        assert schemas[name].encoding == "ros2msg"
        assert schemas[name].data.decode().startswith(text)  # the comments with their units too
        assert "MSG: std_msgs/Header" in schemas[name].data.decode()
    statuses = {(m.agent, m.k): (t, m) for topic, t, m in decoded if topic.endswith("/status")}
    links = {(m.agent, m.k): m for topic, t, m in decoded if topic.endswith("/link")}
    for rec in log.iter_messages("commflock/*/agent/*/status"):
        s = decode_as(rec.payload, Status)
        t, m = statuses[(s.id, s.k)]
        assert t == rec.publish_time_ns == _stamp_ns(m.header)
        assert (m.mode, m.buffer_bytes, m.lag_m, m.cmd_kind, list(m.u)) == (s.mode, s.buffer_bytes, s.lag_m,
                                                                            s.cmd_kind, list(s.u))
        assert m.has_waypoint == (s.waypoint is not None)
    for rec in log.iter_messages("commflock/*/agent/*/link"):
        ln = decode_as(rec.payload, Link)
        m = links[(ln.id, ln.k)]
        assert m.connected == (ln.rssi_dbm is not None) and (m.rssi_dbm if m.connected else None) == ln.rssi_dbm
        assert (m.snr_db, m.prr, m.capacity_bit_per_s, m.delivered_bytes) == (ln.snr_db, ln.prr, ln.capacity_bps,
                                                                              ln.delivered_bytes)
    odom = [(t, m) for topic, t, m in decoded if topic == "/agent_0/odom"]
    assert [(t, m.pose.pose.position.x, m.pose.pose.position.y) for t, m in odom] == \
        [(t, *st.poses[0][:2]) for t, st in _logged_states(log)]
    regions = [m for topic, _, m in decoded if topic == "/markers/regions"]
    assert len(regions) == 4 and {mk.ns for mk in regions[0].markers} == {"regions", "waypoints"}
    obstacles = [m for topic, _, m in decoded if topic == "/markers/obstacles"]
    assert len(obstacles) == 1 and obstacles[0].markers[0].ns == "bounds"


def test_static_markers_are_offered_transient_local(exported):
    bag, _ = exported
    text = (bag / "metadata.yaml").read_text()
    assert "transient_local" in text.lower() or "durability: 1" in text


def test_user_errors_are_one_line(tmp_path, capsys):
    write_synthetic_log(tmp_path / "log.mcap")
    (tmp_path / "taken").mkdir()
    with pytest.raises(CommflockError, match="already exists"):
        export_rosbag2(tmp_path / "log.mcap", tmp_path / "taken")
    with LogWriter(tmp_path / "bare.mcap"):
        pass
    with pytest.raises(CommflockError, match="does not carry its scenario"):
        export_rosbag2(tmp_path / "bare.mcap", tmp_path / "bag")
    assert main(["export", str(tmp_path / "missing.mcap"), "--rosbag2", str(tmp_path / "bag2")]) == 2
    err = capsys.readouterr().err
    assert "no such log file" in err and "Traceback" not in err
