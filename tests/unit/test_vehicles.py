"""Vehicle models against closed forms, footprints and the containment checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import shapely
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.affinity import rotate
from shapely.geometry import MultiPolygon, Point, Polygon, box

from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle
from commflock.agents.vehicles.models.footprint import (
    FootprintCheck,
    footprint_inside,
    footprint_margin,
    path_inside,
    point_travel,
    swept_inflation,
    swept_violation,
)
from commflock.agents.vehicles.models.poses import BodyVelocity, GroundNoise, PoseState, arc_displacement, wrap_angle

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


# --- the closed-form containment check ----------------------------------------------------
def _reference(vehicle, region, poses, inflate, tol):
    """What FootprintCheck.inside must say: shapely on polygons, in the prepared region W
    buffered by tol (prepared geometry may decide touching cases apart from unprepared)."""
    grown = region.buffer(tol) if tol > 0 else region
    shapely.prepare(grown)
    return shapely.covers(grown, vehicle.footprints(poses, inflate))


def _star(rng, n, r_lo, r_hi):
    ang = 2.0 * math.pi * (np.arange(n) + rng.uniform(0.1, 0.9, n)) / n
    rad = rng.uniform(r_lo, r_hi, n)
    return Polygon(np.column_stack([rad * np.cos(ang), rad * np.sin(ang)]))


def _region(kind: str, rng) -> Polygon:
    """A safe region: convex, or with pockets, holes and the round arcs of buffers."""
    car = KinematicCar(2.5, 1.2, 1.6, 0.6, 1.0)
    if kind == "convex":
        return shapely.convex_hull(shapely.multipoints(rng.uniform(-5, 5, (rng.integers(3, 12), 2))))
    if kind == "star":
        return _star(rng, int(rng.integers(5, 14)), 1.5, 5.0)
    if kind == "hole":
        outer = box(-5, -4, 5, 4)
        hole = Point(rng.uniform(-2, 2, 2)).buffer(rng.uniform(0.3, 1.2), quad_segs=int(rng.integers(1, 8)))
        return outer.difference(hole)
    if kind == "notch":                       # a slit, narrower than a footprint
        x = rng.uniform(-2, 2)
        return box(-5, -4, 5, 4).difference(box(x - 0.05, rng.uniform(-3, 0), x + 0.05, 5))
    if kind == "union":                       # a cell holding its car's own footprint (TwoLevel)
        cell = shapely.convex_hull(shapely.multipoints(rng.uniform(-3, 3, (8, 2))))
        centre = cell.centroid
        pose = (centre.x + rng.uniform(-0.5, 0.5), centre.y + rng.uniform(-0.5, 0.5),
                rng.uniform(-math.pi, math.pi))
        return cell.union(car.footprint(pose).buffer(0.05))
    # "bite": a cell without a neighbour's (grown) footprint
    cell = box(-4, -3, 4, 3)
    pose = (rng.uniform(-4, 4), rng.uniform(-3, 3), rng.uniform(-math.pi, math.pi))
    part = cell.difference(car.footprint(pose).buffer(0.05))
    return part if part.geom_type == "Polygon" else max(part.geoms, key=lambda g: g.area)


@settings(max_examples=120, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(["convex", "star", "hole", "notch", "union", "bite"]),
    length=st.floats(1.0, 3.0), width=st.floats(0.5, 1.5), overhang=st.floats(0.0, 1.0),
    tol=st.sampled_from([1e-6, 1e-4, 1e-2]),
)
def test_footprint_check_agrees_with_shapely_covers(seed, kind, length, width, overhang, tol):
    rng = np.random.default_rng(seed)
    car = KinematicCar(length, width, 0.8 * length, 0.6, 1.0, rear_overhang=overhang * length)
    region = _region(kind, rng)
    n = 300
    b = region.bounds
    poses = np.column_stack([rng.uniform(b[0] - 1, b[2] + 1, n), rng.uniform(b[1] - 1, b[3] + 1, n),
                             rng.uniform(-4.0, 4.0, n)])
    inflate = np.where(rng.uniform(size=n) < 0.3, 0.0, rng.uniform(0.0, 0.3, n))
    check = FootprintCheck(car, region, tol)
    assert check.closed_form == (region.geom_type == "Polygon" and region.is_valid)
    got = check.inside(poses, inflate)
    assert np.array_equal(got, _reference(car, region, poses, inflate, tol))
    assert np.array_equal(check.inside(poses), _reference(car, region, poses, 0.0, tol))


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(["convex", "star", "hole", "notch", "union", "bite"]),
    excess=st.sampled_from([-2.0, -1.0, -1e-3, 0.0, 1e-3, 0.5, 1.0, 1.0 + 1e-6, 1.5, 2.0]),
)
def test_footprint_check_agrees_on_footprints_touching_the_boundary(seed, kind, excess):
    # footprints pushed against a boundary segment or corner of W until they stick out
    # by ``excess * tol``: they touch W, W buffered by tol, or lie in between
    rng = np.random.default_rng(seed)
    car = KinematicCar(2.5, 1.2, 1.6, 0.6, 1.0)
    tol = 1e-6
    region = _region(kind, rng)
    rings = [region.exterior, *region.interiors]
    xy = np.concatenate([np.asarray(r.coords)[:-1] for r in rings])
    nxt = np.concatenate([np.roll(np.asarray(r.coords)[:-1], -1, axis=0) for r in rings])
    poses, inflate = [], []
    for _ in range(60):
        k = rng.integers(xy.shape[0])
        a, b = xy[k], nxt[k]
        d = b - a
        if not np.hypot(*d) > 1e-9:
            continue
        normal = np.array([d[1], -d[0]]) / np.hypot(*d)       # outward on the exterior ring
        if region.exterior.is_ccw is False:
            normal = -normal
        base = a + rng.uniform(0.0, 1.0) * d
        if rng.uniform() < 0.4:                               # into the corner at b
            e = nxt[(k + 1) % xy.shape[0]] - b
            if np.hypot(*e) > 1e-9:
                other = np.array([e[1], -e[0]]) / np.hypot(*e) * (1 if region.exterior.is_ccw else -1)
                if np.hypot(*(normal + other)) > 1e-6:
                    normal = (normal + other) / np.hypot(*(normal + other))
                    base = b
        th = rng.uniform(-math.pi, math.pi) if rng.uniform() < 0.7 else math.atan2(d[1], d[0])
        grow = 0.0 if rng.uniform() < 0.5 else rng.uniform(0.0, 0.1)
        fp = car.footprint_coords([(0.0, 0.0, th)], grow)[0]
        reach = np.max(fp @ normal)                           # support along the normal
        shift = base + (excess * tol - reach) * normal
        poses.append((shift[0], shift[1], th))
        inflate.append(grow)
    poses, inflate = np.array(poses), np.array(inflate)
    check = FootprintCheck(car, region, tol)
    assert np.array_equal(check.inside(poses, inflate), _reference(car, region, poses, inflate, tol))


def test_footprint_check_exact_touching_cases():
    # axis-aligned, exactly representable: footprints flush with W, with W buffered by
    # tol (which lies tol out, up to the buffer's rounding), and a hair beyond either
    car = KinematicCar(2.0, 1.0, 1.0, 0.6, 1.0, rear_overhang=0.5)      # x in [-0.5, 1.5]
    W = box(0.0, 0.0, 4.0, 2.0)
    tol = 2.0 ** -20
    fronts = (4.0, 4.0 - 2.0 ** -30, 4.0 + tol / 2, 4.0 + tol, 4.0 + tol * (1 + 2.0 ** -20), 4.0 + 2 * tol)
    for front in fronts:
        for y in (0.5, 1.5, 1.5 + tol, 0.5 - tol / 2):
            poses = np.array([[front - 1.5, y, 0.0]])
            check = FootprintCheck(car, W, tol)
            for grow in (0.0, 2.0 ** -10):
                p = poses - [[grow, 0.0, 0.0]]
                assert check.inside(p, grow)[0] == _reference(car, W, p, grow, tol)[0]


def test_footprint_check_falls_back_to_shapely():
    W = box(-3, -3, 3, 3)
    assert FootprintCheck(CAR, W).closed_form
    assert not FootprintCheck(UNI, W).closed_form                   # discs
    assert not FootprintCheck(CAR, W, tol=0.0).closed_form
    two = MultiPolygon([box(-3, -3, 0, 3), box(1, -3, 4, 3)])
    assert not FootprintCheck(CAR, two).closed_form
    rng = np.random.default_rng(3)
    poses = np.column_stack([rng.uniform(-3, 4, 200), rng.uniform(-3, 3, 200), rng.uniform(-3, 3, 200)])
    for veh, region, tol in ((UNI, W, 1e-6), (CAR, W, 0.0), (CAR, two, 1e-6), (HOL, rotate(W, 0.3), 1e-6)):
        got = FootprintCheck(veh, region, tol).inside(poses, 0.05)
        assert np.array_equal(got, _reference(veh, region, poses, 0.05, tol))
    with pytest.raises(ValueError, match="tol"):
        FootprintCheck(CAR, W, tol=-1.0)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), kind=st.sampled_from(["convex", "star", "union", "bite"]),
       margin=st.sampled_from([0.0, 0.02]))
def test_swept_violation_with_check_is_the_shapely_sweep(seed, kind, margin):
    rng = np.random.default_rng(seed)
    region = _region(kind, rng)
    car = KinematicCar(2.5, 1.2, 1.6, 0.6, 1.0)
    start = np.array([rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-3, 3)])
    s = np.linspace(0.0, rng.uniform(1, 6), 80) * rng.choice([-1, 1])
    kappa = rng.uniform(-0.43, 0.43)
    dx, dy = arc_displacement(start[2], s, kappa * s)
    poses = np.column_stack([start[0] + dx, start[1] + dy, start[2] + kappa * s])
    half = swept_inflation(car, poses, margin)
    ok = _reference(car, region, poses, half, 1e-6)
    want = int(np.flatnonzero(~ok)[0]) if not ok.all() else None
    assert swept_violation(car, poses, region, margin=margin) == want
    check = FootprintCheck(car, region, 1e-6)
    assert swept_violation(car, poses, region, margin=margin, check=check) == want
