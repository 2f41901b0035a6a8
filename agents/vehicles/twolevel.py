"""The two-level architecture of Fig. 4.4 (§4.2.4, §4.5.2).

The high level (flocking, formation, ...) replans every ``plan_period_s`` of clock time
and hands a waypoint and its safe region W to the low level, which drives the vehicle
every control tick (:mod:`commflock.agents.vehicles.lowlevel`) keeping its whole footprint inside W. W is the
unshrunk region ``V_i ∩ L_i ∩ S_i``: regions of different agents are disjoint, so
footprints that stay inside them cannot touch.

What a car holds at a replanning is its **claim**: its footprint swept along a full brake
that keeps the steering of its last command (:func:`brake_claim`), grown by the margin or,
if more, by the lag clearance (:func:`claim_growth`); a kinematic car's is its footprint
grown by the run-on of a stop. The low level's per-tick guard keeps that brake path inside
the region it drove in. Neighbours estimate a car's claim from two sensed poses, grown by
the estimation error bounds (:func:`neighbour_claim`), so the estimate contains the true
one; each car's region is ``(W ∪ own claim) - neighbours' estimated claims``, and the
regions of all cars stay disjoint while each contains its owner's footprint and brake
path. Why, and the bounds: docs/behaviors.md, Vehicles under two levels.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, ClassVar

import numpy as np
import shapely
from shapely.geometry import Polygon

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
from commflock.agents.vehicles.lowlevel.state import DRIVE_ACCEL, ControllerState, LowLevelParams, initial_state
from commflock.agents.vehicles.lowlevel.stopping import brake_length, stop_run_on, tracking_clearance
from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle, Vehicle
from commflock.agents.vehicles.models.poses import GroundNoise, PoseState, arc_displacement, wrap_angle
from commflock.bus.scenario import GroupSpec
from commflock.bus.settings import TwoLevelSettings
from commflock.bus.vehicles import VehicleKind, VehicleSpec

__all__ = ["TwoLevel", "TwoLevelMemory", "vehicle_model", "design_ground", "needs_two_levels", "brake_claim",
           "lag_clearance", "claim_growth", "neighbour_claim", "claim_radius", "claim_reach", "goal_tolerance",
           "model_of", "plan_period",
           "CMD_KIND", "DRIVE_ACCEL"]

#: curvature error of a path estimated from two sensed poses one tick apart, 1/m (the
#: world's car follows (4.16) up to pymunk's joint: measured below 0.009 on fig4.20). These
#: bounds are for flat ground; the ground a car is designed for adds its own (Ground)
KAPPA_ERROR = 0.012
#: speed error of ``chord / dt`` against the speed now, beyond ``a_max dt / 2``, m/s
SPEED_ERROR = 0.05
#: extra growth of an estimated claim, metres (covers differently sampled sweeps)
SAMPLING_SLACK = 0.02
#: largest distance between the footprints a brake claim samples along its path, metres
_SPACING = 0.5

#: the world's command kind for each vehicle of the scenario
CMD_KIND = {VehicleKind.DISC: "velocity", VehicleKind.UNICYCLE: "unicycle", VehicleKind.KINEMATIC_CAR: "car",
            VehicleKind.DYNAMIC_CAR: "accel"}


def vehicle_model(ctx: AgentContext) -> Any:
    """The :mod:`commflock.agents.vehicles.models` model of the agent's group (the
    group's :class:`~commflock.bus.vehicles.VehicleSpec`, as the world's body)."""
    return model_of(ctx.group.vehicle_spec)


def model_of(v: VehicleSpec) -> Any:
    """The :mod:`commflock.agents.vehicles.models` model of a resolved vehicle."""
    if v.kind == VehicleKind.DISC:
        return Holonomic(radius=v.radius_m, v_max=v.v_max)
    if v.kind == VehicleKind.UNICYCLE:
        return Unicycle(radius=v.radius_m, v_max=v.v_max, omega_max=v.omega_max)
    if v.kind == VehicleKind.KINEMATIC_CAR:
        return KinematicCar(length=v.length_m, width=v.width_m, wheelbase=v.wheelbase_m, delta_max=v.delta_max_rad,
                            v_max=v.v_max)
    return DynamicCar(length=v.length_m, width=v.width_m, wheelbase=v.wheelbase_m, delta_max=v.delta_max_rad,
                      v_max=v.v_max, a_max=v.a_max)


@dataclass(frozen=True)
class Ground:
    """The uneven ground a car's claims are designed for: a noise level and a confidence.

    Attributes
    ----------
    noise : GroundNoise
        Expected standard deviations of the terrain (per square-root metre driven).
    sigmas : float
        Standard deviations of drift the claims and margins cover.
    """

    noise: GroundNoise = GroundNoise()
    sigmas: float = 3.0

    @property
    def enabled(self) -> bool:
        return self.noise.enabled and self.sigmas > 0.0

    def drift(self, driven: Any, reach: float) -> Any:
        """Bound on a footprint point's drift after driving ``driven`` metres open loop, metres."""
        return self.sigmas * self.noise.footprint_std(driven, reach)


FLAT = Ground()


