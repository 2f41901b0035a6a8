"""The limits a large run raises: the router's sessions (zenoh takes the key), and --agents growing a grid."""

import json
import subprocess
import sys

import pytest
import zenoh

import commflock.orchestrator.runtime.run as run_module
from commflock.bus.session import BusConfig, zenoh_config
from common import run, small_scenario

pytestmark = pytest.mark.integration


def test_the_router_refuses_sessions_past_max_sessions(tmp_path):
    """zenoh 1.x enforces ``transport/unicast/max_sessions``: the key router_limits raises is the one that bounds."""
    router, listen = run_module.open_router((), (("transport/unicast/max_sessions", "2"),))
    client = BusConfig(mode="client", connect=listen)
    with router, zenoh.open(zenoh_config(client)), zenoh.open(zenoh_config(client)):
        with pytest.raises(zenoh.ZError, match="Unable to connect"):
            zenoh.open(zenoh_config(client))


def test_a_run_opens_its_router_with_limits_for_all_its_processes(tmp_path, monkeypatch):
    asked = []
    real = run_module.router_limits
    monkeypatch.setattr(run_module, "router_limits", lambda clients: asked.append(clients) or real(clients))
    result = run(small_scenario("limits", agents=3, ticks=5), tmp_path / "out")
    assert result.exit_status == 0
    assert asked == [3 + run_module.ROUTER_ROLES]


def test_agents_grows_the_grid_and_the_map_and_the_swarm_runs(tmp_path):
    # hold starts 6 agents on a 3-column grid in a 10 m box: 40 leave it unless it grows
    proc = subprocess.run([sys.executable, "-m", "commflock", "validate", "hold", "--agents", "40"],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert "--agents 40 grew groups[0].start.columns: 3 -> 8" in proc.stdout
    assert "--agents 40 grew world.bounds: [-5, -5, 5, 5] ->" in proc.stdout
    out = tmp_path / "hold"
    proc = subprocess.run([sys.executable, "-m", "commflock", "run", "hold", "--agents", "40", "--duration", "1",
                           "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "--agents 40 grew groups[0].start.columns: 3 -> 8" in proc.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert summary["agents"] == {**summary["agents"], "total": 40, "alive_at_end": 40}
    assert summary["collisions"]["agent_agent"] == 0 and summary["deadline_misses"] == 0
    assert summary["messages"]["lost_in_transport"] == 0
