"""One swarm over two hosts: network namespaces joined by a veth pair (tests/twohosts.py).

Host A runs ``commflock run`` (world, recorder, agents 0-2) and a gateway router with mTLS;
host B runs a router with mTLS, logins and the access control of docs/security.md, and
agents 3-5 as ``commflock agent``. Skipped with the reason where namespaces cannot be made.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest

from twohosts import HostPair, start_two_hosts, unavailable_reason, wait_tick_in

pytestmark = pytest.mark.integration

REMOTE = (3, 4, 5)
RUN_S = 240.0  # bounded wait for a whole run (only a failure waits this long)
FLOCK_TOML = (
    'name = "two-hosts"\nseed = 3\nduration_s = {duration}\n[world]\nbounds = [-8.0, -8.0, 8.0, 8.0]\n'
    '[goal]\nposition = [6.0, 6.0]\nradius_m = 0.5\n[[groups]]\ncount = 6\nbehavior = "flocking"\n'
    'radius_m = 0.2\nparams = {{ d = 1.0, k_phi = 1.0 }}\n'
    'start = {{ kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 3 }}\n')


@pytest.fixture
def pair():
    reason = unavailable_reason()
    if reason:
        pytest.skip(reason)
    hosts = HostPair()
    with hosts:
        yield hosts
    assert not HostPair.exists(hosts.a.netns) and not HostPair.exists(hosts.b.netns)


def _scenario(tmp_path, duration_s: float):
    path = tmp_path / "two-hosts.toml"
    path.write_text(FLOCK_TOML.format(duration=duration_s))
    return path


def test_two_hosts_trajectories_match_one_host(pair, tmp_path):
    scenario = _scenario(tmp_path, 4.0)
    one = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(scenario), "--quiet",
                          "--out", str(tmp_path / "one")], capture_output=True, text=True, timeout=RUN_S,
                         env={**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state-one")})
    assert one.returncode == 0, one.stderr
    swarm = start_two_hosts(pair, scenario, "two-hosts-1", REMOTE, tmp_path / "two", tmp_path)
    try:
        status = swarm.wait_run(RUN_S)
        for p in swarm.agents:
            p.wait(RUN_S)  # remote agents end when the run tells everyone to stop
    finally:
        swarm.stop()
    assert status == 0, swarm.outputs["run"][1]
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["agents"]["alive_at_end"] == 6 and summary["deadline_misses"] == 0
    assert summary["ticks"] == 40
    assert (tmp_path / "two" / "trajectories.csv").read_bytes() == (tmp_path / "one" / "trajectories.csv").read_bytes()
    assert all(p.returncode == 0 for p in swarm.agents), {k: v[1] for k, v in swarm.outputs.items()}


def test_losing_host_b_is_the_death_of_its_agents(pair, tmp_path):
    scenario = _scenario(tmp_path, 8.0)
    swarm = start_two_hosts(pair, scenario, "two-hosts-2", REMOTE, tmp_path / "two", tmp_path)
    try:
        wait_tick_in(pair.a, "two-hosts-2", 20)
        os.kill(swarm.router_b.pid, signal.SIGKILL)  # host B's only door to the run
        status = swarm.wait_run(RUN_S)
    finally:
        swarm.stop()
    assert status == 0, swarm.outputs["run"][1]
    summary = json.loads((tmp_path / "two" / "summary.json").read_text())
    assert summary["ticks"] == 80, summary["ended"]
    assert summary["agents"]["alive_at_end"] == 3
    events = [json.loads(line) for line in (tmp_path / "two" / "events.jsonl").read_text().splitlines()]
    deaths = {e["target"]: e for e in events if e["kind"] == "death"}
    assert set(deaths) == {f"agent/{i}" for i in REMOTE}, events
    assert all(20 <= e["k"] < 80 and e["detail"]["detected_by"] == "lease" for e in deaths.values()), deaths
