"""A linked agent waiting for its world sleeps: it does not wake until the world's token
comes or the run stops, and a stop message or SIGTERM ends the wait.

A zenoh ``recv`` that nothing feeds wakes ten times a second; a thousand agents waiting
through their launch paid half of two cores for it (bench/README.md, "thousand.py").
"""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.integration

# One agent's IO on a real zenoh session (a peer on loopback, no scouting), linked to a
# world socket that never appears; it reports its main thread's id, then waits for a sense.
AGENT = """
import os, sys, zenoh
from commflock.agents.process import AgentIO
from commflock.bus import keys
from commflock.bus.local_links import LocalLinkSpec
from commflock.bus.messages import Stop, encode
from commflock.bus.proc import become_process

become_process("agent", 0, "wait")
conf = zenoh.Config()
conf.insert_json5("scouting/multicast/enabled", "false")
conf.insert_json5("listen/endpoints", '["tcp/127.0.0.1:0"]')
with zenoh.open(conf) as session:
    io = AgentIO("wait", 0, session, radio=False, heading=False)
    io.attach_link(LocalLinkSpec(path=sys.argv[1], secret=bytes(32)))
    if sys.argv[2] == "stop":  # the stop message comes while the agent waits
        import threading
        threading.Timer(1.5, lambda: session.put(keys.control_stop("wait"), encode(Stop(seq=1)))).start()
    print(os.getpid(), flush=True)
    try:
        sense = io.next_sense()
    finally:
        io.close()
    print("returned", sense, flush=True)
"""


def _wakes(pid: int) -> int:
    """Voluntary context switches of the process's main thread so far."""
    status = Path(f"/proc/{pid}/task/{pid}/status").read_text()
    return int(next(line for line in status.splitlines() if line.startswith("voluntary_ctxt_switches")).split()[1])


def _start(tmp_path: Path, mode: str) -> tuple[subprocess.Popen, int]:
    script = tmp_path / "agent.py"
    script.write_text(AGENT)
    proc = subprocess.Popen([sys.executable, str(script), str(tmp_path / "no-world.sock"), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    assert line.strip().isdigit(), proc.stderr.read()[-800:]
    return proc, int(line)


def test_a_waiting_agent_sleeps_and_sigterm_ends_its_wait(tmp_path):
    proc, pid = _start(tmp_path, "term")
    try:
        time.sleep(0.3)  # into its wait
        before = _wakes(pid)
        time.sleep(1.0)
        assert _wakes(pid) - before <= 2  # a zenoh recv would wake about 10 times
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(30) == 128 + signal.SIGTERM
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_a_stop_message_ends_the_wait_of_an_agent_whose_world_never_came(tmp_path):
    proc, _ = _start(tmp_path, "stop")
    try:
        out, err = proc.communicate(timeout=30)
        assert proc.returncode == 0, err[-800:]
        assert "returned None" in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