def design_ground(settings: TwoLevelSettings) -> Ground:
    """The ground a group is designed for, from its two-level settings (metres, radians per sqrt(m)).

    ``ground_position_std``, ``ground_heading_std`` (default 0: flat) and
    ``ground_sigmas`` (default 3) are design parameters, as an engineer would specify the
    terrain a car must cope with; the world's own ``[world.ground_noise]`` is not read.
    """
    noise = GroundNoise(position_std=settings.ground_position_std, heading_std=settings.ground_heading_std)
    return Ground(noise, settings.ground_sigmas)


def brake_claim(vehicle: Vehicle, pose: tuple[float, float, float], speed: float, curvature: float,
                dt: float, *, grow: float = 0.0, spacing: float = _SPACING, ground: Ground = FLAT) -> Polygon:
    """The footprint swept while braking as hard as possible at constant curvature.

    Parameters
    ----------
    vehicle : Vehicle
        The car model (a :class:`~commflock.agents.vehicles.models.bodies.DynamicCar` brakes over a distance;
        any other vehicle stops at once and claims its footprint).
    pose : (x, y, theta)
        Metres, radians.
    speed : float
        Signed speed along the heading, m/s (negative: reversing).
    curvature : float
        Path curvature kept while braking, 1/m.
    dt : float
        Control tick, seconds (the discrete brake's overrun, see
        :func:`commflock.agents.vehicles.lowlevel.stopping.brake_length`).
    grow : float
        Outward growth of every footprint, metres.
    spacing : float
        Largest distance between footprint samples along the path, metres; the hull of
        consecutive samples covers the sweep between them.
    ground : Ground
        Each footprint also grows by the ground's drift bound over the distance braked
        to it (the brake is open loop: its prediction ignores the ground).

    Returns
    -------
    shapely Polygon

    Examples
    --------
    >>> car = DynamicCar(4.0, 2.0, 2.5, 0.6, v_max=8.0, a_max=2.0)
    >>> front = car.outline[:, 0].max()                # 3.25 m ahead of the rear axle
    >>> # 4^2 / (2 * 2) + 2 * 0.01 / 8 beyond the front
    >>> round(float(brake_claim(car, (0.0, 0.0, 0.0), 4.0, 0.0, 0.1).bounds[2] - front), 4)
    4.0025
    """
    x, y, theta = (float(v) for v in pose)
    s_end = brake_length(vehicle, speed, dt) if isinstance(vehicle, DynamicCar) else 0.0
    n = 1 + math.ceil(abs(s_end) * (1.0 + vehicle.reach * abs(curvature)) / spacing)
    s = np.linspace(0.0, s_end, n)
    dx, dy = arc_displacement(theta, s, curvature * s)
    poses = np.column_stack([x + dx, y + dy, theta + curvature * s])
    # between samples h apart a footprint point runs on a circle of radius <= 1/|k| + reach,
    # at most (|k| + reach k^2) h^2 / 8 outside the chord the hull takes
    h = abs(s_end) / max(n - 1, 1)
    k = abs(curvature)
    inflate = grow + (k + vehicle.reach * k * k) * h * h / 8.0
    if ground.enabled:
        inflate = inflate + ground.drift(s, vehicle.reach)
    corners = vehicle.footprint_coords(poses, inflate)
    if n == 1:
        return Polygon(corners[0])
    pairs = np.concatenate([corners[:-1], corners[1:]], axis=1)
    return shapely.union_all(shapely.convex_hull(shapely.multipoints(pairs)))


def lag_clearance(vehicle: Vehicle, lag_s: float, speed: float, curvature: float, dt: float, *,
                  drive_accel: float = DRIVE_ACCEL) -> float:
    """Bound of :func:`~commflock.agents.vehicles.lowlevel.stopping.tracking_clearance` over a full brake, metres.

    The body follows its wheels up to ``lag_s`` late, so braking to rest it may end up
    this far from the model's brake path (the bound at the end of the brake, where the
    speed lost and the distance driven are largest, holds along all of it). Speed and
    curvature are clipped to the car's bounds, as the world clips them. The bound grows
    with ``|speed|`` and ``|curvature|``, so bounds on a neighbour's speed and curvature
    bound its clearance.

    A kinematic car's brake has length 0: its wheels stop at once, but the joint that
    pulls its body (commflock.world.physics) changes the body's velocity by at most
    ``drive_accel`` and a substep late, so the body runs on a lag's travel plus
    ``v^2 / (2 drive_accel)`` (:func:`~commflock.agents.vehicles.lowlevel.stopping.stop_run_on`, which the low
    level's guard keeps too; measured in the world, from 6 m/s at any steering: 0.21 m;
    the lag alone bounds 0.06 m straight). The dynamic car's speed changes by
    far less than the joint can follow in a substep: its lag alone counts.

    Parameters
    ----------
    vehicle : Vehicle
        The car model (a :class:`~commflock.agents.vehicles.models.bodies.DynamicCar` or
        :class:`~commflock.agents.vehicles.models.bodies.KinematicCar`; anything else: 0).
    lag_s : float
        The body's lag behind its wheels, seconds (``tracking_lag_s``; 0: no clearance).
    speed : float
        Signed speed the brake starts from, m/s.
    curvature : float
        Path curvature kept while braking, 1/m.
    dt : float
        Control tick, seconds.
    drive_accel : float
        How hard the wheels pull the body, m/s^2 (group param ``drive_accel``; only the
        kinematic car's stop depends on it).

    Returns
    -------
    float
        Metres.

    Examples
    --------
    >>> car = DynamicCar(4.6, 2.2, 3.3, 0.6, v_max=8.0, a_max=2.0)
    >>> round(lag_clearance(car, 0.01, 8.0, 0.0, 0.1), 3)     # straight: the lag's travel
    0.08
    >>> kin = KinematicCar(4.6, 2.2, 3.3, 0.6, v_max=6.0)
    >>> round(lag_clearance(kin, 0.01, 6.0, 0.0, 0.1), 3)     # 0.06 + 36 / 200
    0.24
    """
    if not isinstance(vehicle, (KinematicCar, DynamicCar)) or lag_s <= 0.0:
        return 0.0
    v = abs(float(np.clip(speed, -vehicle.v_max, vehicle.v_max)))
    k = min(abs(float(curvature)), vehicle.kappa_max)
    if isinstance(vehicle, KinematicCar):
        return float(stop_run_on(vehicle, lag_s, v, k, drive_accel))
    s = abs(brake_length(vehicle, v, dt))
    return float(tracking_clearance(vehicle, lag_s, v, 0.0, k, v * k, s))


