"""Replay: --check re-executes every agent bit for bit; a tampered log is caught; inspect."""

import json
import subprocess
import sys
import threading

import pytest
import zenoh
from msgspec.structs import replace

from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import Status, decode_as, encode
from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config
from common import run
from commflock.orchestrator.logs.inspect_log import inspect_log
from commflock.orchestrator.logs.replay import check_log, replay_log

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def crossing_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("crossing")
    result = run("crossing", out, duration_s=5.0)
    return result, out / "log.mcap"


def test_lockstep_run_passes_check(crossing_run):
    result, log = crossing_run
    report = check_log(log)
    assert report.ok, report.mismatches
    assert report.steps == 10 * 51


def _rewritten(log_path, out_path, change):
    """A copy of the log in which ``change(key, status)`` may drop (None) or alter agent 3's statuses."""
    log = read_log(log_path)
    with LogWriter(out_path, metadata=log.metadata) as out:
        for rec in log.records:
            payload = rec.payload
            if rec.key.endswith("/agent/3/status"):
                status = change(decode_as(payload, Status))
                if status is None:
                    continue
                payload = encode(status)
            out.write(rec.key, payload, log_time_ns=rec.log_time_ns, publish_time_ns=rec.publish_time_ns)
    return out_path


def test_a_status_lost_in_transport_is_counted_not_a_mismatch(crossing_run, tmp_path):
    _, log_path = crossing_run
    lossy = _rewritten(log_path, tmp_path / "log.mcap", lambda st: None if st.k in (20, 33, 34) else st)
    report = check_log(lossy)
    assert report.ok, report.mismatches
    assert report.lost == 3
    assert report.steps == 10 * 51  # the lost steps were placed and re-executed too
    # the world integrated the lost command: it is re-executed up to that tick, and says why not further
    assert report.world_ticks == 21
    assert report.skipped == ["world incarnation 1: ticks 20..: the status of agent 3 at tick 20 (seq 20) "
                              "the world integrated is not in the log"]
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "replay", str(lossy), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "3 status(es) lost in transport" in proc.stdout
    assert "not re-executed: world incarnation 1: ticks 20..:" in proc.stdout


def test_a_tampered_status_after_a_lost_one_is_caught(crossing_run, tmp_path):
    _, log_path = crossing_run

    def change(st):
        if st.k == 20:
            return None
        return replace(st, u=(st.u[0] + 1e-12, st.u[1])) if st.k == 21 else st

    report = check_log(_rewritten(log_path, tmp_path / "log.mcap", change))
    assert [(m.role, m.agent, m.k, m.what) for m in report.mismatches] == [("agent", 3, 21, "lost")]


def test_tampered_command_is_caught(crossing_run, tmp_path):
    _, log_path = crossing_run
    log = read_log(log_path)
    tampered = tmp_path / "log.mcap"
    done = False
    with LogWriter(tampered, metadata=log.metadata) as out:
        for rec in log.records:
            payload = rec.payload
            if not done and rec.key.endswith("/agent/3/status"):
                status = decode_as(payload, Status)
                if status.k == 20:
                    payload = encode(replace(status, u=(status.u[0] + 1e-12, status.u[1])))
                    done = True
            out.write(rec.key, payload, log_time_ns=rec.log_time_ns, publish_time_ns=rec.publish_time_ns)
    report = check_log(tampered)
    assert not report.ok
    # the agent's step does not give that command; the world, given it, moves agent 3's body otherwise
    assert [(m.role, m.agent, m.k, m.what) for m in report.mismatches] == [
        ("agent", 3, 20, "cmd"), ("world", 0, 21, "world/state poses[3][0]")]
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "replay", str(tampered), "--check"],
                          capture_output=True, text=True)
    assert proc.returncode == 1 and "agent 3: first mismatch at tick 20" in proc.stdout


def test_inspect(crossing_run):
    result, log = crossing_run
    info = inspect_log(log)
    assert info["ticks"] == 51 and info["agents"] == 10 and not info["truncated"]
    assert info["keys"][f"commflock/{result.run}/world/state"]["count"] == 51
    proc = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "inspect", str(log), "--json"],
                          capture_output=True, text=True)
    assert json.loads(proc.stdout)["messages"] == info["messages"]


def test_replay_republishes_in_order(crossing_run):
    result, log = crossing_run
    endpoint = free_loopback_endpoint()
    got = []
    with zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,)))) as router:
        with zenoh.open(zenoh_config(BusConfig(mode="client", connect=(endpoint,)))) as viewer:
            arrived = threading.Event()

            def on_state(sample):
                got.append(sample.payload.to_bytes())
                if len(got) == 51:
                    arrived.set()

            sub = viewer.declare_subscriber(f"commflock/{result.run}/world/state", on_state)
            # The viewer's token follows its subscription: once the router sees it, the
            # subscription has arrived too, and replay may start.
            token = viewer.liveliness().declare_token("viewer/ready")
            seen = threading.Event()
            watch = router.liveliness().declare_subscriber("viewer/ready", lambda s: seen.set(), history=True)
            assert seen.wait(10)
            sent = replay_log(log, rate=20.0, pattern="commflock/*/world/state", session=router)
            assert sent == 51
            assert arrived.wait(10)
            sub.undeclare()
            watch.undeclare()
            token.undeclare()
    recorded = [r.payload for r in read_log(log).iter_messages("commflock/*/world/state")]
    assert got == recorded
