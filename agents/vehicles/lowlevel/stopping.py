"""How far a vehicle travels once it stops: brake length, the body's lag clearance and its run-on, metres."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.vehicles.models.bodies import DynamicCar, Vehicle

__all__ = ["brake_length", "tracking_clearance", "stop_run_on"]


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
        The model (its :attr:`~commflock.agents.vehicles.models.bodies.Vehicle.reach`).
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
    >>> from commflock.agents.vehicles.models.bodies import KinematicCar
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
