"""Deadlock yielding with agent IDs (thesis §4.3.3, "Constructing Dead-Locks").

The modification of Algorithm 2 described in the thesis:

- constraint (4.5), ``NF(q') < NF(q) - ε``, is dropped;
- an agent whose step increases NF while a neighbour within its sensing radius has a
  lower ID announces that it yields: it stands still for a predefined period (typically
  one iteration). It takes that step first — the thesis describes agents that "take one
  step back and then stand still";
- while a neighbour yields, the others use asymmetric cell boundaries towards it: 95 %
  of the distance for themselves, 5 % left to the yielding agent.

These are the pure decision functions; announcing and timing are the caller's job.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["YieldState", "next_yield_state", "should_yield", "yield_shares"]


def should_yield(my_id: int, neighbor_ids: ArrayLike, nf_before: float, nf_after: float, *,
                 stall: float = 0.0) -> bool:
    """Whether an agent must announce that it yields.

    The thesis's trigger is a step that increases NF. A deadlock like Fig. 4.6a never
    fires it: two agents pressed against a corner, each with the centroid ahead, stand
    still with NF unchanged, forever (measured: two agents before a gap one body wide
    never pass). With ``stall = ε`` a step that fails to lower NF by ε — what the
    dropped constraint (4.5) demanded — also counts, so a blocked agent gives way.

    Parameters
    ----------
    my_id : int
        The agent's ID.
    neighbor_ids : (M,) array_like of int
        IDs of the neighbours within sensing radius R_max.
    nf_before, nf_after : float
        NF at the current position and at the waypoint just chosen, metres.
    stall : float
        A step counts when ``nf_after > nf_before - stall``, metres; 0 is the
        thesis's rule (NF increases).

    Returns
    -------
    bool
        True when the step counts and some neighbour has a lower ID.

    Examples
    --------
    >>> should_yield(5, [7, 3], nf_before=10.0, nf_after=10.2)
    True
    >>> should_yield(2, [7, 3], nf_before=10.0, nf_after=10.2)
    False
    >>> should_yield(5, [7, 3], nf_before=10.0, nf_after=10.0), should_yield(5, [3], 10.0, 10.0, stall=0.01)
    (False, True)
    """
    ids = np.asarray(neighbor_ids).reshape(-1)
    if not nf_after > nf_before - stall:
        return False
    return bool(ids.size and np.any(ids < my_id))


def yield_shares(
    yielding: ArrayLike,
    *,
    distances: ArrayLike | None = None,
    share: float = 0.95,
    clearance: float = 0.0,
) -> NDArray[np.float64]:
    """Cell-boundary shares towards neighbours, asymmetric towards yielding ones.

    Parameters
    ----------
    yielding : (M,) array_like of bool
        Which neighbours currently yield.
    distances : (M,) array_like, optional
        Distances to the neighbours, metres; needed when ``clearance > 0``.
    share : float
        Fraction of the distance the agent takes towards a yielding neighbour (0.95 in
        the thesis); must be in [0.5, 1).
    clearance : float
        Body clearance, metres. The boundary towards a yielding neighbour stays at
        least this far from it, ``share_j <= 1 - clearance / r_j`` (never below 0.5), so
        that after eroding the cell by the same clearance a waypoint is at least twice
        that distance from the standing neighbour.

    Returns
    -------
    (M,) ndarray
        0.5 for ordinary neighbours, the (capped) ``share`` for yielding ones.

    Examples
    --------
    >>> yield_shares([False, True]).tolist()
    [0.5, 0.95]
    """
    y = np.asarray(yielding, dtype=bool).reshape(-1)
    if not 0.5 <= share < 1.0:
        raise ValueError(f"share: must be in [0.5, 1), got {share!r}")
    if not clearance >= 0.0:
        raise ValueError(f"clearance: must be non-negative, got {clearance!r}")
    out = np.full(y.shape[0], 0.5)
    if not np.any(y):
        return out
    s = np.full(y.shape[0], share)
    if clearance > 0.0:
        if distances is None:
            raise ValueError("distances: required when clearance > 0")
        r = np.asarray(distances, dtype=float).reshape(-1)
        if r.shape[0] != y.shape[0]:
            raise ValueError(f"distances: expected {y.shape[0]} values, got {r.shape[0]}")
        with np.errstate(divide="ignore"):
            s = np.maximum(0.5, np.minimum(s, 1.0 - clearance / r))
    out[y] = s[y]
    return out


@dataclass(frozen=True)
class YieldState:
    """Yielding status of one agent.

    Parameters
    ----------
    remaining : int
        Iterations left to stand still; 0 when not yielding.
    """

    remaining: int = 0

    @property
    def yielding(self) -> bool:
        """True while the agent stands still for others."""
        return self.remaining > 0


def next_yield_state(state: YieldState, *, decided: bool, period: int = 1) -> YieldState:
    """Advance the yield timer by one iteration.

    Parameters
    ----------
    state : YieldState
        State during the iteration that just ended.
    decided : bool
        Result of :func:`should_yield` for the step taken in that iteration (ignored
        while yielding, when no step is taken).
    period : int
        Iterations to stand still after deciding to yield.

    Returns
    -------
    YieldState
        State for the next iteration.

    Examples
    --------
    >>> s = next_yield_state(YieldState(), decided=True)
    >>> s.yielding, next_yield_state(s, decided=False).yielding
    (True, False)
    """
    if period < 1:
        raise ValueError(f"period: must be at least 1, got {period!r}")
    if state.remaining > 0:
        return YieldState(state.remaining - 1)
    if not decided and state.remaining == 0:
        return state  # the same value: no new record on the ticks nobody yields
    return YieldState(period if decided else 0)
