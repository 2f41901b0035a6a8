"""Vehicle models as pure integrators, with their footprints (thesis eq. 3.1, 4.16, §4.5.2).

Four platforms are modelled, each a frozen dataclass with a pure
``step(state, command, dt) -> state``:

=================  ==================  ===============================================
model              command             kinematics
=================  ==================  ===============================================
:class:`Holonomic`     ``(vx, vy)``    world-frame velocity, |v| <= v_max, heading kept
:class:`Unicycle`      ``(v, omega)``  eq. (3.1), differential drive
:class:`KinematicCar`  ``(v, delta)``  eq. (4.16), ``theta' = v tan(delta) / L``
:class:`DynamicCar`    ``(a, delta)``  eq. (4.16) with ``v' = a`` (§4.5.2), |v| <= v_max
=================  ==================  ===============================================

A command is held constant over a tick, so every step is exact: with constant curvature
the reference point moves on a circular arc (or a straight line) whose shape depends only
on the signed distance driven, also while the dynamic car accelerates.

Reference point and footprint
-----------------------------
The pose ``(x, y, theta)`` of a disc robot is its centre. The pose of a car is the
**midpoint of its rear axle**, the point whose velocity eq. (4.16) describes; its
rectangular footprint spans ``[-rear_overhang, length - rear_overhang]`` along the
heading and ``[-width/2, width/2]`` across it. Disc footprints are returned as regular
polygons *circumscribing* the disc, so a polygon test is conservative.

Swept checks
------------
:func:`swept_violation` checks that the footprint stays inside a safe region *between*
sampled poses too: between two poses joined by a constant-curvature arc no footprint
point travels farther than the bound of :func:`point_travel`, so every point of the swept
set lies within half that distance of the footprint at one of the two ends. Inflating
each sampled footprint by that half distance therefore covers the swept set
(:func:`swept_inflation`).

Many footprints of a car against one region are checked by :class:`FootprintCheck` in
closed form (a support function against W's convex hull, a separating-axis test
against the walls of W's pockets and holes) instead of one shapely polygon each; it
answers exactly as shapely does, deferring to shapely the footprints within about
``tol`` of W's boundary.

Examples
--------
>>> car = KinematicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0)
>>> s = car.step(PoseState(0.0, 0.0, 0.0), (1.0, 0.0), 2.0)
>>> round(s.x, 9), round(s.y, 9), round(s.theta, 9)
(2.0, 0.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property
from typing import Sequence

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

__all__ = [
    "PoseState",
    "BodyVelocity",
    "GroundNoise",
    "Vehicle",
    "Holonomic",
    "Unicycle",
    "KinematicCar",
    "DynamicCar",
    "arc_displacement",
    "point_travel",
    "FootprintCheck",
    "footprint_inside",
    "footprint_margin",
    "path_inside",
    "swept_inflation",
    "swept_violation",
    "wrap_angle",
]

_DISC_SIDES = 32


def wrap_angle(angle: float) -> float:
    """Wrap an angle to ``[-pi, pi)``, radians.

    >>> round(wrap_angle(3 * math.pi / 2), 6)
    -1.570796
    """
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class PoseState:
    """Pose of a vehicle's reference point, and its signed forward speed.

    Attributes
    ----------
    x, y : float
        Position of the reference point (disc centre, or a car's rear-axle midpoint),
        metres, world frame.
    theta : float
        Heading, radians, counter-clockwise from the world x axis.
    speed : float
        Signed speed along the heading, m/s (negative when reversing). It is a state of
        :class:`DynamicCar`; the other models report the speed of their last command.
    """

    x: float
    y: float
    theta: float
    speed: float = 0.0

    def as_array(self) -> NDArray[np.float64]:
        """``[x, y, theta]`` as an array (metres, metres, radians)."""
        return np.array([self.x, self.y, self.theta], dtype=float)

    @property
    def position(self) -> NDArray[np.float64]:
        """``[x, y]``, metres."""
        return np.array([self.x, self.y], dtype=float)


@dataclass(frozen=True)
class BodyVelocity:
    """A body-frame twist to hold over a tick.

    Attributes
    ----------
    vx, vy : float
        Velocity of the chosen body point along and across the heading, m/s.
    omega : float
        Angular velocity, rad/s.

    Notes
    -----
    Holding a constant body-frame twist for the whole tick (re-rotating the linear part
    into the world frame as the body turns, as a physics engine does when the velocity
    is set every sub-step in body coordinates) reproduces the model's ``step`` exactly.
    """

    vx: float
    vy: float
    omega: float


@dataclass(frozen=True)
class GroundNoise:
    """Random pose disturbances from uneven ground (thesis §4.5.2, eq. 4.15).

    Over a driven distance ``s`` (metres) the position receives isotropic Gaussian noise
    of standard deviation ``position_std * sqrt(s / 1 m)`` per axis and the heading
    noise of standard deviation ``heading_std * sqrt(s / 1 m)``: the parameters are the
    standard deviations accumulated over **one metre driven**, whatever the tick length
    (a random walk in distance). Standing still or turning on the spot adds no noise.

    Attributes
    ----------
    position_std : float
        Metres per square-root metre driven, >= 0.
    heading_std : float
        Radians per square-root metre driven, >= 0.
    """

    position_std: float = 0.0
    heading_std: float = 0.0

    def __post_init__(self) -> None:
        if not self.position_std >= 0.0:
            raise ValueError(f"position_std must be >= 0, got {self.position_std}")
        if not self.heading_std >= 0.0:
            raise ValueError(f"heading_std must be >= 0, got {self.heading_std}")

    @property
    def enabled(self) -> bool:
        """Whether the ground disturbs anything (either standard deviation > 0)."""
        return self.position_std > 0.0 or self.heading_std > 0.0

    def footprint_std(self, distance: ArrayLike, reach: float) -> NDArray[np.float64]:
        """Bound on the standard deviation of any footprint point's drift, metres.

        Driving ``s`` metres open loop (a brake, whose steering is held), the reference
        point drifts by ``position_std sqrt(s)`` on each axis, the heading by
        ``heading_std sqrt(s)``, which turns a point ``reach`` away by ``reach`` times that
        and bends the path: its lateral offset, the integral of the heading error over the
        distance, has the standard deviation ``heading_std sqrt(s^3 / 3)``. The three are
        correlated, so their standard deviations add (an upper bound of the sum's).

        Parameters
        ----------
        distance : float or array_like
            Distances driven, metres (absolute values are used).
        reach : float
            Largest distance of a footprint point from the reference point, metres.

        Returns
        -------
        ndarray
            Metres, the shape of ``distance``.

        >>> round(float(GroundNoise(0.02, 0.005).footprint_std(16.0, 4.0)), 3)
        0.345
        """
        s = np.abs(np.asarray(distance, dtype=float))
        root = np.sqrt(s)
        return self.position_std * root + self.heading_std * (reach * root + s * np.sqrt(s / 3.0))

    def perturb(self, state: PoseState, distance: float, rng: np.random.Generator) -> PoseState:
        """Return ``state`` disturbed as after driving ``distance`` metres.

        Parameters
        ----------
        state : PoseState
            The noise-free pose at the end of the motion.
        distance : float
            Distance driven, metres (its absolute value is used).
        rng : numpy.random.Generator
            Source of randomness.
        """
        scale = math.sqrt(abs(distance))
        if scale == 0.0:
            return state
        dx, dy, dth = rng.standard_normal(3) * scale
        return replace(
            state,
            x=state.x + self.position_std * dx,
            y=state.y + self.position_std * dy,
            theta=state.theta + self.heading_std * dth,
        )


def arc_displacement(theta: float | NDArray, s: float | NDArray, dtheta: float | NDArray):
    """World displacement of a point moving ``s`` metres while turning ``dtheta`` radians.

    The motion is a circular arc (straight when ``dtheta = 0``) starting with heading
    ``theta``: the chord is ``s * sinc(dtheta / 2)`` long and points along
    ``theta + dtheta / 2``. Works on arrays and for ``s = 0`` (turning on the spot).

    Returns
    -------
    (dx, dy) : tuple of float or ndarray
        Metres.

    >>> dx, dy = arc_displacement(0.0, math.pi / 2, math.pi / 2)   # quarter unit circle
    >>> round(float(dx), 9), round(float(dy), 9)
    (1.0, 1.0)
    """
    chord = s * np.sinc(np.asarray(dtheta) / (2.0 * np.pi))
    mid = theta + 0.5 * np.asarray(dtheta)
    return chord * np.cos(mid), chord * np.sin(mid)


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")


def _check_dt(dt: float) -> None:
    if not (math.isfinite(dt) and dt >= 0.0):
        raise ValueError(f"dt must be a finite number >= 0, got {dt!r}")


def _command(command: ArrayLike) -> tuple[float, float]:
    c = np.asarray(command, dtype=float).reshape(-1)
    if c.shape != (2,) or not np.all(np.isfinite(c)):
        raise ValueError(f"command must be two finite numbers, got {command!r}")
    return float(c[0]), float(c[1])


class Vehicle:
    """Shared behaviour of the vehicle models (not instantiated directly).

    Subclasses provide ``step``, ``velocity_from_command``, ``clip_command`` and the
    footprint description (``_body_outline`` and ``is_disc``).
    """

    is_disc: bool = False

    # -- footprint --------------------------------------------------------------------
    def _body_outline(self) -> NDArray[np.float64]:
        raise NotImplementedError

    @property
    def outline(self) -> NDArray[np.float64]:
        """Footprint vertices in the body frame, (K, 2), metres, counter-clockwise."""
        return self._body_outline()

    @cached_property
    def reach(self) -> float:
        """Largest distance of a footprint point from the reference point, metres.

        Zero for discs: turning a disc about its centre does not move its footprint.
        """
        if self.is_disc:
            return 0.0
        return float(np.max(np.hypot(self.outline[:, 0], self.outline[:, 1])))

    def footprint_coords(self, poses: ArrayLike, inflate: ArrayLike = 0.0) -> NDArray[np.float64]:
        """World coordinates of the footprint at many poses.

        Parameters
        ----------
        poses : (N, 3) array_like
            ``x, y, theta`` rows, metres and radians.
        inflate : float or (N,) array_like
            Grow the footprint outwards by this much, metres: the result contains the
            footprint's Minkowski sum with a disc of that radius (a disc's radius grows;
            a rectangle becomes the octagon circumscribing its rounded offset).

        Returns
        -------
        (N, K, 2) ndarray
            Metres.
        """
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        grow = np.broadcast_to(np.asarray(inflate, dtype=float), (p.shape[0],))
        if self.is_disc:
            base = self._body_outline()  # circumscribed polygon of the disc
            unit = base / np.hypot(base[0, 0], base[0, 1])
            rad = np.hypot(base[0, 0], base[0, 1]) + grow / math.cos(math.pi / _DISC_SIDES)
            return p[:, None, :2] + rad[:, None, None] * unit[None, :, :]
        lo = self._body_outline()
        signs = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
        if np.any(grow != 0.0):
            # the octagon circumscribing the rounded Minkowski sum: each corner becomes
            # two vertices on the tangent perpendicular to its diagonal
            t = math.tan(math.pi / 8.0)
            lo = np.repeat(lo, 2, axis=0)
            sx = np.repeat(signs[:, 0], 2)
            sy = np.repeat(signs[:, 1], 2)
            fx = np.array([1.0, t, t, 1.0, 1.0, t, t, 1.0])
            fy = np.array([t, 1.0, 1.0, t, t, 1.0, 1.0, t])
            off = np.stack([sx * fx, sy * fy], axis=1)
            body = lo[None, :, :] + off[None, :, :] * grow[:, None, None]
        else:
            body = np.broadcast_to(lo, (p.shape[0],) + lo.shape)
        c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
        wx = p[:, None, 0] + c[:, None] * body[:, :, 0] - s[:, None] * body[:, :, 1]
        wy = p[:, None, 1] + s[:, None] * body[:, :, 0] + c[:, None] * body[:, :, 1]
        return np.stack([wx, wy], axis=-1)

    def footprints(self, poses: ArrayLike, inflate: ArrayLike = 0.0) -> NDArray[np.object_]:
        """Footprints at many poses as an array of shapely Polygons (see footprint_coords)."""
        return shapely.polygons(self.footprint_coords(poses, inflate))

    def footprint(self, pose: PoseState | ArrayLike, inflate: float = 0.0) -> Polygon:
        """The footprint at one pose as a shapely Polygon, metres.

        Parameters
        ----------
        pose : PoseState or (3,) array_like
            Pose of the reference point.
        inflate : float
            Outward growth, metres.
        """
        arr = pose.as_array() if isinstance(pose, PoseState) else np.asarray(pose, dtype=float)
        return self.footprints(arr.reshape(1, 3), inflate)[0]

    # -- motion -------------------------------------------------------------------------
    def step(self, state: PoseState, command: ArrayLike, dt: float, *,
             noise: GroundNoise | None = None,
             rng: np.random.Generator | None = None) -> PoseState:
        """Integrate the model exactly over ``dt`` seconds with a constant command.

        Parameters
        ----------
        state : PoseState
            State at the start of the tick.
        command : (2,) array_like
            The model's command (see the class); it is clipped to the model's bounds.
        dt : float
            Tick length, seconds, >= 0.
        noise : GroundNoise, optional
            Disturb the result as driving over uneven ground; needs ``rng``.
        rng : numpy.random.Generator, optional
            Randomness for ``noise``.
        """
        _check_dt(dt)
        out, distance = self._step(state, self.clip_command(command), dt)
        if noise is not None:
            if rng is None:
                raise ValueError("rng must be given together with noise")
            out = noise.perturb(out, distance, rng)
        return out

    def _step(self, state: PoseState, command: tuple[float, float], dt: float) -> tuple[PoseState, float]:
        raise NotImplementedError

    def clip_command(self, command: ArrayLike) -> tuple[float, float]:
        """The command clipped to the model's bounds."""
        raise NotImplementedError

    def velocity_from_command(self, state: PoseState, command: ArrayLike, dt: float, *,
                              point: ArrayLike = (0.0, 0.0)) -> BodyVelocity:
        """The body-frame twist to hold over a tick of ``dt`` seconds so that a rigid body
        lands where :meth:`step` does (see :class:`BodyVelocity`)."""
        raise NotImplementedError

    def stop_command(self, state: PoseState, dt: float) -> tuple[float, float]:
        """A command that stops the vehicle (as fast as the model allows)."""
        return (0.0, 0.0)


def _disc_outline(radius: float) -> NDArray[np.float64]:
    k = np.arange(_DISC_SIDES)
    ang = 2.0 * np.pi * k / _DISC_SIDES
    rad = radius / math.cos(math.pi / _DISC_SIDES)
    return np.stack([rad * np.cos(ang), rad * np.sin(ang)], axis=1)


@dataclass(frozen=True)
class Holonomic(Vehicle):
    """A holonomic disc robot; command ``(vx, vy)``: world-frame velocity, m/s.

    Parameters
    ----------
    radius : float
        Disc radius, metres.
    v_max : float
        Speed bound, m/s; a faster command is scaled down keeping its direction.

    Examples
    --------
    >>> Holonomic(0.5, 1.0).step(PoseState(0.0, 0.0, 0.3), (3.0, 4.0), 1.0)
    PoseState(x=0.6, y=0.8, theta=0.3, speed=1.0)
    """

    radius: float
    v_max: float
    is_disc = True

    def __post_init__(self) -> None:
        _check_positive("radius", self.radius)
        _check_positive("v_max", self.v_max)

    def _body_outline(self) -> NDArray[np.float64]:
        return _disc_outline(self.radius)

    def clip_command(self, command: ArrayLike) -> tuple[float, float]:
        vx, vy = _command(command)
        n = math.hypot(vx, vy)
        if n > self.v_max:
            vx, vy = vx * self.v_max / n, vy * self.v_max / n
        return vx, vy

    def _step(self, state, command, dt):
        vx, vy = command
        speed = math.hypot(vx, vy)
        return PoseState(state.x + vx * dt, state.y + vy * dt, state.theta, speed), speed * dt

    def velocity_from_command(self, state: PoseState, command: ArrayLike, dt: float, *,
                              point: ArrayLike = (0.0, 0.0)) -> BodyVelocity:
        """Body-frame twist reproducing :meth:`step`: the command rotated into the body frame.

        Every body point moves alike (no rotation), so ``point`` is accepted and ignored.
        """
        _check_dt(dt)
        vx, vy = self.clip_command(command)
        c, s = math.cos(state.theta), math.sin(state.theta)
        return BodyVelocity(c * vx + s * vy, -s * vx + c * vy, 0.0)


@dataclass(frozen=True)
class Unicycle(Vehicle):
    """A differential-drive disc robot, eq. (3.1); command ``(v, omega)``, m/s and rad/s.

    Parameters
    ----------
    radius : float
        Disc radius, metres.
    v_max : float
        Bound on |v|, m/s.
    omega_max : float
        Bound on |omega|, rad/s.

    Examples
    --------
    >>> u = Unicycle(0.3, 1.0, 2.0)
    >>> s = u.step(PoseState(0.0, 0.0, 0.0), (1.0, 1.0), math.pi)   # half a unit circle
    >>> round(s.x, 9), round(s.y, 9), round(s.theta, 9)
    (0.0, 2.0, 3.141592654)
    """

    radius: float
    v_max: float
    omega_max: float
    is_disc = True

    def __post_init__(self) -> None:
        _check_positive("radius", self.radius)
        _check_positive("v_max", self.v_max)
        _check_positive("omega_max", self.omega_max)

    def _body_outline(self) -> NDArray[np.float64]:
        return _disc_outline(self.radius)

    def clip_command(self, command: ArrayLike) -> tuple[float, float]:
        v, w = _command(command)
        return float(np.clip(v, -self.v_max, self.v_max)), float(np.clip(w, -self.omega_max, self.omega_max))

    def _step(self, state, command, dt):
        v, w = command
        s, dth = v * dt, w * dt
        dx, dy = arc_displacement(state.theta, s, dth)
        return PoseState(state.x + float(dx), state.y + float(dy), state.theta + dth, v), abs(s)

    def velocity_from_command(self, state: PoseState, command: ArrayLike, dt: float, *,
                              point: ArrayLike = (0.0, 0.0)) -> BodyVelocity:
        """Body-frame twist reproducing :meth:`step`: ``(v, 0, omega)`` at the centre, or the
        velocity of the body-frame ``point`` (metres from the centre)."""
        _check_dt(dt)
        v, w = self.clip_command(command)
        return _twist_at(v, w, point)


@dataclass(frozen=True)
class _CarGeometry(Vehicle):
    """Rectangle footprint and steering geometry shared by the two car models."""

    def _validate_geometry(self) -> None:
        _check_positive("length", self.length)
        _check_positive("width", self.width)
        _check_positive("wheelbase", self.wheelbase)
        _check_positive("v_max", self.v_max)
        if not (0.0 < self.delta_max < math.pi / 2):
            raise ValueError(f"delta_max must be in (0, pi/2) radians, got {self.delta_max!r}")
        if self.rear_overhang is not None and not (0.0 <= self.rear_overhang <= self.length):
            raise ValueError(f"rear_overhang must be in [0, length], got {self.rear_overhang!r}")

    @property
    def overhang(self) -> float:
        """Distance from the rear bumper to the rear axle, metres."""
        if self.rear_overhang is None:
            return 0.5 * (self.length - self.wheelbase) if self.length > self.wheelbase else 0.0
        return float(self.rear_overhang)

    @property
    def r_min(self) -> float:
        """Minimum turning radius of the rear-axle midpoint, ``L / tan(delta_max)``, metres."""
        return self.wheelbase / math.tan(self.delta_max)

    @property
    def kappa_max(self) -> float:
        """Maximum curvature ``1 / r_min``, 1/m."""
        return math.tan(self.delta_max) / self.wheelbase

    def steer_for(self, curvature: float) -> float:
        """Steering angle giving a curvature, ``atan(L * kappa)``, radians (clipped)."""
        return float(np.clip(math.atan(self.wheelbase * curvature), -self.delta_max, self.delta_max))

    def curvature_of(self, delta: float) -> float:
        """Curvature of the path at steering angle ``delta``, ``tan(delta) / L``, 1/m."""
        return math.tan(delta) / self.wheelbase

    def _body_outline(self) -> NDArray[np.float64]:
        back, front = -self.overhang, self.length - self.overhang
        hw = 0.5 * self.width
        return np.array([[back, -hw], [front, -hw], [front, hw], [back, hw]], dtype=float)

    def _arc_step(self, state: PoseState, s: float, delta: float, speed_after: float) -> PoseState:
        dth = s * self.curvature_of(delta)
        dx, dy = arc_displacement(state.theta, s, dth)
        return PoseState(state.x + float(dx), state.y + float(dy), state.theta + dth, speed_after)


@dataclass(frozen=True)
class KinematicCar(_CarGeometry):
    """A kinematic car, eq. (4.16); command ``(v, delta)``: speed m/s, steering angle rad.

    Parameters
    ----------
    length, width : float
        Footprint rectangle, metres.
    wheelbase : float
        Distance L between the rear and front axles, metres.
    delta_max : float
        Steering bound, radians in (0, pi/2); ``r_min = L / tan(delta_max)``.
    v_max : float
        Bound on |v|, m/s.
    rear_overhang : float, optional
        Rear bumper to rear axle, metres; default ``(length - wheelbase) / 2``.

    Examples
    --------
    >>> car = KinematicCar(2.0, 1.0, 1.0, math.pi / 4, 1.0)     # r_min = 1 m
    >>> s = car.step(PoseState(0.0, 0.0, 0.0), (1.0, 0.9), math.pi / 2)
    >>> round(s.x, 9), round(s.y, 9)
    (1.0, 1.0)
    """

    length: float
    width: float
    wheelbase: float
    delta_max: float
    v_max: float
    rear_overhang: float | None = None

    def __post_init__(self) -> None:
        self._validate_geometry()

    def clip_command(self, command: ArrayLike) -> tuple[float, float]:
        v, d = _command(command)
        return float(np.clip(v, -self.v_max, self.v_max)), float(np.clip(d, -self.delta_max, self.delta_max))

    def _step(self, state, command, dt):
        v, delta = command
        return self._arc_step(state, v * dt, delta, v), abs(v * dt)

    def velocity_from_command(self, state: PoseState, command: ArrayLike, dt: float, *,
                              point: ArrayLike = (0.0, 0.0)) -> BodyVelocity:
        """Body-frame twist reproducing :meth:`step`.

        Parameters
        ----------
        state : PoseState
            Current state.
        command : (2,) array_like
            ``(v, delta)``.
        dt : float
            Tick, seconds.
        point : (2,) array_like
            Body-frame point (metres from the rear-axle midpoint, e.g. the rigid body's
            centre of mass) whose velocity is wanted; default the reference point.
        """
        _check_dt(dt)
        v, delta = self.clip_command(command)
        return _twist_at(v, v * self.curvature_of(delta), point)


@dataclass(frozen=True)
class DynamicCar(_CarGeometry):
    """The car of §4.5.2: eq. (4.16) with acceleration as input; command ``(a, delta)``.

    The state's ``speed`` integrates ``a`` (m/s^2) and saturates at ``+-v_max``;
    steering acts immediately.

    Parameters
    ----------
    length, width, wheelbase, delta_max, v_max, rear_overhang
        As :class:`KinematicCar`.
    a_max : float
        Bound on |a|, m/s^2.

    Examples
    --------
    >>> car = DynamicCar(2.0, 1.0, 1.4, 0.5, v_max=1.0, a_max=0.5)
    >>> s = car.step(PoseState(0.0, 0.0, 0.0), (9.0, 0.0), 4.0)   # a clipped to 0.5
    >>> s.speed, s.x                       # 2 s accelerating, then 2 s at v_max
    (1.0, 3.0)
    """

    length: float
    width: float
    wheelbase: float
    delta_max: float
    v_max: float
    a_max: float
    rear_overhang: float | None = None

    def __post_init__(self) -> None:
        self._validate_geometry()
        _check_positive("a_max", self.a_max)

    def clip_command(self, command: ArrayLike) -> tuple[float, float]:
        a, d = _command(command)
        return float(np.clip(a, -self.a_max, self.a_max)), float(np.clip(d, -self.delta_max, self.delta_max))

    def travel(self, speed: float, a: float, dt: float) -> tuple[float, float]:
        """Signed distance driven and final speed after ``dt`` with acceleration ``a``.

        Parameters
        ----------
        speed : float
            Initial speed, m/s (clipped to +-v_max).
        a : float
            Acceleration, m/s^2 (clipped to +-a_max).
        dt : float
            Seconds.

        Returns
        -------
        (s, v) : tuple of float
            Metres, m/s.
        """
        v0 = float(np.clip(speed, -self.v_max, self.v_max))
        a = float(np.clip(a, -self.a_max, self.a_max))
        if a == 0.0:
            return v0 * dt, v0
        v_lim = math.copysign(self.v_max, a)
        t_sat = (v_lim - v0) / a
        if t_sat >= dt:
            return v0 * dt + 0.5 * a * dt * dt, v0 + a * dt
        return v0 * t_sat + 0.5 * a * t_sat * t_sat + v_lim * (dt - t_sat), v_lim

    def _step(self, state, command, dt):
        a, delta = command
        s, v1 = self.travel(state.speed, a, dt)
        # the distance driven, for the noise, is the total |ds| (the speed may change sign)
        v0 = float(np.clip(state.speed, -self.v_max, self.v_max))
        if a != 0.0 and 0.0 < -v0 / a < dt:
            t0 = -v0 / a
            driven = abs(v0 * t0 + 0.5 * a * t0 * t0) + abs(s - (v0 * t0 + 0.5 * a * t0 * t0))
        else:
            driven = abs(s)
        return self._arc_step(state, s, delta, v1), driven

    def stop_command(self, state: PoseState, dt: float) -> tuple[float, float]:
        """Brake as hard as allowed, reaching exactly zero speed when possible this tick."""
        if dt <= 0.0:
            return (0.0, 0.0)
        return (float(np.clip(-state.speed / dt, -self.a_max, self.a_max)), 0.0)

    def braking_distance(self, speed: float, decel: float | None = None) -> float:
        """Distance to stop from ``speed`` at deceleration ``decel`` (default a_max), metres."""
        d = self.a_max if decel is None else decel
        return speed * speed / (2.0 * d)

    def velocity_from_command(self, state: PoseState, command: ArrayLike, dt: float, *,
                              point: ArrayLike = (0.0, 0.0)) -> BodyVelocity:
        """Body-frame twist reproducing :meth:`step` over the tick.

        The linear part is the *mean* speed over the tick, ``s / dt``, so that holding the
        twist for ``dt`` lands on the same pose as :meth:`step`; the new speed is
        :meth:`travel`'s. ``point`` is as in :meth:`KinematicCar.velocity_from_command`.
        """
        _check_dt(dt)
        a, delta = self.clip_command(command)
        if dt == 0.0:
            v_mean = float(np.clip(state.speed, -self.v_max, self.v_max))
        else:
            v_mean = self.travel(state.speed, a, dt)[0] / dt
        return _twist_at(v_mean, v_mean * self.curvature_of(delta), point)


def _twist_at(v: float, omega: float, point: ArrayLike) -> BodyVelocity:
    px, py = np.asarray(point, dtype=float).reshape(2)
    return BodyVelocity(float(v - omega * py), float(omega * px), float(omega))


# ---------------------------------------------------------------------------------------
# checks
# ---------------------------------------------------------------------------------------
def point_travel(vehicle: Vehicle, poses: ArrayLike) -> NDArray[np.float64]:
    """Bound on how far any footprint point travels between consecutive poses, metres.

    Consecutive poses are assumed joined by a constant-curvature arc of the reference
    point (what :meth:`Vehicle.step` produces within a tick). The reference point drives
    ``chord * (dtheta/2) / sin(dtheta/2)``, and a point at distance ``rho`` from it adds
    at most ``rho * |dtheta|``; ``rho`` is :attr:`Vehicle.reach` (zero for discs).

    Parameters
    ----------
    vehicle : Vehicle
    poses : (N, 3) array_like

    Returns
    -------
    (N - 1,) ndarray
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if p.shape[0] < 2:
        return np.zeros(0)
    chord = np.hypot(np.diff(p[:, 0]), np.diff(p[:, 1]))
    dth = np.abs(np.diff(p[:, 2]))
    arc = chord / np.sinc(np.minimum(dth, 1.9 * np.pi) / (2.0 * np.pi))
    return arc + vehicle.reach * dth


def _prepared_region(safe_region: Polygon, tol: float):
    region = safe_region.buffer(tol) if tol > 0.0 else safe_region
    shapely.prepare(region)
    return region


_T8 = math.tan(math.pi / 8.0)          # the octagon of an inflated rectangle (footprint_coords)
_SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class _Segments:
    """Boundary segments ``a -> b`` with unit normals ``n`` and offsets ``k = n . a``."""

    a: NDArray[np.float64]      # (E, 2)
    b: NDArray[np.float64]
    n: NDArray[np.float64]
    k: NDArray[np.float64]      # (E,)
    mid: NDArray[np.float64]    # (E, 2) midpoints
    half: NDArray[np.float64]   # (E,) half lengths
    nw: NDArray[np.float64]     # (2E, 2): n, then n turned clockwise (n . w = nw . u)

    @staticmethod
    def of(a: NDArray, b: NDArray) -> "_Segments":
        d = b - a
        length = np.hypot(d[:, 0], d[:, 1])
        keep = length > 0.0
        a, b, d, length = a[keep], b[keep], d[keep], length[keep]
        n = np.stack([d[:, 1], -d[:, 0]], axis=1) / length[:, None]
        turned = np.stack([n[:, 1], -n[:, 0]], axis=1)
        return _Segments(a, b, n, np.einsum("ij,ij->i", n, a), 0.5 * (a + b), 0.5 * length,
                         np.concatenate([n, turned]))

    def __len__(self) -> int:
        return self.a.shape[0]


def _ring_segments(ring) -> tuple[NDArray, NDArray]:
    xy = np.asarray(ring.coords, dtype=float)[:, :2]
    return xy[:-1], xy[1:]


@dataclass(frozen=True)
class _HullModel:
    """A polygon as its convex hull (half-planes ``n . x <= k``) plus the boundary segments
    that do not lie on the hull (``rest``: the walls of its pockets and holes)."""

    hull: _Segments
    rest: _Segments
    polygon: Polygon            # prepared, for point queries when ``rest`` is not empty

    @staticmethod
    def of(polygon: Polygon, eps: float) -> "_HullModel | None":
        hull = polygon.convex_hull
        if hull.geom_type != "Polygon" or not hull.area > 0.0:
            return None
        ring = hull.exterior if hull.exterior.is_ccw else hull.exterior.reverse()
        h = _Segments.of(*_ring_segments(ring))
        a, b = _ring_segments(polygon.exterior)
        # an exterior segment lies on the hull when both ends are within eps/4 of one hull
        # line (they are inside the hull): a footprint kept eps inside every hull line
        # cannot touch it
        da = h.k[None, :] - a @ h.n.T
        db = h.k[None, :] - b @ h.n.T
        on_hull = np.any((da <= 0.25 * eps) & (db <= 0.25 * eps), axis=1)
        parts = [(a[~on_hull], b[~on_hull])]
        parts += [_ring_segments(r) for r in polygon.interiors]
        rest = _Segments.of(np.concatenate([p[0] for p in parts]), np.concatenate([p[1] for p in parts]))
        if len(rest):
            shapely.prepare(polygon)
        return _HullModel(h, rest, polygon)


class _RectangleRegion:
    """Exact-in-effect containment of (inflated) car footprints in one safe region.

    Decides each footprint with margins that absorb rounding, against W itself (inside
    W implies inside W buffered by tol) and against a region that contains W buffered by
    tol (outside it implies outside); what neither decides goes to shapely.
    """

    def __init__(self, vehicle: "_CarGeometry", inner: _HullModel, outer: _HullModel | None,
                 tol_out: float, eps: float) -> None:
        back, front = -vehicle.overhang, vehicle.length - vehicle.overhang
        self.cx = 0.5 * (back + front)              # rectangle centre ahead of the axle
        self.a, self.b = 0.5 * vehicle.length, 0.5 * vehicle.width
        self.inner, self.outer = inner, outer
        self.tol_out, self.eps = tol_out, eps

    @staticmethod
    def build(vehicle: Vehicle, safe_region, tol: float) -> "_RectangleRegion | None":
        if not isinstance(vehicle, _CarGeometry):
            return None
        if getattr(safe_region, "geom_type", None) != "Polygon" or safe_region.is_empty \
                or not safe_region.is_valid:
            return None
        scale = 1.0 + float(np.max(np.abs(safe_region.bounds))) + 2.0 * (vehicle.reach + vehicle.length)
        eps = 1e-12 * scale                          # >> rounding of the coordinates
        if not tol >= 1e-9 * scale:
            return None
        inner = _HullModel.of(safe_region, eps)
        if inner is None:
            return None
        # GEOS buffers with round joins put the arc vertices on the circle, each chord
        # spanning at most 1.5 (pi/2) / quad_segs, and may fill concavities shallower than
        # 1 % of the distance: W.buffer(tol) lies within 1.01 tol of W (and in its hull
        # grown by tol), hence inside every hull line moved out by 1.5 tol, and inside
        # W.buffer(1.5 tol, quad_segs=4), whose chords stay >= 1.5 tol cos(3 pi/32) away
        tol_out = 1.5 * tol
        outer = None
        if len(inner.rest):
            grown = safe_region.buffer(tol_out, quad_segs=4)
            if grown.geom_type != "Polygon":
                return None
            outer = _HullModel.of(grown, eps)
            if outer is None:
                return None
            shapely.prepare(outer.polygon)
        return _RectangleRegion(vehicle, inner, outer, tol_out, eps)

    def _walls(self, frame, seg: _Segments, crossing: bool) -> NDArray[np.bool_]:
        """Per footprint: with ``crossing`` False, whether every segment is robustly apart
        from it (a gap >= eps on some separating axis: its four edge directions or the
        segment's normal); else whether some segment robustly enters its interior (an
        overlap > eps on every axis)."""
        mx, my, c, s, g = frame
        n, eps = mx.shape[0], self.eps
        # pairs whose bounding discs are apart need no more
        reach = (np.hypot(self.a + g, self.b + g) + eps)[:, None] + seg.half[None, :]
        dx = mx[:, None] - seg.mid[None, :, 0]
        dy = my[:, None] - seg.mid[None, :, 1]
        i, e = np.nonzero(dx * dx + dy * dy <= reach * reach)
        out = np.zeros(n, dtype=bool) if crossing else np.ones(n, dtype=bool)
        if i.size == 0:
            return out
        mxi, myi, ci, si, gi = mx[i], my[i], c[i], s[i], g[i]
        ax, ay = seg.a[e, 0] - mxi, seg.a[e, 1] - myi
        bx, by = seg.b[e, 0] - mxi, seg.b[e, 1] - myi
        xa, ya = ci * ax + si * ay, ci * ay - si * ax        # body frame about the centre
        xb, yb = ci * bx + si * by, ci * by - si * bx
        s1 = self.a + gi
        s2 = self.b + gi
        s3 = self.a + self.b + (1.0 + _T8) * gi
        nx, ny = seg.n[e, 0], seg.n[e, 1]
        au = np.abs(ci * nx + si * ny)
        aw = np.abs(ci * ny - si * nx)
        h = self.a * au + self.b * aw + gi * np.maximum(au + _T8 * aw, _T8 * au + aw)
        dist = np.abs(nx * ax + ny * ay)
        axes = ((xa, xb, s1, eps), (ya, yb, s2, eps),
                (xa + ya, xb + yb, s3, _SQRT2 * eps), (xa - ya, xb - yb, s3, _SQRT2 * eps))
        if crossing:
            hit = dist < h - eps
            for pa, pb, half, tol in axes:
                hit &= (np.minimum(pa, pb) < half - tol) & (np.maximum(pa, pb) > tol - half)
            out[i[hit]] = True
        else:
            apart = dist >= h + eps
            for pa, pb, half, tol in axes:
                apart |= (np.minimum(pa, pb) >= half + tol) | (np.maximum(pa, pb) <= -half - tol)
            out[i[~apart]] = False
        return out

    def classify(self, poses: NDArray, grow: NDArray) -> NDArray[np.int8]:
        """1: inside W (so inside W buffered by tol), 0: outside W buffered by tol, -1: undecided."""
        c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
        mx = poses[:, 0] + self.cx * c               # the rectangle's centre
        my = poses[:, 1] + self.cx * s
        g = np.ascontiguousarray(grow, dtype=float)
        # most outward reach beyond the hull lines n . x <= k, over the lines: the
        # footprint's support along n (n in the body frame: |n . u|, |n . w|) plus n . centre
        hull = self.inner.hull
        e = hull.k.shape[0]
        proj = hull.nw @ np.stack([c, s])             # (2E, N): n . u, n . w
        np.abs(proj, out=proj)
        au, aw = proj[:e], proj[e:]
        over = hull.n @ np.stack([mx, my])
        over -= hull.k[:, None]
        over += self.a * au
        over += self.b * aw
        over += g * np.maximum(au + _T8 * aw, _T8 * au + aw)
        worst = over.max(axis=0)
        inside = worst <= -self.eps
        outside = worst > self.tol_out + self.eps
        if len(self.inner.rest):
            frame = (mx, my, c, s, g)
            todo = np.flatnonzero(inside)
            if todo.size:
                sub = tuple(f[todo] for f in frame)
                ok = shapely.contains_xy(self.inner.polygon, sub[0], sub[1])
                inside[todo] = ok & self._walls(sub, self.inner.rest, crossing=False)
            todo = np.flatnonzero(~inside & ~outside)
            if todo.size:
                sub = tuple(f[todo] for f in frame)
                out = ~shapely.contains_xy(self.outer.polygon, sub[0], sub[1])
                if len(self.outer.rest):
                    out |= self._walls(sub, self.outer.rest, crossing=True)
                outside[todo] = out
        status = np.full(poses.shape[0], -1, dtype=np.int8)
        status[outside] = 0
        status[inside] = 1
        return status


class FootprintCheck:
    """Which footprints of a vehicle lie in a safe region, without a polygon per footprint.

    ``check.inside(poses, inflate)`` is ``shapely.covers(R, vehicle.footprints(poses,
    inflate))`` with R the prepared ``safe_region.buffer(tol)``: the same answer, for
    every footprint. For the cars (rectangles, octagons when inflated) in a valid Polygon
    W with ``tol > 0`` it is computed in closed form: a convex footprint F lies in W iff
    it lies in W's convex hull (its support along each hull normal, a formula of the
    pose), no boundary segment of W off the hull (the walls of W's pockets and holes)
    enters F (a separating-axis test on F's four edge directions and the segment's
    normal) and F's centre is in W. Each test carries a margin ``eps`` far above
    rounding: F counts as inside when it is inside W by ``eps`` (then it is inside R), as
    outside when it leaves a region containing R by ``eps``; the footprints within these
    margins of W's boundary (a band about ``1.5 tol`` wide) are decided by shapely.
    Other vehicles (discs) and regions (MultiPolygons, invalid ones, ``tol = 0``) are
    decided by shapely throughout.

    Parameters
    ----------
    vehicle : Vehicle
    safe_region : shapely Polygon
        The region W.
    tol : float
        Allowed excursion beyond W, metres, >= 0.
    """

    def __init__(self, vehicle: Vehicle, safe_region: Polygon, tol: float = 1e-6) -> None:
        if not (math.isfinite(tol) and tol >= 0.0):
            raise ValueError(f"tol must be >= 0, got {tol}")
        self.vehicle = vehicle
        self.safe_region = safe_region
        self.tol = float(tol)
        self.region = _prepared_region(safe_region, self.tol)
        self._fast = _RectangleRegion.build(vehicle, safe_region, self.tol)

    @property
    def closed_form(self) -> bool:
        """Whether footprints are decided in closed form (else all by shapely)."""
        return self._fast is not None

    def inside(self, poses: ArrayLike, inflate: ArrayLike = 0.0) -> NDArray[np.bool_]:
        """Per pose: the footprint (grown by ``inflate``) lies in W buffered by ``tol``.

        Parameters
        ----------
        poses : (N, 3) array_like
        inflate : float or (N,) array_like
            As :meth:`Vehicle.footprint_coords`, metres.
        """
        p = np.asarray(poses, dtype=float).reshape(-1, 3)
        grow = np.broadcast_to(np.asarray(inflate, dtype=float), (p.shape[0],))
        if p.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        if self._fast is None:
            return shapely.covers(self.region, self.vehicle.footprints(p, grow))
        status = np.concatenate([self._fast.classify(p[i:i + 2048], grow[i:i + 2048])
                                 for i in range(0, p.shape[0], 2048)])
        ok = status > 0
        band = np.flatnonzero(status < 0)
        if band.size:
            ok[band] = shapely.covers(self.region, self.vehicle.footprints(p[band], grow[band]))
        return ok


def swept_inflation(vehicle: Vehicle, poses: ArrayLike, margin: ArrayLike = 0.0) -> NDArray[np.float64]:
    """Inflation of each sampled footprint that covers the sweep to its neighbours, metres.

    Half the larger :func:`point_travel` of the two adjacent intervals, plus ``margin``
    (one value, or one per pose: each interval takes the larger of its two ends').
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    travel = point_travel(vehicle, p)
    m = np.array(np.broadcast_to(np.asarray(margin, dtype=float), (p.shape[0],)))
    half = m.copy()
    if travel.size:
        edge = np.maximum(m[:-1], m[1:]) + 0.5 * travel
        half[:-1] = np.maximum(half[:-1], edge)
        half[1:] = np.maximum(half[1:], edge)
    return half


def swept_violation(vehicle: Vehicle, poses: ArrayLike, safe_region: Polygon, *,
                    tol: float = 1e-6, margin: ArrayLike = 0.0,
                    check: FootprintCheck | None = None) -> int | None:
    """First sampled pose whose swept footprint leaves the safe region, or None.

    Each sampled footprint is inflated by half the larger :func:`point_travel` of its two
    adjacent intervals, which covers everything swept between the samples.

    Parameters
    ----------
    vehicle : Vehicle
    poses : (N, 3) array_like
        Poses along a path made of constant-curvature pieces between samples.
    safe_region : shapely Polygon
        The region W, metres.
    tol : float
        Allowed excursion beyond W, metres.
    margin : float or (N,) array_like
        Extra clearance required from W's boundary, metres (>= 0), one for all poses or
        one per pose.
    check : FootprintCheck, optional
        ``FootprintCheck(vehicle, safe_region, tol)``, for callers that check many paths
        against one region (then ``safe_region`` and ``tol`` are not used).

    Returns
    -------
    int or None
        Index into ``poses`` of the first violation.
    """
    p = np.asarray(poses, dtype=float).reshape(-1, 3)
    if check is None:
        check = FootprintCheck(vehicle, safe_region, tol)
    ok = check.inside(p, swept_inflation(vehicle, p, margin))
    bad = np.flatnonzero(~ok)
    return int(bad[0]) if bad.size else None


def footprint_inside(footprint_polygon: Polygon, safe_region: Polygon, *, tol: float = 1e-6) -> bool:
    """Whether a footprint lies inside the safe region, allowing ``tol`` metres outside.

    Parameters
    ----------
    footprint_polygon : shapely Polygon
        E.g. :meth:`Vehicle.footprint`.
    safe_region : shapely Polygon
        The region W.
    tol : float
        Metres, >= 0.

    >>> from shapely.geometry import box
    >>> footprint_inside(box(0, 0, 1, 1), box(0, 0, 2, 2)), footprint_inside(box(1, 1, 3, 2), box(0, 0, 2, 2))
    (True, False)
    """
    if tol < 0.0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    if safe_region.covers(footprint_polygon):
        return True
    return -footprint_margin(footprint_polygon, safe_region) <= tol


def footprint_margin(footprint_polygon: Polygon, safe_region: Polygon) -> float:
    """Signed clearance between a footprint and the boundary of the safe region, metres.

    Positive: the footprint is inside W and this is its distance to W's boundary.
    Negative: the footprint sticks out and this is minus the largest distance of an
    outside point from W.

    >>> from shapely.geometry import box
    >>> footprint_margin(box(0.5, 0.5, 1, 1), box(0, 0, 2, 2))
    0.5
    """
    if safe_region.covers(footprint_polygon):
        return float(footprint_polygon.distance(safe_region.boundary))
    outside = footprint_polygon.difference(safe_region)
    if outside.is_empty:
        return 0.0
    pts = shapely.points(shapely.get_coordinates(outside))
    return -float(np.max(shapely.distance(safe_region, pts)))


def path_inside(vehicle: Vehicle, poses: Sequence[PoseState] | ArrayLike,
                safe_regions: Polygon | Sequence[Polygon], *, tol: float = 1e-6,
                swept: bool = False) -> int | None:
    """Index of the first pose whose footprint leaves its safe region, or None.

    Parameters
    ----------
    vehicle : Vehicle
    poses : sequence of PoseState or (N, 3) array_like
        The path, e.g. logged poses.
    safe_regions : Polygon or sequence of Polygon
        One region for all poses, or one per pose (the W in force at that pose).
    tol : float
        Allowed excursion, metres.
    swept : bool
        Also check between samples (see :func:`swept_violation`), assuming
        constant-curvature arcs between consecutive poses under the same region.
    """
    if len(poses) and isinstance(poses[0], PoseState):
        arr = np.array([p.as_array() for p in poses], dtype=float)
    else:
        arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    n = arr.shape[0]
    if isinstance(safe_regions, Polygon) or hasattr(safe_regions, "geom_type"):
        regions = [safe_regions] * n
    else:
        regions = list(safe_regions)
        if len(regions) != n:
            raise ValueError(f"safe_regions must be one polygon or {n} polygons, got {len(regions)}")
    if n == 0:
        return None
    # group consecutive poses under the same region for vectorised checks
    start = 0
    while start < n:
        stop = start + 1
        while stop < n and regions[stop] is regions[start]:
            stop += 1
        chunk = arr[start:stop]
        if swept:
            bad = swept_violation(vehicle, chunk, regions[start], tol=tol)
        else:
            region = _prepared_region(regions[start], tol)
            ok = shapely.covers(region, vehicle.footprints(chunk))
            idx = np.flatnonzero(~ok)
            bad = int(idx[0]) if idx.size else None
        if bad is not None:
            return start + bad
        start = stop
    return None
