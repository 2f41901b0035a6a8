"""Line of sight and received power along chosen pairs of robots, measured from a run's log (§5.2).

Sight is judged on where the bodies really were (the world's ``world/state``): the
segment between two centres either meets one of the map's obstacles or not. The power is
the robot-to-robot budget of the scenario's radio (:class:`commflock.radio.robot_links.RobotLinks`,
with its wall term) evaluated at those positions, as the radio process evaluates it for a
frame sent at that tick.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from shapely.geometry import Polygon

from commflock.agents.geometry.pair_sight import segment_clear
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.orchestrator.logs.flock_metrics import Trajectories, load_trajectories
from commflock.radio.model import RadioModel

__all__ = ["PairSight", "pair_sight"]


@dataclass(frozen=True)
class PairSight:
    """One pair over a run: per tick whether the partners saw each other and the power between them.

    Attributes
    ----------
    pair : (int, int)
        The agents' ids.
    clear : (T,) ndarray of bool
        Line of sight at each logged tick.
    power_dbm : (T,) ndarray
        Received power of the pair's link [dBm], NaN without a robot-to-robot radio.
    prr : (T,) ndarray
        Packet reception ratio of a frame on that link (§2.4.1), NaN without a robot-to-robot radio.
    """

    pair: tuple[int, int]
    clear: np.ndarray
    power_dbm: np.ndarray
    prr: np.ndarray

    @property
    def sight_share(self) -> float:
        """Share of the ticks with line of sight."""
        return float(self.clear.mean()) if self.clear.size else float("nan")

    @property
    def blocked_ticks(self) -> int:
        return int((~self.clear).sum())

    def power_quantile(self, q: float) -> float:
        """The ``q`` quantile of the power over the run [dBm] (NaN without a radio)."""
        finite = self.power_dbm[np.isfinite(self.power_dbm)]
        return float(np.quantile(finite, q)) if finite.size else float("nan")


def pair_sight(log: Path | Trajectories, pairs: list[tuple[int, int]]) -> list[PairSight]:
    """Line of sight and power along each of ``pairs`` at every logged tick of a run.

    Parameters
    ----------
    log : Path or Trajectories
        The run's ``log.mcap``, or its trajectories already loaded.
    pairs : list of (int, int)
        Agent ids.

    Returns
    -------
    list of PairSight
        In the order of ``pairs``.
    """
    tr = log if isinstance(log, Trajectories) else load_trajectories(Path(log))
    scenario = tr.scenario
    omap = ObstacleMap.from_geometries([Polygon(o.polygon) for o in scenario.world.obstacles])
    links = RadioModel(scenario).r2r if scenario.radio.r2r_by_radio else None
    out = []
    for i, j in pairs:
        a, b = tr.positions[:, i], tr.positions[:, j]
        clear = np.array([segment_clear(p, q, omap) for p, q in zip(a, b)], dtype=bool)
        none = np.full(len(a), np.nan)
        power = links.links.power_dbm(a, b) if links is not None else none
        prr = links.links.prr(a, b) if links is not None else none
        out.append(PairSight((int(i), int(j)), clear, np.asarray(power, dtype=float), np.asarray(prr, dtype=float)))
    return out
