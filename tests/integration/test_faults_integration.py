"""Fault injection over real processes: kills, freeze/thaw, world restart, agent restart."""

import json

import numpy as np
import pytest

from commflock.bus.log import read_log
from commflock.bus.messages import Event, Resume, WorldState, decode_as
from commflock.bus.scenario import parse_scenario
from common import processes_of_run, run

pytestmark = pytest.mark.integration

FAULTS = [
    {"action": "kill", "target": "agent/1", "at_tick": 5},
    {"action": "freeze", "target": "agent/2", "at_tick": 10},
    {"action": "kill", "target": "world", "at_tick": 20},
    {"action": "thaw", "target": "agent/2", "at_tick": 25},
    {"action": "restart", "target": "agent/1", "at_tick": 35},
]


def _scenario():
    return parse_scenario({
        "name": "faulty", "seed": 2, "duration_s": 6.0, "dt_s": 0.1, "deadline_s": 1.0,
        "world": {"bounds": [-6.0, -6.0, 6.0, 6.0]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "groups": [{"count": 6, "behavior": "goto", "v_max": 0.3, "radius_m": 0.2,
                    "start": {"kind": "grid", "origin": [-3.0, -3.0], "spacing_m": 1.0, "columns": 3}}],
        "faults": FAULTS,
    }, source="test:faulty")


def test_fault_plan(tmp_path):
    result = run(_scenario(), tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["ticks"] == 60, "the run went on after the world was killed"
    faults = {(f["target"], f["action"]): f for f in summary["faults"]}
    assert [f["tick"] for f in summary["faults"]] == [5, 10, 20, 25, 35]
    assert faults[("agent/1", "kill")]["detected_after_s"] < 1.0
    assert faults[("world/0", "kill")]["detected_after_s"] < 1.0
    assert faults[("world/0", "kill")]["back_after_s"] is not None
    # A frozen agent is found by its missed deadline (deadline_s = 1 s here, well within its
    # session's lease), then comes back on thaw.
    assert faults[("agent/2", "freeze")]["detected_by"] == "deadline"
    assert faults[("agent/2", "freeze")]["detected_after_s"] < 1.5
    assert faults[("agent/2", "freeze")]["back_after_s"] is not None
    assert faults[("agent/1", "restart")]["back_after_s"] is not None
    assert summary["deadline_misses"] >= 1  # the frozen agent was braked
    assert summary["agents"]["alive_at_end"] == 6

    log = read_log(tmp_path / "log.mcap")
    states = {}
    for rec in log.iter_messages("commflock/*/world/state"):
        st = decode_as(rec.payload, WorldState)
        states[st.k] = np.array(st.poses)[:, :2]
    # The killed agent's body stays where it stopped until it is restarted at tick 35...
    still = np.array([states[k][1] for k in range(7, 35)])
    assert np.ptp(still, axis=0).max() < 1e-6
    # ... and moves again (towards the goal) after it rejoined.
    assert np.linalg.norm(states[60][1] - states[35][1]) > 0.3
    # The frozen agent did not move while frozen, and moved after the thaw.
    frozen = np.array([states[k][2] for k in range(12, 25)])
    assert np.ptp(frozen, axis=0).max() < 1e-3
    assert np.linalg.norm(states[60][2] - states[26][2]) > 0.3
    kinds = [decode_as(r.payload, Event).kind for r in log.iter_messages("commflock/*/events")]
    assert kinds.count("restart") == 2  # the world, then agent 1
    # One Resume per barrier, numbered on its own key; the kill of tick 5 named the dead agent.
    resumes = [decode_as(r.payload, Resume) for r in log.iter_messages("commflock/*/control/resume")]
    assert [m.k for m in resumes] == [5, 10, 20, 25, 35] and resumes[0].dead == (1,)
    for key in ("control/resume", "control/stop", "control/stop-recorder"):
        seqs = [r.sequence for r in log.iter_messages(f"commflock/*/{key}")]
        assert seqs == list(range(len(seqs))) and seqs, key
    events = [decode_as(r.payload, Event) for r in log.iter_messages("commflock/*/events")]
    # the recorder writes its own counts into the log, past the bus: not the orchestrator's numbering
    published = [e.seq for e in events if e.kind != "recorder_stats"]
    assert published == list(range(len(published)))
    assert processes_of_run(result.run) == []
