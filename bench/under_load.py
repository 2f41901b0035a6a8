"""The fault scenarios under load: do planned faults land, and no live robot die, while
busy loops hold every core?

Starts HOGS busy-loop processes (one per core by default, at the swarm's own priority,
stopped at the end), then runs the fault tests' scenarios RUNS times each: ``fault-plan``
(tests/integration/test_faults_integration.py: a kill, a freeze and its thaw, a killed
world, a restart; six agents) and the built-in ``faults`` (seven of 20 flocking agents
killed, one restarted, the radio killed). A run passes when it did every tick, every
planned kill and freeze was detected (a ``death`` event naming its fault), no death was
unplanned, and the agents alive at the end are those expected. Prints one line per run
and the count that passed.

    python bench/under_load.py --runs 10
    COMMFLOCK_LEASE_MS=800 python bench/under_load.py --runs 3 --scenario fault-plan --hogs 0 --deadline 2

``--deadline`` sets the fault plan's ``deadline_s`` [s] (1 s as the test has it): a frozen
agent is found after about ``max(deadline_s, freeze_after_s)``, or by its lease if sooner.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import NamedTuple

from commflock.bus.scenario import Scenario, parse_scenario
from commflock.orchestrator.runtime.run import RunOptions, run_scenario
from commflock.orchestrator.scenarios import resolve_scenario

#: the fault plan of tests/integration/test_faults_integration.py::test_fault_plan
FAULT_PLAN = (
    {"action": "kill", "target": "agent/1", "at_tick": 5},
    {"action": "freeze", "target": "agent/2", "at_tick": 10},
    {"action": "kill", "target": "world", "at_tick": 20},
    {"action": "thaw", "target": "agent/2", "at_tick": 25},
    {"action": "restart", "target": "agent/1", "at_tick": 35},
)


def fault_plan_scenario() -> Scenario:
    """Six ``goto`` agents under :data:`FAULT_PLAN` (the scenario of ``test_fault_plan``)."""
    return parse_scenario({
        "name": "faulty", "seed": 2, "duration_s": 6.0, "dt_s": 0.1, "deadline_s": 1.0,
        "world": {"bounds": [-6.0, -6.0, 6.0, 6.0]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "groups": [{"count": 6, "behavior": "goto", "v_max": 0.3, "radius_m": 0.2,
                    "start": {"kind": "grid", "origin": [-3.0, -3.0], "spacing_m": 1.0, "columns": 3}}],
        "faults": [dict(f) for f in FAULT_PLAN],
    }, source="bench:fault-plan")


class Case(NamedTuple):
    """A scenario and the agents alive at its end when every fault went as planned."""

    name: str
    scenario: Scenario
    alive_at_end: int


def cases(which: str, deadline_s: float | None = None) -> list[Case]:
    out = []
    if which in ("fault-plan", "both"):
        plan = fault_plan_scenario()
        out.append(Case("fault-plan", plan if deadline_s is None else replace(plan, deadline_s=deadline_s), 6))
    if which in ("faults", "both"):
        out.append(Case("faults", resolve_scenario("faults"), 14))
    return out


def verdict(case: Case, out: Path) -> tuple[bool, str]:
    """Whether the run in ``out`` went as planned, and a one-line account of it."""
    summary = json.loads((out / "summary.json").read_text())
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    planned = sorted((f["target"], f["action"]) for f in summary["faults"] if f["action"] in ("kill", "freeze"))
    detected = sorted((e["target"], e["detail"]["fault"]) for e in events
                      if e["kind"] == "death" and "fault" in e["detail"] and e["detail"]["fault"] in ("kill", "freeze"))
    false_deaths = [d["target"] for d in summary["unplanned_deaths"]]
    alive = summary["agents"]["alive_at_end"]
    freeze = [f["detected_after_s"] for f in summary["faults"] if f["action"] == "freeze"]
    by = sorted({str(e["detail"].get("detected_by")) for e in events if e["kind"] == "death"})
    ok = (summary["ticks"] == case.scenario.ticks and detected == planned and not false_deaths
          and alive == case.alive_at_end)
    line = (f"ticks {summary['ticks']}/{case.scenario.ticks}  detected {len(detected)}/{len(planned)}  "
            f"false deaths {false_deaths or 0}  alive {alive}/{case.alive_at_end}  "
            f"misses {summary.get('deadline_misses')}  detected_by {','.join(by)}"
            + (f"  freeze detected after {freeze[0]:.2f} s" if freeze and freeze[0] is not None else ""))
    return ok, line


def start_hogs(count: int) -> list[subprocess.Popen]:
    """``count`` busy loops, each in its own process group."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
            for _ in range(count)]


def stop_hogs(hogs: list[subprocess.Popen]) -> None:
    for hog in hogs:
        os.killpg(hog.pid, signal.SIGKILL)
    for hog in hogs:
        hog.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--hogs", type=int, default=os.cpu_count() or 2, help="busy loops (default: one per core)")
    parser.add_argument("--scenario", choices=("fault-plan", "faults", "both"), default="both")
    parser.add_argument("--deadline", type=float, default=None, help="the fault plan's deadline_s [s]")
    args = parser.parse_args()
    chosen = cases(args.scenario, args.deadline)
    lease = os.environ.get("COMMFLOCK_LEASE_MS", "default")
    print(f"{args.hogs} busy loops, {args.runs} runs of {', '.join(c.name for c in chosen)}, lease {lease}",
          flush=True)
    passed = {c.name: 0 for c in chosen}
    hogs = start_hogs(args.hogs)
    try:
        for i in range(args.runs):
            for case in chosen:
                with tempfile.TemporaryDirectory() as tmp:
                    started = time.monotonic()
                    run_scenario(case.scenario, RunOptions(out_dir=Path(tmp), quiet=True))
                    ok, line = verdict(case, Path(tmp))
                passed[case.name] += ok
                print(f"{case.name:10s} run {i + 1:2d}: {'pass' if ok else 'FAIL'}  {line}  "
                      f"({time.monotonic() - started:.0f} s)", flush=True)
    finally:
        stop_hogs(hogs)
    for case in chosen:
        print(f"{case.name}: {passed[case.name]}/{args.runs} passed")


if __name__ == "__main__":
    main()
