"""A fast kinematic car driven by the low level stops with its footprint inside W.

In the model a kinematic car (4.16) stops at once. In the pymunk world its wheels do,
but its body follows them a substep late and is pulled by a joint that changes its
velocity by at most ``drive_accel`` (100 m/s^2 by default), so from ``v`` it runs on
about ``lag v + v^2 / (2 drive_accel)``: 0.21 m from 6 m/s. The low level's per-tick
guard keeps both: with the lag's part alone (0.06 m from 6 m/s) a car at 4.5 to 6 m/s that
stops at W's edge (at its waypoint, or where W ends short of it) runs its footprint
up to 0.09 m out of W. These tests drive the real world with what the low level and the
two-level controller offer, whatever the guard keeps of the joint's part, so they also
fail on a guard that keeps the lag's part alone.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
from commflock.agents.vehicles.lowlevel.state import initial_state
from commflock.agents.vehicles.twolevel import TwoLevel
from commflock.agents.vehicles.models.bodies import KinematicCar
from commflock.agents.vehicles.models.footprint import footprint_margin
from commflock.agents.vehicles.models.poses import PoseState
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

DT = 0.1
PARAMS = {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "delta_max_rad": 0.6}
#: the footprint's front bumper ahead of the rear axle, metres (the rear overhang is
#: (length - wheelbase) / 2 = 0.65 m)
FRONT = 4.6 - 0.65


def _car(v_max: float) -> KinematicCar:
    return KinematicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=v_max)


def _world(v_max: float, extra: dict | None = None) -> World:
    scenario = _scenario(v_max, extra)
    return World(scenario, [(0.0, 0.0)])


def _scenario(v_max: float, extra: dict | None = None):
    return parse_scenario({"name": "runon", "seed": 1, "duration_s": 60.0, "dt_s": DT,
                           "world": {"bounds": [-500.0, -500.0, 500.0, 500.0]},
                           "groups": [{"count": 1, "behavior": "hold", "vehicle": "kinematic-car",
                                       "radius_m": 2.5, "v_max": v_max,
                                       "start": {"kind": "grid", "origin": [0.0, 0.0], "spacing_m": 20.0},
                                       "params": {**PARAMS, "plan_period_s": 1.0, **(extra or {})}}]},
                          source="test:runon")


def _sensed(world: World) -> tuple[PoseState, np.ndarray]:
    """The car's measured pose with its signed speed (from the sensed velocity), and that velocity."""
    x, y, theta = (float(v) for v in world.poses()[0])
    velocity = world.velocities()[0]
    speed = math.hypot(velocity[0], velocity[1])
    if math.cos(theta) * velocity[0] + math.sin(theta) * velocity[1] < 0.0:
        speed = -speed
    return PoseState(x, y, theta, speed), velocity


def _drive_low_level(v_max: float, region: Polygon, waypoint, ticks: int) -> tuple[float, PoseState, str]:
    """Drive the world's car by ``lowlevel_step`` towards ``waypoint`` in ``region`` for
    ``ticks`` ticks, then 2 s more at rest (the body runs on after the last stop).
    Returns the smallest footprint margin in W over all ticks, the final pose and mode."""
    car, world = _car(v_max), _world(v_max)
    state = initial_state(car)
    worst = math.inf
    for k in range(ticks + 20):
        pose, _ = _sensed(world)
        worst = min(worst, footprint_margin(car.footprint(pose), region))
        if k < ticks:
            state, command = lowlevel_step(state, pose, waypoint, region, DT)
        else:
            command = car.stop_command(pose, DT)
        world.step([("car", command)])
    pose, _ = _sensed(world)
    return min(worst, footprint_margin(car.footprint(pose), region)), pose, state.mode


@pytest.mark.parametrize("v_max", [3.0, 4.5, 6.0])
@pytest.mark.parametrize("gap", [0.06, 0.1, 0.15])
def test_a_fast_car_stops_at_its_waypoint_inside_w(v_max, gap):
    """Its waypoint puts the front bumper ``gap`` metres short of W's edge: the lag's part
    of the run-on fits there, the joint's does not (before: up to 0.07 m out of W)."""
    waypoint = (30.0, 0.0)
    region = box(-2.0, -2.0, waypoint[0] + FRONT + gap, 2.0)
    worst, pose, mode = _drive_low_level(v_max, region, waypoint, 160)
    assert worst >= 0.0
    # it drove all the way, up to a tick's travel short of the waypoint at most
    assert pose.x > waypoint[0] - v_max * DT - 0.05
    assert mode in ("arrived", "blocked")


