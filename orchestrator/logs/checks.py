"""Checks on a recorded run that the tests and ``commflock inspect`` share.

:func:`footprint_violations`: every vehicle's footprint, at the pose the world recorded,
must lie inside the safe region the agent last published (the two-level architecture's
promise, §4.2.4). The region published at tick k is the one its low level drives in from
tick k on, so the footprint at ticks k and k+1 is checked against it. A tick planned twice
(a restarted world publishes it again, and the agent plans it anew) leaves two statuses of
one k; the world state of k+1 names the one whose command the world integrated
(``applied``), and that one's region is judged. Without it (logs from before the field, or
the run's last tick) the last status recorded is judged.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from shapely.geometry import Polygon

from commflock.bus.log import read_log
from commflock.bus.messages import Status
from commflock.bus.scenario import scenario_from_dict
from commflock.orchestrator.logs.summary import world_states

__all__ = ["FootprintViolation", "FootprintReport", "footprint_report", "footprint_violations"]


@dataclass(frozen=True)
class FootprintViolation:
    agent: int
    k: int
    margin_m: float  # signed distance of the footprint to the region's boundary (negative: outside)


@dataclass(frozen=True)
class FootprintReport:
    """What :func:`footprint_report` found.

    Attributes
    ----------
    checks : int
        Footprint-in-region checks made.
    violations : int
        How many of them found the footprint outside (all of them, not only ``first``).
    first : list of FootprintViolation
        The first ``max_report`` violations.
    worst_m : float
        The smallest footprint-to-boundary margin seen, metres (negative: outside);
        inf when nothing was checked.
    """

    checks: int
    violations: int
    first: list
    worst_m: float


def footprint_violations(log_path: Path, *, tol: float = 1e-3, max_report: int = 20) -> tuple[int, list]:
    """``(checks made, first violations)`` of :func:`footprint_report` (the count of all
    violations is its ``violations``; ``first`` stops at ``max_report``)."""
    report = footprint_report(log_path, tol=tol, max_report=max_report)
    return report.checks, report.first


def footprint_report(log_path: Path, *, tol: float = 1e-3, max_report: int = 20) -> FootprintReport:
    """Check every published safe region against the footprints the world recorded.

    Only agents that publish a safe region are checked (a region of fewer than three
    vertices, e.g. a ``hold`` agent, is skipped), and dead agents are not checked.
    ``tol`` is in metres.
    """
    from commflock.agents.behavior import AgentContext
    from commflock.agents.vehicles.twolevel import vehicle_model
    from commflock.agents.vehicles.models.footprint import footprint_margin
    from commflock.agents.vehicles.models.poses import PoseState

    log = read_log(log_path)
    scenario = scenario_from_dict(json.loads(log.metadata["scenario_json"]))
    models = [vehicle_model(AgentContext(i, scenario, scenario.agent_group(i))) for i in range(scenario.agent_count)]
    states = {st.k: st for st in world_states(log)}
    # agent -> k -> seq -> region, in log order (the last recorded last)
    regions: dict[int, dict[int, dict[int, tuple]]] = {}
    for st in log.decoded("commflock/*/agent/*/status", Status):
        if len(st.safe_region) >= 3:
            plans = regions.setdefault(st.id, {}).setdefault(st.k, {})
            plans.pop(st.seq, None)
            plans[st.seq] = st.safe_region
    checks, count, worst = 0, 0, float("inf")
    violations: list[FootprintViolation] = []
    for agent, by_k in regions.items():
        for k, plans in by_k.items():
            region = Polygon(_applied_plan(plans, states.get(k + 1), agent))
            for kk in (k, k + 1):
                state = states.get(kk)
                if state is None or not state.alive[agent]:
                    continue
                x, y, theta = state.poses[agent]
                margin = footprint_margin(models[agent].footprint(PoseState(x, y, theta)), region)
                checks += 1
                worst = min(worst, margin)
                if margin < -tol:
                    count += 1
                    if len(violations) < max_report:
                        violations.append(FootprintViolation(agent, kk, margin))
    return FootprintReport(checks, count, violations, worst)


def _applied_plan(plans: dict[int, tuple], after, agent: int) -> tuple:
    """The region of the status (by seq) the world integrated, as the next world state
    records it; the last recorded when it does not say."""
    applied = after.applied if after is not None else ()
    seq = applied[agent] if agent < len(applied) else -1
    return plans[seq] if seq in plans else next(reversed(plans.values()))
