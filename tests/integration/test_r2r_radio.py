"""Robot-to-robot frames through the radio (``[radio] robot_to_robot = "radio"``), real processes.

Two robots stand still 14-22 m apart in the lab field; agent 0 announces every tick that it
yields. Where their link is in a deep fade every notice is lost and counted, where it is in a
good spot every one arrives, and a link of PRR near 1/2 delivers the same frames in two
lock-step runs.
"""

import numpy as np
import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import R2RFrames, Status
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.replay import check_log
from commflock.radio.model import RadioModel
from common import run

pytestmark = pytest.mark.integration

TICKS = 20


def pair(receiver_x: float, name: str = "r2r"):
    data = {"name": name, "seed": 3, "duration_s": TICKS * 0.1, "dt_s": 0.1,
            "world": {"bounds": [-1.0, -2.0, 25.0, 2.0]},
            "radio": {"environment": "lab", "robot_to_robot": "radio"},
            "groups": [{"count": 2, "behavior": "plugin_behaviors:Announcer", "radius_m": 0.1, "r_max_m": 30.0,
                        "start": {"kind": "explicit", "positions": [[0.0, 0.0], [receiver_x, 0.0]]}}]}
    return parse_scenario(data, source=f"test:{name}")


def spot(prr_wanted) -> float:
    """A receiver x [m] whose link to (0, 0) has the PRR ``prr_wanted`` picks from the candidates."""
    xs = np.arange(14.0, 22.0, 0.01)
    points = np.stack([xs, np.zeros_like(xs)], axis=1)
    prr = RadioModel(pair(20.0)).r2r.links.prr(np.zeros_like(points), points)
    return float(xs[prr_wanted(prr)])


def frames_of(result, tmp_path):
    log = read_log(tmp_path / "log.mcap")
    records = list(log.decoded(f"commflock/{result.run}/radio/r2r", R2RFrames))
    heard = [s.extra["heard"] for s in log.decoded(f"commflock/{result.run}/agent/1/status", Status)]
    return records, heard


def test_a_notice_in_a_deep_fade_is_lost_and_counted(tmp_path):
    x = spot(np.argmin)
    result = run(pair(x), tmp_path)
    records, heard = frames_of(result, tmp_path)
    counts = result.summary["radio"]["robot_to_robot"]
    assert counts["delivery"] == "radio"
    yields = counts["frames"]["yield"]
    assert yields["sent"] >= TICKS - 2 and yields["lost"] == yields["sent"] and yields["delivered"] == 0
    assert all(p < 1e-9 for r in records for p in r.prr)
    assert set(heard) == {""}  # the receiver never saw agent 0 yielding
    assert check_log(tmp_path / "log.mcap").ok


def test_the_same_notice_in_a_good_spot_arrives(tmp_path):
    x = spot(np.argmax)
    result = run(pair(x), tmp_path)
    records, heard = frames_of(result, tmp_path)
    yields = result.summary["radio"]["robot_to_robot"]["frames"]["yield"]
    assert yields["sent"] >= TICKS - 2 and yields["delivered"] == yields["sent"] and yields["lost"] == 0
    # the notice of tick k (yielding through k + 1) is in the inbox of tick k + 1, as the ideal delivery shows it
    assert all(a == r.k for r in records for a in r.arrival)
    assert heard[0] == "" and set(heard[1:]) == {"0"}
    assert check_log(tmp_path / "log.mcap").ok


def test_delivery_is_reproducible_in_lockstep(tmp_path):
    x = spot(lambda prr: np.argmin(np.abs(prr - 0.5)))
    first = run(pair(x), tmp_path / "a")
    second = run(pair(x), tmp_path / "b")
    a, heard_a = frames_of(first, tmp_path / "a")
    b, heard_b = frames_of(second, tmp_path / "b")
    assert (tmp_path / "a" / "trajectories.csv").read_text() == (tmp_path / "b" / "trajectories.csv").read_text()
    assert [r.arrival for r in a] == [r.arrival for r in b] and heard_a == heard_b
    counts = first.summary["radio"]["robot_to_robot"]["frames"]
    assert counts == second.summary["radio"]["robot_to_robot"]["frames"]
    assert 0 < counts["yield"]["delivered"] < counts["yield"]["sent"]  # a coin, not a certainty
