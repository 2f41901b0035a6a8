"""The tunnel mission as real processes: data crosses a gap only through a relay robot.

Two nodes on each side of a 20 m gap (path loss exponent 4: a direct link across it has
a PRR below 0.001) and one ``relay`` robot that drives into the gap, samples three points and
holds the best. Every data frame that reaches the far side comes from the robot; the
sinks receive data; two lock-step runs give the same trajectories and frame decisions,
and the replay re-executes the log.
"""

import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import R2RFrames
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.replay import check_log
from common import run

pytestmark = pytest.mark.integration

TICKS = 60
SIDE_A, SIDE_B, ROBOT = {0, 1}, {2, 3}, 4


def gap():
    node = {"behavior": "sensor", "radius_m": 0.05, "v_max": 0.1, "r_max_m": 20.0}
    data = {"name": "tunnel-test", "seed": 1, "duration_s": TICKS * 0.2, "dt_s": 0.2,
            "world": {"bounds": [0.0, 0.0, 35.0, 3.0]},
            "radio": {"environment": "corridor", "robot_to_robot": "radio", "path_loss_exponent": 4.0,
                      "params": {"seed": 2}},
            "groups": [dict(node, count=2, params={"sink": 3, "data_rate_Bps": 40.0},
                            start={"kind": "line", "origin": [1.0, 0.6], "spacing_m": 6.0}),
                       dict(node, count=2, params={"sink": 0, "data_rate_Bps": 40.0},
                            start={"kind": "line", "origin": [27.0, 0.6], "spacing_m": 6.0}),
                       {"count": 1, "behavior": "relay", "radius_m": 0.1, "v_max": 1.0, "r_max_m": 20.0,
                        "params": {"lane_offset_m": 0.9, "n_samples": 3, "dwell_ticks": 1},
                        "start": {"kind": "line", "origin": [15.0, 1.5], "spacing_m": 1.0}}]}
    return parse_scenario(data, source="test:tunnel")


def data_frames(folder):
    return [(r.k, f, s, t, p, a) for r in read_log(folder / "log.mcap").decoded("commflock/*/radio/r2r", R2RFrames)
            for f, s, t, p, a in zip(r.family, r.sender, r.receiver, r.prr, r.arrival)]


def test_data_crosses_the_gap_only_through_the_relay(tmp_path):
    result = run(gap(), tmp_path)
    frames = data_frames(tmp_path)
    data = [f for f in frames if f[1] == "data"]
    crossing = [f for f in data if f[5] >= 0 and ({f[2], f[3]} & SIDE_A) and ({f[2], f[3]} & SIDE_B)]
    assert crossing == []  # no data frame went straight across
    assert any(f[2] == ROBOT and f[3] in SIDE_B and f[5] >= 0 for f in data)
    assert any(f[2] == ROBOT and f[3] in SIDE_A and f[5] >= 0 for f in data)
    tunnel = result.summary["tunnel"]
    assert tunnel["delivered_bytes"] > 0 and tunnel["first_delivery_s"] is not None
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    # every byte a sink counted arrived in a data frame the radio delivered
    assert tunnel["data_frames"]["sent"] == result.summary["radio"]["robot_to_robot"]["frames"]["data"]["sent"]
    assert check_log(tmp_path / "log.mcap").ok


def test_a_tunnel_run_is_reproducible_in_lockstep(tmp_path):
    first, second = run(gap(), tmp_path / "a"), run(gap(), tmp_path / "b")
    assert (tmp_path / "a" / "trajectories.csv").read_text() == (tmp_path / "b" / "trajectories.csv").read_text()
    assert data_frames(tmp_path / "a") == data_frames(tmp_path / "b")
    assert first.summary["tunnel"] == second.summary["tunnel"]