def claim_growth(vehicle: Vehicle, margin: float, lag_s: float, speed: float, curvature: float,
                 dt: float, *, drive_accel: float = DRIVE_ACCEL) -> float:
    """How far a car's claim grows beyond its swept footprint, metres.

    At least the margin, and at least the :func:`lag_clearance` of the brake: the region
    must hold the brake path grown by the lag for the car to brake in it, and the claim
    is what a car keeps when its neighbours' claims cut its region.

    Parameters
    ----------
    vehicle : Vehicle
        The car model.
    margin : float
        ``footprint_margin_m``, metres.
    lag_s : float
        The body's lag behind its wheels, seconds.
    speed : float
        Signed speed, m/s.
    curvature : float
        Curvature of the brake, 1/m.
    dt : float
        Control tick, seconds.
    drive_accel : float
        How hard the wheels pull the body, m/s^2 (see :func:`lag_clearance`).

    Examples
    --------
    >>> kin = KinematicCar(1.6, 0.8, 1.0, 0.6, v_max=1.0)      # fig4.16's cars
    >>> claim_growth(kin, 0.05, 0.01, 1.0, kin.kappa_max, 0.1)  # 1 m/s: the margin
    0.05
    """
    return max(float(margin), lag_clearance(vehicle, lag_s, speed, curvature, dt, drive_accel=drive_accel))


def neighbour_claim(vehicle: Vehicle, pose: tuple[float, float, float],
                    before: tuple[float, float, float] | None, dt: float, *, grow: float = 0.0,
                    ground: Ground = FLAT, lag_s: float = 0.0, drive_accel: float = DRIVE_ACCEL) -> Polygon:
    """A superset of a neighbour's :func:`brake_claim`, from its pose now and one tick ago.

    The chord between the two sensed positions gives the speed (the speed now is within
    ``a_max dt / 2`` of ``chord / dt``, plus :data:`SPEED_ERROR`) and, with the heading
    change, the curvature of its last command (within :data:`KAPPA_ERROR`); the claim is
    swept at the upper speed bound and at the curvature and its two error bounds. With no
    earlier pose the neighbour may be moving at ``v_max`` in any direction.

    The neighbour grows its own claim by :func:`claim_growth` (the margin or its brake's
    lag clearance); the estimate grows by the growth at the upper speed bound and the
    largest curvature of the band, which bounds it (:func:`lag_clearance` grows with
    both), plus :data:`SAMPLING_SLACK`.

    A kinematic car claims its footprint grown by the run-on of a stop from its speed
    (:func:`lag_clearance`); its speed is not estimated, so the estimate is its footprint
    grown by that growth at ``v_max`` and ``kappa_max``, the largest it can be. Other
    vehicles (discs, unicycles) claim their footprint grown by the margin.

    On uneven ground (``ground``, the terrain the cars are designed for) the last tick's
    drift blurs the chord, which widens both error bounds (:func:`_speed_bound`,
    :func:`_kappa_error`), and the neighbour's own claim grows by the drift over its
    brake, so this one grows by as much; a wide curvature band is swept at more
    curvatures, close enough that the footprints of neighbouring sweeps overlap.

    Parameters
    ----------
    vehicle : Vehicle
        The neighbour's model.
    pose, before : (x, y, theta)
        Its sensed pose now and one tick earlier (None: not sensed then), metres, radians.
    dt : float
        Tick, seconds.
    grow : float
        The neighbour's margin, metres.
    ground : Ground
        The ground the cars are designed for.
    lag_s : float
        The neighbour's body lag behind its wheels, seconds (0: none).
    drive_accel : float
        How hard the neighbour's wheels pull its body, m/s^2 (its group's ``drive_accel``).
    """
    if not isinstance(vehicle, DynamicCar):
        return vehicle.footprint(np.asarray(pose, dtype=float), _bound_growth(vehicle, grow, lag_s, dt, drive_accel))
    if before is None:
        return vehicle.footprint(np.asarray(pose, dtype=float), _unknown_growth(vehicle, dt, grow, ground, lag_s))
    speed, kappas = _speed_and_curvatures(vehicle, pose, before, dt, ground)
    growth = claim_growth(vehicle, grow, lag_s, speed, max(abs(k) for k in kappas), dt)
    # + SAMPLING_SLACK: the two sweeps are sampled at different points along the path
    return shapely.union_all([brake_claim(vehicle, pose, speed, k, dt, grow=growth + SAMPLING_SLACK, ground=ground)
                              for k in kappas])


