"""The low level's clearance for the world's tracking error (``tracking_lag_s``).

The pymunk body follows its wheels through a joint solved once per physics substep, so
it runs on a little beyond where the car model stops it. These tests drive the real
world (``commflock.world.physics.World``), not the model.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from commflock.agents.vehicles.lowlevel.controller import accept_waypoint, lowlevel_step
from commflock.agents.vehicles.lowlevel.guard import brake_ok
from commflock.agents.vehicles.lowlevel.state import LowLevelParams, initial_state
from commflock.agents.vehicles.lowlevel.stopping import tracking_clearance
from commflock.agents.vehicles.twolevel import brake_claim
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar
from commflock.agents.vehicles.models.footprint import footprint_margin
from commflock.agents.vehicles.models.poses import PoseState
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

DT = 0.1
LAG = 0.01               # one substep of the default 10 per tick
HMMWV = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=8.0, a_max=2.0)


def _world(vehicle: str = "dynamic-car", v_max: float = 8.0) -> World:
    scenario = parse_scenario({
        "name": "tracking", "seed": 1, "duration_s": 60.0, "dt_s": DT,
        "world": {"bounds": [-100.0, -100.0, 2000.0, 2000.0]},
        "groups": [{"count": 1, "behavior": "hold", "vehicle": vehicle, "radius_m": 2.5, "v_max": v_max,
                    "start": {"kind": "grid", "origin": [0.0, 0.0], "spacing_m": 10.0},
                    "params": {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3,
                               # a kinematic car takes no acceleration limit
                               **({"a_max": 2.0} if vehicle == "dynamic-car" else {})}}]},
        source="test:tracking")
    return World(scenario, [(0.0, 0.0)])


def _place(world: World, pose, velocity, wheel_speed: float) -> None:
    """Put body 0 at ``pose`` moving at ``velocity`` (vx, vy) with its wheels at ``wheel_speed``."""
    body, drive = world.bodies[0], world.drives[0]
    body.position = drive.position = (pose[0], pose[1])
    body.angle = pose[2]
    body.velocity = drive.velocity = (velocity[0], velocity[1])
    world.speed[0] = wheel_speed


def _measured(world: World) -> PoseState:
    x, y, theta = world.poses()[0]
    return PoseState(float(x), float(y), float(theta), float(world.speed[0]))


# fig4.20-noyield with 2 m start jitter, seed 3, car 4 at k = 4700 (from the run's log):
# the region it was handed, its pose, body velocity, wheel speed, last command and waypoint
SEED3_REGION = Polygon([
    (1156.9845597746644, 1354.9576223353681), (1162.7075965836975, 1363.7002364330867),
    (1164.3246651430409, 1363.850843153382), (1168.4398381644737, 1363.180146970785),
    (1172.8726035995835, 1360.356298355379), (1175.2293217915774, 1356.7622607483045),
    (1175.9896196868317, 1354.4967318696736), (1176.3704646911885, 1352.614268911081),
    (1176.3932745430955, 1351.2847843653233), (1176.3449639417702, 1347.4571911199216),
    (1173.0249906650577, 1342.3855401518163), (1159.0678334149754, 1344.6602955603448)])
SEED3_POSE = (1163.8919211931457, 1351.2564422765067, -9.555801500325769)
SEED3_VELOCITY = (-1.3461172226420568, 0.17859569835741554)
SEED3_WHEELS = 1.3579131049390964
SEED3_LAST = (-2.0, 0.21087170115977785)
SEED3_WAYPOINT = (1162.6053233260936, 1351.1998454868797)


def _seed3_worst_margin(params: LowLevelParams) -> float:
    """Drive seed 3's car 4 for the 2 s its region was in force, in the world; the
    smallest footprint-to-boundary margin, metres (negative: outside)."""
    world = _world()
    _place(world, SEED3_POSE, SEED3_VELOCITY, SEED3_WHEELS)
    state = replace(initial_state(HMMWV, params), last_command=SEED3_LAST)
    worst = math.inf
    for _ in range(20):
        state, cmd = lowlevel_step(state, _measured(world), SEED3_WAYPOINT, SEED3_REGION, DT)
        world.step([("accel", cmd)])
        worst = min(worst, footprint_margin(HMMWV.footprint(_measured(world)), SEED3_REGION))
    return worst


def test_seed_3s_car_stays_in_its_region_in_the_world():
    # the run's own parameters (two-level dynamic cars: carry speed and gentle turns on)
    params = LowLevelParams(carry_speed=True, gentle_turns=True)
    assert params.tracking_lag_s == LAG
    assert _seed3_worst_margin(params) > 0.0
    # without the clearance the world replays the run: the car plans a manoeuvre whose
    # brake at full lock ends 1e-6 m inside W by the model, and the body stops 1 mm out
    assert _seed3_worst_margin(replace(params, tracking_lag_s=0.0)) < -5e-4


def _brake_errors(v0: float, delta: float) -> tuple[float, float]:
    """Brake in the world from ``v0`` (reached there) along ``delta``; the largest ratio of
    the footprint's distance from the model's prediction to the clearance, and the
    largest such distance, metres."""
    world = _world()
    for _ in range(int(round(v0 / (HMMWV.a_max * DT)))):
        world.step([("accel", (HMMWV.a_max, delta))])
    start = model = _measured(world)
    kappa = HMMWV.curvature_of(delta)
    ratio, error, driven = 0.0, 0.0, 0.0
    while True:
        cmd = (HMMWV.stop_command(model, DT)[0], delta)
        world.step([("accel", cmd)])
        before = model
        model = HMMWV.step(model, cmd, DT)
        driven += abs(HMMWV.travel(before.speed, cmd[0], DT)[0])
        if model.speed == 0.0:
            for _ in range(3):                        # the body settles after the wheels
                world.step([("accel", (0.0, delta))])
        real = _measured(world)
        gap = float(np.max(np.hypot(*(HMMWV.footprint_coords(np.array([[model.x, model.y, model.theta]]))[0]
                                      - HMMWV.footprint_coords(np.array([[real.x, real.y, real.theta]]))[0]).T)))
        bound = float(tracking_clearance(HMMWV, LAG, start.speed, model.speed, kappa, abs(start.speed * kappa), driven))
        ratio, error = max(ratio, gap / bound), max(error, gap)
        if model.speed == 0.0:
            return ratio, error


@pytest.mark.parametrize("v0", [0.4, 1.8, 3.2, 8.0])
@pytest.mark.parametrize("delta", [0.0, 0.3, -0.6])
def test_the_clearance_bounds_the_worlds_brakes(v0, delta):
    ratio, error = _brake_errors(v0, delta)
    assert ratio <= 1.0
    # and it is not vacuous: the world is off by at least a third of it
    assert ratio > 0.33
    assert error > 1e-3 * v0                            # millimetres per m/s: a real error


def test_the_kinematic_cars_run_on_is_within_its_clearance():
    car = KinematicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=1.0)
    world = _world("kinematic-car", v_max=1.0)
    model = _measured(world)
    for _ in range(10):                               # drive at 1 m/s, full lock, then stop
        world.step([("car", (1.0, 0.6))])
        model = car.step(model, (1.0, 0.6), DT)
    start = _measured(world)
    model = start
    for _ in range(3):
        world.step([("car", (0.0, 0.6))])
    real = _measured(world)
    gap = float(np.max(np.hypot(*(car.footprint_coords(np.array([[model.x, model.y, model.theta]]))[0]
                                  - car.footprint_coords(np.array([[real.x, real.y, real.theta]]))[0]).T)))
    # what the guard keeps at the end of a tick at 1 m/s followed by a stop
    bound = float(tracking_clearance(car, LAG, 1.0, 0.0, car.curvature_of(0.6), car.curvature_of(0.6), 0.0))
    assert 1e-3 < gap <= bound


def test_the_guard_keeps_the_clearance_beyond_the_predicted_brake():
    # a car braking at full lock from 1.86 m/s in a region that ends 1 cm beyond its
    # predicted brake path: the model's guard accepts it, the world runs 1.3 cm further
    pose = PoseState(0.0, 0.0, 0.0, 1.86)
    kappa = HMMWV.curvature_of(-0.6)
    region = brake_claim(HMMWV, (0.0, 0.0, 0.0), 1.86, kappa, DT, grow=0.01).union(box(-3.0, -1.5, 0.0, 1.5))
    exact = replace(accept_waypoint(initial_state(HMMWV, LowLevelParams(tracking_lag_s=0.0)), (5.0, 0.0), region),
                    last_command=(0.0, -0.6))
    assert brake_ok(exact, pose, DT, -0.6)
    st = replace(exact, params=LowLevelParams())  # the same region check, with the default tracking lag
    assert not brake_ok(st, pose, DT, -0.6)
    world = _world()
    _place(world, (0.0, 0.0, 0.0), (1.86, 0.0), 1.86)
    for _ in range(3):                                # settle into the turn at speed
        world.step([("accel", (0.0, -0.6))])
    start = _measured(world)
    region = brake_claim(HMMWV, (start.x, start.y, start.theta), start.speed, kappa, DT, grow=0.01)
    model = start
    while model.speed > 0.0:
        cmd = (HMMWV.stop_command(model, DT)[0], -0.6)
        world.step([("accel", cmd)])
        model = HMMWV.step(model, cmd, DT)
    for _ in range(3):
        world.step([("accel", (0.0, -0.6))])
    assert footprint_margin(HMMWV.footprint(model), region) > 0.009
    assert footprint_margin(HMMWV.footprint(_measured(world)), region) < 0.0


def test_tracking_lag_is_validated():
    with pytest.raises(ValueError, match="tracking_lag_s"):
        LowLevelParams(tracking_lag_s=-0.01)
