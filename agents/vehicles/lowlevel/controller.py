"""The low-level step (pure) and its plan/act wrapper, dispatching on the vehicle type.

Examples
--------
>>> from shapely.geometry import box
>>> from commflock.agents.vehicles.models.bodies import KinematicCar
>>> from commflock.agents.vehicles.models.poses import PoseState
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
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike
from shapely.geometry import Polygon

from commflock.agents.vehicles.lowlevel.discs import _holonomic_step, _unicycle_step
from commflock.agents.vehicles.lowlevel.execution import _car_step, _tick_travel, _turn_round
from commflock.agents.vehicles.lowlevel.planning import _replan
from commflock.agents.vehicles.lowlevel.state import ControllerState, LowLevelParams, initial_state
from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle, Vehicle
from commflock.agents.vehicles.models.footprint import FootprintCheck
from commflock.agents.vehicles.models.poses import PoseState

__all__ = ["lowlevel_step", "LowLevelController", "accept_waypoint"]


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
    st = accept_waypoint(ctrl_state, (float(wp[0]), float(wp[1])), safe_region)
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
        st = accept_waypoint(self._state, self._waypoint, safe_region)
        if isinstance(st.vehicle, (KinematicCar, DynamicCar)) and st.mode == "idle":
            st = _replan(st, pose_state)
        self._state = st

    def act(self, pose_state: PoseState, dt: float) -> tuple[float, float]:
        """The command for the coming tick of ``dt`` seconds (stop before any ``plan``)."""
        if self._waypoint is None:
            return self._state.vehicle.stop_command(pose_state, dt)
        self._state, cmd = lowlevel_step(self._state, pose_state, self._waypoint, self._region, dt)
        return cmd


def accept_waypoint(st: ControllerState, wp: tuple[float, float], region: Polygon) -> ControllerState:
    """The controller state for a (new) waypoint [m] and safe region W; the same pair keeps its plan."""
    same = (st.waypoint == wp and st.region is not None
            and (region is st.region or region.equals_exact(st.region, 0.0)))
    if same:
        return st
    ready = FootprintCheck(st.vehicle, region, st.params.tol)
    return replace(st, waypoint=wp, region=region, _ready=ready, segments=(), final=None,
                   final_cost=0.0, mode="idle", retry=False)