@pytest.mark.parametrize("v_max", [3.0, 4.5, 6.0])
def test_a_fast_car_stops_where_w_ends_short_of_its_waypoint(v_max):
    """W ends 5 m short of the waypoint: the car approaches and must stop at W's edge
    (before: up to 0.09 m out of W from 6 m/s)."""
    edge = 30.0
    region = box(-2.0, -2.0, edge, 2.0)
    worst, pose, mode = _drive_low_level(v_max, region, (edge + 5.0, 0.0), 160)
    assert worst >= 0.0
    assert pose.x + FRONT > edge - 1.0                   # it got to the edge
    assert mode == "blocked"


@pytest.mark.parametrize("v_max", [4.5, 6.0])
@pytest.mark.parametrize("region,waypoint", [
    (box(-3.0, -3.0, 30.0, 30.0), (40.0, 10.0)),
    (box(-3.0, -3.0, 30.0, 30.0), (40.0, 25.0)),
    (box(-3.0, -30.0, 30.0, 3.0), (40.0, -12.0)),
    (Polygon([(-3.0, -3.0), (28.0, -3.0), (34.0, 6.0), (-3.0, 6.0)]), (50.0, 2.0)),
], ids=["left", "left-steep", "right", "slanted-edge"])
def test_a_fast_car_turning_towards_an_edge_stops_inside_w(v_max, region, waypoint):
    """The waypoint lies beyond W's edge off the car's heading: it turns, approaches the
    edge at an angle, and must stop with a corner at it (the lag's part alone, from 6 m/s: up to
    0.04 m out of W)."""
    worst, pose, mode = _drive_low_level(v_max, region, waypoint, 200)
    assert worst >= 0.0
    footprint = _car(v_max).footprint(pose)
    assert footprint.distance(region.exterior) < 1.0       # it got to the edge
    assert mode == "blocked"


class _Goal:
    """A high level that hands a fixed waypoint and a fixed box W every planning period."""

    name = "goal"
    needs_radio = False

    def __init__(self, waypoint: tuple[float, float], bounds: tuple[float, float, float, float]) -> None:
        self.waypoint, self.bounds = waypoint, bounds

    def initial_state(self):
        return None

    def step(self, state, obs):
        x0, y0, x1, y1 = self.bounds
        return None, Action("velocity", (0.0, 0.0), waypoint=self.waypoint,
                            safe_region=((x0, y0), (x1, y0), (x1, y1), (x0, y1)))


@pytest.mark.parametrize("v_max,drive_accel", [(6.0, None), (4.0, 50.0), (6.0, 50.0)])
def test_a_two_level_car_keeps_its_footprint_in_its_published_region(v_max, drive_accel):
    """The two-level controller in the world, a group's ``drive_accel`` (the world's pull
    as well) passed down to the guard: every footprint, at the tick a region is published
    and the one after (as ``commflock.orchestrator.logs.checks.footprint_report`` judges), is inside it.
    With 50 m/s^2 the body runs on 0.39 m from 6 m/s."""
    extra = {} if drive_accel is None else {"drive_accel": drive_accel}
    scenario = _scenario(v_max, extra)
    world = World(scenario, [(0.0, 0.0)])
    car = _car(v_max)
    edge = 30.0
    agent = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)),
                     _Goal((edge - FRONT - 0.15, 0.0), (-3.0, -3.0, edge, 3.0)))
    state = agent.initial_state()
    worst, last = math.inf, None
    for k in range(140):
        pose, velocity = _sensed(world)
        if last is not None:                           # the tick after the last published one
            worst = min(worst, footprint_margin(car.footprint(pose), last))
        obs = Observation(k=k, t=k * DT, pose=np.array([pose.x, pose.y, pose.theta]), velocity=velocity,
                          neighbor_ids=np.zeros(0, dtype=int), neighbor_positions=np.zeros((0, 2)),
                          neighbor_radii=np.zeros(0), neighbor_headings=np.zeros(0))
        state, action = agent.step(state, obs)
        region = Polygon(action.safe_region)
        worst = min(worst, footprint_margin(car.footprint(pose), region))
        last = region
        world.step([("car", action.u)])
    assert worst >= 0.0
    assert _sensed(world)[0].x + FRONT > edge - 1.5     # it got to the edge
