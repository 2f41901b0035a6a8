"""Fault plans: which process gets which signal at which tick.

A scenario's ``[[faults]]`` entries are resolved once, before the run, into concrete
:class:`PlannedFault` items: ``at_s`` becomes the first tick at or after that simulated
time, and ``target = "agents"`` with a ``fraction`` becomes that many agent ids drawn
with the fault's seed (or the scenario's), so the same scenario kills the same agents.
A random tick within a window is not a field: write one entry per kill, or use
:func:`random_kill_plan` to generate them.
"""

from __future__ import annotations

import math
import signal
from dataclasses import dataclass

import numpy as np

from commflock.bus.scenario import FaultSpec, Scenario

__all__ = ["PlannedFault", "resolve_faults", "SIGNALS", "random_kill_plan"]

SIGNALS = {
    "kill": signal.SIGKILL,
    "term": signal.SIGTERM,
    "freeze": signal.SIGSTOP,
    "thaw": signal.SIGCONT,
}


@dataclass(frozen=True)
class PlannedFault:
    """One action on one process (``agent/3``, ``radio/0``, ``world/0``, ``recorder/0``) at a tick."""

    tick: int
    action: str
    target: str


def _child_name(target: str) -> str:
    return target if "/" in target else f"{target}/0"


def resolve_faults(scenario: Scenario) -> list[PlannedFault]:
    """The scenario's fault plan as concrete actions, sorted by tick."""
    out: list[PlannedFault] = []
    for index, fault in enumerate(scenario.faults):
        tick = _tick(fault, scenario.dt_s)
        if fault.target == "agents":
            rng = np.random.default_rng([fault.seed if fault.seed is not None else scenario.seed, index, 0xFA])
            n = scenario.agent_count
            count = int(round((fault.fraction or 0.0) * n))
            ids = sorted(rng.choice(n, size=count, replace=False).tolist()) if count else []
            out.extend(PlannedFault(tick, fault.action, f"agent/{i}") for i in ids)
        else:
            out.append(PlannedFault(tick, fault.action, _child_name(fault.target)))
    return sorted(out, key=lambda f: (f.tick, f.target))


def _tick(fault: FaultSpec, dt: float) -> int:
    if fault.at_tick is not None:
        return fault.at_tick
    return int(math.ceil((fault.at_s or 0.0) / dt - 1e-9))


def random_kill_plan(n_agents: int, fraction: float, first_tick: int, last_tick: int, seed: int) -> list[dict]:
    """``[[faults]]`` tables killing ``fraction`` of the agents at random ticks in a window."""
    rng = np.random.default_rng(seed)
    count = int(round(fraction * n_agents))
    ids = rng.choice(n_agents, size=count, replace=False)
    ticks = rng.integers(first_tick, last_tick + 1, size=count)
    return [{"action": "kill", "target": f"agent/{int(i)}", "at_tick": int(k)} for i, k in zip(ids, ticks)]
