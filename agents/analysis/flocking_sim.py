"""Offline simulation of a flock under Algorithm 2, without processes (tests, reproductions)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon
from shapely.geometry.base import BaseGeometry

from commflock.agents.flocking.behavior import group_flocking_params

from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.waypoint import flocking_step, yield_decision
from commflock.agents.flocking.yielding import YieldState, next_yield_state
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.navigation_cache import scenario_navigation
from commflock.agents.geometry.visibility import ObstacleMap, as_obstacle_map
from commflock.bus.scenario import Scenario
from commflock.bus.starts import start_positions

__all__ = ["SimulationResult", "convergence_iteration", "simulate_flocking", "simulate_scenario"]


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of :func:`simulate_flocking`.

    Attributes
    ----------
    positions : (T+1, N, 2) ndarray
        Positions after each iteration (index 0: start), metres.
    min_separation : (T+1,) ndarray
        Smallest centre distance between two agents, metres.
    max_separation : (T+1,) ndarray
        Largest centre distance between two agents, metres.
    min_clearance : (T+1,) ndarray
        Smallest distance from an agent centre to an obstacle, metres.
    nf : (T+1, N) ndarray
        NF of every agent, metres.
    yielding : (T+1, N) ndarray of bool
        Agents standing still for others in the following iteration.
    """

    positions: NDArray[np.float64]
    min_separation: NDArray[np.float64]
    max_separation: NDArray[np.float64]
    min_clearance: NDArray[np.float64]
    nf: NDArray[np.float64]
    yielding: NDArray[np.bool_]


def simulate_flocking(
    initial: ArrayLike,
    nav: NavigationFunction,
    params: FlockingParams,
    *,
    iterations: int,
    obstacles: ObstacleMap | BaseGeometry | Iterable[BaseGeometry] | None = None,
    bounds: ArrayLike | None = None,
    ids: ArrayLike | None = None,
    yield_period: int = 1,
) -> SimulationResult:
    """Synchronous multi-agent loop of Algorithm 2 (pure, no processes, no messages).

    Every iteration each agent senses the others within ``r_max`` and computes its step
    from the same snapshot; then all move. With ``params.yielding`` the §4.3.3 rule is
    applied: yield announcements made in one iteration take effect in the next.

    Parameters
    ----------
    initial : (N, 2) array_like
        Start positions, metres.
    nav : NavigationFunction
    params : FlockingParams
    iterations : int
        Number of synchronous updates.
    obstacles : ObstacleMap, Polygon, MultiPolygon, sequence or None
    bounds : (4,) array_like, optional
        World rectangle; default ``nav.bounds``.
    ids : (N,) array_like of int, optional
        Agent IDs for yielding; default ``0 .. N-1``.
    yield_period : int
        Iterations a yielding agent stands still.

    Returns
    -------
    SimulationResult
    """
    pos = np.array(initial, dtype=float).reshape(-1, 2)
    n = pos.shape[0]
    if iterations < 0:
        raise ValueError(f"iterations: must be non-negative, got {iterations!r}")
    agent_ids = np.arange(n) if ids is None else np.asarray(ids).reshape(-1)
    if agent_ids.shape[0] != n:
        raise ValueError(f"ids: expected {n} IDs, got {agent_ids.shape[0]}")
    omap = as_obstacle_map(obstacles)
    b = nav.bounds if bounds is None else bounds
    states = [YieldState() for _ in range(n)]
    hist = [pos.copy()]
    yflags = [np.zeros(n, dtype=bool)]
    for _ in range(iterations):
        diff = pos[:, None, :] - pos[None, :, :]
        dist = np.hypot(diff[..., 0], diff[..., 1])
        now_yielding = np.array([s.yielding for s in states])
        new = pos.copy()
        decided = np.zeros(n, dtype=bool)
        for i in range(n):
            if params.yielding and now_yielding[i]:
                continue
            sense = (dist[i] < params.r_max) & (np.arange(n) != i)
            step = flocking_step(
                pos[i], pos[sense], nav, params, obstacles=omap, bounds=b,
                yielding_neighbors=now_yielding[sense] if params.yielding else None,
            )
            decided[i], step = yield_decision(int(agent_ids[i]), agent_ids[sense], pos[i], step, nav, params)
            new[i] = step.waypoint
        states = [next_yield_state(s, decided=bool(dd), period=yield_period) for s, dd in zip(states, decided)]
        pos = new
        hist.append(pos.copy())
        yflags.append(np.array([s.yielding for s in states]))
    traj = np.stack(hist)
    iu = np.triu_indices(n, 1)
    d = np.hypot(*(traj[:, :, None, :] - traj[:, None, :, :]).transpose(3, 0, 1, 2))[:, iu[0], iu[1]]
    if d.shape[1] == 0:  # a single agent
        d = np.stack([np.full(traj.shape[0], np.inf), np.zeros(traj.shape[0])], axis=1)
    clear = omap.distance(traj.reshape(-1, 2)).reshape(traj.shape[0], n).min(axis=1)
    nfv = nav(traj.reshape(-1, 2)).reshape(traj.shape[0], n)
    return SimulationResult(
        positions=traj,
        min_separation=d.min(axis=1),
        max_separation=np.where(np.isfinite(d), d, 0.0).max(axis=1),
        min_clearance=clear,
        nf=nfv,
        yielding=np.stack(yflags),
    )


def simulate_scenario(scenario: Scenario, *, iterations: int | None = None, **changes: Any) -> SimulationResult:
    """:func:`simulate_flocking` of a one-group ``flocking`` scenario, as its agents would step.

    The parameters are the group's (:func:`~commflock.agents.flocking.behavior.group_flocking_params`,
    planning every tick), the navigation function the agents load, the scenario's starts,
    map and bounds, and the yield period ``yield_ticks``. Bodies move exactly to their
    waypoints: there is no physics, so a run of the swarm differs by its tracking errors.

    Parameters
    ----------
    scenario : Scenario
        With one group whose behavior is ``flocking``.
    iterations : int, optional
        Default: the scenario's ticks.
    **changes
        Fields of :class:`FlockingParams` to replace, e.g. ``yielding=True, yield_on_stall=False``.

    Returns
    -------
    SimulationResult
    """
    if len(scenario.groups) != 1 or scenario.groups[0].behavior != "flocking":
        raise ValueError(f"{scenario.name}: expected one flocking group")
    group = scenario.groups[0]
    settings = group.settings.behavior
    params = replace(group_flocking_params(group, scenario.dt_s), **changes)
    goal = scenario.agent_goal(0)
    nav = scenario_navigation(scenario, goal, settings.xi_m)
    obstacles = ObstacleMap.from_geometries([Polygon(o.polygon) for o in scenario.world.obstacles])
    return simulate_flocking(start_positions(scenario), nav, params,
                             iterations=scenario.ticks if iterations is None else iterations,
                             obstacles=obstacles, bounds=scenario.world.bounds, yield_period=settings.yield_ticks)


def convergence_iteration(result: SimulationResult, goal: ArrayLike, radius: float) -> int | None:
    """First iteration at which every agent is within ``radius`` [m] of ``goal`` [m], or None."""
    g = np.asarray(goal, dtype=float).reshape(2)
    dist = np.hypot(result.positions[..., 0] - g[0], result.positions[..., 1] - g[1])
    hits = np.flatnonzero(np.all(dist <= radius, axis=1))
    return int(hits[0]) if hits.size else None
