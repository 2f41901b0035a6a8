"""Formation control over real processes: Theorem 4.4.1 and the Fig. 4.13 perturbation."""

import numpy as np
import pytest

from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.experiments.reproductions.formation_runs import run_formation

pytestmark = pytest.mark.integration


def test_fig4_13_perturbation_is_attenuated_without_contacts(tmp_path):
    m = run_formation("fig4.13", tmp_path)
    assert (m["contacts_agent_agent"], m["contacts_agent_obstacle"]) == (0, 0)
    assert m["final_lattice_defects"] == 0
    p = m["positions"]
    # The displaced middle agent returns to the centre of its six neighbours.
    centre = p[-1][1:7].mean(axis=0)
    assert np.linalg.norm(p[-1][0] - centre) < 0.05
    assert np.linalg.norm(p[0][0] - p[0][1:7].mean(axis=0)) > 0.45
    assert check_log(tmp_path / "log.mcap").ok


def test_fig4_14_steers_around_obstacles_without_contacts(tmp_path):
    m = run_formation("fig4.14", tmp_path, duration_s=60.0)
    assert (m["contacts_agent_agent"], m["contacts_agent_obstacle"]) == (0, 0)
    assert m["min_center_distance_m"] > 0.2
    assert m["travel_m"] > 15.0


def test_operator_steers_a_live_formation(tmp_path):
    """`commflock steer` from another terminal turns the formation; the replay still matches."""
    import subprocess
    import sys
    import threading


    from commflock.bus import keys
    from commflock.bus.log import read_log
    from commflock.bus.messages import Clock, Status, decode_as
    from commflock.bus.session import free_loopback_endpoint

    endpoint = free_loopback_endpoint()
    run_name = "steer-test"
    env_dir = tmp_path / "state"
    import os

    env = {**os.environ, "COMMFLOCK_STATE_DIR": str(env_dir)}
    proc = subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "run", "fig4.14", "--duration", "40",
                             "--quiet", "--listen", endpoint, "--run-name", run_name, "--out", str(tmp_path / "out")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    ticking = threading.Event()
    from common import open_client

    session = open_client(endpoint, run=run_name, state=env_dir)
    with session:
        sub = session.declare_subscriber(keys.clock(run_name), lambda s: decode_as(
            s.payload.to_bytes(), Clock).k >= 10 and ticking.set())
        assert ticking.wait(60)
        steer = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "steer", run_name, "180", "--degrees"],
                               env=env, capture_output=True, text=True)
        assert steer.returncode == 0, steer.stderr
        sub.undeclare()
    assert proc.wait(120) == 0, proc.stderr.read().decode()
    log = read_log(tmp_path / "out" / "log.mcap")
    alphas = [decode_as(r.payload, Status).extra.get("heading_in") for r in log.iter_messages(
        f"commflock/{run_name}/agent/0/status")]
    assert alphas[0] is None and alphas[-1] == pytest.approx(np.pi)
    assert check_log(tmp_path / "out" / "log.mcap").ok
