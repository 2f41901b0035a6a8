"""Navigation functions cached on disk, keyed by a hash of map, goal and ξ.

The orchestrator builds each navigation function a run needs once, before it launches
the agents; every agent then loads the same file instead of recomputing it (100 agents
would otherwise each solve the same grid). Files are written to a temporary name and
renamed, so a reader never sees half a file.
"""

from __future__ import annotations

import os
from pathlib import Path

from shapely.geometry import Polygon

from agents.navigation import NavigationFunction, cache_key
from bus.scenario import Scenario

__all__ = ["default_cache_dir", "cached_navigation", "scenario_navigation"]


def default_cache_dir() -> Path:
    """``$COMMFLOCK_CACHE_DIR`` or ``~/.cache/commflock``, with a ``nav`` folder."""
    base = os.environ.get("COMMFLOCK_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "commflock")
    return Path(base) / "nav"


def cached_navigation(obstacles: list[Polygon], bounds: tuple[float, float, float, float],
                      goal: tuple[float, float], xi: float, cache_dir: str | Path | None = None) -> NavigationFunction:
    """Load the navigation function for (map, goal, ξ [m]) from the cache, or build and store it."""
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / f"{cache_key(obstacles, bounds, goal, xi)}.npz"
    if path.exists():
        try:
            return NavigationFunction.load(path)
        except (OSError, ValueError, KeyError):
            path.unlink(missing_ok=True)  # a damaged file is rebuilt
    nav = NavigationFunction.build(obstacles, bounds, goal, xi)
    tmp = path.with_suffix(f".{os.getpid()}.tmp")
    nav.save(tmp)
    os.replace(tmp, path)
    return nav


def scenario_navigation(scenario: Scenario, goal: tuple[float, float], xi: float,
                        cache_dir: str | Path | None = None) -> NavigationFunction:
    """The navigation function of the scenario's map towards ``goal``."""
    obstacles = [Polygon(o.polygon) for o in scenario.world.obstacles]
    return cached_navigation(obstacles, scenario.world.bounds, goal, xi, cache_dir)
