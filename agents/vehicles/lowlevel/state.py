"""The low level's tuning, its path pieces and the state it carries between ticks (frozen)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle, Vehicle
from commflock.agents.vehicles.models.poses import GroundNoise, PoseState

__all__ = ["LowLevelParams", "Segment", "ControllerState", "initial_state", "DRIVE_ACCEL", "MODES"]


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
        standard deviation (:meth:`~commflock.agents.vehicles.models.poses.GroundNoise.footprint_std`) over the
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


def _pose(p: PoseState) -> NDArray[np.float64]:
    return np.array([p.x, p.y, p.theta], dtype=float)
