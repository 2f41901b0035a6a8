"""The checks of a whole scenario, once its fields are read: what no single field can tell.

:func:`commflock.bus.scenario.parse_scenario` ends with :func:`check_scenario`; the
checks that need a behavior's code are the orchestrator's
(``commflock.orchestrator.validation``).
"""

from __future__ import annotations

import re
from typing import TYPE_CHECKING

import numpy as np

from commflock.bus.errors import ScenarioError
from commflock.bus.faults import AGENT_TARGET
from commflock.bus.starts import start_positions

if TYPE_CHECKING:
    from commflock.bus.scenario import Scenario

__all__ = ["check_scenario", "MAX_AGENTS"]

#: The most agents a run takes, all groups together. Each agent is an OS process of
#: about 8.3 MB PSS (bench/README.md: 1657 MB at N = 200), so 2000 agents fill 17 GB, and
#: with its threads (4 measured: zenoh runs one runtime in an agent, bus/session.py) they
#: take 8000 of Linux's default 32 768 task ids; the world's state and every sense list
#: all bodies, so a tick grows with N too.
MAX_AGENTS = 2000

#: A scenario's name names its output folder (``runs/<name>``) and its runs on the bus:
#: one path component of portable characters, never ``.``, ``..`` or hidden.
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,63}")


def check_scenario(scenario: Scenario) -> None:
    """The checks of a whole scenario, its fields read: what no single field can tell.

    :func:`parse_scenario` ends with them and :meth:`Scenario.with_overrides` repeats
    them; the checks that need a behavior's code (its goal, its map) are the
    orchestrator's (``commflock.orchestrator.validation``).

    Raises
    ------
    ScenarioError
        The first problem found: a name that is no folder name, a run of no tick, no
        group or more than :data:`MAX_AGENTS` agents, an obstacle outside the map, a goal
        outside the map or in an obstacle, a start outside the map, in an obstacle or on
        another agent, a fault on a process the run does not have.
    """
    source = scenario.source
    if not _NAME.fullmatch(scenario.name):
        raise ScenarioError(source, "name", f"must be 1-64 letters, digits, '_', '.' or '-', starting with a letter "
                                            f"or digit (it names the folder runs/<name>); got {scenario.name!r}")
    if scenario.ticks < 1:
        raise ScenarioError(source, "duration_s", f"{scenario.duration_s} s is less than one tick of dt_s = "
                                                  f"{scenario.dt_s} s: the run would have 0 ticks")
    if not scenario.groups:
        raise ScenarioError(source, "groups", "a scenario needs at least one [[groups]] table of agents")
    if scenario.agent_count > MAX_AGENTS:
        raise ScenarioError(source, "groups", f"{scenario.agent_count} agents in all, more than the {MAX_AGENTS} a "
                                              "run takes (MAX_AGENTS: each agent is an OS process)")
    _check_map(scenario)
    _check_starts(scenario)
    _check_faults(scenario)


def _check_map(scenario: Scenario) -> None:
    """Every obstacle overlaps the map; every goal lies in it and in no obstacle."""
    from shapely.geometry import Point, Polygon, box

    world = scenario.world
    area = box(*world.bounds)
    obstacles = [Polygon(o.polygon) for o in world.obstacles]
    for k, obstacle in enumerate(obstacles):
        if obstacle.intersection(area).area <= 0.0:
            raise ScenarioError(scenario.source, f"world.obstacles[{k}].polygon",
                                f"lies outside world.bounds {world.bounds}")
    xmin, ymin, xmax, ymax = world.bounds
    for i, g in enumerate(scenario.groups):
        target = g.goal if g.goal is not None else scenario.goal.position
        if target is None:
            continue
        field_name = f"groups[{i}].goal" if g.goal is not None else "goal.position"
        if not (xmin <= target[0] <= xmax and ymin <= target[1] <= ymax):
            raise ScenarioError(scenario.source, field_name, f"{target} lies outside world.bounds {world.bounds}")
        for k, obstacle in enumerate(obstacles):
            if obstacle.intersects(Point(target)):
                name = f" ({world.obstacles[k].name})" if world.obstacles[k].name else ""
                raise ScenarioError(scenario.source, field_name, f"{target} lies in obstacle {k}{name}")


def _check_faults(scenario: Scenario) -> None:
    """Every fault's target is a process the run has."""
    n = scenario.agent_count
    for i, fault in enumerate(scenario.faults):
        target = fault.target
        if target.startswith("agent/"):
            match = AGENT_TARGET.fullmatch(target)
            if match is None:
                raise ScenarioError(scenario.source, f"faults[{i}].target",
                                    f"{target!r} is not agent/<id> with a whole id (agent/0 to agent/{n - 1})")
            if int(match.group(1)) >= n:
                raise ScenarioError(scenario.source, f"faults[{i}].target",
                                    f"there is no {target}: the scenario has agents 0 to {n - 1}")
        elif target == "radio" and not scenario.radio.enabled:
            raise ScenarioError(scenario.source, f"faults[{i}].target",
                                "the scenario has no radio process (give a [radio] table with base stations)")


def _check_starts(scenario: Scenario) -> None:
    from shapely.geometry import Point, Polygon

    positions = start_positions(scenario)
    xmin, ymin, xmax, ymax = scenario.world.bounds
    obstacles = [Polygon(o.polygon) for o in scenario.world.obstacles]
    first = 0
    for gi, group in enumerate(scenario.groups):
        for j in range(group.count):
            x, y = positions[first + j]
            r = group.radius_m
            field_name = f"groups[{gi}].start"
            if not (xmin + r <= x <= xmax - r and ymin + r <= y <= ymax - r):
                raise ScenarioError(scenario.source, field_name,
                                    f"agent {first + j} starts at ({x:.3g}, {y:.3g}), outside world.bounds")
            body = Point(x, y).buffer(r)
            for k, obs in enumerate(obstacles):
                if body.intersects(obs):
                    raise ScenarioError(scenario.source, field_name,
                                        f"agent {first + j} starts at ({x:.3g}, {y:.3g}) inside obstacle {k}")
        first += group.count
    radii = np.array([scenario.agent_group(i).radius_m for i in range(len(positions))])
    pts = np.asarray(positions)
    if len(pts) > 1:
        for i, j in _close_pairs(pts, 2 * radii.max()):
            if np.hypot(*(pts[i] - pts[j])) < radii[i] + radii[j]:
                raise ScenarioError(scenario.source, "groups",
                                    f"agents {i} and {j} overlap at the start; widen start.spacing_m")


def _close_pairs(pts: np.ndarray, reach: float) -> list[tuple[int, int]]:
    """Index pairs (i < j) of points within ``reach`` [m] of each other, in order.

    Up to a thousand points by one distance matrix (8 MB): the orchestrator checks a
    scenario before the launch, and importing scipy's k-d tree for it cost half a second.
    """
    if len(pts) > 1000:
        from scipy.spatial import cKDTree

        return sorted(cKDTree(pts).query_pairs(reach))
    d = np.hypot(pts[:, None, 0] - pts[None, :, 0], pts[:, None, 1] - pts[None, :, 1])
    i, j = np.nonzero(np.triu(d <= reach, k=1))
    return list(zip(i.tolist(), j.tolist()))
