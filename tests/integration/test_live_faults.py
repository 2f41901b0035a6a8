"""``commflock kill|freeze|thaw`` on a live run: the operator's FaultRequest reaches the orchestrator."""

import json
import os
import signal
import subprocess
import sys
import threading

import pytest

from commflock.bus import keys
from commflock.bus.messages import Event, decode_as
from common import open_client, processes_of_run, start_cli_run, wait_tick

pytestmark = pytest.mark.integration

HOLD = (
    'name = "live"\nseed = 3\nduration_s = 300.0\n[world]\nbounds = [-6.0, -6.0, 6.0, 6.0]\n'
    '[goal]\nposition = [4.0, 4.0]\nradius_m = 0.5\n[[groups]]\ncount = 3\nbehavior = "hold"\n'
    'radius_m = 0.2\nstart = { kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 3 }\n')


def _cli(tmp_path, *args):
    return subprocess.run([sys.executable, "-m", "commflock", *args], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")})


def test_live_faults_are_applied_and_recorded(tmp_path):
    proc, endpoint = start_cli_run(tmp_path, HOLD, "live-faults")
    try:
        with open_client(endpoint, run="live-faults", state=tmp_path / "state") as session:
            wait_tick(session, "live-faults", 10)
            wrong = _cli(tmp_path, "kill", "live-faults", "agent/01")
            assert wrong.returncode != 0 and wrong.stderr.count("\n") == 1, wrong.stderr
            assert "agent/01" in wrong.stderr and "Traceback" not in wrong.stderr
            killed = threading.Event()
            sub = session.declare_subscriber(keys.events("live-faults"), lambda s: _is_kill(s.payload.to_bytes())
                                             and killed.set())
            for action, target in (("freeze", "agent/1"), ("thaw", "agent/1"), ("kill", "agent/2")):
                done = _cli(tmp_path, action, "live-faults", target)
                assert done.returncode == 0, done.stderr
            assert killed.wait(60), "the kill was never applied"
            sub.undeclare()
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=180)
        assert proc.returncode == 130, err.decode()[-2000:]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=30)
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    applied = [(f["action"], f["target"]) for f in summary["faults"]]
    assert applied == [("freeze", "agent/1"), ("thaw", "agent/1"), ("kill", "agent/2")]
    assert summary["agents"]["alive_at_end"] == 2
    assert processes_of_run("live-faults") == []


def _is_kill(payload: bytes) -> bool:
    event = decode_as(payload, Event)
    return event.kind == "fault" and event.target == "agent/2" and event.detail.get("action") == "kill"
