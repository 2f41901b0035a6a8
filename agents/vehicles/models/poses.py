"""Pose, body velocity and ground drift of a platform, and the exact arc a constant-curvature move drives."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["PoseState", "BodyVelocity", "GroundNoise", "arc_displacement", "wrap_angle"]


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
