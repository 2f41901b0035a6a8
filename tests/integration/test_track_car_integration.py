"""The track behavior on a kinematic car under the two levels (Fig. 4.4) over the real radio."""

import json

import pytest

from commflock.orchestrator.logs.checks import footprint_report
from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.experiments.reproductions.track_runs import run_policy

pytestmark = pytest.mark.integration

DURATION = 40.0


def test_track_car_over_the_radio(tmp_path):
    rdp = run_policy("rdp", tmp_path / "rdp", duration_s=DURATION, scenario="track-car")
    never = run_policy("never-stop", tmp_path / "never", duration_s=DURATION, scenario="track-car")
    log = tmp_path / "rdp" / "log.mcap"
    # Data flow and the buffer's accounting hold under the two levels (measured every tick).
    generated = 11500 / 8 * DURATION
    assert rdp["received_bytes"] + rdp["buffer_final_bytes"] == pytest.approx(generated, rel=0.02)
    # It tracks: the lag stays within a few metres over the whole run, on both sides late on.
    lag = rdp["lag"]
    assert lag.min() > -6.0 and lag.max() < 4.0
    assert abs(rdp["lag_mean_second_half_m"]) < 2.5
    # It stops from time to time, parks at good points, and keeps its buffer bounded: far
    # below never stopping's, which grows all the way.
    assert rdp["stops"] >= 2 and rdp["parked_ticks"] > 20 and set(rdp["modes"]) == {"drive", "stop"}
    assert rdp["c_s_bps"] > rdp["c_d_bps"] > 0
    assert rdp["buffer_final_bytes"] < 0.5 * never["buffer_final_bytes"]
    assert rdp["buffer"].max() < 0.75 * never["buffer"].max()
    assert never["stop_share"] == 0.0
    # Safety of the two levels: no contact, every footprint inside its published region.
    summary = json.loads((tmp_path / "rdp" / "summary.json").read_text())
    assert summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    report = footprint_report(log)
    assert report.checks > 0 and report.violations == 0, report.first
    assert check_log(log).ok
