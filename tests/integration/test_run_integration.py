"""Real runs: real zenoh sessions, real OS processes, a real pymunk world, real files."""

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from commflock.bus import keys
from commflock.bus.log import read_log
from commflock.bus.messages import Clock, Status, decode_as
from commflock.bus.session import free_loopback_endpoint
from common import open_client, processes_of_run, read_trajectories, run, small_scenario

pytestmark = pytest.mark.integration


def test_six_agents_fifty_ticks(tmp_path):
    scenario = small_scenario(agents=6, ticks=50, behavior="goto")
    result = run(scenario, tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ticks"] == 50 and summary["agents"]["total"] == 6
    assert summary["agents"]["alive_at_end"] == 6
    log = read_log(tmp_path / "log.mcap")
    assert not log.truncated
    for agent in range(6):
        ticks = {decode_as(r.payload, Status).k for r in log.iter_messages(keys.status(result.run, agent))}
        assert set(range(50)) <= ticks, f"agent {agent} missing a status (its command) for ticks {set(range(50)) - ticks}"
    assert summary["deadline_misses"] == 0
    assert summary["messages"]["count"] == len(log.records)
    assert summary["messages"]["lost_in_transport"] == 0 and summary["messages"]["rejected"] == 0
    rows = read_trajectories(tmp_path / "trajectories.csv")
    assert len(rows) == 51 * 6
    assert {r["agent"] for r in rows} == {str(i) for i in range(6)}
    last = [r for r in rows if float(r["t_s"]) == pytest.approx(5.0)]
    # goto at 1 m/s for 5 s from (-3..-1, -3..-2) towards (4, 4): everyone has moved.
    assert all(float(r["x"]) > -1.0 for r in last)
    assert processes_of_run(result.run) == []


def test_cli_run_reports_launch_from_the_commands_start(tmp_path):
    """launch_s counts from the process's creation: the interpreter and imports included."""
    done = subprocess.run(
        [sys.executable, "-m", "commflock.orchestrator.cli", "run", "hold", "--duration", "0.5", "--quiet",
         "--out", str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads((tmp_path / "summary.json").read_text())
    # the command imported something before run_scenario began, and forked every agent
    # after it began: so 0 < prelaunch_s < launch_s, and spawn_s (counted from run_scenario's
    # start) lies within what follows it
    assert 0.0 < summary["prelaunch_s"] < summary["launch_s"]
    assert 0.0 < summary["spawn_s"] <= summary["launch_s"] - summary["prelaunch_s"]
    assert summary["peak_memory_mb"] > 0.0
    library = run("hold", tmp_path / "library", duration_s=0.5)
    assert library.summary["prelaunch_s"] is None and library.summary["launch_s"] > 0.0


def test_crossing_collides_and_hold_does_not(tmp_path):
    crossing = run("crossing", tmp_path / "crossing", duration_s=8.0)
    assert crossing.summary["collisions"]["agent_agent"] > 0
    assert crossing.summary["min_separation_m"] < 0.05
    hold = run("hold", tmp_path / "hold", duration_s=2.0)
    assert hold.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    assert hold.summary["min_separation_m"] > 0.5


def test_lockstep_is_deterministic(tmp_path):
    first = run("crossing", tmp_path / "a", duration_s=6.0)
    second = run("crossing", tmp_path / "b", duration_s=6.0)
    a = (tmp_path / "a" / "trajectories.csv").read_text()
    b = (tmp_path / "b" / "trajectories.csv").read_text()
    assert a == b
    assert first.summary["collisions"] == second.summary["collisions"]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_interrupted_run_leaves_nothing_behind(tmp_path, signum):
    endpoint = free_loopback_endpoint()
    run_name = f"stopme-{signum}"
    proc = subprocess.Popen(
        [sys.executable, "-m", "commflock.orchestrator.cli", "run", "hold", "--duration", "300", "--quiet",
         "--listen", endpoint, "--run-name", run_name, "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True,
        env={**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")},
    )
    ticking = threading.Event()

    def on_clock(sample):
        if decode_as(sample.payload.to_bytes(), Clock).k >= 5:
            ticking.set()

    try:
        with open_client(endpoint, run=run_name, state=tmp_path / "state") as session:
            sub = session.declare_subscriber(keys.clock(run_name), on_clock)
            assert ticking.wait(60), "the run never started ticking"
            assert len(processes_of_run(run_name)) >= 8  # recorder, world, 6 agents
            proc.send_signal(signum)
            proc.wait(60)
            sub.undeclare()
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 130, proc.stderr.read().decode()
    assert processes_of_run(run_name) == []
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["interrupted"] is True and summary["ticks"] >= 5
    assert summary["ended"]["reason"] == "interrupted" and summary["agents"]["alive_at_end"] == 6
    assert not read_log(tmp_path / "log.mcap").truncated


def test_sigkilled_orchestrator_takes_the_swarm_with_it(tmp_path):
    """A SIGKILL cannot be caught; the kernel must still take every robot process down."""
    import os
    import time

    endpoint = free_loopback_endpoint()
    run_name = "killed-orchestrator"
    proc = subprocess.Popen(
        [sys.executable, "-m", "commflock.orchestrator.cli", "run", "hold", "--duration", "300", "--realtime", "--quiet",
         "--listen", endpoint, "--run-name", run_name, "--out", str(tmp_path)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        env={**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")},
    )
    ticking = threading.Event()
    with open_client(endpoint, run=run_name, state=tmp_path / "state") as session:
        sub = session.declare_subscriber(keys.clock(run_name), lambda s: decode_as(
            s.payload.to_bytes(), Clock).k >= 3 and ticking.set())
        assert ticking.wait(60)
        assert len(processes_of_run(run_name)) >= 8
        proc.kill()
        proc.wait(10)
        sub.undeclare()
    deadline = time.monotonic() + 10
    while processes_of_run(run_name) and time.monotonic() < deadline:
        time.sleep(0.1)  # the kernel delivers the death signals asynchronously
    assert processes_of_run(run_name) == []


def test_the_router_takes_another_port_when_the_free_one_is_taken(monkeypatch):
    import socket

    import commflock.orchestrator.runtime.run as run_module

    held = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    held.bind(("127.0.0.1", 0))
    held.listen()
    taken = f"tcp/127.0.0.1:{held.getsockname()[1]}"
    offered = [taken]  # the first port "found free" is already someone else's
    real = run_module.free_loopback_endpoint
    monkeypatch.setattr(run_module, "free_loopback_endpoint", lambda: offered.pop() if offered else real())
    try:
        session, listen = run_module.open_router(())
        with session:
            assert listen != (taken,)
    finally:
        held.close()
