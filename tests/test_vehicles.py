"""Vehicle models against closed forms, footprints and the containment checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Point, Polygon, box

from agents.vehicles import (
    BodyVelocity,
    DynamicCar,
    GroundNoise,
    Holonomic,
    KinematicCar,
    PoseState,
    Unicycle,
    arc_displacement,
    footprint_inside,
    footprint_margin,
    path_inside,
    point_travel,
    swept_violation,
    wrap_angle,
)

CAR = KinematicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0)
DYN = DynamicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0, a_max=0.5)
UNI = Unicycle(radius=0.3, v_max=1.0, omega_max=2.0)
HOL = Holonomic(radius=0.3, v_max=1.0)


def integrate(vehicle, state, command, total, n):
    for _ in range(n):
        state = vehicle.step(state, command, total / n)
    return state


# --- closed forms -------------------------------------------------------------------------
def test_unicycle_constant_turn_is_circle_of_radius_v_over_omega():
    v, w = 0.8, 0.5
    centre = np.array([0.0, v / w])            # left of the start pose heading +x
    s = PoseState(0.0, 0.0, 0.0)
    for _ in range(50):
        s = UNI.step(s, (v, w), 0.37)
        assert math.hypot(s.x - centre[0], s.y - centre[1]) == pytest.approx(v / w, abs=1e-9)
    full = UNI.step(PoseState(1.0, 2.0, 0.3), (v, w), 2 * math.pi / w)
    assert (full.x, full.y) == pytest.approx((1.0, 2.0), abs=1e-9)


def test_unicycle_turns_on_the_spot():
    s = UNI.step(PoseState(1.0, 2.0, 0.0), (0.0, 1.0), 0.5)
    assert (s.x, s.y, s.theta) == pytest.approx((1.0, 2.0, 0.5))


def test_kinematic_car_at_full_steer_turns_at_r_min():
    assert CAR.r_min == pytest.approx(1.4 / math.tan(0.6))
    s = PoseState(0.0, 0.0, 0.0)
    pts = []
    for _ in range(40):
        s = CAR.step(s, (1.0, CAR.delta_max), 0.25)
        pts.append((s.x, s.y))
    d = np.hypot(np.array(pts)[:, 0], np.array(pts)[:, 1] - CAR.r_min)
    assert np.allclose(d, CAR.r_min, atol=1e-9)
    # right turn, reversing: same radius, centre on the right
    s = CAR.step(PoseState(0.0, 0.0, 0.0), (-1.0, -CAR.delta_max), 1.0)
    assert math.hypot(s.x, s.y + CAR.r_min) == pytest.approx(CAR.r_min)
    assert s.x < 0.0


def test_kinematic_car_heading_rate_is_v_tan_delta_over_L():
    s = CAR.step(PoseState(0.0, 0.0, 0.0), (0.7, 0.3), 0.1)
    assert s.theta == pytest.approx(0.7 * math.tan(0.3) / 1.4 * 0.1)


def test_commands_are_clipped_to_bounds():
    assert CAR.clip_command((5.0, 2.0)) == (1.0, 0.6)
    assert UNI.clip_command((-5.0, -9.0)) == (-1.0, -2.0)
    assert HOL.clip_command((3.0, 4.0)) == pytest.approx((0.6, 0.8))
    assert DYN.clip_command((-3.0, -1.0)) == (-0.5, -0.6)


def test_dynamic_car_speed_saturates_and_respects_a_max():
    s = PoseState(0.0, 0.0, 0.0, 0.0)
    speeds = [0.0]
    for _ in range(60):
        s = DYN.step(s, (10.0, 0.2), 0.1)          # a clipped to a_max
        speeds.append(s.speed)
    dv = np.diff(speeds)
    assert np.all(np.abs(dv) <= DYN.a_max * 0.1 + 1e-12)
    assert max(speeds) == pytest.approx(DYN.v_max)
    assert speeds[-1] == pytest.approx(DYN.v_max)
    # braking from v_max: stops after v^2 / (2 a) when the command brings v to zero
    s = PoseState(0.0, 0.0, 0.0, 1.0)
    x0 = s.x
    while abs(s.speed) > 1e-12:
        s = DYN.step(s, DYN.stop_command(s, 0.1), 0.1)
    assert s.x - x0 == pytest.approx(DYN.braking_distance(1.0), abs=1e-9)


def test_dynamic_car_travel_closed_form():
    s, v = DYN.travel(0.2, 0.5, 1.0)
    assert (s, v) == pytest.approx((0.2 + 0.25, 0.7))
    s, v = DYN.travel(0.8, 0.5, 1.0)              # saturates after 0.4 s
    assert v == pytest.approx(1.0)
    assert s == pytest.approx(0.8 * 0.4 + 0.25 * 0.16 + 0.6)
    s, v = DYN.travel(0.3, -0.5, 2.0)             # through zero into reverse
    assert (s, v) == pytest.approx((0.6 - 1.0, -0.7))


def test_holonomic_moves_in_world_frame_and_keeps_heading():
    s = HOL.step(PoseState(0.0, 0.0, 1.0), (0.0, -1.0), 2.0)
    assert (s.x, s.y, s.theta) == pytest.approx((0.0, -2.0, 1.0))


@settings(max_examples=60, deadline=None)
@given(
    v=st.floats(-1.0, 1.0), d=st.floats(-0.6, 0.6), a=st.floats(-0.5, 0.5),
    dt1=st.floats(0.0, 2.0), dt2=st.floats(0.0, 2.0), v0=st.floats(-1.0, 1.0),
)
def test_steps_compose_exactly(v, d, a, dt1, dt2, v0):
    for veh, cmd, s0 in ((CAR, (v, d), PoseState(0.3, -0.2, 0.4)),
                         (UNI, (v, 2 * d), PoseState(0.3, -0.2, 0.4)),
                         (DYN, (a, d), PoseState(0.3, -0.2, 0.4, v0))):
        once = veh.step(s0, cmd, dt1 + dt2)
        twice = veh.step(veh.step(s0, cmd, dt1), cmd, dt2)
        assert (once.x, once.y, once.theta, once.speed) == pytest.approx(
            (twice.x, twice.y, twice.theta, twice.speed), abs=1e-9)


def test_arc_displacement_quarter_circle():
    dx, dy = arc_displacement(0.0, math.pi, math.pi / 2)  # radius 2, quarter turn
    assert (float(dx), float(dy)) == pytest.approx((2.0, 2.0))


def test_wrap_angle_range():
    for a in np.linspace(-20, 20, 101):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert math.cos(w) == pytest.approx(math.cos(a))


# --- velocities for the physics world ----------------------------------------------------
def _integrate_twist(state: PoseState, tw: BodyVelocity, dt: float, n: int = 4000) -> PoseState:
    x, y, th = state.x, state.y, state.theta
    h = dt / n
    for _ in range(n):
        c, s = math.cos(th + 0.5 * tw.omega * h), math.sin(th + 0.5 * tw.omega * h)
        x += (c * tw.vx - s * tw.vy) * h
        y += (s * tw.vx + c * tw.vy) * h
        th += tw.omega * h
    return PoseState(x, y, th)


@pytest.mark.parametrize("veh,cmd,s0", [
    (HOL, (0.3, -0.6), PoseState(0.0, 0.0, 0.7)),
    (UNI, (0.8, 1.1), PoseState(0.0, 0.0, 0.7)),
    (CAR, (-0.9, 0.5), PoseState(0.0, 0.0, 0.7)),
    (DYN, (0.5, -0.4), PoseState(0.0, 0.0, 0.7, 0.6)),
    (DYN, (-0.5, 0.4), PoseState(0.0, 0.0, 0.7, 0.2)),
])
def test_velocity_from_command_reproduces_step(veh, cmd, s0):
    dt = 0.8
    tw = veh.velocity_from_command(s0, cmd, dt)
    got = _integrate_twist(s0, tw, dt)
    want = veh.step(s0, cmd, dt)
    assert (got.x, got.y, got.theta) == pytest.approx((want.x, want.y, want.theta), abs=1e-6)


def test_velocity_at_an_offset_point():
    s0 = PoseState(0.0, 0.0, 0.0)
    point = (0.7, 0.1)                      # e.g. the rectangle's centre
    tw = CAR.velocity_from_command(s0, (1.0, 0.4), 0.1, point=point)
    omega = math.tan(0.4) / 1.4
    assert (tw.vx, tw.vy, tw.omega) == pytest.approx((1.0 - omega * 0.1, omega * 0.7, omega))


# --- footprints ---------------------------------------------------------------------------
def test_car_footprint_reference_is_rear_axle():
    fp = CAR.footprint(PoseState(0.0, 0.0, 0.0))
    back = (2.0 - 1.4) / 2
    assert fp.bounds == pytest.approx((-back, -0.5, 2.0 - back, 0.5))
    assert fp.area == pytest.approx(2.0)
    rotated = CAR.footprint(PoseState(1.0, 1.0, math.pi / 2))
    assert rotated.bounds == pytest.approx((0.5, 1.0 - back, 1.5, 1.0 + 2.0 - back))
    custom = KinematicCar(2.0, 1.0, 1.4, 0.6, 1.0, rear_overhang=0.0)
    assert custom.footprint((0.0, 0.0, 0.0)).bounds == pytest.approx((0.0, -0.5, 2.0, 0.5))


def test_disc_footprint_circumscribes_the_disc():
    fp = UNI.footprint(PoseState(2.0, -1.0, 0.3))
    disc = Point(2.0, -1.0).buffer(0.3 * (1 - 1e-9), quad_segs=64)
    assert fp.covers(disc)
    assert fp.area == pytest.approx(math.pi * 0.09, rel=0.01)


def test_inflated_footprint_contains_minkowski_sum():
    for veh in (CAR, UNI):
        pose = (0.4, -0.3, 0.9)
        grown = veh.footprint(pose, inflate=0.2)
        exact = veh.footprint(pose).buffer(0.2 * (1 - 1e-9), quad_segs=32)
        assert grown.covers(exact)
        assert grown.area - exact.area < 0.02


def test_vectorised_footprints_match_single():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 2.0, 1.0], [-1.0, 0.5, -2.0]])
    many = CAR.footprints(poses)
    for p, fp in zip(poses, many):
        assert fp.equals(CAR.footprint(p))


# --- ground noise -------------------------------------------------------------------------
def test_ground_noise_scales_with_sqrt_distance():
    noise = GroundNoise(position_std=0.05, heading_std=0.02)
    rng = np.random.default_rng(7)
    s0 = PoseState(0.0, 0.0, 0.0)
    assert noise.perturb(s0, 0.0, rng) == s0
    ends = np.array([noise.perturb(s0, 4.0, rng).as_array() for _ in range(4000)])
    assert np.std(ends[:, 0]) == pytest.approx(0.05 * 2.0, rel=0.06)
    assert np.std(ends[:, 2]) == pytest.approx(0.02 * 2.0, rel=0.06)
    # driving one metre in ten ticks accumulates the per-metre std
    xs = []
    for _ in range(1500):
        s = s0
        for _ in range(10):
            s = CAR.step(s, (1.0, 0.0), 0.1, noise=noise, rng=rng)
        xs.append(s.y)
    assert np.std(xs) == pytest.approx(0.05, rel=0.1)


def test_noise_needs_rng():
    with pytest.raises(ValueError, match="rng"):
        CAR.step(PoseState(0, 0, 0), (1.0, 0.0), 0.1, noise=GroundNoise(0.1, 0.1))


# --- checks -------------------------------------------------------------------------------
def test_footprint_inside_and_margin():
    W = box(-1.0, -1.0, 3.0, 1.0)
    fp = CAR.footprint((0.0, 0.0, 0.0))
    assert footprint_inside(fp, W)
    assert footprint_margin(fp, W) == pytest.approx(0.5)
    out = CAR.footprint((1.5, 0.0, 0.0))          # front at 3.2
    assert not footprint_inside(out, W)
    assert footprint_margin(out, W) == pytest.approx(-0.2)
    assert footprint_inside(out, W, tol=0.25)


def test_path_inside_finds_first_violation():
    W = box(-1.0, -1.0, 3.0, 1.0)
    poses = [PoseState(x, 0.0, 0.0) for x in np.linspace(0.0, 2.0, 11)]
    assert path_inside(CAR, poses, W) == 7                  # x = 1.4 puts the front at 3.1
    assert path_inside(CAR, poses[:7], W) is None
    regions = [W] * 5 + [box(-5, -5, 5, 5)] * 6
    assert path_inside(CAR, poses, regions) is None
    with pytest.raises(ValueError, match="safe_regions"):
        path_inside(CAR, poses, [W, W])


def test_swept_check_sees_between_samples():
    # a U-shaped region: the two end poses are inside, the straight between them is not
    U = Polygon([(-1, -1), (5, -1), (5, 3), (4, 3), (4, 0), (0, 0), (0, 3), (-1, 3)])
    poses = np.array([[-0.5, 2.0, 0.0], [4.5, 2.0, 0.0]])
    assert path_inside(UNI, poses, U) is None
    assert path_inside(UNI, poses, U, swept=True) is not None
    assert swept_violation(UNI, poses, U) is not None


def test_point_travel_bound():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    assert point_travel(CAR, poses) == pytest.approx([1.0])
    spin = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5]])
    assert point_travel(CAR, spin) == pytest.approx([0.5 * CAR.reach])
    assert point_travel(UNI, spin) == pytest.approx([0.0])


@pytest.mark.parametrize("kwargs,name", [
    (dict(radius=0.0, v_max=1.0), "radius"),
    (dict(radius=1.0, v_max=-1.0), "v_max"),
])
def test_holonomic_validation(kwargs, name):
    with pytest.raises(ValueError, match=name):
        Holonomic(**kwargs)


def test_car_validation():
    with pytest.raises(ValueError, match="delta_max"):
        KinematicCar(2.0, 1.0, 1.4, 2.0, 1.0)
    with pytest.raises(ValueError, match="wheelbase"):
        KinematicCar(2.0, 1.0, 0.0, 0.5, 1.0)
    with pytest.raises(ValueError, match="a_max"):
        DynamicCar(2.0, 1.0, 1.4, 0.5, 1.0, a_max=0.0)
    with pytest.raises(ValueError, match="rear_overhang"):
        KinematicCar(2.0, 1.0, 1.4, 0.5, 1.0, rear_overhang=3.0)
    with pytest.raises(ValueError, match="omega_max"):
        Unicycle(0.3, 1.0, 0.0)
    with pytest.raises(ValueError, match="dt"):
        CAR.step(PoseState(0, 0, 0), (1.0, 0.0), -0.1)
    with pytest.raises(ValueError, match="command"):
        CAR.step(PoseState(0, 0, 0), (1.0, float("nan")), 0.1)
    with pytest.raises(ValueError, match="position_std"):
        GroundNoise(-1.0, 0.0)
