"""Local links in real runs: the same trajectories as on zenoh alone, and a hello that
proves nothing is refused and counted while the run goes on undisturbed."""

import glob
import os
import socket
import tempfile
import threading
import time

import pytest

from commflock.bus.local_links import ACCEPTED, hello, link_key
from commflock.orchestrator.runtime.run import RunOptions, run_scenario
from common import small_scenario

pytestmark = pytest.mark.integration


def _run(tmp, duration, **options):
    scenario = small_scenario("links", agents=4, ticks=round(duration / 0.1), behavior="goto")
    return run_scenario(scenario, RunOptions(out_dir=tmp, quiet=True, **options))


def test_links_change_no_trajectory(tmp_path):
    linked = _run(tmp_path / "linked", 3.0)
    plain = _run(tmp_path / "zenoh", 3.0, local_links=False)
    assert linked.summary["ended"]["reason"] == plain.summary["ended"]["reason"] == "completed"
    assert (tmp_path / "linked" / "trajectories.csv").read_bytes() == (tmp_path / "zenoh" / "trajectories.csv").read_bytes()
    assert linked.summary["local_links"] is True and plain.summary["local_links"] is False


def _linked_as(path, agent_id, key):
    """What the world answers a hello (b"" when it closes the link without a word)."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    sock.settimeout(5.0)
    try:
        sock.connect(path)
        sock.send(hello(agent_id, key))
        return sock.recv(64)
    except (ConnectionResetError, BrokenPipeError):
        return b""
    finally:
        sock.close()


def test_a_hello_that_proves_nothing_is_refused_and_counted(tmp_path):
    before = set(glob.glob(os.path.join(tempfile.gettempdir(), "commflock-links-*", "world.sock")))
    seen: dict = {}

    def attack() -> None:  # beside the run, as another process of its user would
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            found = set(glob.glob(os.path.join(tempfile.gettempdir(), "commflock-links-*", "world.sock"))) - before
            if found:
                path = seen["path"] = found.pop()
                seen["mode"] = os.stat(os.path.dirname(path)).st_mode
                seen["answers"] = [_linked_as(path, 1, link_key(b"\0" * 32, 1)),  # a key of no run
                                   _linked_as(path, 1, os.urandom(32)),
                                   _linked_as(path, 9, link_key(b"\0" * 32, 9))]  # no such agent
                return
            time.sleep(0.02)

    attacker = threading.Thread(target=attack)
    attacker.start()
    result = _run(tmp_path / "run", 6.0)  # the run on this (main) thread: it sets signal handlers
    attacker.join(60)
    assert seen.get("answers") == [b"", b"", b""], seen
    assert seen["mode"] & 0o077 == 0  # only the run's user enters the folder
    summary = result.summary
    assert summary["ended"]["reason"] == "completed"
    assert summary["messages"]["rejected_by_process"]["world/0"] == 3
    assert summary["deadline_misses"] == 0
    _run(tmp_path / "plain", 6.0)
    assert (tmp_path / "run" / "trajectories.csv").read_bytes() == (tmp_path / "plain" / "trajectories.csv").read_bytes()
    assert not os.path.exists(seen["path"])  # the folder and its socket go with the run
