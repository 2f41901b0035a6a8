"""The ``diversity`` behavior as real processes: a best member is chosen and the others' data reach it.

Three robots in a lattice λ/2 apart orbit the base station in the lab field with
``robot_to_robot = "radio"``; each tick they report their SNR by radio, name the carrier from
the reports of the tick before, and relay their buffers to it. Two lock-step runs give the
same trajectories, the same frame decisions and the same carriers.
"""

import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import R2RFrames, Status
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.replay import check_log
from common import run

pytestmark = pytest.mark.integration

TICKS = 30


def trio():
    data = {"name": "diversity-test", "seed": 2, "duration_s": TICKS * 0.2, "dt_s": 0.2,
            "world": {"bounds": [-25.0, -25.0, 25.0, 25.0]},
            "radio": {"environment": "lab", "robot_to_robot": "radio",
                      "base_stations": [{"position": [0.0, 0.0], "tx_power_dbm": -10.0}]},
            "groups": [{"count": 3, "behavior": "diversity", "radius_m": 0.02, "v_max": 1.0,
                        "start": {"kind": "hex", "origin": [20.0, 0.0], "spacing_m": 0.0625},
                        "params": {"spacing_m": 0.0625, "hop_m": 0.125, "dwell_ticks": 2}}]}
    return parse_scenario(data, source="test:diversity")


def statuses(result, folder):
    log = read_log(folder / "log.mcap")
    by_tick: dict[int, dict[int, Status]] = {}
    for s in log.decoded(f"commflock/{result.run}/agent/*/status", Status):
        by_tick.setdefault(s.k, {})[s.id] = s
    return log, by_tick


def test_the_best_member_carries_and_relayed_data_reach_it(tmp_path):
    result = run(trio(), tmp_path)
    log, by_tick = statuses(result, tmp_path)
    group = result.summary["diversity"][0]
    assert group["members"] == [0, 1, 2] and group["ticks"] >= TICKS
    # tick 0 has no reports (each carries its own); then no report is lost centimetres apart and all agree
    assert group["agreed_ticks"] == group["ticks"] - 1
    # from the second tick on the carrier is the member whose report of the tick before was highest
    for k in range(2, TICKS):
        named = {s.extra["carrier"] for s in by_tick[k].values()}
        best = max(by_tick[k - 1].values(), key=lambda s: (s.extra["own_snr_db"], -s.id)).id
        assert named == {best}
    relays = result.summary["radio"]["robot_to_robot"]["frames"]["relay"]
    assert relays["sent"] > 0 and relays["delivered"] > 0
    arrived = sum(s.extra["relayed_in_bytes"] for t in by_tick.values() for s in t.values())
    assert arrived == group["relayed_bytes_received"] > 0
    # relayed bytes arrive only where the sender aimed them: at the carrier of the tick before
    for k, t in by_tick.items():
        for s in t.values():
            if s.extra["relayed_in_bytes"] > 0:
                assert by_tick[k - 1][s.id].extra["carrier"] == s.id
    assert sum(result.summary["radio"]["base_received_bytes"].values()) > 0
    assert check_log(tmp_path / "log.mcap").ok


def test_a_diversity_run_is_reproducible_in_lockstep(tmp_path):
    first, second = run(trio(), tmp_path / "a"), run(trio(), tmp_path / "b")
    assert (tmp_path / "a" / "trajectories.csv").read_text() == (tmp_path / "b" / "trajectories.csv").read_text()
    (la, ta), (lb, tb) = statuses(first, tmp_path / "a"), statuses(second, tmp_path / "b")
    frames = [[(r.sender, r.receiver, r.prr, r.arrival) for r in log.decoded("commflock/*/radio/r2r", R2RFrames)]
              for log in (la, lb)]
    assert frames[0] == frames[1]
    assert ({k: {i: (s.extra["carrier"], s.offered_bytes, s.relay) for i, s in t.items()} for k, t in ta.items()}
            == {k: {i: (s.extra["carrier"], s.offered_bytes, s.relay) for i, s in t.items()} for k, t in tb.items()})
    assert first.summary["diversity"] == second.summary["diversity"]
