"""The local agents' links on zenoh's low-latency transport, and the same results without it."""

import json

import pytest

import commflock.orchestrator.runtime.run as run_module
from commflock.bus import keys
from commflock.bus.log import read_log
from commflock.bus.messages import Status, decode_as
from common import run, small_scenario

pytestmark = pytest.mark.integration


def _statuses(path, run_name, agents):
    log = read_log(path / "log.mcap")
    out = {}
    for agent in range(agents):
        for rec in log.iter_messages(keys.status(run_name, agent)):
            st = decode_as(rec.payload, Status)
            out[(st.k, st.id)] = (st.cmd_kind, st.u, st.mode, st.waypoint, st.safe_region)
    return out


def test_agents_on_low_latency_links_plan_exactly_as_on_ordinary_ones(tmp_path, monkeypatch):
    scenario = small_scenario("transport", agents=5, ticks=30, behavior="flocking",
                              extra={"groups": [{"count": 5, "behavior": "flocking", "radius_m": 0.2, "v_max": 1.0,
                                                 "r_max_m": 3.0, "params": {"d": 1.0},
                                                 "start": {"kind": "grid", "origin": [-4.0, -4.0],
                                                           "spacing_m": 1.0, "columns": 3}}]})
    fast = run(scenario, tmp_path / "fast")
    # past the size limit a run keeps the ordinary transport (a sense must fit one batch)
    monkeypatch.setattr(run_module, "LOW_LATENCY_MAX_AGENTS", 4)
    plain = run(scenario, tmp_path / "plain")
    summaries = [json.loads((tmp_path / name / "summary.json").read_text()) for name in ("fast", "plain")]
    assert [s["agent_transport"] for s in summaries] == ["low-latency", "ordinary"]
    for s in summaries:
        assert s["deadline_misses"] == 0
        assert s["messages"]["lost_in_transport"] == 0 and s["messages"]["rejected"] == 0
    a = _statuses(tmp_path / "fast", fast.run, 5)
    b = _statuses(tmp_path / "plain", plain.run, 5)
    assert len(a) == 5 * 31 and a == b  # ticks 0..30: the world publishes the last state too
    assert any(u != (0.0, 0.0) for _, u, _, _, _ in a.values())  # they flocked, not held
