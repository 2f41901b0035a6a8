"""The navigation function of a logged run, for drawing its contours."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Callable

from commflock.bus.log import read_log
from commflock.bus.scenario import scenario_from_dict

__all__ = ["navigation_for_log"]


def navigation_for_log(log_path: Path) -> Callable | None:
    """The NF towards the first group's goal with that group's ξ, or None without a goal."""
    from commflock.agents.geometry.navigation_cache import scenario_navigation

    log = read_log(log_path)
    text = log.metadata.get("scenario_json")
    if not text:
        return None
    scenario = scenario_from_dict(json.loads(text))
    goal = scenario.agent_goal(0)
    if goal is None:
        return None
    group = scenario.groups[0]
    # the grid a flocking or formation group navigates by; the default grid for any other
    xi = group.settings.behavior.xi_m if group.behavior in ("flocking", "formation") else 0.25
    return scenario_navigation(scenario, goal, xi)
