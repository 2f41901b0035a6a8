"""Where relay robots stand: the gap between two groups of nodes, slots along it, the safe step.

Rule (docs/behaviors.md, "Relays in a tunnel"):

1. **the gap** (:func:`gap_ends`): of each group's nodes not known to have failed, the one
   nearest the other group's live nodes (their centroid) is that group's end;
2. **slots** (:func:`slots`): ``m`` relays stand evenly spaced on the segment between the
   two ends, the relay of rank r (0 nearest group A) at ``a + (r + 1) / (m + 1) (b - a)``.
   Under the log-distance path loss of §2.4 the mean SNR of a hop falls with its length,
   so equal hops maximise the weakest hop's planned SNR (:func:`planned_hop_snr_db`, with
   the shadowing's margin); the real field, multipath at both ends, is then sampled
   there (§3.2, :mod:`commflock.agents.station.sampling`);
   In a bore that bends (a relay's ``path``, the bore's centre line), the slots are chosen
   on that line instead (:func:`path_slots`): of the points every ``step_m`` along it
   between the two ends, the m that minimise the sum over the hops of ``1 / SNR`` planned
   with the map's walls (the total transmit power that gives every hop the same SNR): on a
   straight line this is even spacing again (``d^n`` is convex), round a corner it puts a
   relay where both legs are in sight, since a hop through the rock pays ``wall_loss_db``
   per wall;
3. **the safe step** (:func:`safe_step`): a step is cut short so that the robot stays in
   its Voronoi cell shrunk by its radius and a margin (the bisector with every sensed
   body, the flocking safe region of §4.2 without the obstacles term): two robots that
   each keep to their own cell never touch, and static nodes never move out of theirs.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray

from commflock.bus.walls import walls_crossed

__all__ = ["ROBOT_TX_POWER_DBM", "gap_ends", "slots", "planned_hop_snr_db", "hop_snr_db", "relays_needed", "path_slots", "path_relays_needed",
           "path_waypoint", "safe_step", "best_sample"]

#: a robot's transmit power [dBm]: the radio's robot-to-robot links send at the CC2420's full power
ROBOT_TX_POWER_DBM = 0.0

#: a planned-SNR function: rows of end points (M, 2), (M, 2) [m] -> planned SNR (M,) [dB]
HopSnr = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64]]


def gap_ends(group_a: dict[int, tuple[float, float]], group_b: dict[int, tuple[float, float]],
             failed: set[int]) -> tuple[int, int] | None:
    """The ids of the last live node of each group towards the other (None if a group has none).

    Ties go to the smaller id.

    >>> a = {0: (2.0, 0.0), 1: (8.0, 0.0), 2: (14.0, 0.0)}
    >>> b = {3: (20.0, 0.0), 4: (26.0, 0.0)}
    >>> gap_ends(a, b, failed={2, 3})
    (1, 4)
    """
    live_a = {i: p for i, p in group_a.items() if i not in failed}
    live_b = {i: p for i, p in group_b.items() if i not in failed}
    if not live_a or not live_b:
        return None

    def nearest(own: dict[int, tuple[float, float]], other: dict[int, tuple[float, float]]) -> int:
        c = np.mean(np.array(list(other.values())), axis=0)
        return min(own, key=lambda i: (math.hypot(own[i][0] - c[0], own[i][1] - c[1]), i))

    return nearest(live_a, live_b), nearest(live_b, live_a)


def slots(a: ArrayLike, b: ArrayLike, m: int) -> NDArray[np.float64]:
    """``(m, 2)`` evenly spaced points strictly between a and b [m], rank 0 nearest a.

    >>> slots((0.0, 0.0), (9.0, 0.0), 2).tolist()
    [[3.0, 0.0], [6.0, 0.0]]
    """
    pa, pb = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    f = np.arange(1, m + 1, dtype=float)[:, None] / (m + 1)
    return pa + f * (pb - pa)


def planned_hop_snr_db(hop_m: float, *, tx_power_dbm: float, pl0_db: float, exponent: float,
                       noise_floor_dbm: float, shadowing_std_db: float = 0.0, margin_sigmas: float = 1.0) -> float:
    """The SNR [dB] a hop of ``hop_m`` metres is planned with: log-distance path loss (§2.4.1)
    less ``margin_sigmas`` shadowing standard deviations (a path's shadowing is the mean of
    its two ends', so its deviation is ``sigma / sqrt(2)`` for ends decorrelated).

    >>> round(planned_hop_snr_db(10.0, tx_power_dbm=0.0, pl0_db=40.0, exponent=4.0, noise_floor_dbm=-95.0), 6)
    15.0
    """
    d = max(hop_m, 0.1)
    return (tx_power_dbm - pl0_db - 10.0 * exponent * math.log10(d) - noise_floor_dbm
            - margin_sigmas * shadowing_std_db / math.sqrt(2.0))


def hop_snr_db(pa: ArrayLike, pb: ArrayLike, *, pl0_db: float, exponent: float, noise_floor_dbm: float,
               margin_db: float = 0.0, walls: tuple = (), wall_loss_db: float = 0.0,
               tx_power_dbm: float = ROBOT_TX_POWER_DBM) -> NDArray[np.float64]:
    """The planned SNR [dB] of hops a[i]–b[i] [m]: log-distance path loss (§2.4.1) less
    ``wall_loss_db`` per wall of ``walls`` crossed (multi-wall model) and ``margin_db``.

    >>> hop_snr_db([[0.0, 0.0]], [[10.0, 0.0]], pl0_db=40.0, exponent=4.0, noise_floor_dbm=-95.0).tolist()
    [15.0]
    """
    a, b = np.asarray(pa, dtype=float).reshape(-1, 2), np.asarray(pb, dtype=float).reshape(-1, 2)
    d = np.maximum(np.hypot(*(a - b).T), 0.1)
    snr = tx_power_dbm - pl0_db - 10.0 * exponent * np.log10(d) - noise_floor_dbm - margin_db
    if wall_loss_db > 0.0:
        snr = snr - wall_loss_db * walls_crossed(a, b, walls)
    return snr


def relays_needed(gap_m: float, required_snr_db: float, *, max_relays: int = 10, **budget: float) -> int | None:
    """The fewest relays whose equal hops over ``gap_m`` [m] all plan an SNR of at least
    ``required_snr_db`` (:func:`planned_hop_snr_db`; ``budget`` its keywords); None beyond ``max_relays``.

    >>> relays_needed(24.0, 15.0, tx_power_dbm=0.0, pl0_db=40.0, exponent=4.0, noise_floor_dbm=-95.0)
    2
    """
    for m in range(0, max_relays + 1):
        if planned_hop_snr_db(gap_m / (m + 1), **budget) >= required_snr_db:
            return m
    return None


def _path_points(path: ArrayLike, a: ArrayLike, b: ArrayLike, step_m: float) -> NDArray[np.float64]:
    """a, the points every ``step_m`` (or less) along ``path`` between a's and b's projections, then b."""
    line = shapely.LineString(np.asarray(path, dtype=float))
    sa, sb = line.project(shapely.Point(a)), line.project(shapely.Point(b))
    n = max(2, math.ceil(abs(sb - sa) / step_m))
    inner = [line.interpolate(sa + (sb - sa) * i / n) for i in range(1, n)]
    return np.array([tuple(map(float, a))] + [(q.x, q.y) for q in inner] + [tuple(map(float, b))])


def _best_chain(pts: NDArray[np.float64], m: int, snr_db: HopSnr) -> tuple[list[int], float]:
    """Indices of the m intermediate points minimising the sum of 1 / SNR over the m + 1 hops
    (dynamic programming over ordered points), and the weakest hop's planned SNR [dB]."""
    n = len(pts)
    i, j = np.triu_indices(n, k=1)
    snr = np.full((n, n), -np.inf)
    snr[i, j] = snr_db(pts[i], pts[j])
    inv = 10.0 ** (-snr / 10.0)
    cost = np.full((m + 2, n), np.inf)
    back = np.zeros((m + 2, n), dtype=int)
    cost[0, 0] = 0.0
    for h in range(1, m + 2):
        for q in range(1, n):
            total = cost[h - 1, :q] + inv[:q, q]
            back[h, q] = int(np.argmin(total))
            cost[h, q] = total[back[h, q]]
    chain = [n - 1]
    for h in range(m + 1, 0, -1):
        chain.append(back[h, chain[-1]])
    chain.reverse()
    weakest = min(float(snr[u, v]) for u, v in zip(chain[:-1], chain[1:]))
    return chain[1:-1], weakest


def path_slots(path: ArrayLike, a: ArrayLike, b: ArrayLike, m: int, *, snr_db: HopSnr,
               step_m: float = 0.5) -> NDArray[np.float64]:
    """``(m, 2)`` slots [m] on ``path`` between the gap's ends a and b, rank 0 nearest a.

    Of the points every ``step_m`` along the path, the m that minimise the sum over the
    m + 1 hops (a, slots, b) of ``10^(-SNR/10)``, SNR planned by ``snr_db``.

    >>> flat = lambda p, q: 55.0 - 40.0 * np.log10(np.maximum(np.hypot(*(p - q).T), 0.1))
    >>> path_slots([[0.0, 1.5], [30.0, 1.5]], (0.0, 0.6), (24.0, 0.6), 2, snr_db=flat).tolist()
    [[8.0, 1.5], [16.0, 1.5]]
    """
    pts = _path_points(path, a, b, step_m)
    chain, _ = _best_chain(pts, m, snr_db)
    return pts[chain]


def path_relays_needed(path: ArrayLike, a: ArrayLike, b: ArrayLike, required_snr_db: float, *, snr_db: HopSnr,
                       max_relays: int = 6, step_m: float = 0.5) -> int | None:
    """The fewest relays whose :func:`path_slots` plan gives every hop at least ``required_snr_db``
    (None beyond ``max_relays``): :func:`relays_needed` for a bore with walls and bends."""
    pts = _path_points(path, a, b, step_m)
    for m in range(0, max_relays + 1):
        if _best_chain(pts, m, snr_db)[1] >= required_snr_db:
            return m
    return None


def path_waypoint(path: ArrayLike, position: ArrayLike, goal: ArrayLike, *, tolerance_m: float) -> tuple[float, float]:
    """Where to head for next [m] to reach ``goal`` along ``path``: its first vertex between the
    robot's and the goal's projections (farther than ``tolerance_m``), else the goal itself.

    >>> path_waypoint([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]], (2.0, 0.0), (10.0, 6.0), tolerance_m=0.1)
    (10.0, 0.0)
    """
    pts = np.asarray(path, dtype=float)
    line = shapely.LineString(pts)
    s0, s1 = line.project(shapely.Point(position)), line.project(shapely.Point(goal))
    arcs = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    ahead = [k for k in range(len(pts)) if min(s0, s1) < arcs[k] < max(s0, s1)]
    if ahead:
        k = ahead[0] if s1 > s0 else ahead[-1]
        if math.dist(pts[k], position) > tolerance_m:
            return float(pts[k][0]), float(pts[k][1])
    return float(goal[0]), float(goal[1])


def safe_step(position: ArrayLike, step: ArrayLike, others: ArrayLike, *, radius_m: float,
              margin_m: float) -> NDArray[np.float64]:
    """The longest part ``alpha * step`` (alpha in [0, 1]) that keeps the robot in its shrunk Voronoi cell.

    The cell's constraint for a body at q: ``(x - (p + q) / 2) · n <= -(radius_m + margin_m)``
    with ``n = (q - p) / |q - p|``. A robot already closer than that does not move towards q.

    Parameters
    ----------
    position : (2,) array_like
        The robot's position p [m].
    step : (2,) array_like
        The step it wants [m].
    others : (M, 2) array_like
        Sensed bodies' positions [m].
    radius_m, margin_m : float
        The robot's radius and the clearance kept beyond it [m].

    Examples
    --------
    >>> safe_step((0.0, 0.0), (2.0, 0.0), [[2.0, 0.0]], radius_m=0.1, margin_m=0.0).tolist()
    [0.9, 0.0]
    """
    p, u = np.asarray(position, dtype=float), np.asarray(step, dtype=float)
    q = np.asarray(others, dtype=float).reshape(-1, 2)
    alpha = 1.0
    for qi in q:
        gap = qi - p
        dist = float(np.hypot(*gap))
        if dist < 1e-12:
            continue
        n = gap / dist
        towards = float(u @ n)
        if towards <= 0.0:
            continue
        room = dist / 2.0 - (radius_m + margin_m)
        alpha = min(alpha, max(0.0, room) / towards)
    return alpha * u


def best_sample(readings: list[float]) -> int:
    """Index of the best reading (the first of equals): the §3.2 'best' strategy.

    >>> best_sample([-80.0, -70.0, -70.0])
    1
    """
    return int(np.argmax(np.asarray(readings, dtype=float)))
