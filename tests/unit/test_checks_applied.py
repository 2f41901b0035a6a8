"""The footprint check judges the plan the world acted on when a tick was planned twice.

A restarted world publishes the tick it was integrating again, and every agent plans it
anew: the log then holds two statuses of one tick per agent. The world state of the next
tick names, per agent, the seq of the status whose command was integrated.
"""

from __future__ import annotations

import json
from dataclasses import replace

from commflock.bus.log import LogWriter
from commflock.bus.messages import Status, WorldState, encode
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.checks import footprint_report
from commflock.world import step as world_step

SCENARIO = parse_scenario({
    "name": "twice", "seed": 1, "duration_s": 1.0, "dt_s": 0.1,
    "world": {"bounds": [-20.0, -20.0, 20.0, 20.0]},
    "groups": [{"count": 1, "vehicle": "kinematic-car", "radius_m": 1.5,
                "params": {"length_m": 2.0, "width_m": 1.0, "wheelbase_m": 1.2},
                "start": {"kind": "explicit", "positions": [[0.0, 0.0]]}}],
}, source="test:twice")


def _box(x0: float, y0: float, x1: float, y1: float) -> tuple:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def _state(seq: int, k: int, x: float, applied: tuple[int, ...]) -> bytes:
    return encode(WorldState(seq=seq, k=k, t=0.1 * k, ids=(0,), poses=((x, 0.0, 0.0),), velocities=((0.0,) * 3,),
                             alive=(True,), contacts_agent_agent=0, contacts_agent_obstacle=0, min_gap_m=1.0,
                             deadline_misses=0, applied=applied))


def _status(seq: int, k: int, region: tuple) -> bytes:
    return encode(Status(seq=seq, k=k, t=0.1 * k, id=0, cmd_kind="car", u=(1.0, 0.0), yield_until=-1,
                         offered_bytes=0, behavior="test", mode="driving", waypoint=None, safe_region=region,
                         buffer_bytes=0, lag_m=0.0))


def _log(path, applied: tuple[int, ...]) -> None:
    """Tick 0 planned twice: first a region ahead (the car drives 3 m into it), then, as
    the restarted world republished tick 0, a region about where it stood."""
    ahead, behind = _box(-2.0, -2.0, 6.0, 2.0), _box(-2.0, -2.0, 2.0, 2.0)
    messages = [("world/state", _state(0, 0, 0.0, ())),
                ("agent/0/status", _status(0, 0, ahead)),
                ("world/state", _state(0, 0, 0.0, ())),          # the restarted world
                ("agent/0/status", _status(1, 0, behind)),
                ("world/state", _state(1, 1, 3.0, applied))]
    with LogWriter(path, metadata={"scenario_json": json.dumps(SCENARIO.to_dict())}) as log:
        for i, (key, payload) in enumerate(messages):
            log.write(f"commflock/twice/{key}", payload, log_time_ns=i, publish_time_ns=i)


def test_the_region_of_the_status_the_world_applied_is_judged(tmp_path):
    _log(tmp_path / "log.mcap", applied=(0,))        # the first plan's command was integrated
    report = footprint_report(tmp_path / "log.mcap")
    assert report.checks == 2 and report.violations == 0


def test_the_other_plan_would_have_been_a_violation(tmp_path):
    _log(tmp_path / "log.mcap", applied=(1,))        # the second plan's: the car left its region
    report = footprint_report(tmp_path / "log.mcap")
    assert report.violations == 1 and report.first[0].k == 1 and report.worst_m < -1.0


def test_without_the_field_the_last_status_is_judged(tmp_path):
    _log(tmp_path / "log.mcap", applied=())          # logs from before the field
    assert footprint_report(tmp_path / "log.mcap").violations == 1


def test_the_world_names_the_status_it_integrated():
    state, _ = world_step.publish(world_step.initial_state(SCENARIO), alive=[True])
    state = world_step.integrate(replace(state, k=4), [Status(
        seq=7, k=4, t=0.4, id=0, cmd_kind="car", u=(0.5, 0.0), yield_until=-1, offered_bytes=0, behavior="test",
        mode="", waypoint=None, safe_region=(), buffer_bytes=0, lag_m=0.0)])
    assert state.applied == (7,)
    state, out = world_step.publish(state, alive=[True])
    assert out.state.applied == (7,)
    state = world_step.integrate(state, [None])      # no status of tick 5: braked
    assert state.applied == (-1,) and state.deadline_misses == 1
