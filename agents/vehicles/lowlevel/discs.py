"""Low-level controllers of the disc robots: the holonomic disc and the unicycle."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from commflock.agents.vehicles.lowlevel.checks import _inside
from commflock.agents.vehicles.lowlevel.paths import _arc_samples, _direct_arc
from commflock.agents.vehicles.lowlevel.state import ControllerState, _pose
from commflock.agents.vehicles.models.bodies import Holonomic, Unicycle
from commflock.agents.vehicles.models.poses import PoseState, wrap_angle

__all__: list[str] = []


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
