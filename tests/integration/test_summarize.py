"""``commflock summarize``: the outputs of a run rebuilt from its log alone (real runs)."""

import json
import signal
import subprocess
import sys

import psutil
import pytest

from common import open_client, processes_of_run, read_trajectories, run, small_scenario, start_cli_run, wait_tick

pytestmark = pytest.mark.integration

HOLD_LONG = (
    'name = "long"\nseed = 3\nduration_s = 300.0\n[world]\nbounds = [-6.0, -6.0, 6.0, 6.0]\n'
    '[goal]\nposition = [4.0, 4.0]\nradius_m = 0.5\n[[groups]]\ncount = 4\nbehavior = "hold"\n'
    'radius_m = 0.2\nstart = { kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 2 }\n')


def test_rebuilt_outputs_equal_the_runs_own(tmp_path):
    out = tmp_path / "run"
    run(small_scenario(ticks=40), out)
    rebuilt = tmp_path / "rebuilt"
    proc = subprocess.run([sys.executable, "-m", "commflock", "summarize", str(out / "log.mcap"), "--out",
                           str(rebuilt)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.count("\n") == 1 and "40 ticks" in proc.stdout
    assert (rebuilt / "trajectories.csv").read_bytes() == (out / "trajectories.csv").read_bytes()
    original = json.loads((out / "summary.json").read_text())
    summary = json.loads((rebuilt / "summary.json").read_text())
    for figure in ("ticks", "contacts", "min_separation_m", "deadline_misses", "messages", "alive_at_end"):
        if figure in original:
            assert summary[figure] == original[figure], figure
    assert summary["rebuilt_from_log"]["truncated"] is False and summary["launch_s"] is None


def test_summary_of_a_run_whose_orchestrator_was_killed(tmp_path):
    proc, endpoint = start_cli_run(tmp_path, HOLD_LONG, "killed-orch")
    try:
        with open_client(endpoint, run="killed-orch", state=tmp_path / "state") as session:
            wait_tick(session, "killed-orch", 150)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        children = processes_of_run("killed-orch")
        _, alive = psutil.wait_procs(children, timeout=30)
        assert not alive, "children outlived their orchestrator"
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=30)
    out = tmp_path / "out"
    assert not (out / "summary.json").exists()
    done = subprocess.run([sys.executable, "-m", "commflock", "summarize", str(out / "log.mcap")],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "log truncated" in done.stdout
    summary = json.loads((out / "summary.json").read_text())
    assert summary["rebuilt_from_log"]["truncated"] is True
    assert summary["ticks"] >= 1
    rows = read_trajectories(out / "trajectories.csv")
    assert rows and {r["agent"] for r in rows} == {"0", "1", "2", "3"}
    assert len(rows) % 4 == 0