#: on uneven ground, a wide curvature band is swept at curvatures whose brake paths end
#: at most this far apart sideways (less than a car's width, so their footprints overlap)
_CURVATURE_GAP = 1.0
_MAX_CURVATURES = 9


def _bound_growth(vehicle: Vehicle, grow: float, lag_s: float, dt: float, drive_accel: float) -> float:
    """Growth of the footprint of a vehicle that stops at once, at its bounds of speed and
    curvature (the largest its own :func:`claim_growth` can be), metres; the margin for
    a vehicle without a lag clearance."""
    if not isinstance(vehicle, KinematicCar):
        return grow
    return claim_growth(vehicle, grow, lag_s, vehicle.v_max, vehicle.kappa_max, dt, drive_accel=drive_accel)


def _unknown_growth(vehicle: DynamicCar, dt: float, grow: float, ground: Ground, lag_s: float) -> float:
    """Growth of the footprint that covers any claim of a car not sensed a tick ago, metres:
    a brake from ``v_max`` in any direction, its drift, and its largest lag clearance."""
    stop = brake_length(vehicle, vehicle.v_max, dt)
    drift = float(ground.drift(stop, vehicle.reach)) if ground.enabled else 0.0
    return grow + stop + drift + lag_clearance(vehicle, lag_s, vehicle.v_max, vehicle.kappa_max, dt)


def _speed_and_curvatures(vehicle: DynamicCar, pose, before, dt: float, ground: Ground) -> tuple[float, list[float]]:
    """Upper bound of a sensed car's signed speed (m/s) and the curvatures its claim is
    estimated at (1/m, sorted, within the car's bounds)."""
    theta = pose[2]
    speed, chord = _speed_bound(vehicle, pose, before, dt, ground)
    kappa = wrap_angle(theta - before[2]) / (math.copysign(chord, speed)) if chord > 1e-6 else 0.0
    kmax = vehicle.kappa_max
    err = _kappa_error(chord, ground)
    offsets: Any = (-KAPPA_ERROR, 0.0, KAPPA_ERROR)
    if ground.enabled:
        s = abs(brake_length(vehicle, speed, dt))
        spread = 2.0 * err * (0.5 * s * s + vehicle.reach * s)    # sideways, metres, across the band
        offsets = np.linspace(-err, err, min(_MAX_CURVATURES, max(3, 1 + math.ceil(spread / _CURVATURE_GAP))))
    return speed, sorted({float(np.clip(kappa + e, -kmax, kmax)) for e in offsets})


def _kappa_error(chord: float, ground: Ground) -> float:
    """Bound on the error of the curvature estimated from a tick's chord (metres), 1/m.

    The ground turns the heading by ``heading_std sqrt(chord)`` over the tick (the
    sensed poses themselves are exact), an error of that over the chord in curvature.
    """
    if not ground.enabled:
        return KAPPA_ERROR
    return KAPPA_ERROR + ground.sigmas * ground.noise.heading_std / math.sqrt(max(chord, 1e-4))


def _speed_bound(vehicle: DynamicCar, pose, before, dt: float, ground: Ground = FLAT) -> tuple[float, float]:
    """Signed upper bound of a sensed car's speed now (m/s), and the chord it drove (m).

    On uneven ground the chord also holds the tick's drift, at most ``sigmas
    position_std sqrt(chord)`` on each axis (so sqrt(2) times that in length).
    """
    x, y, theta = pose
    cx, cy = x - before[0], y - before[1]
    chord = math.hypot(cx, cy)
    sign = 1.0 if cx * math.cos(theta) + cy * math.sin(theta) >= 0.0 else -1.0
    error = SPEED_ERROR
    if ground.enabled:
        error += math.sqrt(2.0) * ground.sigmas * ground.noise.position_std * math.sqrt(chord) / dt
    return sign * min(vehicle.v_max, chord / dt + 0.5 * vehicle.a_max * dt + error), chord


