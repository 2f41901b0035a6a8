"""Car execution: following the committed plan tick by tick, switching to a cheaper leg, the speed profile."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from commflock.agents.vehicles.lowlevel.checks import PathSweeps
from commflock.agents.vehicles.lowlevel.guard import _brake, _guard
from commflock.agents.vehicles.lowlevel.paths import _advance, _cost, _direct_arc, _gear, _leg, _remaining, _speed_cap
from commflock.agents.vehicles.lowlevel.planning import _end_pose, _faces_away, _first_run, _longest_move, _replan
from commflock.agents.vehicles.lowlevel.state import ControllerState, LowLevelParams, Segment, _EPS, _pose
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar, Vehicle
from commflock.agents.vehicles.models.poses import PoseState

__all__: list[str] = []


def _current_plan(st: ControllerState, p: NDArray) -> tuple[ControllerState, list[Segment] | None]:
    """Remaining segments from the current pose; None when the closing leg is lost."""
    veh, prm = st.vehicle, st.params
    # a segment counts as driven this close to its end (the kinematic car lands on it
    # exactly unless disturbed; the dynamic one stops within a fraction of a tick)
    done_tol = (0.02 if isinstance(veh, KinematicCar) else 0.2) * prm.goal_tol
    segs = list(st.segments)
    remaining: list[Segment] = []
    while segs:
        rem = _remaining(segs[0], p)
        if rem > done_tol:
            break
        segs.pop(0)
    if segs:
        remaining.append(replace(segs[0], length=_remaining(segs[0], p)))
        remaining.extend(segs[1:])
    st = replace(st, segments=tuple(segs))
    if not segs and st.final is not None and st.mode == "maneuver":
        st = replace(st, mode="drive")
    if st.final is None:
        return st, remaining
    q = np.array(segs[-1].end) if segs else p
    d, side = st.final
    fin = _leg(q, st.waypoint, veh.r_min, d, side)
    if fin is None:
        return st, None
    if not segs:
        # the shorter turning side is free to take over near alignment
        other = _leg(q, st.waypoint, veh.r_min, d, -side)
        if other is not None and _arc_of(other) < _arc_of(fin) and _arc_of(other) < 2 * prm.resolution:
            fin, st = other, replace(st, final=(d, -side))
    return st, remaining + fin


def _arc_of(segs: list[Segment]) -> float:
    return segs[0].length if segs and abs(segs[0].curvature) > _EPS else 0.0


def _try_switch(st: ControllerState, pose: PoseState, p: NDArray, plan: list[Segment]) -> ControllerState:
    """Adopt a direct leg from here if it is feasible and clearly cheaper."""
    veh, prm = st.vehicle, st.params
    gear = plan[0].direction if plan else _gear(veh, pose)
    now = _cost(veh, prm, plan, gear) if st.mode != "approach" else math.inf
    options = []
    for d in (1, -1):
        for side in (1, -1):
            if st.final == (d, side) and not st.segments:
                continue
            fin = _leg(p, st.waypoint, veh.r_min, d, side)
            if fin is None:
                continue
            if st.turning_round and _faces_away(st, p, _end_pose(p, (None, (), None, fin))):
                continue
            cost = _cost(veh, prm, fin, gear)
            if cost < now - prm.switch_margin:
                options.append((cost, d, side, fin))
    options.sort(key=lambda o: o[0])
    moving = _gear(veh, pose)
    if moving:                         # a moving dynamic car cannot take these legs now
        options = [o for o in options if o[3][0].direction == moving
                   and _first_run(o[3]) >= veh.braking_distance(pose.speed)]
    if not options:
        return st
    sweeps = PathSweeps(st, [p] * len(options), [o[3] for o in options])
    j = sweeps.first_feasible(range(len(options)))
    if j is None:
        return st
    cost, d, side, _ = options[j]
    return replace(st, segments=(), final=(d, side), final_cost=cost, mode="drive")


def _car_step(st: ControllerState, pose: PoseState, dt: float):
    veh, prm = st.vehicle, st.params
    p = _pose(pose)
    tx, ty = st.waypoint
    dist = math.hypot(tx - p[0], ty - p[1])
    moving = abs(pose.speed) > 1e-6 and isinstance(veh, DynamicCar)
    if (dist <= prm.goal_tol or (st.mode == "arrived" and (dist <= 2.0 * prm.goal_tol or (moving and prm.carry_speed)))
            or (moving and prm.carry_speed and _passing(st, pose, p, dt))):
        st = replace(st, segments=(), final=None, mode="arrived")
        return st, _brake(st, pose, dt)
    if st.mode == "blocked":
        if not (st.retry and not moving):
            return st, _brake(st, pose, dt)
        st = replace(st, mode="idle", retry=False)     # blocked while moving: look again at rest
    if st.mode in ("idle", "arrived"):
        st = _replan(st, pose)
        if st.mode == "blocked":
            return _blocked(st, pose, dt)
    for attempt in (0, 1):
        st, plan = _current_plan(st, p)
        if plan is not None and (st.segments or st.final is None):
            st = _try_switch(st, pose, p, plan)
            st, plan = _current_plan(st, p)
        if plan:
            if prm.gentle_turns and isinstance(veh, DynamicCar) and not st.segments and st.final is not None:
                cmd = _command_for(st, pose, p, plan, dt, gentle=True)
                if _guard(st, pose, cmd, dt):
                    return st, cmd
            cmd = _command_for(st, pose, p, plan, dt)
            if _guard(st, pose, cmd, dt):
                return st, cmd
        if attempt == 0:
            # the closing leg was lost, the approach is over, or the tick is unsafe
            st = _replan(st, pose)
            if st.mode == "blocked":
                return _blocked(st, pose, dt)
    return _blocked(st, pose, dt)


def _tick_travel(veh: Vehicle, pose: PoseState, cmd, dt: float) -> float:
    """Signed distance the reference point drives along its path this tick, metres."""
    if isinstance(veh, KinematicCar):
        return veh.clip_command(cmd)[0] * dt
    return veh.travel(pose.speed, veh.clip_command(cmd)[0], dt)[0]


def _ahead(pose: PoseState, target: tuple[float, float]) -> float:
    """Distance of ``target`` ahead of the car along its heading (negative: behind), metres."""
    return math.cos(pose.theta) * (target[0] - pose.x) + math.sin(pose.theta) * (target[1] - pose.y)


def _turn_round(st: ControllerState, pose: PoseState) -> ControllerState:
    """Start turning round once the car has reversed ``reverse_budget`` and its waypoint is
    still behind it (replanning at once); stop once the waypoint is ahead and the car has
    driven forward as far as it reversed."""
    ahead = _ahead(pose, st.waypoint)
    if st.turning_round:
        # not at the first waypoint ahead: a car standing across its way (waypoint just
        # ahead, then just behind) went back to reversing and was stuck for minutes
        done = ahead > 0.0 and st.reversed_m <= 0.0
        return replace(st, turning_round=False) if done else st
    if st.reversed_m > st.params.reverse_budget and ahead < 0.0:
        return replace(st, turning_round=True, segments=(), final=None, mode="idle", retry=False)
    return st


def _passing(st: ControllerState, pose: PoseState, p: NDArray, dt: float) -> bool:
    """On the closing leg, whether the car passes the waypoint within this tick (ahead by
    at most this tick's travel, within ``pass_tol`` sideways)."""
    if st.segments or st.final is None:
        return False
    tx, ty = st.waypoint
    c, s = math.cos(p[2]), math.sin(p[2])
    along = math.copysign(1.0, pose.speed) * (c * (tx - p[0]) + s * (ty - p[1]))
    side = -s * (tx - p[0]) + c * (ty - p[1])
    return along <= abs(pose.speed) * dt and abs(side) <= st.params.pass_tol and along > -st.params.pass_tol


def _blocked(st: ControllerState, pose: PoseState, dt: float):
    """Stop and hold until a new waypoint or W (a dynamic car still moving looks again at rest)."""
    moving = isinstance(st.vehicle, DynamicCar) and abs(pose.speed) > 1e-6
    st = replace(st, segments=(), final=None, mode="blocked", retry=moving)
    return st, _brake(st, pose, dt)


def _command_for(st: ControllerState, pose: PoseState, p: NDArray, plan: list[Segment], dt: float,
                 gentle: bool = False):
    veh, prm = st.vehicle, st.params
    seg = plan[0]
    kappa = seg.curvature
    cap = _speed_cap(veh, prm, seg)
    closing = not st.segments and st.final is not None
    if closing and gentle:
        d = st.final[0]
        k_direct, length, beta = _direct_arc(p, st.waypoint, d)
        if abs(k_direct) <= veh.kappa_max * (1 + 1e-9) and abs(beta) < math.pi / 2:
            fast = veh.v_max * (1.0 if d > 0 else prm.reverse_speed)
            # the lateral acceleration of the slow minimum-radius turn, v^2 |kappa|
            lateral = (prm.turn_speed * veh.v_max) ** 2 * veh.kappa_max
            kappa = k_direct
            cap = min(fast, math.sqrt(lateral / max(abs(k_direct), _EPS)))
            plan = [Segment(d, kappa, length)]
            seg = plan[0]
    elif closing:
        # straight phase: (almost) no arc left -> the one arc through the waypoint at
        # full speed, the closed-loop form of "then straight" (a line when aligned)
        d = st.final[0]
        arc = _arc_of(plan)
        fast = veh.v_max * (1.0 if d > 0 else prm.reverse_speed)
        # the kinematic car ends its arcs exactly on a tick (each arc tick covers more
        # than half a tick at the turning speed), so only a deviation leaves less; the
        # dynamic car may overshoot an arc by up to a tick
        if isinstance(veh, KinematicCar):
            near = min(0.5 * veh.v_max * prm.turn_speed * dt, 2.0 * prm.resolution)
        else:
            near = min(fast * dt, 2.0 * prm.resolution)
        if arc <= near:
            k_direct, length, beta = _direct_arc(p, st.waypoint, d)
            if abs(k_direct) <= veh.kappa_max * (1 + 1e-9) and abs(beta) < math.pi / 2:
                kappa = k_direct
                cap = fast
                plan = [Segment(d, kappa, length)]
                seg = plan[0]
    delta = veh.steer_for(kappa)
    if isinstance(veh, KinematicCar):
        # a whole number of ticks, each slightly slower than the cap, ends the segment exactly
        ticks = max(1, math.ceil(seg.length / (cap * dt) - 1e-9))
        return (seg.direction * seg.length / (ticks * dt), delta)
    runout = 0.0
    if prm.carry_speed and closing and len(plan) == 1 and seg.direction > 0:
        # the free straight run of W beyond the waypoint: braking may end there
        end = _advance(p, seg)
        stop = veh.braking_distance(cap, prm.brake_ratio * veh.a_max)
        runout = _longest_move(st, np.array(end), Segment(1, 0.0, stop))
    return (_accel(veh, prm, pose, plan, cap, dt, runout), delta)


def _accel(veh: DynamicCar, prm: LowLevelParams, pose: PoseState, plan: list[Segment],
           cap0: float, dt: float, runout: float = 0.0) -> float:
    """Acceleration tracking the speed profile along the remaining plan (stopping
    ``runout`` metres beyond its end when the whole plan is one gear)."""
    d = plan[0].direction
    v = pose.speed
    if v * d < -1e-9:                       # moving the wrong way: brake first
        return float(np.clip(-v / dt, -veh.a_max, veh.a_max))
    u = abs(v)
    ab = prm.brake_ratio * veh.a_max
    # distance to the next stop (change of gear or the end) and speed caps on the way
    s_stop, allow, ahead = 0.0, cap0, 0.0
    for i, seg in enumerate(plan):
        if seg.direction != d:
            break
        if i > 0:
            reach = max(ahead - u * dt, 0.0)
            allow = min(allow, math.sqrt(_speed_cap(veh, prm, seg) ** 2 + 2.0 * ab * reach))
        ahead += seg.length
        s_stop = ahead
    if all(seg.direction == d for seg in plan):
        s_stop += runout
    rest = s_stop - 0.5 * u * dt
    if rest <= 0.0:
        v1 = 0.0
    else:
        v1 = 0.5 * (-ab * dt + math.sqrt((ab * dt) ** 2 + 8.0 * ab * rest))
    v1 = max(0.0, min(v1, allow, veh.v_max))
    return float(np.clip(d * (v1 - u) / dt, -veh.a_max, veh.a_max))
