"""How fast a run's cars went: the scenario's route, each car's arrival and mean speed.

The thesis gives times, not speeds (fig4.16: "about 2.5 minutes" at up to 1 m/s; fig4.20:
"after 2 min 45 s"), so the speed a run should reach is the route over that time. The
route is measured on the map (:func:`commflock.agents.geometry.route.route_length`, the
navigation function's descent from the centre of the starts to the goal), and a car's
speed is the path it drove until it first reached the goal over the time it took.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from shapely.geometry import Polygon

from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.route import route_length
from commflock.bus.scenario import Scenario
from commflock.bus.starts import start_positions

__all__ = ["ROUTE_CELLS", "CarPace", "car_pace", "scenario_route_m"]

#: grid cells across the longer side of the world a route is measured on: 0.25 m cells in
#: fig4.16's 100 m, 5 m in fig4.20's 2 km (its bridge is 24 m wide)
ROUTE_CELLS = 400


def scenario_route_m(scenario: Scenario, *, xi_m: float | None = None) -> float:
    """The route of ``scenario`` [m]: NF descent from the mean start position to the goal.

    ``xi_m`` is the grid spacing [m] (default: the longer side over :data:`ROUTE_CELLS`).

    Raises
    ------
    ValueError
        When the scenario has no goal, or the starts' centre is walled off from it.
    """
    if scenario.goal is None:
        raise ValueError(f"{scenario.source}: a route needs a [goal]")
    x0, y0, x1, y1 = scenario.world.bounds
    xi_m = max(x1 - x0, y1 - y0) / ROUTE_CELLS if xi_m is None else xi_m
    obstacles = [Polygon(o.polygon) for o in scenario.world.obstacles]
    nav = NavigationFunction.build(obstacles, scenario.world.bounds, scenario.goal.position, xi_m)
    return route_length(nav, np.mean(np.asarray(start_positions(scenario), dtype=float), axis=0))


@dataclass(frozen=True)
class CarPace:
    """Per-car arrival and speed of one run.

    Attributes
    ----------
    arrival_s : (N,) ndarray
        First time each car was within the goal radius [s]; nan if it never was.
    driven_m : (N,) ndarray
        Path each car drove until then (to the end of the run if it never arrived) [m].
    mean_speed_m_s : float
        Mean over the cars that arrived (after tick 0) of ``driven_m / arrival_s`` [m/s]; nan if none arrived.
    """

    arrival_s: np.ndarray
    driven_m: np.ndarray
    mean_speed_m_s: float


def car_pace(positions: np.ndarray, dt_s: float, goal: tuple[float, float], radius_m: float) -> CarPace:
    """Arrival and mean speed from a run's positions.

    Parameters
    ----------
    positions : (T, N, 2) ndarray
        Every car's position at every tick [m], tick 0 first.
    dt_s : float
        Tick length [s].
    goal : (float, float)
        Goal centre [m].
    radius_m : float
        A car within this distance of ``goal`` has arrived [m].

    Examples
    --------
    >>> p = np.array([[[0.0, 0.0]], [[1.0, 0.0]], [[2.0, 0.0]], [[3.0, 0.0]]])
    >>> pace = car_pace(p, 0.5, (3.0, 0.0), 1.0)
    >>> pace.arrival_s.tolist(), pace.driven_m.tolist(), pace.mean_speed_m_s
    ([1.0], [2.0], 2.0)
    """
    p = np.asarray(positions, dtype=float)
    inside = np.hypot(p[..., 0] - goal[0], p[..., 1] - goal[1]) <= radius_m
    steps = np.hypot(*np.diff(p, axis=0).transpose(2, 0, 1))  # (T-1, N)
    arrived = inside.any(axis=0)
    first = np.where(arrived, inside.argmax(axis=0), p.shape[0] - 1)
    cumulative = np.vstack([np.zeros((1, p.shape[1])), np.cumsum(steps, axis=0)])
    driven = cumulative[first, np.arange(p.shape[1])]
    arrival = np.where(arrived, first * dt_s, np.nan)
    moved = arrived & (first > 0)  # a car that starts in the goal has no speed to show
    speeds = driven[moved] / arrival[moved]
    mean = float(np.mean(speeds)) if speeds.size else float("nan")
    return CarPace(arrival_s=arrival, driven_m=driven, mean_speed_m_s=mean)
