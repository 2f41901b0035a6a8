"""A user's own behavior by import path; one that raises brakes its robot instead of killing it."""

import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import Status, decode_as
from common import run, small_scenario
from commflock.orchestrator.logs.replay import check_log

pytestmark = pytest.mark.integration


def test_plugin_behavior_that_raises_brakes(tmp_path):
    scenario = small_scenario("plugin", agents=3, ticks=20, behavior="plugin_behaviors:Boom")
    result = run(scenario, tmp_path)
    assert result.summary["agents"]["alive_at_end"] == 3
    assert result.summary["unplanned_deaths"] == []
    statuses = [decode_as(r.payload, Status) for r in read_log(tmp_path / "log.mcap").iter_messages(
        f"commflock/{result.run}/agent/0/status")]
    assert [s.mode for s in statuses[:5]] == ["east"] * 5
    assert all(s.mode == "error" and "the controller has a bug" in s.extra["error"] for s in statuses[5:])
    assert check_log(tmp_path / "log.mcap").ok
