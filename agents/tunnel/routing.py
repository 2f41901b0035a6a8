"""Hop-by-hop routing over measured links: beacons, PRR estimates, most-delivering distance vectors.

Every node (a static sensor or a relay robot) broadcasts a beacon every
``beacon_period_ticks``: one frame per destination, carrying its route metric to it (-1:
no route). A node estimates the packet reception ratio of each neighbour's link from the
beacon frames it heard over the last ``window_ticks``,

``PRR_j = frames heard from j / (D × beacon rounds in the window)``:

the PRR of frames *from* j, which by reciprocity of the channel (§2.4.2, the link budget
is symmetric in its two ends) is the PRR of frames *to* j in expectation, so no reverse
report is needed. Links below ``min_prr`` are not used.

Link cost: ``c_j = -ln PRR_j + hop_cost``. Data frames get one try (no acknowledgement),
so a route delivers the product of its hops' PRRs; the sum of ``-ln PRR`` is minus the log
of that product, and the least sum is the most-delivering route. ``hop_cost`` (0.1 by
default, ``-ln 0.905``) makes every hop cost something: an extra hop is taken only when it
lifts the route's delivery by about 10 %, and metrics grow by at least that along a route,
which the loop rule below needs. It is also the slack that rule leaves a next hop's metric
to rise by estimation noise before the route is refused (a 40-frame window resolves a PRR
to 0.025, so a clean link's ``-ln PRR`` wanders by about 0.05). (ETX, ``1 / PRR``, counts
the tries a retrying link spends; without retries it prefers one long lossy hop to two
clean ones.)

Route metric (distance vector, Bellman–Ford): ``m(d) = 0`` at d itself, else
``min_j c_j + m_j(d)`` over the neighbours whose advert for d is fresh (heard within the
window); the tie rule is the smaller metric, then the smaller neighbour id, so every run
picks the same route. A metric above ``max_metric`` is no route (it bounds counting to
infinity).

Loops: a neighbour is a *feasible* next hop only if its advertised metric is strictly
below the node's feasibility distance FD(d), the smallest metric it advertised since it
last had no route for d (Babel's feasibility condition, RFC 8966 §2.4): with stale adverts
a node cannot pick a neighbour that routes through it, since that neighbour's metric is at
least the node's own plus ``hop_cost``. The current next hop's adverts are taken whatever
their metric (the route follows its successor): a loop needs a switch to a neighbour, and
every switch is checked, while FD stays at most every metric the node advertised. A node
that has had no route for d for a whole window resets FD(d) to infinity and accepts any
route again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

__all__ = ["RoutingParams", "RoutingState", "prr_estimates", "link_cost", "update_routes", "beacon_due", "beacon"]

_INF = math.inf


@dataclass(frozen=True)
class RoutingParams:
    """The routing constants every node of a scenario shares.

    Parameters
    ----------
    destinations : tuple of int
        The sinks routes are kept to (agent ids).
    beacon_period_ticks : int
        A beacon round every this many ticks (from tick 0).
    window_ticks : int
        The PRR estimate's window and an advert's lifetime, ticks.
    min_prr : float
        Links with an estimated PRR below this are not used.
    max_metric : float
        A route metric above this counts as no route.
    hop_cost : float
        What every hop adds to the metric besides ``-ln PRR`` (> 0).
    """

    destinations: tuple[int, ...]
    beacon_period_ticks: int = 1
    window_ticks: int = 25
    min_prr: float = 0.2
    max_metric: float = 30.0
    hop_cost: float = 0.1


@dataclass(frozen=True)
class RoutingState:
    """What a node knows of its neighbours and routes (never written to: steps copy).

    ``heard``: neighbour -> ticks at which a beacon frame from it arrived (one entry per
    frame, within the window); ``adverts``: (neighbour, destination) -> (metric, tick heard);
    ``rssi``: neighbour -> RSSI of its newest beacon [dBm]; ``routes``: destination ->
    (metric, next hop) or absent; ``fd``: destination -> feasibility distance;
    ``lost_since``: destination -> first tick without a route.
    """

    heard: dict[int, tuple[int, ...]] = field(default_factory=dict)
    adverts: dict[tuple[int, int], tuple[float, int]] = field(default_factory=dict)
    rssi: dict[int, float] = field(default_factory=dict)
    routes: dict[int, tuple[float, int]] = field(default_factory=dict)
    fd: dict[int, float] = field(default_factory=dict)
    lost_since: dict[int, int] = field(default_factory=dict)


def beacon_due(k: int, params: RoutingParams) -> bool:
    """Whether tick k is a beacon round."""
    return k % params.beacon_period_ticks == 0


def _rounds(k: int, params: RoutingParams) -> int:
    """Beacon rounds whose frames arrive in the window (k - W, k]: a beacon of tick t arrives at t + 1."""
    lo = max(1, k - params.window_ticks + 1)
    p = params.beacon_period_ticks
    return sum(1 for t in range(lo, k + 1) if (t - 1) % p == 0)


def prr_estimates(state: RoutingState, k: int, params: RoutingParams) -> dict[int, float]:
    """Each neighbour's estimated PRR at tick k: frames heard over frames sent in the window.

    >>> p = RoutingParams(destinations=(9,), window_ticks=4)
    >>> prr_estimates(RoutingState(heard={3: (2, 4)}), 4, p)
    {3: 0.5}
    """
    expected = len(params.destinations) * _rounds(k, params)
    if expected == 0:
        return {}
    return {j: min(1.0, sum(1 for t in ts if t > k - params.window_ticks) / expected)
            for j, ts in sorted(state.heard.items())}


def link_cost(prr: float, hop_cost: float) -> float:
    """A link's cost in the route metric: ``-ln prr + hop_cost`` (inf at a PRR of 0).

    >>> round(link_cost(0.5, 0.1), 6)
    0.793147
    """
    return -math.log(prr) + hop_cost if prr > 0.0 else _INF


def update_routes(state: RoutingState, k: int, me: int, beacons: tuple[tuple[int, int, float, float], ...],
                  params: RoutingParams) -> RoutingState:
    """The node's state after the beacon frames that arrived for tick k.

    Parameters
    ----------
    state : RoutingState
        Before tick k.
    k : int
        Tick.
    me : int
        This node's id.
    beacons : tuple of (sender, destination, metric, RSSI [dBm])
        The beacon frames that arrived for tick k (metric -1: the sender has no route).
    params : RoutingParams
        The shared constants.

    Returns
    -------
    RoutingState
        With the frames counted, stale entries dropped and the routes recomputed.
    """
    horizon = k - params.window_ticks
    heard = {j: tuple(t for t in ts if t > horizon) for j, ts in state.heard.items()}
    adverts = {key: v for key, v in state.adverts.items() if v[1] > horizon}
    rssi = dict(state.rssi)
    for sender, dest, metric, level in beacons:
        if sender == me:
            continue
        heard[sender] = heard.get(sender, ()) + (k,)
        adverts[(sender, dest)] = (float(metric), k)
        rssi[sender] = float(level)
    heard = {j: ts for j, ts in heard.items() if ts}
    fresh = RoutingState(heard=heard, adverts=adverts, rssi=rssi)
    prr = prr_estimates(fresh, k, params)
    routes: dict[int, tuple[float, int]] = {}
    fd, lost = dict(state.fd), dict(state.lost_since)
    for d in params.destinations:
        if d == me:
            routes[d] = (0.0, me)
            continue
        bound = fd.get(d, _INF)
        successor = state.routes.get(d, (0.0, -1))[1]
        best: tuple[float, int] | None = None
        for (j, dest), (metric, _) in sorted(adverts.items()):
            p = prr.get(j, 0.0)
            if dest != d or metric < 0.0 or p < params.min_prr or not (metric < bound or j == successor):
                continue
            cost = link_cost(p, params.hop_cost) + metric
            if cost <= params.max_metric and (best is None or (cost, j) < best):
                best = (cost, j)
        if best is None:
            lost.setdefault(d, k)
            if k - lost[d] >= params.window_ticks:
                fd.pop(d, None)
        else:
            routes[d] = best
            lost.pop(d, None)
            fd[d] = min(fd.get(d, _INF), best[0])
    return replace(fresh, routes=routes, fd=fd, lost_since=lost)


def beacon(state: RoutingState, params: RoutingParams) -> tuple[tuple[int, float], ...]:
    """The beacon's entries: (destination, metric) for every destination, -1 where there is no route."""
    return tuple((d, state.routes[d][0] if d in state.routes else -1.0) for d in params.destinations)
