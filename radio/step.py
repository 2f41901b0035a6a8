"""The radio's tick as a pure step: from a world state to every agent's link.

:func:`step` takes the radio's state (the bytes each agent has delivered so far and the
PRR of its link at the last tick) and one ``world/state``, and returns the next state
with the ``link`` of every agent and the base station's ``base_received`` totals. It does
no I/O; the radio process (:mod:`commflock.radio.process`) feeds it every world state it
receives and publishes what it returns, and ``replay --check`` feeds it the recorded ones.

The offers a world state relays are those of the tick before it (the world took them
from each agent's status): they are sent as frames during that tick over the link it had
then (``last_prr``), so every delivery is the same in every run.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from commflock.bus.messages import BaseReceived, Inbox, Link, R2RFrames, WorldState
from commflock.radio import r2r
from commflock.radio.model import RadioModel

__all__ = ["RadioState", "RadioMessages", "initial_state", "step"]


@dataclass(frozen=True)
class RadioState:
    """The radio between two world states.

    Attributes
    ----------
    totals : (N,) int64 ndarray
        Bytes each agent has delivered to the base station so far [B] (never written to).
    last_prr : (N,) ndarray
        Each agent's packet reception ratio at the last world state (never written to).
    r2r : R2RState or None
        Robot-to-robot frames on the air and received (``robot_to_robot = "radio"`` only).
    """

    totals: np.ndarray
    last_prr: np.ndarray
    r2r: r2r.R2RState | None = None


@dataclass(frozen=True)
class RadioMessages:
    """What the radio publishes for one world state; every ``seq`` is 0 (the publisher numbers them)."""

    links: tuple[Link, ...]
    base: BaseReceived
    inboxes: tuple[Inbox, ...] = ()
    r2r: R2RFrames | None = None


def initial_state(n: int, robot_to_robot: bool = False) -> RadioState:
    """The radio of ``n`` agents before its first world state: nothing delivered, no link
    (and nothing on the air between robots, with ``robot_to_robot``)."""
    return RadioState(totals=np.zeros(n, dtype=np.int64), last_prr=np.zeros(n),
                      r2r=r2r.initial_state(n) if robot_to_robot else None)


def step(model: RadioModel, state: RadioState, world: WorldState) -> tuple[RadioState, RadioMessages | None]:
    """Deliver the offers ``world`` relays, then evaluate every agent's link at its pose.

    Parameters
    ----------
    model : RadioModel
        The scenario's link model (constant).
    state : RadioState
        The radio before ``world``.
    world : WorldState
        The world at tick k: poses [m] and the bytes offered during tick k - 1.

    Returns
    -------
    (RadioState, RadioMessages or None)
        The next state and the messages; ``state`` and None for a world state of another
        number of bodies than the radio's (it is ignored).
    """
    n = len(state.totals)
    if len(world.poses) != n:
        return state, None
    k = world.k
    delivered = np.zeros(n, dtype=np.int64)
    for agent, offered in enumerate(world.offered_bytes[:n]):
        delivered[agent] = model.deliver(agent, k - 1, int(offered), float(state.last_prr[agent]))
    totals = state.totals + delivered
    fig = model.link_figures(np.array(world.poses, dtype=float)[:, :2], k)
    rssi, heard, snr, prr, capacity = fig["rssi_dbm"], fig["heard"], fig["snr_db"], fig["prr"], fig["capacity_bps"]
    links = tuple(Link(seq=0, k=k, t=world.t, id=i, rssi_dbm=int(rssi[i]) if heard[i] else None,
                       snr_db=float(snr[i]), prr=float(prr[i]), capacity_bps=float(capacity[i]),
                       delivered_bytes=int(delivered[i])) for i in range(n))
    base = BaseReceived(seq=0, k=k, ids=tuple(range(n)), total_bytes=tuple(int(x) for x in totals))
    if model.r2r is None or state.r2r is None:
        return RadioState(totals=totals, last_prr=prr), RadioMessages(links=links, base=base)
    r2r_state, inboxes, record = r2r.deliver(model.r2r, state.r2r, world)
    return (RadioState(totals=totals, last_prr=prr, r2r=r2r_state),
            RadioMessages(links=links, base=base, inboxes=inboxes, r2r=record))