def claim_radius(vehicle: Vehicle, pose, before, dt: float, ground: Ground = FLAT, *, grow: float = 0.0,
                 lag_s: float = 0.0, drive_accel: float = DRIVE_ACCEL) -> float:
    """Distance from a sensed car's reference point that its :func:`neighbour_claim` (same
    arguments) stays within, metres.

    The reference point brakes at most ``s`` metres along its path, and every swept
    footprint is inflated by the claim's growth, :data:`SAMPLING_SLACK`, the ground's
    drift and :func:`brake_claim`'s allowance for the chords between its samples; the
    hull of footprints within that distance stays within it (a disc is convex). A
    neighbour farther than this from a region cannot cut it.

    Parameters
    ----------
    vehicle : Vehicle
        The neighbour's model.
    pose, before : (x, y, theta)
        Its sensed pose now and one tick earlier (None: not sensed then), metres, radians.
    dt : float
        Tick, seconds.
    ground : Ground
        The ground the cars are designed for.
    grow : float
        The neighbour's margin, metres.
    lag_s : float
        The neighbour's body lag behind its wheels, seconds.
    drive_accel : float
        How hard the neighbour's wheels pull its body, m/s^2.

    Returns
    -------
    float
        Metres.
    """
    if not isinstance(vehicle, DynamicCar):
        return _outline_radius(vehicle, _bound_growth(vehicle, grow, lag_s, dt, drive_accel))
    if before is None:
        return _outline_radius(vehicle, _unknown_growth(vehicle, dt, grow, ground, lag_s))
    speed, kappas = _speed_and_curvatures(vehicle, pose, before, dt, ground)
    k = max(abs(c) for c in kappas)
    s = abs(brake_length(vehicle, speed, dt))
    drift = float(ground.drift(s, vehicle.reach)) if ground.enabled else 0.0
    # brake_claim's chords between samples h <= spacing / (1 + reach k) apart ask at most k spacing^2 / 8
    inflate = claim_growth(vehicle, grow, lag_s, speed, k, dt) + SAMPLING_SLACK + drift + k * _SPACING ** 2 / 8.0
    return s + _outline_radius(vehicle, inflate)


def claim_reach(ctx: AgentContext) -> float:
    """Farthest the agent's own claim can reach from its reference point, metres.

    The :func:`claim_radius` of its own vehicle, margin, lag and ground as a neighbour
    not sensed a tick ago sees it (any speed up to ``v_max``, any heading): a region
    that holds the disc of this radius about the reference point holds the claim
    :class:`TwoLevel` keeps there, whatever the car does (for a disc: its radius plus
    the margin; for a kinematic car: its footprint grown by the run-on of a stop).
    """
    g = ctx.group
    return claim_radius(vehicle_model(ctx), (0.0, 0.0, 0.0), None, ctx.dt, design_ground(g.two_level),
                        grow=g.two_level.footprint_margin_m, lag_s=_tracking_lag(g, ctx.scenario),
                        drive_accel=g.vehicle_spec.drive_accel)


def _outline_radius(vehicle: Vehicle, inflate: float) -> float:
    """Largest distance of the footprint inflated by ``inflate`` (metres) from its
    reference point, metres (the inflated outline's corners reach beyond ``reach + inflate``)."""
    corners = vehicle.footprint_coords(np.zeros((1, 3)), inflate)[0]
    return float(np.max(np.hypot(corners[:, 0], corners[:, 1])))


def goal_tolerance(settings: TwoLevelSettings) -> float:
    """A group's ``goal_tol_m``: within this distance of its waypoint the low level stops
    the vehicle (default 0.05, ``LowLevelParams.goal_tol``), metres."""
    return settings.goal_tol_m


def _tracking_lag(group: GroupSpec, scenario: Any) -> float:
    """A group's ``tracking_lag_s``, seconds: by default one physics substep of the scenario
    (the body follows its wheels through a joint solved once per substep, commflock.world.physics)."""
    lag = group.two_level.tracking_lag_s
    return lag if lag is not None else scenario.dt_s / scenario.world.substeps


def plan_period(group: GroupSpec, dt: float) -> float:
    """A group's ``plan_period_s`` [s]: how often its high level replans (default every tick of ``dt``)."""
    period = group.two_level.plan_period_s
    return period if period is not None else dt


def _wider(a: Ground, b: Ground) -> Ground:
    """The ground with the larger of both standard deviations and confidences."""
    noise = GroundNoise(max(a.noise.position_std, b.noise.position_std), max(a.noise.heading_std, b.noise.heading_std))
    return Ground(noise, max(a.sigmas, b.sigmas))


def needs_two_levels(ctx: AgentContext) -> bool:
    """Cars and unicycles always; discs when they plan less often than every tick."""
    period = plan_period(ctx.group, ctx.scenario.dt_s)
    return ctx.group.vehicle != VehicleKind.DISC or period > ctx.scenario.dt_s * (1 + 1e-9)


@dataclass(frozen=True)
class TwoLevelMemory:
    """High-level state, low-level state, and the plan in force."""

    high: Any
    low: ControllerState
    waypoint: tuple[float, float] | None = None
    region: tuple[tuple[float, float], ...] = ()
    status: Action | None = None
    # neighbours' sensed (id, x, y, theta) at the last two distinct ticks: a tick's sense
    # may arrive twice, and the one before it is what the claims are estimated from
    seen_k: int = -1
    seen: tuple[tuple[int, float, float, float], ...] = ()
    prev_k: int = -1
    prev: tuple[tuple[int, float, float, float], ...] = ()


