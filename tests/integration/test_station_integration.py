"""The station behavior over the real radio process lifts RSSI above the local average."""

import numpy as np
import pytest

from common import processes_of_run
from commflock.orchestrator.experiments.reproductions.station import station_experiment
from commflock.orchestrator.logs.replay import check_log

pytestmark = pytest.mark.integration


def test_station_beats_staying_put(tmp_path):
    res = station_experiment(tmp_path, trials=8, seed=5)
    station = res["station"]["gains_db"]
    hold = res["hold"]["gains_db"]
    assert np.all(np.isfinite(station)) and np.all(np.isfinite(hold))
    # Going to the best of 9 samples avoids the deep fades and gains several dB on average.
    assert station.min() > -1.0
    assert station.mean() > 3.0
    assert station.mean() > hold.mean() + 2.0
    assert res["station"]["summary"]["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    assert check_log(tmp_path / "fig3.14-station" / "log.mcap").ok
    assert processes_of_run(res["station"]["summary"]["run"]) == []
