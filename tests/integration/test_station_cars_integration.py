"""Kinematic cars at station over the real radio process, under two levels (Fig. 4.4).

The built-in ``station-cars`` scenario with two of its cars: each samples its nine
points and parks where it measured the best, its footprint inside its published region
throughout, without a contact.
"""

import math

import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import Status
from common import processes_of_run, run
from commflock.orchestrator.logs.checks import footprint_report
from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.logs.summary import world_states

pytestmark = pytest.mark.integration


def test_cars_sample_around_their_stations_and_park_at_the_best(tmp_path):
    result = run("station-cars", tmp_path, agents=2, duration_s=45.0)
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    log_path = tmp_path / "log.mcap"
    report = footprint_report(log_path)
    assert report.checks > 0 and report.violations == 0
    log = read_log(log_path)
    poses = {st.k: st.poses for st in world_states(log)}
    statuses: dict[int, list[Status]] = {}
    for st in log.decoded("commflock/*/agent/*/status", Status):
        statuses.setdefault(st.id, []).append(st)
    assert sorted(statuses) == [0, 1]
    for agent, sts in statuses.items():
        sts.sort(key=lambda s: s.k)
        # the ticks the behaviour took a sample at, with the reading it took there
        taken, count = [], 0
        for st in sts:
            if st.extra["samples"] > count:
                count = int(st.extra["samples"])
                taken.append((st.k, st.extra["rssi_dbm"]))
        waypoints = {tuple(st.waypoint) for st in sts if st.mode == "sampling"}
        final = sts[-1]
        assert len(waypoints) == 9 and len(taken) == 9 and final.extra["skipped"] == 0, agent
        assert len({tuple(round(v, 2) for v in poses[k][agent][:2]) for k, _ in taken}) == 9
        assert final.mode == "done" and final.extra["low_mode"] == "arrived"
        valued = [(k, r) for k, r in taken if r is not None]
        best_k, best = max(valued, key=lambda t: t[1])          # the first of equals, as the behaviour
        assert final.extra["best_sample_dbm"] == best
        # it went back to where it stood for the best sample, and stopped there
        where = tuple(float(v) for v in poses[best_k][agent][:2])
        assert final.waypoint == pytest.approx(where)
        assert math.dist(poses[max(poses)][agent][:2], where) <= 0.025
    assert check_log(log_path).ok
    assert processes_of_run(result.summary["run"]) == []
