"""Garbage on every key a process subscribes to is dropped and counted, never a crash."""

import contextlib
import json
import os
import subprocess
import sys
import threading

import msgpack
import numpy as np
import pytest

from commflock.bus import keys
from commflock.bus.messages import Clock, decode_as, encode
from commflock.bus.session import BLOCK, free_loopback_endpoint
from common import open_client, processes_of_run

pytestmark = pytest.mark.integration

SCENARIO = """
name = "fuzzed"
seed = 1
# Long enough that every garbage payload is in before the world's last tick even on a
# loaded machine (at 6 s a lock-step run once ended with 72 of 300 still in flight).
duration_s = 40.0
deadline_s = 2.0
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[radio]
environment = "lab"
base_stations = [{ position = [4.0, 4.0] }]
[[groups]]
count = 3
behavior = "station"
radius_m = 0.05
v_max = 0.2
params = { n_samples = 4, spacing_m = 0.05, allowed_deviation_m = 0.1 }
start = { kind = "line", origin = [-1.0, 0.0], spacing_m = 1.0 }
"""


def _garbage(rng):
    """Random bytes, wrong-schema msgpack, a valid message of the wrong type, times no log can hold."""
    yield bytes(rng.integers(0, 256, size=int(rng.integers(0, 64)), dtype=np.uint8))
    yield msgpack.packb({"_t": "sense", "_v": 1, "seq": "x"})
    yield msgpack.packb([1, 2, {"a": None}])
    yield encode(Clock(seq=0, k=-5, t=0.0, dt=0.1))
    yield msgpack.packb({"_t": "status", "_v": 99})
    yield msgpack.packb({"_t": "sense", "_v": 1, "seq": 3, "k": 2**63, "t": 1e300})  # times beyond the log's


def test_fuzzed_keys_are_counted_and_the_run_survives(tmp_path):
    path = tmp_path / "fuzzed.toml"
    path.write_text(SCENARIO)
    endpoint = free_loopback_endpoint()
    run_name = "fuzzed-run"
    env = {**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")}
    proc = subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(path), "--quiet", "--listen",
                             endpoint, "--run-name", run_name, "--out", str(tmp_path / "out")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    # Garbage from the run's own logins (a buggy process, not an outsider: the bus admits no
    # one else), each on keys its login may put on.
    state = tmp_path / "state"
    idents = ("world", "radio", "operator", *(f"agent-{i}" for i in range(3)))
    sessions = {ident: open_client(endpoint, run=run_name, state=state, identity=ident) for ident in idents}
    session = sessions["operator"]
    targets = {
        "agent": [("world", keys.sense(run_name, i)) for i in range(3)]
        + [("radio", keys.link(run_name, i)) for i in range(3)],
        # station agents are not steerable, so nobody subscribes: sent, harmless, not counted
        "nobody": [("operator", keys.operator_heading(run_name))],
        "world": [(f"agent-{i}", keys.status(run_name, i)) for i in range(3)],
        "radio": [("world", keys.world_state(run_name))],
    }
    sent = {role: 0 for role in targets}
    ticking = threading.Event()
    rng = np.random.default_rng(0)
    with contextlib.ExitStack() as stack:
        for opened in sessions.values():
            stack.enter_context(opened)
        sub = session.declare_subscriber(keys.clock(run_name), lambda s: decode_as(
            s.payload.to_bytes(), Clock).k >= 5 and ticking.set())
        assert ticking.wait(60), "the run never started"
        for _ in range(20):
            for role, key_list in targets.items():
                for ident, key in key_list:
                    for payload in _garbage(rng):
                        # BLOCK: zenoh's default for puts drops on a full queue, and on a
                        # loaded machine 15 of 300 once never left this client.
                        sessions[ident].put(key, payload, congestion_control=BLOCK)
                        sent[role] += 1
        for payload in _garbage(rng):  # the orchestrator drops each (its fault requests' loop)
            session.put(keys.operator_fault(run_name), payload, congestion_control=BLOCK)
        sub.undeclare()
    assert proc.wait(120) == 0, proc.stderr.read().decode()
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["agents"]["alive_at_end"] == 3
    assert summary["unplanned_deaths"] == [] and summary["deadline_misses"] == 0
    assert summary["faults"] == []  # no garbage fault request was taken for one
    assert summary["ticks"] == 400
    by = summary["messages"]["rejected_by_process"]
    # Each agent got its own share of sense and link garbage.
    assert sum(v for k, v in by.items() if k.startswith("agent/")) >= sent["agent"] - 3 * 5
    assert by["world/0"] >= sent["world"]
    assert by["radio/0"] >= sent["radio"]
    assert summary["messages"]["rejected"] > 0  # the recorder kept the garbage, counted as such
    assert processes_of_run(run_name) == []