class TwoLevel:
    """Wraps a high-level behavior with the low-level vehicle controller (Fig. 4.4).

    A high level with ``between_plans(state, obs)`` has it called on the ticks between
    planning rounds (``track``: its buffer and lag are measured every tick); its status
    fields are reported, and a waypoint it returns replaces the plan's inside the plan's W.
    """

    needs_radio: ClassVar[bool] = False
    steerable: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext, high: Any) -> None:
        self.ctx = ctx
        self.high = high
        self.name = high.name
        self.needs_radio = high.needs_radio
        self.steerable = bool(getattr(high, "steerable", False))
        # called on the ticks between planning rounds, if the high level has it
        self.between = getattr(high, "between_plans", None)
        self.vehicle = vehicle_model(ctx)
        self.kind = CMD_KIND[ctx.group.vehicle]
        period = plan_period(ctx.group, ctx.scenario.dt_s)
        self.plan_every = max(1, int(round(period / ctx.scenario.dt_s)))
        self._polygons: dict[tuple, Polygon] = {}
        settings = ctx.group.two_level
        self.margin = settings.footprint_margin_m
        # a dynamic car keeps its speed from one waypoint to the next where W lets it
        # brake beyond the waypoint (commflock.agents.vehicles.lowlevel.state.LowLevelParams.carry_speed)
        # the ground it is designed for widens the low level's margins and the claims
        self.ground = design_ground(settings)
        # a car that has reversed reverse_budget metres towards waypoints behind it turns
        # round (commflock.agents.vehicles.lowlevel.state.LowLevelParams.reverse_budget; inf: never)
        budget = settings.reverse_budget
        # the body follows its wheels up to one physics substep late (commflock.world.physics: a
        # joint solved per substep); the low level keeps clear of W's edge by what that
        # lag can move the footprint (commflock.agents.vehicles.lowlevel.stopping.tracking_clearance)
        self.lag = _tracking_lag(ctx.group, ctx.scenario)
        # a kinematic car's wheels stop at once; its body, pulled by at most drive_accel,
        # runs on (commflock.agents.vehicles.lowlevel.stopping.stop_run_on): its claim (lag_clearance) and its low
        # level's guard keep that run-on
        self.drive_accel = ctx.group.vehicle_spec.drive_accel
        # how close to its waypoint the reference point stops (group param goal_tol_m);
        # turn_speed: the speed of the minimum-radius turns, a fraction of v_max (a car
        # tracking a curved path must turn at least at the path's speed); reverse_speed:
        # that of reversing
        self.low_params = LowLevelParams(goal_tol=goal_tolerance(settings),
                                         carry_speed=settings.carry_speed,
                                         turn_speed=settings.turn_speed,
                                         reverse_speed=settings.reverse_speed,
                                         gentle_turns=settings.gentle_turns,
                                         reverse_budget=budget,
                                         ground=self.ground.noise, ground_sigmas=self.ground.sigmas,
                                         tracking_lag_s=self.lag, drive_accel=self.drive_accel)
        # the high level keeps its point δ clear of obstacles; a car manoeuvring in W can
        # bring its reference point closer (see _unstick)
        safety = getattr(high, "params", None) or getattr(high, "safety", None)
        self.clearance = float(getattr(safety, "clearance", 0.0) or 0.0)
        obstacles = [Polygon(o.polygon) for o in ctx.scenario.world.obstacles]
        self._grown = shapely.union_all(obstacles).buffer(self.clearance) if obstacles and self.clearance else None
        groups = [ctx.scenario.agent_group(i) for i in range(ctx.scenario.agent_count)]
        self.models = [vehicle_model(AgentContext(i, ctx.scenario, g)) for i, g in enumerate(groups)]
        # a neighbour's claim grows by the ground its group is designed for, ours by ours:
        # the estimate covers the wider of the two
        self.grounds = [_wider(self.ground, design_ground(g.two_level)) for g in groups]
        # a neighbour's claim grows by its own margin and lag clearance (claim_growth): the
        # estimate uses its lag and the larger margin
        self.margins = [max(self.margin, g.two_level.footprint_margin_m) for g in groups]
        self.lags = [_tracking_lag(g, ctx.scenario) for g in groups]
        self.drive_accels = [g.vehicle_spec.drive_accel for g in groups]

    def initial_state(self) -> TwoLevelMemory:
        return TwoLevelMemory(high=self.high.initial_state(), low=initial_state(self.vehicle, self.low_params))

    def _polygon(self, coords: tuple[tuple[float, float], ...]) -> Polygon:
        poly = self._polygons.get(coords)
        if poly is None:
            if len(self._polygons) > 8:
                self._polygons.clear()
            poly = self._polygons[coords] = Polygon(coords) if len(coords) >= 3 else Polygon()
        return poly

    def _stop(self, pose: PoseState) -> tuple[float, float]:
        stop = getattr(self.vehicle, "stop_command", None)
        if stop is not None:
            return tuple(float(c) for c in stop(pose, self.ctx.dt))
        return (0.0, 0.0)

    def _own_region(self, coords: tuple[tuple[float, float], ...], obs: Observation, state: TwoLevelMemory,
                    speed: float) -> tuple:
        """The high level's W, made to hold our claim and none of our neighbours'.

        The high level sees points (rear axles); vehicles have extent and, for the dynamic
        car, a brake path. W' = (W ∪ own claim) minus every sensed neighbour's estimated
        claim (see the module docstring). The own claim grows by the margin or, if more,
        by the lag clearance of its brake (:func:`claim_growth`; a kinematic car's: the
        run-on of its stop), so that it holds the brake path the low level needs; each
        estimate grows by the same bound at the neighbour's upper speed and curvature
        (a kinematic neighbour's: at its bounds). As all agents plan at the same tick from
        the same instant, the regions stay disjoint: what one adds is contained in what
        every neighbour removes. With no W from the high level (it yields, or found none),
        or when neighbours' claims cut our brake path, the car keeps its claim, to brake in.

        Parameters
        ----------
        coords : tuple of (x, y)
            The high level's W, metres (fewer than 3 points: none).
        obs : Observation
            This tick's observation.
        state : TwoLevelMemory
            The memory (last command, neighbours' poses a tick ago).
        speed : float
            Our signed speed, m/s.

        Returns
        -------
        tuple of (x, y)
            The region's exterior, metres.
        """
        if isinstance(self.vehicle, Holonomic):
            return coords
        x, y, theta = (float(v) for v in obs.pose)
        car = isinstance(self.vehicle, (KinematicCar, DynamicCar))
        kappa = self.vehicle.curvature_of(state.low.last_command[1]) if car else 0.0
        # grown by the margin or, faster, by the lag clearance of the brake (a kinematic
        # car's: of its stop), so that it holds `held` below: it is the region we publish
        # when neighbours cut ours
        grow = claim_growth(self.vehicle, self.margin, self.lag, speed, kappa, self.ctx.dt,
                            drive_accel=self.drive_accel)
        mine = brake_claim(self.vehicle, (x, y, theta), speed, kappa, self.ctx.dt, grow=grow, ground=self.ground)
        region = Polygon(coords).union(mine) if len(coords) >= 3 else mine
        if obs.k == 0:          # every body starts at rest
            before = {int(i): (float(p[0]), float(p[1]), 0.0) for i, p in zip(obs.neighbor_ids, obs.neighbor_positions)}
            if obs.neighbor_headings is not None:
                before = {i: (b[0], b[1], float(h)) for (i, b), h in zip(before.items(), obs.neighbor_headings)}
        else:
            last = state.seen if state.seen_k == obs.k - 1 else state.prev if state.prev_k == obs.k - 1 else ()
            before = {int(i): (bx, by, bt) for i, bx, by, bt in last}
        headings = obs.neighbor_headings
        # a neighbour whose claim cannot reach our region is skipped (most of them: the
        # sweeps are what replanning costs)
        extent = float(np.max(np.hypot(*(np.asarray(region.envelope.exterior.coords) - (x, y)).T)))
        others = []
        for j, (nid, pos) in enumerate(zip(obs.neighbor_ids, obs.neighbor_positions)):
            th = float(headings[j]) if headings is not None and j < len(headings) else 0.0
            known = 0 <= int(nid) < len(self.models)
            model = self.models[int(nid)] if known else self.vehicle
            ground = self.grounds[int(nid)] if known else self.ground
            margin = self.margins[int(nid)] if known else self.margin
            lag = self.lags[int(nid)] if known else self.lag
            pull = self.drive_accels[int(nid)] if known else self.drive_accel
            pose_j = (float(pos[0]), float(pos[1]), th)
            seen = before.get(int(nid))
            reach = claim_radius(model, pose_j, seen, self.ctx.dt, ground, grow=margin, lag_s=lag, drive_accel=pull)
            if math.hypot(pose_j[0] - x, pose_j[1] - y) > extent + reach:
                continue
            others.append(neighbour_claim(model, pose_j, seen, self.ctx.dt, grow=margin, ground=ground, lag_s=lag,
                                          drive_accel=pull))
        if others:
            region = region.difference(shapely.union_all(others))
        # what we sweep if we brake now: the footprint and, moving, the brake path, grown
        # by the body's lag (the margin's growth aside; `mine` holds it). Checking the
        # footprint alone published regions a neighbour's claim had cut short of our brake
        # path, and the car braked out of them (fig4.20 with start jitter, seed 2: 1.2 cm)
        held = brake_claim(self.vehicle, (x, y, theta), speed, kappa, self.ctx.dt, ground=self.ground,
                           grow=lag_clearance(self.vehicle, self.lag, speed, kappa, self.ctx.dt,
                                              drive_accel=self.drive_accel))
        if region.geom_type != "Polygon":
            parts = [g for g in getattr(region, "geoms", []) if g.geom_type == "Polygon"]
            parts.sort(key=lambda g: (not g.contains(held), -g.area))
            region = parts[0] if parts else Polygon()
        if region.is_empty or not region.contains(held) or len(region.interiors):
            # A neighbour's estimated claim covers part of our footprint or brake path:
            # after a missed tick (no pose one tick ago, so the estimate is the
            # conservative disc) or when two brake paths touch. Never publish a region
            # without our claim (nor one with a hole, which a status cannot carry): keep
            # our claim, which we hold anyway, and brake in it.
            region = mine
        return tuple((float(a), float(b)) for a, b in list(region.exterior.coords)[:-1])

    def _unstick(self, waypoint: tuple[float, float], plan: Action, region: tuple, obs: Observation,
                 ) -> tuple[float, float]:
        """A waypoint that takes the reference point back where the high level can plan.

        The high level treats the car as a disc of ``radius_m`` about its reference point
        and keeps that point δ inside its cell and δ clear of obstacles (its shrunk region
        W_δ). The low level keeps the *footprint* in W, which reaches up to the cell's
        boundary and the obstacles, so two cars can end with their reference points
        closer than 2δ, or one closer than δ to a ditch. From there the high level finds
        no admissible step (W_δ does not contain the agent) and would keep the car
        standing for good (fig4.20: two cars at the bridge for 200 s; fig4.16: six cars
        in pairs for 300 s). When the high level stays put there, the waypoint becomes
        the nearest point of W_δ or, if W_δ is empty, of W clear of the obstacles grown
        by δ; the next plan starts from it. Otherwise the high level's waypoint stands.
        """
        q = shapely.Point(float(obs.pose[0]), float(obs.pose[1]))
        if math.dist(waypoint, (q.x, q.y)) > 1e-6 or len(region) < 3:
            return waypoint
        shrunk = Polygon(plan.safe_region) if len(plan.safe_region) >= 3 else Polygon()
        if not shrunk.is_empty and shrunk.is_valid:
            target = shrunk if shrunk.contains(q) else shrunk.intersection(Polygon(region))
        elif self._grown is not None and self._grown.contains(q):
            target = Polygon(region).difference(self._grown)
        else:
            return waypoint
        if target.is_empty or target.contains(q):
            return waypoint
        inner = target.buffer(-self.margin)
        from shapely.ops import nearest_points

        point = nearest_points(inner if not inner.is_empty else target, q)[0]
        return (float(point.x), float(point.y))

    def step(self, state: TwoLevelMemory, obs: Observation) -> tuple[TwoLevelMemory, Action]:
        replan = state.waypoint is None or obs.k % self.plan_every == 0
        x, y, theta = (float(v) for v in obs.pose)
        speed = self._speed(obs)
        if replan:
            high_state, plan = self.high.step(state.high, obs)
            waypoint = plan.waypoint if plan.waypoint is not None else (float(obs.pose[0]), float(obs.pose[1]))
            region = self._own_region(plan.extra_region or plan.safe_region, obs, state, speed)
            if len(plan.extra_region or plan.safe_region) >= 3:     # not while yielding
                waypoint = self._unstick(waypoint, plan, region, obs)
            state = replace(state, high=high_state, waypoint=waypoint, region=region, status=plan)
        elif self.between is not None:
            # a high level that measures every tick (track: its buffer, lag and rates); its
            # status of the tick is reported and the plan's W stays in force. It may move
            # its waypoint (W is what keeps the cars apart; the waypoint is only where to go)
            high_state, status = self.between(state.high, obs)
            waypoint = state.waypoint if status.waypoint is None else status.waypoint
            state = replace(state, high=high_state, status=status, waypoint=waypoint)
        pose = PoseState(x, y, theta, speed)
        region_poly = self._polygon(state.region)
        if region_poly.is_empty or not region_poly.is_valid:
            # No region to move in (neighbours' claims cover even our own): stand,
            # braking as the vehicle can.
            low = state.low
            command = self._stop(pose)
        else:
            low, command = lowlevel_step(state.low, pose, state.waypoint, region_poly, self.ctx.dt)
        plan = state.status
        extra = {**(plan.extra if plan else {}), "low_mode": low.mode, "planned": replan}
        action = Action(self.kind, (float(command[0]), float(command[1])), mode=plan.mode if plan else "",
                        waypoint=state.waypoint, safe_region=state.region, extra=extra,
                        yield_until=plan.yield_until if (plan and replan) else None,
                        uplink_bytes=plan.uplink_bytes if plan else None,
                        buffer_bytes=plan.buffer_bytes if plan else 0, lag_m=plan.lag_m if plan else 0.0,
                        tell_heading=plan.tell_heading if (plan and replan) else None,
                        relay=plan.relay if (plan and replan) else None)
        headings = obs.neighbor_headings
        seen = tuple((int(nid), float(pos[0]), float(pos[1]),
                      float(headings[j]) if headings is not None and j < len(headings) else 0.0)
                     for j, (nid, pos) in enumerate(zip(obs.neighbor_ids, obs.neighbor_positions)))
        if obs.k != state.seen_k:
            state = replace(state, prev_k=state.seen_k, prev=state.seen, seen_k=obs.k, seen=seen)
        return replace(state, low=low), action

    def _speed(self, obs: Observation) -> float:
        """Signed speed along the heading, m/s.

        A dynamic car reads its wheels (``obs.wheel_speed``, its odometry). The sensed
        velocity on uneven ground also holds the tick's drift (``position_std sqrt(v dt)
        / dt`` per axis: 0.18 m/s at 8 m/s for 0.02), which made a brake predicted from
        it up to 2 m short, and a car braked "to rest" by it crept on at a few cm/s, out
        of its region. Without wheel speeds (an older log) the sensed velocity.
        """
        if obs.wheel_speed is not None and isinstance(self.vehicle, DynamicCar):
            return float(obs.wheel_speed)
        vx, vy = float(obs.velocity[0]), float(obs.velocity[1])
        speed = math.hypot(vx, vy)
        theta = float(obs.pose[2])
        return -speed if math.cos(theta) * vx + math.sin(theta) * vy < 0 else speed
