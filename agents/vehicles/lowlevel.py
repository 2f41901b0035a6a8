"""Low-level controllers of the two-level architecture (thesis Fig. 4.4, §4.5.2, Fig. 4.18).

The high level hands each agent a waypoint and a safe region ``W`` (a shapely Polygon)
every planning period; the low level, called every control tick, drives the platform's
reference point to the waypoint (final heading free) while the **whole footprint stays in
W**. Every candidate motion is checked by sweeping the footprint along the predicted path
(:func:`commflock.agents.vehicles.models.swept_violation`), and a per-tick guard re-checks the motion of the
coming tick; when no motion is safe the vehicle stops (for the dynamic car: brakes as hard
as it can, steering along the safest brake path).

Controllers, chosen by the vehicle type
---------------------------------------
Holonomic disc
    Straight towards the waypoint at bounded speed; the tick's step is shortened to the
    last sample whose swept disc is inside W.
Unicycle (differential drive)
    Turn on the spot towards the waypoint, then drive along the arc through it (a straight
    line up to the heading tolerance), shortened as for the holonomic disc.
Kinematic and dynamic cars (§4.5.2)
    The shortest paths with bounded curvature are made of minimum-radius arcs and straight
    segments (Dubins), so the primary path turns towards the waypoint at ``r_min`` at a
    slow speed (``turn_speed``) and then drives straight at full speed; on the straight
    the car steers along the single arc through the waypoint, which closes the loop on
    pose errors. When the waypoint is inside the minimum turning circle or that path would
    leave W, the controller searches, cheapest first (time, plus ``gear_penalty`` per
    change between forward and reverse), among

    * the same turn-then-straight leg in reverse, or turning the other way;
    * one or two prefix moves (forward or reverse; left, straight or right, up to a
      quarter turn) followed by such a leg -- e.g. reversing with opposite steer until
      the waypoint is reachable (Fig. 4.18 c), or a three-point turn;
    * Dubins turn-straight-turn paths ending at the waypoint with a heading at which the
      footprint fits there (needed when W is tight around the waypoint);
    * a multi-point turn: alternate forward and reverse moves at opposite full steer,
      each as long as W allows, until one of the above closes;

    and commits to the first whose swept footprint stays in W (the sweeps of many
    candidates are checked at once, coarse samples first, by
    :class:`commflock.agents.vehicles.models.FootprintCheck`: the decisions are those of sweeping every
    sample of each candidate in turn, at a small fraction of the cost). While committed, it
    switches as soon as a direct leg from the current pose becomes feasible and cheaper
    ("reverse until the waypoint is reachable, then go"). If nothing reaches the waypoint,
    it follows the feasible part of the candidate ending closest to it, and stops
    (``mode = "blocked"``) when no progress is possible, holding until a new waypoint or
    W arrives. The dynamic car (acceleration input) follows the same geometric path (the
    path of a car with instantaneous steering depends only on the distance driven) with a
    speed profile bounded by ``a_max``: it brakes at ``brake_ratio * a_max`` to stop at
    every change of gear and at the waypoint, and its guard requires that after the
    coming tick a full brake at ``a_max`` along some constant steering still keeps the
    footprint in W.

Modes (:data:`MODES`): ``idle`` (nothing planned yet), ``drive`` (on the closing
turn-then-straight leg), ``maneuver`` (committed moves first), ``approach`` (the waypoint
cannot be reached: getting closer), ``arrived``, ``blocked`` (stopped; the disc robots
re-evaluate every tick, the cars hold until a new waypoint or W).

The controller is pure: :func:`lowlevel_step` maps ``(state, pose, waypoint, W, dt)`` to
``(state, command)`` with a frozen :class:`ControllerState`, so a replay re-runs it
exactly; :class:`LowLevelController` wraps it with ``plan`` / ``act``.

Examples
--------
>>> from shapely.geometry import box
>>> from commflock.agents.vehicles.models import KinematicCar, PoseState
>>> car = KinematicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0)
>>> state, pose, W = initial_state(car), PoseState(0.0, 0.0, 0.0), box(-10, -10, 10, 10)
>>> for _ in range(200):
...     state, cmd = lowlevel_step(state, pose, (3.0, 4.0), W, 0.1)
...     pose = car.step(pose, cmd, 0.1)
>>> state.mode, math.hypot(pose.x - 3.0, pose.y - 4.0) <= state.params.goal_tol
('arrived', True)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from commflock.agents.vehicles.models import (
    DynamicCar,
    FootprintCheck,
    GroundNoise,
    Holonomic,
    KinematicCar,
    PoseState,
    Unicycle,
    Vehicle,
    arc_displacement,
    swept_violation,
    wrap_angle,
)

__all__ = [
    "LowLevelParams",
    "Segment",
    "ControllerState",
    "initial_state",
    "lowlevel_step",
    "LowLevelController",
    "turn_then_straight",
    "sample_path",
    "brake_length",
    "tracking_clearance",
    "stop_run_on",
    "DRIVE_ACCEL",
    "MODES",
]

MODES = ("idle", "drive", "maneuver", "approach", "arrived", "blocked")
_EPS = 1e-9

#: how hard the world's wheels pull a body by default, m/s^2 (group param ``drive_accel``,
#: commflock.world.physics.body_specs)
DRIVE_ACCEL = 100.0


@dataclass(frozen=True)
class LowLevelParams:
    """Tuning of the low-level controllers.

    Attributes
    ----------
    goal_tol : float
        The waypoint counts as reached within this distance, metres.
    turn_speed : float
        Speed on minimum-radius arcs as a fraction of ``v_max`` (slow, "chosen not to give
        slipping", §4.5.2), in (0, 1].
    reverse_speed : float
        Speed when reversing, fraction of ``v_max``, in (0, 1].
    heading_tol : float
        Unicycle: turn on the spot until the waypoint is within this bearing, radians.
    resolution : float
        Sweep sampling: the footprint is inflated by at most this much between samples
        (a conservative margin), metres.
    tol : float
        Containment tolerance of the footprint in W, metres.
    gear_penalty : float
        Cost of each change between forward and reverse, seconds.
    maneuver_steps : int
        Number of prefix-move lengths tried, from ``r_min * pi/2 / maneuver_steps`` up to
        a quarter turn ``r_min * pi/2``.
    max_checks : int
        At most this many candidate manoeuvres are swept per replanning.
    shuffle_moves : int
        Most moves of a multi-point turn in a tight region.
    brake_ratio : float
        Dynamic car: planned braking uses this fraction of ``a_max``, in (0, 1].
    switch_margin : float
        A committed manoeuvre is abandoned for a direct leg only if that saves this much
        time, seconds (hysteresis).
    carry_speed : bool
        Dynamic car: on the closing straight, brake only as much as the free run of W
        beyond the waypoint requires instead of stopping at it, and count the waypoint
        reached when passing it (within ``pass_tol``). The car then keeps moving between
        waypoints that a high level replans faster than the car stops; the per-tick guard
        still keeps a full brake inside W. Off: stop at every waypoint (Fig. 4.18).
    pass_tol : float
        With ``carry_speed``: a waypoint passed this close sideways counts as reached,
        metres.
    ground : GroundNoise
        The uneven ground the controller is designed for (a design parameter, like the
        terrain a real car is specified for; not the world's truth). The predictions
        ignore it, so every check of a motion keeps ``ground_sigmas`` times the drift's
        standard deviation (:meth:`~commflock.agents.vehicles.models.GroundNoise.footprint_std`) over the
        distance driven from the measured pose clear of W's boundary: the per-tick guard
        along the tick and the brake after it, the planner by the bound of a brake at the
        turning speed. Default: flat ground, no margin.
    ground_sigmas : float
        How many standard deviations of ground drift the margins cover, >= 0.
    gentle_turns : bool
        Dynamic car, on the closing leg: steer along the one arc through the waypoint
        whenever it is within the steering range, at the speed whose lateral
        acceleration is that of the slow minimum-radius turn (``turn_speed`` at
        ``r_min``), instead of turning at ``r_min`` and ``turn_speed`` first. The guard
        checks it; where it fails, the planned leg is driven. Off: Fig. 4.18's leg.
    reverse_budget : float
        Cars: net distance reversed (reverse minus forward, never below 0) after which a
        car whose waypoint lies behind it *turns round*, metres; ``math.inf`` (the default):
        never (two-level cars: group param ``reverse_budget``).
        A waypoint just behind is always cheapest to reverse to, so a high level that
        keeps placing its waypoints a step behind the car (a formation after a turn)
        would have it reverse the whole way at ``reverse_speed``. While turning round,
        plans that end facing away from the waypoint cost ``turn_round_penalty`` more;
        the car turns round as soon as such a plan fits in W, and stops turning round
        once the waypoint is ahead of it and it has driven forward as far as it reversed.
    turn_round_penalty : float
        Cost added, while turning round, to each plan ending with the car facing more
        than a quarter turn away from the bearing to the waypoint, seconds.
    tracking_lag_s : float
        Cars: how late the body may follow its wheels, seconds (0: the model is exact;
        two-level cars: group param ``tracking_lag_s``, by default one physics substep
        of the scenario). Predicted from a measured pose, the body then runs up to the
        lag times the speed it loses further along the path, and its path starts turned
        by up to twice the lag's turn (:func:`tracking_clearance`); the per-tick
        guard keeps that much clearance to W's boundary along the tick and the brake
        after it, the planner that of a brake from the turning speed. Default 0.01 s:
        the world's body follows its wheels through a joint solved once per physics
        substep (10 per 0.1 s tick); measured, the footprint ended 0.4 to 0.7 times the
        resulting clearance from where the model put it, for brakes from 0.2 to 8 m/s
        at any steering (``tests/unit/test_lowlevel_tracking.py``).
    drive_accel : float
        Kinematic cars: how hard the world's wheels pull the body, m/s^2 (> 0;
        ``math.inf``: at once; two-level cars: group param ``drive_accel``, default the
        world's 100). The wheels stop at once, the body a joint's stopping distance
        ``v^2 / (2 drive_accel)`` later, beyond the lag's run-on: the guard and the
        planner keep the whole run-on of a stop (:func:`stop_run_on`). Ignored when
        ``tracking_lag_s`` is 0 (the model is exact).
    """

    goal_tol: float = 0.05
    turn_speed: float = 0.4
    reverse_speed: float = 0.25
    heading_tol: float = 0.02
    resolution: float = 0.02
    tol: float = 1e-6
    gear_penalty: float = 1.0
    maneuver_steps: int = 8
    max_checks: int = 120
    shuffle_moves: int = 8
    brake_ratio: float = 0.8
    switch_margin: float = 0.05
    carry_speed: bool = False
    pass_tol: float = 0.5
    ground: GroundNoise = GroundNoise()
    ground_sigmas: float = 3.0
    gentle_turns: bool = False
    reverse_budget: float = math.inf
    turn_round_penalty: float = 60.0
    tracking_lag_s: float = 0.01
    drive_accel: float = DRIVE_ACCEL

    def __post_init__(self) -> None:
        for name in ("goal_tol", "resolution"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0, got {value!r}")
        for name in ("turn_speed", "reverse_speed", "brake_ratio"):
            value = getattr(self, name)
            if not (0.0 < value <= 1.0):
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        if math.isnan(self.drive_accel) or self.drive_accel <= 0.0:
            raise ValueError(f"drive_accel must be > 0 (math.inf: at once), got {self.drive_accel!r}")
        if math.isnan(self.reverse_budget) or self.reverse_budget < 0.0:
            raise ValueError(f"reverse_budget must be >= 0 (math.inf: off), got {self.reverse_budget!r}")
        for name in ("heading_tol", "tol", "gear_penalty", "switch_margin", "pass_tol", "ground_sigmas",
                     "turn_round_penalty", "tracking_lag_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        for name in ("maneuver_steps", "max_checks", "shuffle_moves"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class Segment:
    """A piece of a car path: constant curvature in one gear.

    Attributes
    ----------
    direction : int
        +1 forward, -1 reverse.
    curvature : float
        Signed path curvature, 1/m (positive: centre of the turn on the car's left).
    length : float
        Length driven by the reference point, metres, >= 0.
    end : tuple of float, optional
        The pose ``(x, y, theta)`` where the segment ends, for committed segments.
    """

    direction: int
    curvature: float
    length: float
    end: tuple[float, float, float] | None = None


@dataclass(frozen=True)
class ControllerState:
    """Everything the low level remembers between ticks (immutable).

    Attributes
    ----------
    vehicle : Vehicle
        The platform model (selects the controller).
    params : LowLevelParams
    waypoint : tuple of float or None
        The waypoint in force, metres.
    region : shapely Polygon or None
        The safe region W in force.
    segments : tuple of Segment
        Committed manoeuvre moves still to drive (cars), each with its end pose.
    final : tuple of int or None
        ``(direction, side)`` of the closing turn-then-straight leg (cars); recomputed
        from the current pose once ``segments`` is empty. None while approaching a
        waypoint that cannot be reached.
    final_cost : float
        Time cost of the closing leg from the end of ``segments`` when planned, seconds.
    mode : str
        One of :data:`MODES`.
    replans : int
        Number of full replannings so far (diagnostics).
    last_command : tuple of float
        The command returned last tick.
    retry : bool
        Blocked while still moving (dynamic car): plan again once at rest.
    reversed_m : float
        Cars: net distance reversed recently (each tick adds the distance reversed and
        takes off the distance driven forward, never below 0), metres.
    turning_round : bool
        Cars: the car has reversed more than ``reverse_budget`` towards a waypoint
        behind it and prefers plans that leave it facing the waypoint.
    """

    vehicle: Vehicle
    params: LowLevelParams = field(default_factory=LowLevelParams)
    waypoint: tuple[float, float] | None = None
    region: Polygon | None = None
    segments: tuple[Segment, ...] = ()
    final: tuple[int, int] | None = None
    final_cost: float = 0.0
    mode: str = "idle"
    replans: int = 0
    last_command: tuple[float, float] = (0.0, 0.0)
    retry: bool = False
    reversed_m: float = 0.0
    turning_round: bool = False
    _ready: Any = field(default=None, compare=False, repr=False)


def initial_state(vehicle: Vehicle, params: LowLevelParams | None = None) -> ControllerState:
    """A fresh controller state for ``vehicle`` (no waypoint yet)."""
    if not isinstance(vehicle, (Holonomic, Unicycle, KinematicCar, DynamicCar)):
        raise ValueError(f"vehicle must be one of the commflock.agents.vehicles.models models, got {type(vehicle).__name__}")
    return ControllerState(vehicle=vehicle, params=params if params is not None else LowLevelParams())


def lowlevel_step(ctrl_state: ControllerState, pose_state: PoseState, waypoint: ArrayLike,
                  safe_region: Polygon, dt: float) -> tuple[ControllerState, tuple[float, float]]:
    """One control tick of the low-level controller (pure).

    Parameters
    ----------
    ctrl_state : ControllerState
        From :func:`initial_state` or the previous tick.
    pose_state : PoseState
        The measured pose (and, for the dynamic car, speed).
    waypoint : (2,) array_like
        Target of the reference point, metres. A new value triggers replanning.
    safe_region : shapely Polygon
        The region W the footprint must stay in. A new value triggers replanning.
    dt : float
        Control tick, seconds, > 0.

    Returns
    -------
    (ControllerState, command)
        The command is the vehicle model's: ``(vx, vy)``, ``(v, omega)``, ``(v, delta)``
        or ``(a, delta)``.
    """
    if not (math.isfinite(dt) and dt > 0.0):
        raise ValueError(f"dt must be a finite number > 0, got {dt!r}")
    wp = np.asarray(waypoint, dtype=float).reshape(-1)
    if wp.shape != (2,) or not np.all(np.isfinite(wp)):
        raise ValueError(f"waypoint must be two finite numbers, got {waypoint!r}")
    if not hasattr(safe_region, "geom_type") or safe_region.is_empty:
        raise ValueError("safe_region must be a non-empty shapely polygon")
    st = _accept(ctrl_state, (float(wp[0]), float(wp[1])), safe_region)
    vehicle = st.vehicle
    if isinstance(vehicle, Holonomic):
        st, cmd = _holonomic_step(st, pose_state, dt)
    elif isinstance(vehicle, Unicycle):
        st, cmd = _unicycle_step(st, pose_state, dt)
    else:
        st = _turn_round(st, pose_state)
        st, cmd = _car_step(st, pose_state, dt)
        st = replace(st, reversed_m=max(0.0, st.reversed_m - _tick_travel(vehicle, pose_state, cmd, dt)))
    cmd = (float(cmd[0]), float(cmd[1]))
    return replace(st, last_command=cmd), cmd


class LowLevelController:
    """Stateful wrapper of :func:`lowlevel_step`: ``plan`` on a new waypoint, ``act`` per tick.

    Parameters
    ----------
    vehicle : Vehicle
    params : LowLevelParams, optional
    """

    def __init__(self, vehicle: Vehicle, params: LowLevelParams | None = None) -> None:
        self._state = initial_state(vehicle, params)
        self._waypoint: tuple[float, float] | None = None
        self._region: Polygon | None = None

    @property
    def state(self) -> ControllerState:
        """The current (immutable) controller state."""
        return self._state

    def plan(self, pose_state: PoseState, waypoint: ArrayLike, safe_region: Polygon) -> None:
        """Take a new waypoint and safe region (every planning period) and plan at once."""
        wp = np.asarray(waypoint, dtype=float).reshape(2)
        self._waypoint = (float(wp[0]), float(wp[1]))
        self._region = safe_region
        st = _accept(self._state, self._waypoint, safe_region)
        if isinstance(st.vehicle, (KinematicCar, DynamicCar)) and st.mode == "idle":
            st = _replan(st, pose_state)
        self._state = st

    def act(self, pose_state: PoseState, dt: float) -> tuple[float, float]:
        """The command for the coming tick of ``dt`` seconds (stop before any ``plan``)."""
        if self._waypoint is None:
            return self._state.vehicle.stop_command(pose_state, dt)
        self._state, cmd = lowlevel_step(self._state, pose_state, self._waypoint, self._region, dt)
        return cmd


# ---------------------------------------------------------------------------------------
# bookkeeping
# ---------------------------------------------------------------------------------------
def _accept(st: ControllerState, wp: tuple[float, float], region: Polygon) -> ControllerState:
    same = (st.waypoint == wp and st.region is not None
            and (region is st.region or region.equals_exact(st.region, 0.0)))
    if same:
        return st
    ready = FootprintCheck(st.vehicle, region, st.params.tol)
    return replace(st, waypoint=wp, region=region, _ready=ready, segments=(), final=None,
                   final_cost=0.0, mode="idle", retry=False)


def _inside(st: ControllerState, poses: NDArray, margin: float = 0.0) -> int | None:
    return swept_violation(st.vehicle, poses, st.region, margin=margin, check=st._ready)


def _plan_inside(st: ControllerState, poses: NDArray, driven: NDArray | float = 0.0) -> int | None:
    """Check of a planned path: one ``resolution`` more clearance than the per-tick guard
    needs, so that a guard (sampled differently) always accepts driving the plan (and the
    :func:`_plan_margin` of each sample's distance ``driven`` along it)."""
    return _inside(st, poses, _plan_margin(st, driven))


def _noise_margin(st: ControllerState, driven: ArrayLike) -> NDArray | float:
    """Clearance for the ground drift after driving ``driven`` metres open loop (0 on flat ground)."""
    prm = st.params
    if not prm.ground.enabled:
        return 0.0
    return prm.ground_sigmas * prm.ground.footprint_std(driven, st.vehicle.reach)


#: the planner's ground margin counts a tick of up to this long before the brake, seconds
_PLAN_TICK_S = 0.2


def _plan_margin(st: ControllerState, driven: NDArray | float = 0.0) -> NDArray | float:
    """Clearance of planned paths at distances ``driven`` (metres) along them, metres.

    ``resolution``, plus what the guard will want there, up to that of a tick and a full
    brake at the turning speed: the tracking lag's (:func:`_plan_lag`) and on uneven
    ground the drift bound over the distance driven. The guard of a dynamic car wants
    that much beside its manoeuvres a little ahead of it (on straights it slows the car
    where W is tighter), and nothing at the measured pose, where a plan starts. (A margin
    that was the full one from the start left a car that the ground had put closer to a
    ditch blocked on the bridge for 335 s.)
    """
    prm, veh = st.params, st.vehicle
    v = prm.turn_speed * veh.v_max
    cap = v * _PLAN_TICK_S + (veh.braking_distance(v) if isinstance(veh, DynamicCar) else 0.0)
    margin = prm.resolution + _plan_lag(st, driven, v, cap)
    if prm.ground.enabled:
        margin = margin + _noise_margin(st, np.minimum(driven, cap))
    return margin


def _plan_lag(st: ControllerState, driven: NDArray | float, v: float, cap: float) -> NDArray | float:
    """The clearance the guard keeps for a stop from up to speed ``v`` (m/s) at full lock,
    ``driven`` metres (at most ``cap``) from the measured pose, metres.

    A dynamic car there is at most as fast as ``sqrt(2 a_max driven)`` faster than it was
    (so nothing is kept where the plan starts), and its brake's :func:`tracking_clearance`
    counts; a kinematic car changes speed at once, from ``v`` and to rest after the tick
    (twice the speed lost), over its first tick, and the whole run-on of its stop counts
    (:func:`stop_run_on`: the lag's and the joint's ``fast^2 / (2 drive_accel)``).
    """
    veh, lag = st.vehicle, st.params.tracking_lag_s
    if lag <= 0.0 or not isinstance(veh, (KinematicCar, DynamicCar)):
        return 0.0
    d = np.asarray(driven, dtype=float)
    if isinstance(veh, DynamicCar):
        fast = np.minimum(v, np.sqrt(2.0 * veh.a_max * d))
        return tracking_clearance(veh, lag, fast, 0.0, veh.kappa_max, fast * veh.kappa_max, np.minimum(d, cap))
    fast = v * np.minimum(1.0, d / (v * _PLAN_TICK_S))
    return stop_run_on(veh, lag, fast, veh.kappa_max, st.params.drive_accel, speed_lost=2.0 * fast,
                       turn_rate=fast * veh.kappa_max, distance=np.minimum(d, cap))


def _pose(p: PoseState) -> NDArray[np.float64]:
    return np.array([p.x, p.y, p.theta], dtype=float)


# ---------------------------------------------------------------------------------------
# disc robots
# ---------------------------------------------------------------------------------------
def _line_samples(p: NDArray, d: NDArray, resolution: float) -> NDArray:
    n = max(1, int(math.ceil(float(np.hypot(*d)) / (2.0 * resolution))))
    f = np.linspace(0.0, 1.0, n + 1)
    out = np.repeat(p[None, :], n + 1, axis=0)
    out[:, 0] += f * d[0]
    out[:, 1] += f * d[1]
    return out


def _safe_fraction(st: ControllerState, samples: NDArray) -> float:
    bad = _inside(st, samples)
    if bad is None:
        return 1.0
    if bad == 0:
        return 0.0
    return (bad - 1) / (samples.shape[0] - 1)


def _holonomic_step(st: ControllerState, pose: PoseState, dt: float):
    veh: Holonomic = st.vehicle
    p = _pose(pose)
    d = np.asarray(st.waypoint) - p[:2]
    dist = float(np.hypot(*d))
    if dist <= st.params.goal_tol:
        return replace(st, mode="arrived"), (0.0, 0.0)
    step = d * min(1.0, veh.v_max * dt / dist)
    f = _safe_fraction(st, _line_samples(p, step, st.params.resolution))
    if f <= 0.0:
        return replace(st, mode="blocked"), (0.0, 0.0)
    return replace(st, mode="drive"), (f * step[0] / dt, f * step[1] / dt)


def _direct_arc(p: NDArray, target: tuple[float, float], direction: int) -> tuple[float, float, float]:
    """Curvature, length and half-turn of the one arc (tangent to the heading) to target."""
    dx, dy = target[0] - p[0], target[1] - p[1]
    c, s = math.cos(p[2]), math.sin(p[2])
    xt, yt = c * dx + s * dy, -s * dx + c * dy
    d2 = xt * xt + yt * yt
    kappa = 2.0 * yt / d2 if d2 > 0 else 0.0
    beta = math.atan2(yt, direction * xt)          # bearing from the direction of travel
    d = math.sqrt(d2)
    if abs(beta) < 1e-9:
        length = d
    elif abs(math.sin(beta)) > 1e-12:
        length = d * abs(beta) / abs(math.sin(beta))   # chord d subtends 2 beta
    else:
        length = math.inf                              # straight behind: no such arc
    return kappa, length, beta


def _arc_samples(p: NDArray, s_signed: float, kappa: float, spacing: float, s_from: float = 0.0) -> NDArray:
    """Poses along one arc from signed distance s_from to s_signed."""
    n = max(1, int(math.ceil(abs(s_signed - s_from) / spacing)))
    s = np.linspace(s_from, s_signed, n + 1)
    dth = kappa * s
    dx, dy = arc_displacement(p[2], s, dth)
    return np.stack([p[0] + dx, p[1] + dy, p[2] + dth], axis=1)


def _unicycle_step(st: ControllerState, pose: PoseState, dt: float):
    veh: Unicycle = st.vehicle
    prm = st.params
    p = _pose(pose)
    tx, ty = st.waypoint
    dist = math.hypot(tx - p[0], ty - p[1])
    if dist <= prm.goal_tol:
        return replace(st, mode="arrived"), (0.0, 0.0)
    err = wrap_angle(math.atan2(ty - p[1], tx - p[0]) - p[2])
    if abs(err) > prm.heading_tol:
        # turning on the spot does not move a disc's footprint
        return replace(st, mode="drive"), (0.0, float(np.clip(err / dt, -veh.omega_max, veh.omega_max)))
    kappa, length, _ = _direct_arc(p, st.waypoint, +1)
    v = min(veh.v_max, length / dt)
    if abs(v * kappa) > veh.omega_max:
        v = veh.omega_max / abs(kappa)
    f = _safe_fraction(st, _arc_samples(p, v * dt, kappa, 2.0 * prm.resolution))
    if f <= 0.0:
        return replace(st, mode="blocked"), (0.0, 0.0)
    return replace(st, mode="drive"), (f * v, f * v * kappa)


# ---------------------------------------------------------------------------------------
# cars: geometry of paths
# ---------------------------------------------------------------------------------------
def turn_then_straight(pose: ArrayLike, target: ArrayLike, r: float, direction: int,
                       side: int) -> tuple[float, float] | None:
    """The minimum-radius turn then straight line from a pose to a point (heading free).

    Parameters
    ----------
    pose : (3,) array_like
        ``x, y, theta`` of the reference point, metres and radians.
    target : (2,) array_like
        Metres.
    r : float
        Turning radius, metres.
    direction : int
        +1 driving forward, -1 reversing.
    side : int
        +1 turning about a centre on the car's left, -1 on its right.

    Returns
    -------
    (arc, straight) or None
        Lengths driven on the arc and on the line, metres; None when the target is
        strictly inside that turning circle.

    Examples
    --------
    >>> turn_then_straight((0, 0, 0), (1, 1), 1.0, +1, +1)      # a quarter circle
    (1.5707963267948966, 0.0)
    >>> [round(v, 6) for v in turn_then_straight((0, 0, 0), (-3, 0), 1.0, -1, +1)]
    [0.0, 3.0]
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    tx, ty = float(target[0]), float(target[1])
    c, s = math.cos(th), math.sin(th)
    dx, dy = tx - x, ty - y
    X = direction * (c * dx + s * dy)
    Y = side * (-s * dx + c * dy)
    px, py = X, Y - r
    rho2 = px * px + py * py
    if rho2 < r * r * (1.0 - 1e-12):
        return None
    line = math.sqrt(max(rho2 - r * r, 0.0))
    phi = (math.atan2(py, px) + math.atan2(r, line)) % (2.0 * math.pi)
    if phi > 2.0 * math.pi - 1e-9:
        phi = 0.0
    return r * phi, line


def _advance(p, seg: Segment, s: float | None = None) -> tuple[float, float, float]:
    """Pose after driving ``s`` (default all) of ``seg`` from ``p`` (scalar arc_displacement)."""
    return _advance_by(p, seg.direction, seg.curvature, seg.length if s is None else s)


def _advance_by(p, direction: int, curvature: float, length: float) -> tuple[float, float, float]:
    ss = direction * length
    half = 0.5 * curvature * ss
    chord = ss * (math.sin(half) / half if abs(half) > 1e-8 else 1.0 - half * half / 6.0)
    mid = p[2] + half
    return (p[0] + chord * math.cos(mid), p[1] + chord * math.sin(mid), p[2] + 2.0 * half)


def _with_ends(p, segs: list[Segment]) -> tuple[tuple[Segment, ...], tuple[float, float, float]]:
    """Segments to commit to, with their end poses; arcs are split into pieces of at most a
    quarter turn so that the remaining part can be read off the heading unambiguously."""
    out = []
    p = (float(p[0]), float(p[1]), float(p[2]))
    for seg in segs:
        turn = abs(seg.curvature) * seg.length
        pieces = max(1, math.ceil(turn / (math.pi / 2.0) - 1e-9))
        piece = Segment(seg.direction, seg.curvature, seg.length / pieces)
        for _ in range(pieces):
            p = _advance(p, piece)
            out.append(Segment(piece.direction, piece.curvature, piece.length, p))
    return tuple(out), p


def _leg(p: NDArray, target, r: float, direction: int, side: int) -> list[Segment] | None:
    cs = turn_then_straight(p, target, r, direction, side)
    return None if cs is None else _Leg(direction, side / r, *cs).segments()


class _Leg(NamedTuple):
    """A turn-then-straight leg by its lengths (its segments made only when needed)."""

    direction: int
    curvature: float
    arc: float
    line: float

    def segments(self) -> list[Segment]:
        segs = []
        if self.arc > _EPS:
            segs.append(Segment(self.direction, self.curvature, self.arc))
        if self.line > _EPS:
            segs.append(Segment(self.direction, 0.0, self.line))
        return segs

    def cost(self, veh: Vehicle, prm: LowLevelParams, gear: int) -> float:
        """``_cost(veh, prm, self.segments(), gear)``, the same sums."""
        t, owe = 0.0, gear != 0 and self.direction != gear
        for length, kappa in ((self.arc, self.curvature), (self.line, 0.0)):
            if length > _EPS:
                if owe:
                    t += prm.gear_penalty
                    owe = False
                frac = prm.turn_speed if abs(kappa) > _EPS else 1.0        # as _speed_cap
                if self.direction < 0:
                    frac = min(frac, prm.reverse_speed)
                t += length / (frac * veh.v_max)
        return t

    def end(self, p) -> tuple[float, float, float]:
        """The pose at its end from ``p``, as ``_advance`` over its segments."""
        if self.arc > _EPS:
            p = _advance_by(p, self.direction, self.curvature, self.arc)
        if self.line > _EPS:
            p = _advance_by(p, self.direction, 0.0, self.line)
        return p


def _final_segments(c) -> list[Segment]:
    """The segments after the prefix of a candidate of :func:`_candidates`."""
    return c[3].segments() if isinstance(c[3], _Leg) else c[3]


def sample_path(vehicle: Vehicle, pose: ArrayLike, segments, resolution: float):
    """Poses along a car path, spaced so that no footprint point moves more than 2·resolution.

    Parameters
    ----------
    vehicle : Vehicle
    pose : (3,) array_like
        Start pose, metres and radians.
    segments : sequence of Segment
    resolution : float
        Metres.

    Returns
    -------
    poses : (N, 3) ndarray
        Including the start pose.
    seg_index : (N,) ndarray of int
        Which segment each sample lies on (-1 for the start).
    seg_s : (N,) ndarray
        Distance driven along that segment, metres.
    """
    table = _PathTable(vehicle.reach, [pose], [segments], resolution)
    return table.rows(np.arange(table.bounds[-1]))


class _PathTable:
    """The samples of many car paths (each as :func:`sample_path` has it), computed for
    any chosen rows only. Path j has rows ``bounds[j]:bounds[j + 1]``, its start first."""

    def __init__(self, reach: float, starts, paths, resolution: float) -> None:
        flat = [(j, i, seg.direction, seg.curvature, seg.length)
                for j, segments in enumerate(paths) for i, seg in enumerate(segments)]
        table = np.array(flat, dtype=float).reshape(-1, 5)
        table = table[table[:, 4] > 0.0]
        self.owner = table[:, 0].astype(np.int64)
        self.index = table[:, 1].astype(np.int64)
        self.sign, self.kappa, self.length = table[:, 2], table[:, 3], table[:, 4]
        # samples per segment: as many as keep them 2 resolution apart for every point
        spacing = 2.0 * resolution / (1.0 + reach * np.abs(self.kappa))
        self.count = np.maximum(np.ceil(self.length / spacing), 1.0).astype(np.int64)
        self.step = self.length / self.count
        self.start = np.array([(q[0], q[1], q[2]) for q in starts], dtype=float).reshape(-1, 3)
        self.bounds = np.zeros(len(paths) + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.owner, weights=self.count, minlength=len(paths)).astype(np.int64) + 1,
                  out=self.bounds[1:])
        # absolute row of each segment's first sample (its start is the row before), and
        # the rank of each segment on its path
        before = np.cumsum(self.count) - self.count
        at_path_start = np.searchsorted(self.owner, self.owner, side="left")
        self.first = self.bounds[self.owner] + 1 + before - before[at_path_start]
        rank = np.arange(self.owner.size) - at_path_start
        # distance driven on the path before each segment
        total = np.cumsum(self.length) - self.length
        self.offset = total - total[at_path_start]
        # the pose each segment starts from: the last sample of the one before
        self.seg_start = np.empty((self.owner.size, 3))
        here = self.start.copy()
        for r in range(int(rank.max()) + 1 if rank.size else 0):
            sel = np.flatnonzero(rank == r)
            self.seg_start[sel] = here[self.owner[sel]]
            here[self.owner[sel]] = self._along(sel, self.length[sel])

    def _along(self, seg: NDArray, s: NDArray) -> NDArray:
        """Poses at unsigned distances s along segments seg from their starts."""
        q = self.seg_start[seg]
        sd = self.sign[seg] * s
        dth = self.kappa[seg] * sd
        chord = sd * np.sinc(dth / (2.0 * np.pi))           # as arc_displacement
        mid = q[:, 2] + 0.5 * dth
        return np.stack([q[:, 0] + chord * np.cos(mid), q[:, 1] + chord * np.sin(mid), q[:, 2] + dth], axis=1)

    def locate(self, rows: NDArray):
        """Segment (-1 for a path start) and sample number k >= 1 on it of each row."""
        if self.owner.size == 0:
            return np.full(rows.shape, -1, dtype=np.int64), np.zeros(rows.shape, dtype=np.int64)
        seg = np.searchsorted(self.first, rows, side="right") - 1
        at = np.maximum(seg, 0)
        k = rows - self.first[at] + 1
        return np.where((seg < 0) | (k > self.count[at]), -1, seg), k

    def driven(self, rows: NDArray) -> NDArray:
        """Distance driven along its path to each of the given absolute rows, metres."""
        seg, k = self.locate(rows)
        on = seg >= 0
        out = np.zeros(rows.size)
        if on.any():
            sg, kk = seg[on], k[on]
            s = np.where(kk == self.count[sg], self.length[sg], kk.astype(float) * self.step[sg])
            out[on] = self.offset[sg] + s
        return out

    def rows(self, rows: NDArray):
        """``sample_path``'s ``(poses, seg_index, seg_s)`` at the given absolute rows."""
        seg, k = self.locate(rows)
        on = seg >= 0
        poses = np.empty((rows.size, 3))
        seg_index = np.full(rows.size, -1, dtype=np.int64)
        seg_s = np.zeros(rows.size)
        if not on.all():
            path = np.searchsorted(self.bounds, rows[~on], side="right") - 1
            poses[~on] = self.start[path]
        if on.any():
            sg, kk = seg[on], k[on]
            s = np.where(kk == self.count[sg], self.length[sg], kk.astype(float) * self.step[sg])
            poses[on] = self._along(sg, s)
            seg_index[on] = self.index[sg]
            seg_s[on] = s
        return poses, seg_index, seg_s


def _speed_cap(veh: Vehicle, prm: LowLevelParams, seg: Segment) -> float:
    frac = 1.0
    if abs(seg.curvature) > _EPS:
        frac = prm.turn_speed
    if seg.direction < 0:
        frac = min(frac, prm.reverse_speed)
    return frac * veh.v_max


def _cost(veh: Vehicle, prm: LowLevelParams, segs, gear: int) -> float:
    """Time to drive ``segs`` starting in gear ``gear`` (0: standing), seconds."""
    t = 0.0
    turn, back, v_max = prm.turn_speed, prm.reverse_speed, veh.v_max
    for seg in segs:
        length = seg.length
        if length <= 0.0:
            continue
        direction = seg.direction
        if gear != 0 and direction != gear:
            t += prm.gear_penalty
        gear = direction
        frac = turn if abs(seg.curvature) > _EPS else 1.0        # as _speed_cap
        if direction < 0:
            frac = min(frac, back)
        t += length / (frac * v_max)
    return t


def _remaining(seg: Segment, p: NDArray) -> float:
    ex, ey, eth = seg.end
    if abs(seg.curvature) > _EPS:
        return wrap_angle(eth - p[2]) / (seg.curvature * seg.direction)
    return seg.direction * ((ex - p[0]) * math.cos(p[2]) + (ey - p[1]) * math.sin(p[2]))


def _gear(veh: Vehicle, pose: PoseState) -> int:
    if isinstance(veh, DynamicCar) and abs(pose.speed) > 1e-6:
        return 1 if pose.speed > 0 else -1
    return 0


# ---------------------------------------------------------------------------------------
# cars: planning
# ---------------------------------------------------------------------------------------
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
        sweeps = _Sweeps(st, [p] * len(part), [list(c[1]) + _final_segments(c) for c in part])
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
        sweeps = _Sweeps(st, [p] * len(rest), [list(c[1]) + _final_segments(c) for c in rest])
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
    _settle(list(groups.values()))              # all first violations, one query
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
    bad = _plan_inside(st, poses, seg_s)
    if bad is None:
        return seg.length
    return float(seg_s[bad - 1]) if bad > 1 else 0.0


#: the swept check of a planned path looks at every COARSE-th sample first (of the first
#: EARLY of them, where violations mostly are, then of the rest): a violation there
#: settles the path at a fraction of the cost of all samples
_COARSE = 16
_EARLY = 8


def _ranges(lo: NDArray, hi: NDArray, step: int = 1) -> tuple[NDArray, NDArray]:
    """``np.arange(lo[i], hi[i], step)`` of all i, concatenated, and the i of each."""
    counts = np.maximum(-((lo - hi) // step), 0)
    group = np.repeat(np.arange(lo.size), counts)
    first = np.cumsum(counts) - counts
    return lo[group] + step * (np.arange(group.size) - first[group]), group


class _Sweeps:
    """Paths from given poses, checked as :func:`_plan_inside` checks their samples, lazily.

    First every ``_COARSE``-th sample of all paths (of their first ``_EARLY`` such
    samples in one query, then of the rest of the paths still clear), each footprint
    inflated by less than the swept check does (by the least travel over one sample
    interval on the path, in closed form, less far more than rounding): a violation
    there is one of the swept check too. Then, as asked (:meth:`settle`, :func:`_settle`:
    many paths in one query), the samples exactly as ``_plan_inside(st,
    sample_path(...)[0])`` has them, up to the first coarse violation: ``feasible(j)`` is
    that check passing for path j and ``first_bad(j)`` its result.
    """

    def __init__(self, st: ControllerState, starts, paths) -> None:
        veh, prm = st.vehicle, st.params
        self.check, self.reach, self.st = st._ready, veh.reach, st
        self.margin = prm.resolution
        # with a tracking lag or on uneven ground each sample's clearance grows with the
        # distance driven to it
        self.noisy = prm.ground.enabled or (prm.tracking_lag_s > 0.0 and not isinstance(veh, (Holonomic, Unicycle)))
        self.table = t = _PathTable(veh.reach, starts, paths, prm.resolution)
        n = len(paths)
        self.bad = np.full(n, -2, dtype=np.int64)       # -2 unknown, -1 feasible, else index
        self.samples: dict[int, tuple] = {}             # j -> sample_path's arrays (a prefix)
        # each sample's footprint grows by margin plus half the travel to a neighbour; the
        # travel over one sample interval of a segment is step (1 + reach |kappa|), so the
        # least of these on the path (less far more than rounding) bounds it from below
        self.grow = np.full(n, self.margin)
        if t.owner.size:
            travel = t.step * (1.0 + veh.reach * np.abs(t.kappa))
            travel = np.maximum(travel * (1.0 - 1e-7) - 1e-9, 0.0)
            firsts = np.flatnonzero(np.diff(t.owner, prepend=-1))
            self.grow[t.owner[firsts]] += 0.5 * np.minimum.reduceat(travel, firsts)
        # first coarse violation (absolute row) per path, -1 if none
        self.coarse_bad = np.full(n, -1, dtype=np.int64)
        lo, hi = t.bounds[:-1], t.bounds[1:]
        early = lo + _EARLY * _COARSE
        short = early >= hi
        self._coarse(lo, np.where(short, hi + _COARSE - 1, early), np.arange(n))
        later = np.flatnonzero((self.coarse_bad < 0) & ~short)
        self._coarse(early[later], hi[later] + _COARSE - 1, later)

    def _coarse(self, lo: NDArray, hi: NDArray, paths: NDArray) -> None:
        """Check every ``_COARSE``-th row of ``lo[i]:hi[i]`` of paths ``paths`` (a row at or
        past the end of its path made its last) and note the first violation of each."""
        if paths.size == 0:
            return
        rows, group = _ranges(lo, hi, _COARSE)
        path = paths[group]
        rows = np.minimum(rows, self.table.bounds[path + 1] - 1)
        grow = self.grow[path]
        if self.noisy:
            grow = grow + (_plan_margin(self.st, self.table.driven(rows)) - self.margin)
        fail = ~self.check.inside(self.table.rows(rows)[0], grow)
        owners, at_first = np.unique(path[fail], return_index=True)
        self.coarse_bad[owners] = rows[fail][at_first]

    def settle(self, js) -> None:
        """Find the first violation of each path of ``js``, in one query."""
        _settle([(self, js)])

    def _to_settle(self, js):
        """The poses and inflations that settle the paths ``js`` not settled yet, and the
        function taking their check's result; None if there are none."""
        js = np.array([j for j in js if self.bad[j] == -2], dtype=np.int64)
        if js.size == 0:
            return None
        lo, hi = self.table.bounds[js], self.table.bounds[js + 1]
        cb = self.coarse_bad[js]
        stop = np.where(cb >= 0, cb, hi)                  # check rows lo:stop
        end = np.minimum(hi, stop + 1)                    # sample one more: the travel after
        rows, group = _ranges(lo, end)
        poses, seg_index, seg_s = self.table.rows(rows)
        bounds = np.zeros(js.size + 1, dtype=np.int64)
        np.cumsum(end - lo, out=bounds[1:])
        margin = _plan_margin(self.st, self.table.driven(rows)) if self.noisy else self.margin
        half = _inflation(self.reach, poses, bounds, margin)
        look = np.flatnonzero(rows < stop[group])

        def settled(ok: NDArray) -> None:
            bad = look[~ok]
            first = np.full(js.size, -1, dtype=np.int64)
            owners, at = np.unique(group[bad], return_index=True)
            first[owners] = rows[bad[at]] - lo[owners]
            for i, j in enumerate(js.tolist()):
                if first[i] >= 0:
                    self.bad[j] = first[i]
                else:                                     # the coarse violation, or none
                    self.bad[j] = cb[i] - lo[i] if cb[i] >= 0 else -1
                sl = slice(bounds[i], bounds[i + 1])
                self.samples[j] = (poses[sl], seg_index[sl], seg_s[sl])

        return poses[look], half[look], settled

    def prefix(self, j: int, n: int):
        """``sample_path``'s ``(poses, seg_index, seg_s)`` of path ``j``, first n samples."""
        have = self.samples.get(j)
        if have is None or have[0].shape[0] < n:
            a = int(self.table.bounds[j])
            have = self.table.rows(np.arange(a, a + n))
        return tuple(x[:n] for x in have)

    def first_bad(self, j: int) -> int | None:
        """Index (into path j's samples) of the first violation, or None."""
        self.settle([j])
        return None if self.bad[j] == -1 else int(self.bad[j])

    def feasible(self, j: int) -> bool:
        """Whether path j keeps the swept footprint in W."""
        if self.coarse_bad[j] >= 0:
            return False
        return self.first_bad(j) is None

    def first_feasible(self, js) -> int | None:
        """The first path of ``js`` (in that order) that is feasible, or None; the paths
        that pass the coarse check are settled together."""
        survivors = [j for j in js if self.coarse_bad[j] < 0]
        self.settle(survivors)
        return next((j for j in survivors if self.bad[j] == -1), None)


def _settle(pairs) -> None:
    """:meth:`_Sweeps.settle` of several sweeps (of one controller state), in one query."""
    works = [w for w in (sw._to_settle(js) for sw, js in pairs) if w is not None]
    if not works:
        return
    ok = pairs[0][0].check.inside(np.concatenate([w[0] for w in works]),
                                  np.concatenate([w[1] for w in works]))
    at = 0
    for poses, _, settled in works:
        settled(ok[at:at + poses.shape[0]])
        at += poses.shape[0]


def _inflation(reach: float, poses: NDArray, bounds: NDArray, margin: NDArray | float) -> NDArray:
    """:func:`commflock.agents.vehicles.models.swept_inflation` of each path ``bounds[j]:bounds[j + 1]`` of
    ``poses`` (the same sums), ``margin`` one value or one per pose."""
    total = poses.shape[0]
    m = np.broadcast_to(np.asarray(margin, dtype=float), (total,))
    left = m.copy()
    right = m.copy()
    if total >= 2:
        chord = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        dth = np.abs(np.diff(poses[:, 2]))
        arc = chord / np.sinc(np.minimum(dth, 1.9 * np.pi) / (2.0 * np.pi))
        grow = np.maximum(m[:-1], m[1:]) + 0.5 * (arc + reach * dth)
        left[:-1] = grow
        right[1:] = grow
        left[bounds[1:] - 1] = m[bounds[1:] - 1]              # no interval across two paths
        right[bounds[:-1]] = m[bounds[:-1]]
    return np.maximum(left, right)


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
                sweeps = _Sweeps(st, [starts[i][1] for i, _ in paths], [c[2] for _, c in paths])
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


# ---------------------------------------------------------------------------------------
# cars: execution
# ---------------------------------------------------------------------------------------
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
    sweeps = _Sweeps(st, [p] * len(options), [o[3] for o in options])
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


def _faces_away(st: ControllerState, p: NDArray, end) -> bool:
    """Whether a plan from p ending at pose ``end`` leaves the car facing more than a
    quarter turn away from the bearing from p to the waypoint."""
    bearing = math.atan2(st.waypoint[1] - p[1], st.waypoint[0] - p[0])
    return math.cos(end[2] - bearing) < 0.0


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


def _tick_arc(veh: Vehicle, pose: PoseState, cmd, dt: float):
    """Signed-distance interval swept along the commanded arc this tick, and its curvature."""
    if isinstance(veh, KinematicCar):
        v, delta = veh.clip_command(cmd)
        return min(0.0, v * dt), max(0.0, v * dt), veh.curvature_of(delta)
    a, delta = veh.clip_command(cmd)
    s_end, _ = veh.travel(pose.speed, a, dt)
    v0 = float(np.clip(pose.speed, -veh.v_max, veh.v_max))
    pts = [0.0, s_end]
    if a != 0.0 and 0.0 < -v0 / a < dt:          # the speed changes sign within the tick
        t0 = -v0 / a
        pts.append(v0 * t0 + 0.5 * a * t0 * t0)
    return min(pts), max(pts), veh.curvature_of(delta)


def _arc_ok(st: ControllerState, p: NDArray, lo: float, hi: float, kappa: float, driven: float = 0.0,
            clearance=None) -> bool:
    """Whether the swept footprint along the arc ``lo..hi`` (signed metres) from p stays in
    W, each sample ``_noise_margin`` of ``driven`` plus its distance from p clear, and
    ``clearance(distance from p)`` (metres, of an array of metres) more if given."""
    if hi - lo <= 0.0:
        return True
    spacing = st.params.resolution / (1.0 + st.vehicle.reach * abs(kappa))
    samples = _arc_samples(p, hi, kappa, spacing, s_from=lo)
    margin = 0.0
    if st.params.ground.enabled or clearance is not None:
        dist = np.abs(np.linspace(lo, hi, samples.shape[0]))
        margin = _noise_margin(st, driven + dist)
        if clearance is not None:
            margin = margin + clearance(dist)
    return _inside(st, samples, margin) is None


def brake_length(vehicle: DynamicCar, speed: float, dt: float) -> float:
    """Signed distance a full brake from ``speed`` (m/s) drives, metres.

    Discrete braking (``a = -v/dt`` in the last tick of ``dt`` seconds) runs at most
    ``a_max dt^2 / 8`` further than the continuous ``v^2 / (2 a_max)``.
    """
    v = float(np.clip(speed, -vehicle.v_max, vehicle.v_max))
    if v == 0.0:
        return 0.0
    return math.copysign(vehicle.braking_distance(v) + vehicle.a_max * dt * dt / 8.0, v)


def tracking_clearance(vehicle: Vehicle, lag_s: float, speed_from: ArrayLike, speed_to: ArrayLike,
                       curvature: float, turn_rate: float, distance: ArrayLike) -> NDArray[np.float64]:
    """How far the body's footprint may be from the model's prediction, metres.

    A body that follows its wheels up to ``lag_s`` late trails the model's position by
    up to the lag times its speed, but turns with its wheels. Predicted from a measured
    pose, it therefore (a) runs up to ``lag_s |speed_from - speed_to|`` further along the
    path than the model, which moves a footprint point by up to ``1 + reach |curvature|``
    times that, and (b) moves along a path that starts turned against its heading, the
    whole predicted path turned about the measured pose: a point ``distance`` along it is
    that angle times the distance off. The angle is taken as twice the lag's turn,
    ``2 lag_s turn_rate``: the body's velocity points where its heading was a lag ago
    (in the world: exactly one substep's turn when sensed), and it moves on it for up to
    another lag before the wheels' direction is renewed (measured: the first tick of a
    brake from 8 m/s at full lock moved the body sideways as a path turned by 1.5 times
    the lag's turn).

    Parameters
    ----------
    vehicle : Vehicle
        The model (its :attr:`~commflock.agents.vehicles.models.Vehicle.reach`).
    lag_s : float
        The body's lag behind its wheels, seconds.
    speed_from, speed_to : float or array_like
        Signed speed at the measured pose and at the predicted point, m/s.
    curvature : float
        Path curvature at the point, 1/m.
    turn_rate : float
        Bound on the turn rate at the measured pose, rad/s.
    distance : float or array_like
        Distance driven from the measured pose to the point, metres.

    Returns
    -------
    ndarray
        Metres (broadcast over the array arguments).

    Examples
    --------
    >>> car = DynamicCar(4.6, 2.2, 3.3, 0.6, v_max=8.0, a_max=2.0)
    >>> # a straight brake from 8 m/s to rest runs on at most 8 cm for a 0.01 s lag
    >>> round(float(tracking_clearance(car, 0.01, 8.0, 0.0, 0.0, 0.0, 16.0)), 3)
    0.08
    """
    lost = np.abs(np.asarray(speed_from, dtype=float) - np.asarray(speed_to, dtype=float))
    turned = 2.0 * abs(turn_rate) * np.asarray(distance, dtype=float)
    return lag_s * (lost * (1.0 + vehicle.reach * abs(curvature)) + turned)


def stop_run_on(vehicle: Vehicle, lag_s: float, speed: ArrayLike, curvature: float, drive_accel: float, *,
                speed_lost: ArrayLike | None = None, turn_rate: ArrayLike | None = None,
                distance: ArrayLike = 0.0) -> NDArray[np.float64]:
    """How far a kinematic car's body may run on beyond the model when it stops, metres.

    The model stops at once; the world's body follows its wheels up to ``lag_s`` late
    (:func:`tracking_clearance` of the stop) and is pulled by a joint that changes its
    velocity by at most ``drive_accel``, so it runs on a further ``v^2 / (2 drive_accel)``
    for a stop from speed ``v``. Measured in the pymunk world (4.6 x 2.2 m car, 100
    m/s^2): 10, 30, 100 and 210 mm from 1, 2, 4 and 6 m/s at any steering; this bound
    there is 15, 40, 120 and 240 mm straight (``tests/unit/test_twolevel_kinematic_lag.py``).
    The one formula of a kinematic car's stop: its claim (:func:`commflock.agents.vehicles.twolevel.lag_clearance`),
    the per-tick guard and the planner's margin use it.

    Parameters
    ----------
    vehicle : Vehicle
        The kinematic car's model (its reach turns the lag's run-on along a curved path
        into the footprint's).
    lag_s : float
        How late the body follows its wheels, seconds (``tracking_lag_s``).
    speed : float or array_like
        Speed the body stops from, m/s (its sign does not matter).
    curvature : float
        Path curvature there, 1/m.
    drive_accel : float
        How hard the wheels pull the body, m/s^2 (> 0; ``math.inf``: no joint term).
    speed_lost, turn_rate, distance : float or array_like, optional
        As :func:`tracking_clearance`'s ``|speed_from - speed_to|``, ``turn_rate`` and
        ``distance`` (m/s, rad/s, metres) for a stop predicted ``distance`` metres ahead
        of the measured pose; default ``|speed|``, ``|speed curvature|`` and 0: a stop
        at the measured pose.

    Returns
    -------
    ndarray
        The run-on, metres, one per element of the broadcast ``speed``, ``speed_lost``,
        ``turn_rate`` and ``distance``.

    Examples
    --------
    >>> car = KinematicCar(4.6, 2.2, 3.3, 0.6, v_max=6.0)
    >>> round(float(stop_run_on(car, 0.01, 6.0, 0.0, 100.0)), 3)     # 0.06 + 36 / 200
    0.24
    >>> round(float(stop_run_on(car, 0.01, 1.0, 0.0, 100.0)), 3)     # fig4.16's speed: 0.01 + 0.005
    0.015
    """
    v = np.abs(np.asarray(speed, dtype=float))
    lost = v if speed_lost is None else speed_lost
    turn = v * abs(curvature) if turn_rate is None else turn_rate
    return tracking_clearance(vehicle, lag_s, lost, 0.0, curvature, turn, distance) + v * v / (2.0 * drive_accel)


def _turn_rate(st: ControllerState, speed: float, kappa: float) -> float:
    """Bound on the turn rate at the measured pose, rad/s: the body turned along the last
    command's curvature and turns along ``kappa`` now (1/m)."""
    last = st.vehicle.curvature_of(st.last_command[1])
    return abs(speed) * max(abs(kappa), abs(last))


def _brake_ok(st: ControllerState, pose: PoseState, dt: float, delta: float, driven: float = 0.0,
              measured: PoseState | None = None) -> bool:
    """Whether a full brake from ``pose`` along steering ``delta`` keeps the footprint in W,
    with the ground's margin of ``driven`` metres more and the :func:`tracking_clearance`
    of a prediction from ``measured`` (default: ``pose``; the tick before the brake
    drove ``driven`` metres from it)."""
    veh = st.vehicle
    s = brake_length(veh, pose.speed, dt)
    kappa = veh.curvature_of(delta)
    clearance = None
    lag = st.params.tracking_lag_s
    if lag > 0.0:
        start = pose if measured is None else measured
        v_b = float(np.clip(pose.speed, -veh.v_max, veh.v_max))
        turn = _turn_rate(st, max(abs(start.speed), abs(v_b)), kappa)

        def clearance(dist: NDArray) -> NDArray:
            # the speed left after braking ``dist`` metres at a_max
            v = np.copysign(np.sqrt(np.maximum(v_b * v_b - 2.0 * veh.a_max * dist, 0.0)), v_b)
            return tracking_clearance(veh, lag, start.speed, v, kappa, turn, driven + dist)

    return _arc_ok(st, _pose(pose), min(0.0, s), max(0.0, s), kappa, driven, clearance)


def _brake_steer(st: ControllerState, pose: PoseState, dt: float, prefer=()) -> float | None:
    """A steering angle along which a full brake from ``pose`` keeps the footprint in W."""
    veh: DynamicCar = st.vehicle
    for delta in (*prefer, 0.0, veh.delta_max, -veh.delta_max):
        if _brake_ok(st, pose, dt, delta):
            return delta
    return None


def _guard(st: ControllerState, pose: PoseState, cmd, dt: float) -> bool:
    """Whether the coming tick stays in W (and, for the dynamic car, whether after it a
    full brake keeping the commanded steering still keeps the footprint in W), keeping
    the :func:`tracking_clearance` of the body's lag (``tracking_lag_s``); a kinematic
    car keeps the whole run-on of a stop at the tick's end (:func:`stop_run_on`, with the
    joint's ``v^2 / (2 drive_accel)``), growing from nothing at the measured pose.

    The brake must be along the *commanded* steering, not just some steering: at the
    next replanning that brake path is the car's claim (:func:`commflock.agents.vehicles.twolevel.brake_claim`),
    which its neighbours estimate from the heading change they sense, so it has to be
    inside the region the car drove in.
    """
    veh, lag = st.vehicle, st.params.tracking_lag_s
    lo, hi, kappa = _tick_arc(veh, pose, cmd, dt)
    if isinstance(veh, KinematicCar):
        clearance = None
        if lag > 0.0 and hi - lo > 0.0:
            v = veh.clip_command(cmd)[0]
            fast = max(abs(pose.speed), abs(v))
            turn = _turn_rate(st, fast, kappa)
            # the body may still run on at the measured speed, and after a stop at the
            # tick's end at this one: their sum, growing from nothing at the measured pose.
            # The joint slows the body from at most the faster of the two (slowing to v
            # in the tick, then to rest, runs on no further than stopping from it)
            run_on = abs(pose.speed - v) + abs(v)
            span = hi - lo
            pull = st.params.drive_accel

            def clearance(dist: NDArray) -> NDArray:
                f = dist / span
                return stop_run_on(veh, lag, fast * f, kappa, pull, speed_lost=run_on * f, turn_rate=turn,
                                   distance=dist)

        return _arc_ok(st, _pose(pose), lo, hi, kappa, clearance=clearance)
    # a dynamic car's speed changes by a_max dt at most in the tick: its lag there is
    # checked where the brake after it starts
    if not _arc_ok(st, _pose(pose), lo, hi, kappa):
        return False
    # on uneven ground the brake's margin counts the tick driven before it
    return _brake_ok(st, veh.step(pose, cmd, dt), dt, veh.clip_command(cmd)[1], max(-lo, hi), measured=pose)


def _brake(st: ControllerState, pose: PoseState, dt: float) -> tuple[float, float]:
    """Stop; the dynamic car brakes along a steering whose brake path stays in W."""
    veh = st.vehicle
    if not isinstance(veh, DynamicCar) or abs(pose.speed) < 1e-12:
        return veh.stop_command(pose, dt)
    a = veh.stop_command(pose, dt)[0]
    last = st.last_command[1]
    delta = _brake_steer(st, pose, dt, prefer=(last,))
    return (a, last if delta is None else delta)
