"""Two sites: agents attached to a second router linked to the run's router."""

import subprocess
import sys

import pytest

from commflock.bus import keys
from commflock.bus.log import read_log
from commflock.bus.messages import Status, decode_as
from commflock.bus.session import free_loopback_endpoint
from common import sites_scenario
from commflock.orchestrator.runtime.run import RunOptions, run_scenario

pytestmark = pytest.mark.integration


def test_remote_agents_join_through_a_second_router(tmp_path):
    site_a = free_loopback_endpoint()
    site_b = free_loopback_endpoint()
    scenario, scenario_file = sites_scenario(tmp_path)
    run_name = "two-sites"
    procs = [subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "router", "--listen", site_b,
                               "--connect", site_a], stdout=subprocess.PIPE, stderr=subprocess.PIPE)]
    for agent in (4, 5):
        procs.append(subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "agent", "--connect", site_b,
                                       "--run", run_name, "--id", str(agent), "--scenario", str(scenario_file)],
                                      stdout=subprocess.PIPE, stderr=subprocess.PIPE))
    try:
        result = run_scenario(scenario, RunOptions(out_dir=tmp_path / "out", quiet=True, listen=(site_a,),
                                                   run_name=run_name, remote_agents=(4, 5), launch_timeout_s=60))
        for p in procs[1:]:
            p.wait(20)  # remote agents end when the run tells everyone to stop
    finally:
        for p in procs:
            if p.poll() is None:
                p.terminate()
                p.wait(10)
    assert result.summary["agents"]["alive_at_end"] == 6
    log = read_log(tmp_path / "out" / "log.mcap")
    for agent in range(6):
        ticks = {decode_as(r.payload, Status).k for r in log.iter_messages(keys.status(run_name, agent))}
        assert set(range(30)) <= ticks, f"agent {agent} missed ticks"
    assert result.summary["deadline_misses"] == 0
    assert all(p.returncode == 0 for p in procs[1:])
