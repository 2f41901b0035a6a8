"""The low-level controllers: reaching waypoints while the footprint stays in W (§4.5.2)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from commflock.agents.vehicles.lowlevel.checks import plan_inside, settle_sweeps, PathSweeps
from commflock.agents.vehicles.lowlevel.controller import LowLevelController, accept_waypoint, lowlevel_step
from commflock.agents.vehicles.lowlevel.paths import sample_path, turn_then_straight
from commflock.agents.vehicles.lowlevel.state import LowLevelParams, Segment, initial_state
from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle
from commflock.agents.vehicles.models.footprint import footprint_inside, footprint_margin, swept_inflation
from commflock.agents.vehicles.models.poses import GroundNoise, PoseState, arc_displacement

CAR = KinematicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0)
DYN = DynamicCar(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0, a_max=0.5)
UNI = Unicycle(radius=0.4, v_max=1.0, omega_max=1.5)
HOL = Holonomic(radius=0.4, v_max=1.0)
DT = 0.1
SUB = 4


@dataclass
class Run:
    poses: list = field(default_factory=list)
    commands: list = field(default_factory=list)
    modes: list = field(default_factory=list)
    min_margin: float = math.inf
    state: object = None

    @property
    def final(self) -> PoseState:
        return self.poses[-1]

    @property
    def reversed(self) -> bool:
        return any(p.speed < -1e-9 for p in self.poses)


def drive(vehicle, start, waypoint, region, *, horizon=80.0, noise=None, rng=None,
          params=None, regions=None) -> Run:
    """Closed loop with the exact model; the margin to W is measured at every sub-step."""
    run = Run(poses=[start])
    state = initial_state(vehicle, params)
    pose = start
    for k in range(int(round(horizon / DT))):
        W = regions(k) if regions is not None else region
        state, cmd = lowlevel_step(state, pose, waypoint, W, DT)
        run.commands.append(cmd)
        run.modes.append(state.mode)
        for _ in range(SUB):
            pose = vehicle.step(pose, cmd, DT / SUB, noise=noise, rng=rng)
            run.poses.append(pose)
            run.min_margin = min(run.min_margin, footprint_margin(vehicle.footprint(pose), W))
        if state.mode in ("arrived", "blocked") and abs(pose.speed) < 1e-9 and not state.retry:
            break
    run.state = state
    return run


def dist(pose: PoseState, waypoint) -> float:
    return math.hypot(pose.x - waypoint[0], pose.y - waypoint[1])


# --- geometry of the primary path ----------------------------------------------------------
def test_turn_then_straight_closed_forms():
    r = 2.0
    assert turn_then_straight((0, 0, 0), (5, 0), r, +1, +1) == pytest.approx((0.0, 5.0))
    assert turn_then_straight((0, 0, 0), (2, 2), r, +1, +1) == pytest.approx((math.pi, 0.0))
    assert turn_then_straight((0, 0, 0), (0, 4), r, +1, +1) == pytest.approx((2 * math.pi, 0.0))
    assert turn_then_straight((0, 0, 0), (0.5, 1.0), r, +1, +1) is None      # inside the circle
    arc, line = turn_then_straight((0, 0, 0), (-3, -4), r, -1, -1)             # reversing
    segs = [Segment(-1, -1 / r, arc), Segment(-1, 0.0, line)]
    poses, _, _ = sample_path(CAR, (0, 0, 0), segs, 0.05)
    assert poses[-1, :2] == pytest.approx((-3, -4), abs=1e-9)


# --- reaching waypoints in an open box ---------------------------------------------------------
@pytest.mark.parametrize("vehicle", [CAR, DYN, UNI, HOL], ids=lambda v: type(v).__name__)
def test_reaches_waypoints_from_random_poses_in_open_box(vehicle):
    rng = np.random.default_rng(2024)
    W = box(-8.0, -8.0, 8.0, 8.0)
    prm = LowLevelParams()
    for _ in range(8):
        start = PoseState(*rng.uniform(-4, 4, 2), rng.uniform(-math.pi, math.pi))
        waypoint = tuple(rng.uniform(-4.5, 4.5, 2))
        run = drive(vehicle, start, waypoint, W)
        assert run.state.mode == "arrived"
        assert dist(run.final, waypoint) <= prm.goal_tol
        assert run.min_margin >= 0.0
        assert abs(run.final.speed) < 1e-9 or not isinstance(vehicle, DynamicCar)


def test_kinematic_car_turns_at_r_min_slowly_then_drives_straight_fast():
    run = drive(CAR, PoseState(0.0, 0.0, 0.0), (3.0, 5.0), box(-8, -8, 8, 8))
    v = np.array([c[0] for c in run.commands])
    steer = np.array([c[1] for c in run.commands])
    turning = np.abs(steer) > 0.5
    straight = np.abs(steer) < 1e-6
    assert turning.any() and straight.any()
    assert np.all(steer[turning] == pytest.approx(CAR.delta_max))
    assert v[turning].max() <= 0.4 * CAR.v_max + 1e-9
    assert v[straight].max() == pytest.approx(CAR.v_max, rel=0.05)
    assert np.flatnonzero(turning).max() < np.flatnonzero(straight).min()   # turn, then straight
    assert not run.reversed and not (v < 0).any()


def test_dynamic_car_bounded_acceleration_and_stops_at_waypoint():
    run = drive(DYN, PoseState(0.0, 0.0, 0.0), (-2.0, 6.0), box(-8, -8, 8, 8))
    a = np.array([c[0] for c in run.commands])
    speeds = np.array([p.speed for p in run.poses])
    assert np.all(np.abs(a) <= DYN.a_max + 1e-12)
    assert np.all(np.abs(speeds) <= DYN.v_max + 1e-12)
    assert run.state.mode == "arrived" and abs(run.final.speed) < 1e-9
    assert dist(run.final, (-2.0, 6.0)) <= 0.05


# --- Fig. 4.18 situations -------------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_waypoint_behind_in_tight_region_is_reached_by_reversing(vehicle):
    W = box(-3.0, -1.2, 3.0, 1.2)                  # a 2.4 m wide corridor, r_min = 2.05 m
    waypoint = (-1.5, 0.3)
    run = drive(vehicle, PoseState(0.0, 0.0, 0.0), waypoint, W)
    assert run.state.mode == "arrived"
    assert dist(run.final, waypoint) <= 0.05
    assert run.reversed or any(c[0] < 0 for c in run.commands)
    assert run.min_margin >= 0.0


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_waypoint_too_close_reverses_then_drives_ahead(vehicle):
    waypoint = (1.0, 1.2)                          # inside the left minimum turning circle
    assert turn_then_straight((0, 0, 0), waypoint, CAR.r_min, +1, +1) is None
    run = drive(vehicle, PoseState(0.0, 0.0, 0.0), waypoint, box(-4, -3, 5, 4))
    assert run.state.mode == "arrived" and run.min_margin >= 0.0
    speeds = np.array([p.speed for p in run.poses]) if vehicle is DYN else \
        np.array([c[0] for c in run.commands])
    back = np.flatnonzero(speeds < -1e-9)
    ahead = np.flatnonzero(speeds > 1e-9)
    assert back.size and ahead.size and back.min() < ahead.max()   # reverse, then forward


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_turn_that_would_leave_region_is_replaced_by_manoeuvre(vehicle):
    W = box(-4.0, -1.5, 2.3, 5.0)                  # the direct left turn swings out at x = 3.06
    waypoint = (-2.0, 3.5)
    run = drive(vehicle, PoseState(0.0, 0.0, 0.0), waypoint, W)
    assert run.min_margin >= 0.0
    assert run.state.mode == "arrived"
    assert run.reversed or any(c[0] < 0 for c in run.commands)


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_narrow_region_multi_point_turn_never_leaves(vehicle):
    W = box(-2.5, -4.5, 2.5, 1.0)                  # narrower than the car's turning sweep
    run = drive(vehicle, PoseState(0.0, 0.0, 0.0), (1.0, -3.5), W)
    assert run.min_margin >= 0.0
    assert run.state.mode in ("arrived", "blocked")
    if run.state.mode == "arrived":
        assert dist(run.final, (1.0, -3.5)) <= 0.05


# --- nothing feasible: stop ---------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", [CAR, DYN, UNI, HOL], ids=lambda v: type(v).__name__)
def test_stops_when_region_is_just_the_footprint(vehicle):
    start = PoseState(0.0, 0.0, 0.0)
    W = vehicle.footprint(start).buffer(0.01, join_style="mitre")
    run = drive(vehicle, start, (5.0, 5.0), W, horizon=3.0)
    assert run.min_margin >= 0.0
    assert dist(run.final, (0.0, 0.0)) < 0.05
    assert run.state.mode in ("blocked", "drive")        # the unicycle may turn on the spot


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_footprint_outside_region_commands_stop(vehicle):
    state = initial_state(vehicle)
    W = box(-0.2, -0.4, 1.0, 0.4)                  # smaller than the car
    state, cmd = lowlevel_step(state, PoseState(0.0, 0.0, 0.0), (5.0, 0.0), W, DT)
    assert cmd[0] == 0.0 and state.mode == "blocked"


def test_dynamic_car_brakes_in_time_when_region_shrinks():
    # cruising at v_max; the new W ends 1.6 m ahead of the front bumper: brake and stop inside
    start = PoseState(0.0, 0.0, 0.0, DYN.v_max)
    W = box(-2.0, -2.0, 1.7 + 1.6, 2.0)
    run = drive(DYN, start, (10.0, 0.0), W, horizon=10.0)
    assert run.min_margin >= 0.0
    assert abs(run.final.speed) < 1e-9
    assert run.state.mode == "blocked"


def test_region_shrinking_mid_run_stops_inside():
    big, small = box(-8, -8, 8, 8), box(-1.5, -3.5, 5.0, 3.5)

    def regions(k):
        return big if k < 30 else small

    run = drive(CAR, PoseState(0.0, 0.0, 0.0), (7.0, 6.0), None, regions=regions, horizon=30.0)
    late = run.poses[30 * SUB:]
    assert all(footprint_inside(CAR.footprint(p), small) for p in late)


# --- disc robots ---------------------------------------------------------------------------------
def test_holonomic_clipped_at_boundary():
    W = box(-2.0, -2.0, 2.0, 2.0)
    run = drive(HOL, PoseState(0.0, 0.0, 0.0), (5.0, 0.0), W, horizon=10.0)
    assert run.min_margin >= 0.0
    assert run.state.mode == "blocked"
    assert run.final.x == pytest.approx(2.0 - HOL.radius / math.cos(math.pi / 32), abs=0.05)
    speeds = [math.hypot(*c) for c in run.commands]
    assert max(speeds) <= HOL.v_max + 1e-12


def test_unicycle_turns_on_the_spot_then_drives():
    run = drive(UNI, PoseState(0.0, 0.0, 0.0), (-3.0, 0.5), box(-5, -5, 5, 5))
    v = np.array([c[0] for c in run.commands])
    first_drive = np.flatnonzero(v > 0).min()
    assert np.all(v[:first_drive] == 0.0) and first_drive > 0
    assert run.state.mode == "arrived" and run.min_margin >= 0.0


# --- noise, replay, wrapper -----------------------------------------------------------------------
@pytest.mark.parametrize("vehicle", [CAR, DYN, UNI], ids=lambda v: type(v).__name__)
def test_reaches_waypoint_with_ground_noise(vehicle):
    rng = np.random.default_rng(11)
    noise = GroundNoise(position_std=0.01, heading_std=0.01)
    W = box(-8, -8, 8, 8)
    for waypoint in ((4.0, 3.0), (-3.0, 2.0)):
        run = drive(vehicle, PoseState(0.0, 0.0, 0.3), waypoint, W, noise=noise, rng=rng)
        assert run.state.mode == "arrived"
        assert dist(run.final, waypoint) <= 0.06
        assert run.min_margin >= -0.05


def test_replay_reproduces_commands():
    W = box(-3.0, -1.2, 3.0, 1.2)
    state = initial_state(DYN)
    pose = PoseState(0.0, 0.0, 0.0)
    log = []
    for _ in range(40):
        new_state, cmd = lowlevel_step(state, pose, (-1.5, 0.3), W, DT)
        log.append((state, pose, cmd))
        state, pose = new_state, DYN.step(pose, cmd, DT)
    for old_state, old_pose, cmd in log:
        assert lowlevel_step(old_state, old_pose, (-1.5, 0.3), W, DT)[1] == cmd


def test_controller_wrapper_matches_pure_step():
    W = box(-8, -8, 8, 8)
    ctrl = LowLevelController(CAR)
    pose = PoseState(1.0, -1.0, 2.0)
    assert ctrl.act(pose, DT) == (0.0, 0.0)               # no waypoint yet
    ctrl.plan(pose, (4.0, 2.0), W)
    state = initial_state(CAR)
    for _ in range(150):
        cmd = ctrl.act(pose, DT)
        state, ref = lowlevel_step(state, pose, (4.0, 2.0), W, DT)
        assert cmd == ref
        pose = CAR.step(pose, cmd, DT)
    assert ctrl.state.mode == "arrived"


def test_validation():
    state = initial_state(CAR)
    W = box(-1, -1, 1, 1)
    with pytest.raises(ValueError, match="dt"):
        lowlevel_step(state, PoseState(0, 0, 0), (1, 0), W, 0.0)
    with pytest.raises(ValueError, match="waypoint"):
        lowlevel_step(state, PoseState(0, 0, 0), (1, 0, 3), W, DT)
    with pytest.raises(ValueError, match="safe_region"):
        lowlevel_step(state, PoseState(0, 0, 0), (1, 0), Polygon(), DT)
    with pytest.raises(ValueError, match="goal_tol"):
        LowLevelParams(goal_tol=0.0)
    with pytest.raises(ValueError, match="turn_speed"):
        LowLevelParams(turn_speed=1.5)
    with pytest.raises(ValueError, match="vehicle"):
        initial_state("car")


def test_fig4_18_reproduction(tmp_path):
    from commflock.orchestrator.experiments.reproduce import registry, run_reproduction

    result = run_reproduction(registry()["fig4.18"], tmp_path)
    assert registry()["fig4.18"].verdict(result).kind == "reproduced", result.note
    for name in "abc":
        fig = result.figures[name]
        assert fig["min_margin_m"] >= 0.0 and fig["mode"] == "arrived"
    assert not result.figures["a"]["reversed"]
    assert result.figures["b"]["reversed"] and not result.figures["b"]["direct_turn_stays_in_W"]
    assert result.figures["c"]["reversed"] and result.figures["c"]["inside_turning_circle"]
    assert (tmp_path / "fig4.18.png").exists() and (tmp_path / "fig4.18.json").exists()


# --- the planner's sweeps ------------------------------------------------------------------
def _reference_samples(vehicle, pose, segments, resolution):
    """sample_path the straightforward way: np.linspace and arc_displacement per segment."""
    p = np.asarray(pose, dtype=float)
    chunks, idx, ss = [p[None, :]], [np.array([-1])], [np.array([0.0])]
    for i, seg in enumerate(segments):
        if seg.length <= 0.0:
            continue
        spacing = 2.0 * resolution / (1.0 + vehicle.reach * abs(seg.curvature))
        n = max(1, int(math.ceil(seg.length / spacing)))
        s = np.linspace(0.0, seg.length, n + 1)[1:]
        sd = seg.direction * s
        dth = seg.curvature * sd
        dx, dy = arc_displacement(p[2], sd, dth)
        chunk = np.stack([p[0] + dx, p[1] + dy, p[2] + dth], axis=1)
        chunks.append(chunk)
        idx.append(np.full(n, i))
        ss.append(s)
        p = chunk[-1]
    return np.concatenate(chunks), np.concatenate(idx), np.concatenate(ss)


_SEG = st.builds(
    Segment, st.sampled_from([1, -1]),
    st.one_of(st.just(0.0), st.sampled_from([1 / CAR.r_min, -1 / CAR.r_min]), st.floats(-0.5, 0.5)),
    st.one_of(st.just(0.0), st.floats(1e-9, 1e-3), st.floats(0.0, 9.0)))


@settings(max_examples=150, deadline=None)
@given(pose=st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(-7, 7)),
       segments=st.lists(_SEG, max_size=5), resolution=st.sampled_from([0.02, 0.05]))
def test_sample_path_samples_are_bit_exact(pose, segments, resolution):
    got = sample_path(CAR, pose, segments, resolution)
    want = _reference_samples(CAR, pose, segments, resolution)
    for a, b in zip(got, want):
        assert a.shape == b.shape and np.array_equal(a, b)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), tight=st.booleans())
def test_lazy_sweeps_agree_with_the_plain_swept_check(seed, tight):
    # the coarse-first, batched sweeps of the planner decide each path (and find its
    # first violation) exactly as the swept check of all its samples does
    rng = np.random.default_rng(seed)
    car = KinematicCar(length=2.5, width=1.2, wheelbase=1.6, delta_max=0.6, v_max=1.0)
    r = 2.9 if tight else 6.0
    cell = Polygon([(r * math.cos(a), r * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 7)[:-1] + 0.5])
    region = cell.union(car.footprint((0.5, 0.0, 0.3)).buffer(0.05)) if rng.uniform() < 0.5 else cell
    state = accept_waypoint(initial_state(car), (0.0, 0.0), region)
    starts, paths = [], []
    for _ in range(int(rng.integers(1, 25))):
        starts.append((rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-math.pi, math.pi)))
        kappas = [0.0, 1 / car.r_min, -1 / car.r_min]
        paths.append([Segment(int(rng.choice([-1, 1])), float(rng.choice(kappas)), float(rng.uniform(0.0, 6.0)))
                      for _ in range(int(rng.integers(0, 4)))])
    want = []
    for q, path in zip(starts, paths):
        poses, seg_index, seg_s = sample_path(car, q, path, state.params.resolution)
        # each sample's clearance grows with the distance driven to it (the tracking lag's)
        offsets = np.concatenate([[0.0], np.cumsum([seg.length for seg in path])])
        driven = np.where(seg_index >= 0, offsets[np.maximum(seg_index, 0)] + seg_s, 0.0)   # -1: the start
        want.append(plan_inside(state, poses, driven))
    sweeps = PathSweeps(state, starts, paths)
    assert [sweeps.feasible(j) for j in range(len(paths))] == [w is None for w in want]
    first = next((j for j, w in enumerate(want) if w is None), None)
    assert PathSweeps(state, starts, paths).first_feasible(range(len(paths))) == first
    other = PathSweeps(state, starts, paths)
    settle_sweeps([(other, range(len(paths)))])
    assert [other.first_bad(j) for j in range(len(paths))] == want
    for j, w in enumerate(want):
        if w:
            full = sample_path(car, starts[j], paths[j], state.params.resolution)
            for a, b in zip(other.prefix(j, w), full):
                assert np.array_equal(a, b[:w])


def test_swept_inflation_is_half_the_larger_neighbouring_travel():
    poses = np.array([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.4, 0.0, 0.0], [0.5, 0.0, 0.2]])
    half = swept_inflation(CAR, poses, 0.02)
    t = [0.1, 0.3, 0.1 / np.sinc(0.2 / (2 * np.pi)) + CAR.reach * 0.2]   # the arc, its points
    assert half == pytest.approx(0.02 + 0.5 * np.array([t[0], max(t[0], t[1]), max(t[1], t[2]), t[2]]))


# --- turning round after a reversing budget ------------------------------------------------
def _follow_behind(vehicle, budget, seconds=60.0):
    """A car facing east given, every 1 s, a waypoint 0.8 m west of it (a formation that
    has turned round behind it) in a wide region: distance reversed and driven forward
    (metres) and the final pose."""
    W = box(-60.0, -6.0, 20.0, 6.0)
    params = LowLevelParams(reverse_budget=budget, carry_speed=isinstance(vehicle, DynamicCar))
    state, pose = initial_state(vehicle, params), PoseState(0.0, 0.0, 0.0)
    back = ahead = 0.0
    waypoint = None
    for k in range(int(round(seconds / DT))):
        if k % 10 == 0:
            waypoint = (pose.x - 0.8, pose.y)
        state, cmd = lowlevel_step(state, pose, waypoint, W, DT)
        new = vehicle.step(pose, cmd, DT)
        assert footprint_inside(vehicle.footprint(new), W)
        step = math.hypot(new.x - pose.x, new.y - pose.y)
        speed = cmd[0] if isinstance(vehicle, KinematicCar) else new.speed
        back, ahead = (back + step, ahead) if speed < 0.0 else (back, ahead + step)
        pose = new
    return back, ahead, pose


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_car_that_keeps_reversing_turns_round(vehicle):
    back, ahead, pose = _follow_behind(vehicle, math.inf)
    assert ahead == 0.0 and back > 14.0                 # off: reverses all the way
    back, ahead, pose = _follow_behind(vehicle, 4.0)
    assert back < 4.0 + 6.0                             # the budget, then the turn
    assert math.cos(pose.theta - math.pi) > 0.95        # facing west ...
    assert ahead > back and pose.x < -15.0              # ... driving forward, further


@pytest.mark.parametrize("vehicle", [CAR, DYN], ids=lambda v: type(v).__name__)
def test_reverse_budget_leaves_plans_alone_until_it_triggers(vehicle):
    cases = [((1.0, 1.2), box(-4, -3, 5, 4)), ((-1.5, 0.3), box(-3.0, -1.2, 3.0, 1.2)),
             ((-2.0, 3.5), box(-4.0, -1.5, 2.3, 5.0)), ((1.0, -3.5), box(-2.5, -4.5, 2.5, 1.0)),
             ((6.0, 5.0), box(-10, -10, 10, 10))]
    for waypoint, W in cases:
        runs = [drive(vehicle, PoseState(0.0, 0.0, 0.0), waypoint, W,
                      params=LowLevelParams(reverse_budget=b)) for b in (math.inf, 4.0)]
        assert not runs[1].state.turning_round
        assert runs[0].commands == runs[1].commands
