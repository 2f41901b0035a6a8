"""The four platforms as pure integrators with their footprints (thesis eq. 3.1, 4.16, §4.5.2).

Examples
--------
>>> car = KinematicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0)
>>> s = car.step(PoseState(0.0, 0.0, 0.0), (1.0, 0.0), 2.0)
>>> round(s.x, 9), round(s.y, 9), round(s.theta, 9)
(2.0, 0.0, 0.0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from commflock.agents.vehicles.models.poses import BodyVelocity, GroundNoise, PoseState, arc_displacement

__all__ = ["Vehicle", "Holonomic", "Unicycle", "KinematicCar", "DynamicCar"]


_DISC_SIDES = 32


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
