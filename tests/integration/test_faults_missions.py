"""Missions under faults: a third of the flock SIGKILLed at random ticks."""

import json
import os
import signal
import time

import numpy as np
import pytest

from commflock.bus.scenario import parse_scenario
from common import open_client, processes_of_run, run, start_cli_run, wait_tick
from commflock.orchestrator.runtime.faults import random_kill_plan
from commflock.orchestrator.logs.flock_metrics import load_trajectories
from commflock.orchestrator.scenarios import resolve_scenario

pytestmark = pytest.mark.integration


def _open_field(seed: int):
    kills = random_kill_plan(18, 1 / 3, 5, 60, seed=seed)
    return parse_scenario({
        "name": "open-faults", "seed": seed, "duration_s": 100.0, "dt_s": 0.5,
        "world": {"bounds": [0.0, 0.0, 24.0, 24.0]},
        "goal": {"position": [16.0, 16.0], "radius_m": 3.5},
        "groups": [{"count": 18, "behavior": "flocking", "radius_m": 0.1, "v_max": 2.0, "r_max_m": 3.0,
                    "params": {"d": 1.0, "k_phi": 1.0, "xi": 0.25, "yielding": True},
                    "start": {"kind": "grid", "origin": [3.0, 3.0], "spacing_m": 1.0, "columns": 6}}],
        "faults": kills,
    }, source="test:open-faults")


@pytest.mark.parametrize("seed", [3])
def test_a_third_killed_survivors_reach_the_goal(tmp_path, seed):
    scenario = _open_field(seed)
    result = run(scenario, tmp_path)
    s = result.summary
    killed = {f["target"] for f in s["faults"] if f["action"] == "kill"}
    assert len(killed) == 6
    assert s["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    # Every death is detected, fast (loopback, SIGKILL closes the socket at once).
    delays = [f["detected_after_s"] for f in s["faults"]]
    assert all(d is not None for d in delays) and max(delays) < 1.0
    tr = load_trajectories(tmp_path / "log.mcap")
    survivors = [i for i in range(18) if f"agent/{i}" not in killed]
    final = tr.positions[-1][survivors]
    assert np.all(np.hypot(*(final - scenario.goal.position).T) <= scenario.goal.radius_m)
    # The dead stay where they died.
    for name in killed:
        i = int(name.split("/")[1])
        tick = next(f["tick"] for f in s["faults"] if f["target"] == name)
        assert np.ptp(tr.positions[int(tick) + 1:, i], axis=0).max() < 1e-6
    assert processes_of_run(result.run) == []


def test_faults_scenario(tmp_path):
    # the last fault is at tick 250 and the survivors are all in the goal region from tick 496 on
    scenario = resolve_scenario("faults").with_overrides(duration_s=55.0)
    result = run(scenario, tmp_path)
    s = result.summary
    assert s["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    by_target = {(f["target"], f["action"]): f for f in s["faults"]}
    assert all(f["detected_after_s"] is not None and f["detected_after_s"] < 1.0
               for f in s["faults"] if f["action"] == "kill")
    assert by_target[("radio/0", "kill")]["back_after_s"] is not None
    assert by_target[("agent/13", "restart")]["back_after_s"] is not None
    assert s["agents"]["alive_at_end"] == 14
    assert s["unplanned_deaths"] == []
    assert s["ticks"] == scenario.ticks
    # Every survivor reaches the goal: the dead are obstacles to them, not flockmates.
    dead = {f["target"] for f in s["faults"] if f["action"] == "kill"} - {"agent/13", "radio/0"}
    survivors = [i for i in range(20) if f"agent/{i}" not in dead]
    assert len(survivors) == 14
    final = load_trajectories(tmp_path / "log.mcap").positions[-1][survivors]
    assert np.all(np.hypot(*(final - scenario.goal.position).T) <= scenario.goal.radius_m)


OPEN_FIELD_TOML = """
name = "outside-kills"
seed = 5
duration_s = 100.0
dt_s = 0.5
[world]
bounds = [0.0, 0.0, 24.0, 24.0]
[goal]
position = [16.0, 16.0]
radius_m = 3.5
[[groups]]
count = 12
behavior = "flocking"
radius_m = 0.1
v_max = 2.0
r_max_m = 3.0
params = { d = 1.0, k_phi = 1.0, xi = 0.25, yielding = true }
start = { kind = "grid", origin = [3.0, 3.0], spacing_m = 1.0, columns = 4 }
"""


def test_outside_kill_minus_nine_mid_mission(tmp_path):
    """A third of a flock killed by pid from outside while `commflock run` goes on."""
    run_name = "outside-kills"
    proc, endpoint = start_cli_run(tmp_path, OPEN_FIELD_TOML, run_name)
    victims = {10: 5, 20: 6, 30: 9, 40: 2}  # tick -> agent, as a person would pick them from `ps`
    killed_ns: dict[str, int] = {}
    with open_client(endpoint, run=run_name, state=tmp_path / "state") as session:
        for tick, agent in victims.items():
            wait_tick(session, run_name, tick)
            pid = next(p.pid for p in processes_of_run(run_name)
                       if f"commflock agent {agent} " in " ".join(p.cmdline()))
            killed_ns[f"agent/{agent}"] = time.time_ns()
            os.kill(pid, signal.SIGKILL)
    assert proc.wait(300) == 0, proc.stderr.read().decode()
    out = tmp_path / "out"
    s = json.loads((out / "summary.json").read_text())
    assert sorted(d["target"] for d in s["unplanned_deaths"]) == sorted(f"agent/{a}" for a in victims.values())
    # The orchestrator cannot know when an outside kill happened; the test does.
    deaths = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    detected_ns = {e["target"]: e["wall_ns"] for e in deaths if e.get("kind") == "death"}
    assert all(0 < detected_ns[t] - killed_ns[t] < 1e9 for t in killed_ns)
    assert s["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    final = load_trajectories(out / "log.mcap").positions[-1]
    survivors = [i for i in range(12) if i not in victims.values()]
    assert np.all(np.hypot(*(final[survivors] - [16.0, 16.0]).T) <= 3.5)
    assert processes_of_run(run_name) == []
