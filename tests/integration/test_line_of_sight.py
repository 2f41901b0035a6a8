"""Line of sight between pairs (§5.2) over real processes: the partners see each other on every tick."""

import pytest

from common import processes_of_run, run
from commflock.bus.log import read_log
from commflock.bus.messages import Status
from commflock.orchestrator.logs.flock_metrics import load_trajectories
from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.logs.sight_metrics import pair_sight
from commflock.orchestrator.scenarios import resolve_scenario

pytestmark = pytest.mark.integration


def test_the_los_course_keeps_its_pairs_in_sight_on_every_tick_without_contact(tmp_path):
    scenario = resolve_scenario("los").with_overrides(duration_s=20.0)  # past the wall's end
    result = run(scenario, tmp_path)
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    tr = load_trajectories(tmp_path / "log.mcap")
    assert tr.positions[-1][:, 1].max() > 6.6  # the flock is round the corner
    for sight in pair_sight(tr, [(1, 3), (4, 6)]):
        assert sight.clear.all(), (sight.pair, sight.blocked_ticks)
    # each partner held its region on every tick it planned
    held = [st.extra["los_held"] for st in read_log(tmp_path / "log.mcap").decoded("commflock/*/agent/*/status", Status)
            if st.id in (1, 3, 4, 6) and "los_held" in st.extra]
    assert held and min(held) == 1
    assert check_log(tmp_path / "log.mcap").ok
    assert processes_of_run(result.run) == []
