"""The cars' per-tick guard: after the coming tick a brake along some steering must keep the footprint in W."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from commflock.agents.vehicles.lowlevel.checks import _inside, _noise_margin
from commflock.agents.vehicles.lowlevel.paths import _arc_samples
from commflock.agents.vehicles.lowlevel.state import ControllerState, _pose
from commflock.agents.vehicles.lowlevel.stopping import brake_length, stop_run_on, tracking_clearance
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar, Vehicle
from commflock.agents.vehicles.models.poses import PoseState

__all__ = ["brake_ok"]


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


def _turn_rate(st: ControllerState, speed: float, kappa: float) -> float:
    """Bound on the turn rate at the measured pose, rad/s: the body turned along the last
    command's curvature and turns along ``kappa`` now (1/m)."""
    last = st.vehicle.curvature_of(st.last_command[1])
    return abs(speed) * max(abs(kappa), abs(last))


def brake_ok(st: ControllerState, pose: PoseState, dt: float, delta: float, driven: float = 0.0,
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
        if brake_ok(st, pose, dt, delta):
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
    return brake_ok(st, veh.step(pose, cmd, dt), dt, veh.clip_command(cmd)[1], max(-lo, hi), measured=pose)


def _brake(st: ControllerState, pose: PoseState, dt: float) -> tuple[float, float]:
    """Stop; the dynamic car brakes along a steering whose brake path stays in W."""
    veh = st.vehicle
    if not isinstance(veh, DynamicCar) or abs(pose.speed) < 1e-12:
        return veh.stop_command(pose, dt)
    a = veh.stop_command(pose, dt)[0]
    last = st.last_command[1]
    delta = _brake_steer(st, pose, dt, prefer=(last,))
    return (a, last if delta is None else delta)
