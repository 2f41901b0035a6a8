"""What a flocking or formation run shows, measured from its log (thesis §4.3.3, §4.4).

All figures come from the world's ``world/state`` messages (where the bodies really
were) and the agents' ``status`` (the navigation-function values they computed), so the
tests and the reproductions check the run, not a model of it.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.distance import pdist

from commflock.bus.log import read_log
from commflock.bus.messages import Status
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.orchestrator.logs.summary import world_states

__all__ = ["Trajectories", "load_trajectories", "flocking_bound_violations", "nearest_neighbour_stats",
           "convergence_tick", "elongation"]


@dataclass
class Trajectories:
    """Positions (T, N, 2) [m] per tick, alive flags (T, N), NF per agent and tick (nan if none)."""

    scenario: Scenario
    ticks: np.ndarray
    positions: np.ndarray
    alive: np.ndarray
    nf: np.ndarray
    contacts: tuple[int, int]
    min_gap_m: float


def load_trajectories(log_path: Path) -> Trajectories:
    log = read_log(log_path)
    scenario = scenario_from_dict(json.loads(log.metadata["scenario_json"]))
    states = world_states(log)
    ticks = np.array([s.k for s in states])
    positions = np.array([np.array(s.poses)[:, :2] for s in states])
    alive = np.array([s.alive for s in states], dtype=bool)
    index = {int(k): i for i, k in enumerate(ticks)}
    nf = np.full(positions.shape[:2], np.nan)
    for st in log.decoded("commflock/*/agent/*/status", Status):
        if st.k in index and "nf" in st.extra:
            nf[index[st.k], st.id] = float(st.extra["nf"])
    last = states[-1]
    return Trajectories(scenario, ticks, positions, alive, nf,
                        (last.contacts_agent_agent, last.contacts_agent_obstacle),
                        min(s.min_gap_m for s in states))


def flocking_bound_violations(tr: Trajectories, k0_index: int = 0) -> tuple[int, float, float]:
    """Proposition 4.3.3: max pairwise distance vs 2 · max NF at tick k0, for every later tick.

    Returns (ticks violating, largest max pairwise distance [m], the bound [m]).
    """
    bound = 2.0 * float(np.nanmax(tr.nf[k0_index]))
    worst = 0.0
    violations = 0
    for i in range(k0_index, len(tr.ticks)):
        p = tr.positions[i][tr.alive[i]] if tr.alive[i].any() else tr.positions[i]
        if len(p) < 2:
            continue
        dmax = float(pdist(p).max())
        worst = max(worst, dmax)
        violations += int(dmax > bound + 1e-9)
    return violations, worst, bound


def nearest_neighbour_stats(points: np.ndarray) -> tuple[float, float]:
    """Mean and standard deviation [m] of every agent's nearest-neighbour distance."""
    dist, _ = cKDTree(points).query(points, k=2)
    return float(dist[:, 1].mean()), float(dist[:, 1].std())


def convergence_tick(tr: Trajectories, radius: float, goal: tuple[float, float]) -> int | None:
    """First tick at which every agent is within ``radius`` [m] of ``goal``, or None."""
    d = np.hypot(tr.positions[..., 0] - goal[0], tr.positions[..., 1] - goal[1])
    inside = np.all(d <= radius, axis=1)
    hits = np.nonzero(inside)[0]
    return int(tr.ticks[hits[0]]) if hits.size else None


def elongation(points: np.ndarray, direction: np.ndarray) -> float:
    """Extent along ``direction`` over the extent across it (1: round; > 1: strung out)."""
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    v = np.array([-u[1], u[0]])
    along = points @ u
    across = points @ v
    return float(np.ptp(along) / max(np.ptp(across), 1e-9))
