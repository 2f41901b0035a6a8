"""Car path planning: the candidate paths to the waypoint, cheapest first, and the first whose sweep stays in W."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from commflock.agents.vehicles.lowlevel.checks import PathSweeps, plan_inside, settle_sweeps
from commflock.agents.vehicles.lowlevel.paths import (
    _Leg,
    _advance,
    _cost,
    _final_segments,
    _gear,
    _leg,
    _with_ends,
    sample_path,
    turn_then_straight,
)
from commflock.agents.vehicles.lowlevel.state import ControllerState, LowLevelParams, Segment, _EPS, _pose
from commflock.agents.vehicles.models.bodies import DynamicCar, Vehicle
from commflock.agents.vehicles.models.poses import PoseState, wrap_angle

__all__: list[str] = []


def _dubins_csc(p: NDArray, goal: NDArray, r: float, direction: int) -> list[list[Segment]]:
    """Turn-straight-turn paths (Dubins' LSL, RSR, LSR, RSL) from pose p to pose goal.

    For ``direction = -1`` the car reverses along the path: it is planned forward for the
    car turned around, and each arc's curvature flips sign in the car's frame.
    """
    words = _dubins_words_to(p, goal[:2], (goal[2],), r, direction)[0]
    return [_dubins_segments(word, r, direction) for word in words]


def _dubins_words_to(p, target, headings, r: float, direction: int) -> list[list[tuple]]:
    """For each of ``headings``: ``(s1, s2, turn1, line, turn2)`` of each path of
    :func:`_dubins_csc` from p to ``target`` with that heading, in its order (the turning
    senses, the two turns in radians, the straight in metres)."""
    th0 = p[2] + math.pi if direction < 0 else p[2]
    two_pi = 2.0 * math.pi
    starts = [(s1, (p[0] - s1 * r * math.sin(th0), p[1] + s1 * r * math.cos(th0))) for s1 in (1, -1)]
    words = []
    for h in headings:
        th1 = h + math.pi if direction < 0 else h
        sin1, cos1 = math.sin(th1), math.cos(th1)
        ends = [(s2, (target[0] - s2 * r * sin1, target[1] + s2 * r * cos1)) for s2 in (1, -1)]
        out = []
        for s1, c1 in starts:
            for s2, c2 in ends:
                dx, dy = c2[0] - c1[0], c2[1] - c1[1]
                dist = math.hypot(dx, dy)
                phi = math.atan2(dy, dx)
                if s1 == s2:
                    psi, line = phi, dist
                else:
                    if dist < 2.0 * r:
                        continue
                    psi = phi + s1 * math.asin(2.0 * r / dist)
                    line = math.sqrt(max(dist * dist - 4.0 * r * r, 0.0))
                out.append((s1, s2, (s1 * (psi - th0)) % two_pi, line, (s2 * (th1 - psi)) % two_pi))
        words.append(out)
    return words


def _dubins_segments(word, r: float, direction: int) -> list[Segment]:
    s1, s2, a1, line, a2 = word
    return [Segment(direction, kappa * direction, length)
            for length, kappa in ((r * a1, s1 / r), (line, 0.0), (r * a2, s2 / r)) if length > _EPS]


def _dubins_costs(veh: Vehicle, prm: LowLevelParams, q, target, headings, r: float, gear: int) -> list:
    """``(cost, word, direction)`` of the Dubins paths from q to ``target`` with each of
    ``headings`` (for each heading forward then reverse, each in :func:`_dubins_csc`'s
    order), the cost ``_cost`` of ``_dubins_segments(word, r, direction)``, the same sums."""
    words = {d: _dubins_words_to(q, target, headings, r, d) for d in (1, -1)}
    rates = {}
    for d in (1, -1):                                  # as _speed_cap on arcs and straights
        arc = prm.turn_speed if 1.0 / r > _EPS else 1.0
        line = 1.0
        if d < 0:
            arc, line = min(arc, prm.reverse_speed), min(line, prm.reverse_speed)
        rates[d] = (arc * veh.v_max, line * veh.v_max, gear != 0 and d != gear)
    out = []
    for k in range(len(headings)):
        for d in (1, -1):
            arc, line, shift = rates[d]
            for word in words[d][k]:
                t, owe = 0.0, shift
                for length, rate in ((r * word[2], arc), (word[3], line), (r * word[4], arc)):
                    if length > _EPS:
                        if owe:
                            t += prm.gear_penalty
                            owe = False
                        t += length / rate
                out.append((t, word, d))
    return out


def _candidates(veh, prm, p: NDArray, target, gear: int, lead: tuple[Segment, ...] = (),
                goal_headings=()):
    """All manoeuvre candidates from pose p: (cost, prefix, final, fin, final_cost), ``fin``
    the closing leg (a :class:`_Leg`) or none (``[]``), see :func:`_final_segments`.

    Besides turn-then-straight legs (after zero, one or two prefix moves), Dubins
    turn-straight-turn paths to the waypoint with each heading of ``goal_headings`` are
    included (as committed moves, ``final = None``): they matter where only some headings
    fit the footprint at the waypoint.
    """
    r = veh.r_min
    km = 1.0 / r
    out = []

    def add(prefix: tuple[Segment, ...], q) -> None:
        before = _cost(veh, prm, prefix, gear)
        g = prefix[-1].direction if prefix else gear
        for d in (1, -1):
            for side in (1, -1):
                cs = turn_then_straight(q, target, r, d, side)
                if cs is None:
                    continue
                fin = _Leg(d, side / r, *cs)
                fc = fin.cost(veh, prm, g)
                # a small tie-break prefers fewer moves among equally fast paths
                total = before + fc + 1e-3 * len(prefix)
                out.append((total, prefix, (d, side), fin, fc))

    base = lead
    q0 = np.array(lead[-1].end) if lead else p
    add(base, q0)
    for h in goal_headings:
        goal = np.array([target[0], target[1], h])
        for d in (1, -1):
            for path in _dubins_csc(q0, goal, r, d):
                segs, _ = _with_ends(q0, path)
                total = _cost(veh, prm, base + segs, gear) + 1e-3 * (len(segs) + 1)
                out.append((total, base + segs, None, [], 0.0))
    k = prm.maneuver_steps
    lengths = [r * (math.pi / 2.0) * (i + 1) / k for i in range(k)]
    coarse = lengths[1::2] if k > 1 else lengths
    for d1 in (1, -1):
        for k1 in (km, 0.0, -km):
            for l1 in lengths:
                s1, q1 = _with_ends(q0, [Segment(d1, k1, l1)])
                add(base + s1, q1)
        for k1 in (km, -km):
            for l1 in coarse:
                s1, q1 = _with_ends(q0, [Segment(d1, k1, l1)])
                for k2 in (km, 0.0, -km):
                    for l2 in coarse:
                        s2, q2 = _with_ends(q1, [Segment(-d1, k2, l2)])
                        add(base + s1 + s2, q2)
    return out


def _first_run(segs) -> float:
    """Length driven before the first change of gear."""
    total, gear = 0.0, None
    for seg in segs:
        if gear is not None and seg.direction != gear:
            break
        gear = seg.direction
        total += seg.length
    return total


def _replan(st: ControllerState, pose: PoseState) -> ControllerState:
    """Full replanning from the current pose (cars)."""
    veh, prm = st.vehicle, st.params
    p = _pose(pose)
    target = st.waypoint
    gear = _gear(veh, pose)
    headings = _fitting_headings(st, target)
    cands = []
    if isinstance(veh, DynamicCar) and gear != 0:
        stop_len = veh.braking_distance(pose.speed)
        for c in _candidates(veh, prm, p, target, gear, goal_headings=headings):
            segs = list(c[1]) + _final_segments(c)
            if segs and segs[0].direction == gear and _first_run(segs) >= stop_len:
                cands.append(c)
        kappa_now = veh.curvature_of(st.last_command[1])
        brake_len = veh.braking_distance(pose.speed, prm.brake_ratio * veh.a_max)
        lead, _ = _with_ends(p, [Segment(gear, kappa_now, brake_len)])
        cands += _candidates(veh, prm, p, target, gear, lead, goal_headings=headings)
    else:
        cands = _candidates(veh, prm, p, target, gear, goal_headings=headings)
    if st.turning_round:
        cands = [(c[0] + prm.turn_round_penalty, *c[1:]) if _faces_away(st, p, _end_pose(p, c)) else c
                 for c in cands]
    cands.sort(key=lambda c: c[0])

    # cheap necessary test first: the footprint where each candidate ends must be in W
    ok = np.zeros(0, dtype=bool)
    if cands:
        ends = np.array([_end_pose(p, c) for c in cands])
        ok = st._ready.inside(ends)
    # the cheapest candidates first, a few at a time (each batch swept coarse samples
    # first): the first feasible one in cost order is the plan
    good = [c for c, g in zip(cands, ok) if g][:prm.max_checks]
    tried = []
    done, batch = 0, 1
    while done < len(good):
        part = good[done:done + batch]
        sweeps = PathSweeps(st, [p] * len(part), [list(c[1]) + _final_segments(c) for c in part])
        j = sweeps.first_feasible(range(len(part)))
        if j is not None:
            c = part[j]
            mode = "maneuver" if c[1] else "drive"
            return replace(st, segments=c[1], final=c[2], final_cost=c[4], mode=mode,
                           replans=st.replans + 1)
        tried += [(c, sweeps, j) for j, c in enumerate(part)]
        done += len(part)
        batch = min(4 * batch, 32)
    # in tight regions: a multi-point turn (shuffle) until a closing leg fits
    if gear == 0:
        found = _shuffle(st, p, target, headings)
        if found is not None:
            moves, final, fcost = found
            return replace(st, segments=moves, final=final, final_cost=fcost, mode="maneuver",
                           replans=st.replans + 1)
    # nothing reaches the waypoint: follow the feasible part that ends closest to it
    # (also the cheapest candidates whose end is outside W)
    rest = [c for c, g in zip(cands, ok) if not g][:12]
    if rest:
        sweeps = PathSweeps(st, [p] * len(rest), [list(c[1]) + _final_segments(c) for c in rest])
        sweeps.settle([j for j in range(len(rest)) if sweeps.coarse_bad[j] < 0])
        tried += [(c, sweeps, j) for j, c in enumerate(rest) if not sweeps.feasible(j)]
    best = _closest_truncation(st, pose, p, tried)
    if best is None:
        return replace(st, segments=(), final=None, mode="blocked", replans=st.replans + 1)
    segs, _ = _with_ends(p, best)
    return replace(st, segments=segs, final=None, final_cost=0.0, mode="approach",
                   replans=st.replans + 1)


def _closest_truncation(st: ControllerState, pose: PoseState, p: NDArray, tried) -> list[Segment] | None:
    """Of the infeasible candidates ``tried`` (``(candidate, sweeps, j)`` in order), the
    feasible part that ends closest to the waypoint (the first of equals), if that is
    closer than now by ``goal_tol``."""
    veh, prm = st.vehicle, st.params
    target = st.waypoint
    gear = _gear(veh, pose)
    groups: dict[int, tuple] = {}
    for _, sweeps, j in tried:
        groups.setdefault(id(sweeps), (sweeps, []))[1].append(j)
    settle_sweeps(list(groups.values()))              # all first violations, one query
    best, best_d = None, math.hypot(target[0] - p[0], target[1] - p[1]) - prm.goal_tol
    for c, sweeps, j in tried:
        bad = sweeps.first_bad(j)
        if bad <= 1:
            continue
        segs = list(c[1]) + _final_segments(c)
        poses, seg_idx, seg_s = sweeps.prefix(j, bad)
        last = bad - 1
        trunc = list(segs[: seg_idx[last]])
        trunc.append(replace(segs[seg_idx[last]], length=float(seg_s[last])))
        if isinstance(veh, DynamicCar) and gear != 0 and _first_run(trunc) < veh.braking_distance(pose.speed):
            continue
        d = math.hypot(target[0] - poses[last, 0], target[1] - poses[last, 1])
        if d < best_d:
            best, best_d = trunc, d
    return best


def _fitting_headings(st: ControllerState, target, count: int = 24) -> list[float]:
    """Headings (of ``count`` evenly spaced) at which the footprint fits at the waypoint,
    when some but not all do; empty otherwise (then the plain legs suffice or nothing fits)."""
    hs = np.linspace(-math.pi, math.pi, count, endpoint=False)
    poses = np.column_stack([np.full(count, target[0]), np.full(count, target[1]), hs])
    ok = st._ready.inside(poses, st.params.resolution)
    if ok.all() or not ok.any():
        return []
    return [float(h) for h in hs[ok]]


def _longest_move(st: ControllerState, q: NDArray, seg: Segment) -> float:
    """Longest feasible part of ``seg`` driven from ``q``, metres."""
    poses, _, seg_s = sample_path(st.vehicle, q, [seg], st.params.resolution)
    bad = plan_inside(st, poses, seg_s)
    if bad is None:
        return seg.length
    return float(seg_s[bad - 1]) if bad > 1 else 0.0


def _shuffle(st: ControllerState, p: NDArray, target, goal_headings=()):
    """A multi-point turn: alternate forward and reverse moves at full, opposite steer.

    Each move turns the heading the same way and is driven as far as W allows (at most a
    quarter turn); from a third, two thirds and the end of each move the closing legs (and
    Dubins paths to the fitting ``goal_headings``) are tried, cheapest first. Returns
    ``(moves, final, final_cost)`` or None.
    """
    veh, prm = st.vehicle, st.params
    r = veh.r_min
    bearing = wrap_angle(math.atan2(target[1] - p[1], target[0] - p[0]) - p[2])
    senses = (1, -1) if bearing >= 0 else (-1, 1)
    min_move = 4.0 * prm.resolution
    for sense in senses:
        for first in (1, -1):
            q, moves, gear = p, (), first
            done, blocked = 0, False
            while done < prm.shuffle_moves and not blocked:
                # a few moves ahead, then the closing paths from a third, two thirds and
                # the end of each, swept together (the first feasible in that order wins)
                starts = []
                for _ in range(min(_SHUFFLE_AHEAD, prm.shuffle_moves - done)):
                    done += 1
                    move = Segment(gear, sense * gear / r, r * math.pi / 2.0)
                    length = _longest_move(st, q, move)
                    if length < min_move:
                        blocked = True
                        break
                    for frac in (1.0 / 3.0, 2.0 / 3.0, 1.0):
                        part, qq = _with_ends(q, [replace(move, length=frac * length)])
                        starts.append((moves + part, qq, _closings(st, qq, target, gear, goal_headings)))
                    seg, q = _with_ends(q, [replace(move, length=length)])
                    moves = moves + seg
                    gear = -gear
                paths = [(i, c) for i, (_, _, closing) in enumerate(starts) for c in closing]
                if not paths:
                    continue
                sweeps = PathSweeps(st, [starts[i][1] for i, _ in paths], [c[2] for _, c in paths])
                found = sweeps.first_feasible(range(len(paths)))
                if found is not None:
                    i, (fcost, final, fin) = paths[found]
                    before, qq, _ = starts[i]
                    if final is None:
                        path, _ = _with_ends(qq, fin)
                        return before + path, None, 0.0
                    return before, final, fcost
    return None


#: shuffle moves planned ahead before their closing paths are swept together
_SHUFFLE_AHEAD = 4


def _closings(st: ControllerState, q, target, gear: int, goal_headings) -> list[tuple]:
    """The 12 cheapest closing paths from q, ``(cost, final, segments)`` by cost: the
    turn-then-straight legs (``final = (direction, side)``) and the Dubins paths to the
    fitting ``goal_headings`` (``final = None``)."""
    veh, prm = st.vehicle, st.params
    r = veh.r_min
    closing = []
    for d in (1, -1):
        for side in (1, -1):
            fin = _leg(q, target, r, d, side)
            if fin is not None:
                closing.append((_cost(veh, prm, fin, gear), (d, side), fin))
    if goal_headings:
        closing += [(cost, None, (word, d))
                    for cost, word, d in _dubins_costs(veh, prm, q, target, goal_headings, r, gear)]
    closing.sort(key=lambda c: c[0])
    return [c if c[1] is not None else (c[0], None, _dubins_segments(c[2][0], r, c[2][1]))
            for c in closing[:12]]


def _end_pose(p, c) -> tuple[float, float, float]:
    q = c[1][-1].end if c[1] else (p[0], p[1], p[2])
    if isinstance(c[3], _Leg):
        return c[3].end(q)
    for seg in c[3]:
        q = _advance(q, seg)
    return q


def _faces_away(st: ControllerState, p: NDArray, end) -> bool:
    """Whether a plan from p ending at pose ``end`` leaves the car facing more than a
    quarter turn away from the bearing from p to the waypoint."""
    bearing = math.atan2(st.waypoint[1] - p[1], st.waypoint[0] - p[0])
    return math.cos(end[2] - bearing) < 0.0
