"""Agent processes are kept on one CPU each, round-robin; ``--no-pin`` leaves them free."""

import os
import subprocess
import sys
import time

import pytest

from commflock.bus.proc import run_cpus
from common import processes_of_run

pytestmark = pytest.mark.integration

SCENARIO = """
name = "pinned"
seed = 1
mode = "realtime"
duration_s = 4.0
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[[groups]]
count = 4
behavior = "hold"
radius_m = 0.1
v_max = 0.2
start = { kind = "line", origin = [-2.0, 0.0], spacing_m = 1.0 }
"""


def agents_affinity(tmp_path, *extra: str) -> tuple[dict[int, set[int]], set[int]]:
    """Start a run, read every agent's CPU affinity while it runs, stop it."""
    path = tmp_path / "pinned.toml"
    path.write_text(SCENARIO)
    run_name = f"pinned-{len(extra)}"
    proc = subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(path), "--quiet", "--run-name",
                             run_name, "--out", str(tmp_path / f"out{len(extra)}"), *extra],
                            env={**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")},
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        found: dict[int, set[int]] = {}
        deadline = time.monotonic() + 60
        while len(found) < 4 and time.monotonic() < deadline:
            for p in processes_of_run(run_name):
                words = " ".join(p.cmdline()).split()
                if words[:2] == ["commflock", "agent"]:
                    found[int(words[2])] = set(os.sched_getaffinity(p.pid))
            time.sleep(0.2)
        others = {frozenset(os.sched_getaffinity(p.pid)) for p in processes_of_run(run_name)
                  if " ".join(p.cmdline()).split()[:2] in (["commflock", "world"], ["commflock", "recorder"])}
    finally:
        assert proc.wait(120) == 0, proc.stderr.read().decode()
    assert processes_of_run(run_name) == []
    return found, set().union(*others) if others else set()


@pytest.mark.skipif(not hasattr(os, "sched_getaffinity") or len(run_cpus()) < 2, reason="needs two CPUs (Linux)")
def test_agents_are_pinned_round_robin_and_the_rest_are_free(tmp_path):
    cpus = run_cpus()
    found, others = agents_affinity(tmp_path)
    assert sorted(found) == [0, 1, 2, 3]
    assert [found[i] for i in range(4)] == [{cpus[i % len(cpus)]} for i in range(4)]
    assert others == set(cpus)  # the world and the recorder take whichever CPU is free

    free, _ = agents_affinity(tmp_path, "--no-pin")
    assert [free[i] for i in range(4)] == [set(cpus)] * 4
