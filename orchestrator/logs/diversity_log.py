"""A diversity group's ticks read from a run's log: each member's SNR, who carried, what arrived.

For every group of behavior ``diversity`` (:mod:`commflock.agents.diversity.behavior`),
:func:`diversity_groups` gathers per tick the SNR each member's ``link`` gave [dB], its
position in ``world/state`` [m] and what its ``status`` says (the carrier it named, the
relayed bytes that reached it). :func:`diversity_summary` turns that into the figures of
``summary.json``: the group's best SNR per tick and its member, the outage count (best SNR
below the group's ``outage_snr_db``), the ticks the members agreed on a carrier and those
the carrier was the best, and the bytes relayed to carriers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from commflock.bus.log import LogContents
from commflock.bus.messages import Link, Status, WorldState
from commflock.bus.scenario import Scenario

__all__ = ["DiversityTicks", "diversity_groups", "diversity_summary"]


@dataclass(frozen=True)
class DiversityTicks:
    """One diversity group over the ticks every member has a link and a status for.

    Attributes
    ----------
    members : tuple of int
        The group's agent ids.
    threshold_db : float
        Its ``outage_snr_db`` [dB].
    ticks : (T,) int ndarray
    snr_db : (T, N) ndarray
        Each member's SNR to the base station at the tick [dB].
    positions : (T, N, 2) ndarray
        Each member's position [m].
    named : (T, N) int ndarray
        The carrier each member named for the tick.
    relayed_in : (T, N) int ndarray
        Relayed bytes that reached each member for the tick [B].
    """

    members: tuple[int, ...]
    threshold_db: float
    ticks: np.ndarray
    snr_db: np.ndarray
    positions: np.ndarray
    named: np.ndarray
    relayed_in: np.ndarray

    @property
    def best(self) -> np.ndarray:
        """The best member's index in ``members`` per tick (the lowest among equals)."""
        return np.argmax(self.snr_db, axis=1)

    @property
    def best_snr_db(self) -> np.ndarray:
        """The group's best SNR per tick [dB]."""
        return self.snr_db.max(axis=1)


def diversity_groups(scenario: Scenario, log: LogContents) -> list[DiversityTicks]:
    """Every ``diversity`` group of the run, tick by tick (ticks missing a member's link or status left out)."""
    groups, first = [], 0
    spans = []
    for g in scenario.groups:
        if g.behavior == "diversity":
            spans.append((tuple(range(first, first + g.count)), float(g.settings.behavior.outage_snr_db)))
        first += g.count
    if not spans:
        return []
    snr: dict[tuple[int, int], float] = {}
    for link in log.decoded("commflock/*/agent/*/link", Link):
        snr[(link.k, link.id)] = float(link.snr_db)
    status: dict[tuple[int, int], Status] = {}
    for st in log.decoded("commflock/*/agent/*/status", Status):
        status[(st.k, st.id)] = st
    poses = {w.k: np.array(w.poses, dtype=float)[:, :2] for w in log.decoded("commflock/*/world/state", WorldState)}
    for members, threshold in spans:
        ticks = sorted(k for k in poses if all((k, i) in snr and (k, i) in status for i in members))
        pick = lambda f: np.array([[f(k, i) for i in members] for k in ticks]).reshape(len(ticks), len(members))  # noqa: E731
        groups.append(DiversityTicks(
            members=members, threshold_db=threshold, ticks=np.array(ticks, dtype=int),
            snr_db=pick(lambda k, i: snr[(k, i)]),
            positions=np.array([poses[k][list(members)] for k in ticks]).reshape(len(ticks), len(members), 2),
            named=pick(lambda k, i: int(status[(k, i)].extra.get("carrier", -1))).astype(int),
            relayed_in=pick(lambda k, i: int(status[(k, i)].extra.get("relayed_in_bytes", 0))).astype(int)))
    return groups


def diversity_summary(scenario: Scenario, log: LogContents) -> list[dict[str, Any]]:
    """The ``diversity`` section of ``summary.json``: one entry per group (see the module docstring)."""
    out = []
    for g in diversity_groups(scenario, log):
        t = len(g.ticks)
        members = np.array(g.members)
        outage = int(np.count_nonzero(g.best_snr_db < g.threshold_db)) if t else 0
        agreed = np.all(g.named == g.named[:, :1], axis=1) if t else np.zeros(0, dtype=bool)
        carrier_is_best = agreed & (g.named[:, 0] == members[g.best]) if t else agreed
        out.append({
            "members": list(g.members), "outage_snr_db": g.threshold_db, "ticks": t,
            "outage_ticks": outage, "outage_share": outage / t if t else None,
            "single_outage_share": [float(np.mean(g.snr_db[:, j] < g.threshold_db)) if t else None
                                    for j in range(len(members))],
            "best_member_ticks": {str(i): int(np.count_nonzero(members[g.best] == i)) for i in g.members},
            "agreed_ticks": int(np.count_nonzero(agreed)), "carrier_was_best_ticks": int(np.count_nonzero(carrier_is_best)),
            "relayed_bytes_received": int(g.relayed_in.sum()),
            "mean_best_snr_db": float(np.mean(g.best_snr_db)) if t else None,
        })
    return out
