"""A fast car's fallback region holds its brake path grown by the body's lag.

The low level keeps the tracking clearance of the body's lag behind its wheels beyond
every brake it plans (:func:`commflock.agents.vehicles.lowlevel.stopping.tracking_clearance`), so a region the car
can brake in holds its brake path grown by that clearance. When neighbours' claims cut
its region a car publishes its own claim instead; a claim grown by the 0.05 m margin
only falls short of the clearance above about 5 m/s straight (0.08 m at 8 m/s, 0.68 m at
full lock). These tests use only what the two-level controller offers, whatever the claim
grows by, so they also fail on a claim grown by the margin alone. Where
the body's run-on matters they drive the real pymunk world.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from shapely.geometry import Polygon

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.agents.vehicles.lowlevel.stopping import brake_length, tracking_clearance
from commflock.agents.vehicles.twolevel import TwoLevel, brake_claim, neighbour_claim
from commflock.agents.vehicles.models.bodies import DynamicCar
from commflock.agents.vehicles.models.footprint import footprint_margin
from commflock.agents.vehicles.models.poses import PoseState, arc_displacement
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

DT = 0.1
LAG = 0.01               # one substep of the default 10 per tick
MARGIN = 0.05            # footprint_margin_m's default
HMMWV = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=8.0, a_max=2.0)
PARAMS = {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "a_max": 2.0, "delta_max_rad": 0.6}


def _scenario(count: int, plan_period_s: float = 1.0):
    return parse_scenario({
        "name": "lag", "seed": 1, "duration_s": 60.0, "dt_s": DT,
        "world": {"bounds": [-500.0, -500.0, 500.0, 500.0]},
        "groups": [{"count": count, "behavior": "hold", "vehicle": "dynamic-car", "radius_m": 2.5, "v_max": 8.0,
                    "start": {"kind": "grid", "origin": [0.0, 0.0], "spacing_m": 20.0},
                    "params": {**PARAMS, "plan_period_s": plan_period_s}}]}, source="test:lag")


class _Box:
    """A high level whose W is a fixed box, far short of a fast car's brake path."""

    name = "box"
    needs_radio = False

    def __init__(self, bounds: tuple[float, float, float, float]) -> None:
        self.bounds = bounds

    def initial_state(self):
        return None

    def step(self, state, obs):
        x0, y0, x1, y1 = self.bounds
        box = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))
        return None, Action("velocity", (0.0, 0.0), waypoint=(float(obs.pose[0]), float(obs.pose[1])),
                            safe_region=box)


def _lagging_brake_path(pose, speed: float, delta: float) -> Polygon:
    """The brake path grown by the low level's tracking clearance at its end (where the
    speed lost and the distance driven are largest), from commflock.agents.vehicles.lowlevel directly."""
    kappa = HMMWV.curvature_of(delta)
    s = abs(brake_length(HMMWV, speed, DT))
    clearance = float(tracking_clearance(HMMWV, LAG, speed, 0.0, kappa, abs(speed * kappa), s))
    return brake_claim(HMMWV, pose, speed, kappa, DT, grow=clearance)


def _along(pose, delta: float, s: float) -> tuple[float, float, float]:
    """The pose ``s`` metres along the arc of steering ``delta`` from ``pose``."""
    kappa = HMMWV.curvature_of(delta)
    dx, dy = arc_displacement(pose[2], np.array([s]), np.array([kappa * s]))
    return (pose[0] + float(dx[0]), pose[1] + float(dy[0]), pose[2] + kappa * s)


def _fallback_region(pose, speed: float, delta: float, cut_at: float) -> Polygon:
    """The region car 0 publishes at a replanning at ``speed`` (its last command steering
    ``delta``) when car 1 stands ``cut_at`` metres along its brake path."""
    scenario = _scenario(2)
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _Box((-3.0, -3.0, 3.0, 3.0)))
    other = _along(pose, delta, cut_at)
    state = car.initial_state()
    action = None
    for k in (9, 10):                                  # the second tick replans, a tick after the first
        obs = Observation(k=k, t=k * DT, pose=np.array(pose), velocity=np.zeros(3), neighbor_ids=np.array([1]),
                          neighbor_positions=np.array([other[:2]]), neighbor_radii=np.array([2.5]),
                          neighbor_headings=np.array([other[2]]), wheel_speed=speed)
        state = replace(state, low=replace(state.low, last_command=(0.0, delta)))
        state, action = car.step(state, obs)
    assert obs.k % car.plan_every == 0
    # the neighbour's claim cuts the brake path, not the footprint: the car keeps its claim
    theirs = neighbour_claim(HMMWV, other, other, DT, grow=MARGIN)   # standing: no lag
    assert brake_claim(HMMWV, pose, speed, HMMWV.curvature_of(delta), DT).intersects(theirs)
    assert not HMMWV.footprint(np.array(pose)).intersects(theirs)
    return Polygon(action.safe_region)


@pytest.mark.parametrize("speed,delta,cut_at", [(8.0, 0.0, 12.0), (8.0, 0.6, 9.0), (8.0, -0.6, 9.0),
                                                (6.0, 0.3, 8.0), (-2.0, 0.0, -5.0)])
def test_the_fallback_region_holds_the_lagging_brake_path(speed, delta, cut_at):
    """Fails before the claim grew by the lag clearance: at 8 m/s straight the region
    held the brake path grown by 0.05 m, the low level needs 0.08 m (at full lock 0.68)."""
    pose = (1.0, 2.0, 0.4)
    region = _fallback_region(pose, speed, delta, cut_at)
    assert region.buffer(1e-6).contains(_lagging_brake_path(pose, speed, delta))


@pytest.mark.parametrize("delta", [0.0, 0.6])
def test_the_world_brakes_inside_the_fallback_region(delta):
    """The thesis's requirement in the pymunk world: braking from 8 m/s along the last
    command, the whole footprint stays inside the region published at the replanning."""
    scenario = _scenario(1)
    world = World(scenario, [(0.0, 0.0)])
    for _ in range(40):                                # reach 8 m/s along delta
        world.step([("accel", (HMMWV.a_max, delta))])
    x, y, theta = (float(v) for v in world.poses()[0])
    speed = float(world.speed[0])
    assert speed == pytest.approx(8.0)
    region = _fallback_region((x, y, theta), speed, delta, 9.0)
    model = PoseState(x, y, theta, speed)
    worst = math.inf
    for _ in range(60):
        command = (HMMWV.stop_command(model, DT)[0], delta)
        world.step([("accel", command)])
        model = HMMWV.step(model, command, DT)
        px, py, pt = (float(v) for v in world.poses()[0])
        worst = min(worst, footprint_margin(HMMWV.footprint(np.array([px, py, pt])), region))
    assert model.speed == 0.0 and abs(float(world.speed[0])) < 1e-9
    assert worst >= 0.0


def test_fast_cars_planned_at_the_same_tick_get_disjoint_regions():
    """Two cars at 8 m/s, their high levels' cells split at x = 0: car 0's brake path runs
    into car 1's cell, short of car 1's own. What car 0 adds there (its claim, grown by
    its lag clearance) car 1 removes (its estimate of that claim)."""
    scenario = _scenario(2)
    cars = [TwoLevel(AgentContext(i, scenario, scenario.agent_group(i)), _Box(b))
            for i, b in enumerate([(-40.0, -40.0, 0.0, 40.0), (0.0, -40.0, 40.0, 40.0)])]
    now = [(-1.5, 0.0, 1.45), (6.0, 0.0, 0.5 * math.pi)]
    before = [(x - 0.8 * math.cos(t), y - 0.8 * math.sin(t), t) for x, y, t in now]
    regions = []
    for i, car in enumerate(cars):
        j, state = 1 - i, car.initial_state()
        for k, poses in ((9, before), (10, now)):
            obs = Observation(k=k, t=k * DT, pose=np.array(poses[i]), velocity=np.zeros(3),
                              neighbor_ids=np.array([j]), neighbor_positions=np.array([poses[j][:2]]),
                              neighbor_radii=np.array([2.5]), neighbor_headings=np.array([poses[j][2]]),
                              wheel_speed=8.0)
            state = replace(state, low=replace(state.low, last_command=(0.0, 0.0)))
            state, action = car.step(state, obs)
        regions.append(Polygon(action.safe_region))
    assert _lagging_brake_path(now[0], 8.0, 0.0).bounds[2] > 1.0          # into car 1's cell
    for pose, region in zip(now, regions):
        assert region.buffer(1e-6).contains(_lagging_brake_path(pose, 8.0, 0.0))
    assert regions[0].intersection(regions[1]).area < 1e-9


@pytest.mark.parametrize("speed", [5.5, 8.0])
def test_a_lone_fast_car_keeps_its_cell_and_its_brake_path_beyond_it(speed):
    """With no neighbour at all: the lagging brake path runs out of W, and a claim grown
    by the margin only did not hold it beyond W, so the check fell back to the claim and
    the car lost its whole cell (and the claim did not hold the brake path either)."""
    scenario = _scenario(1)
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _Box((-10.0, -10.0, 10.0, 10.0)))
    state = car.initial_state()
    state = replace(state, low=replace(state.low, last_command=(0.0, 0.0)))
    obs = Observation(k=10, t=1.0, pose=np.zeros(3), velocity=np.zeros(3), neighbor_ids=np.zeros(0, dtype=int),
                      neighbor_positions=np.zeros((0, 2)), neighbor_radii=np.zeros(0),
                      neighbor_headings=np.zeros(0), wheel_speed=speed)
    _, action = car.step(state, obs)
    region = Polygon(action.safe_region).buffer(1e-6)
    path = _lagging_brake_path((0.0, 0.0, 0.0), speed, 0.0)
    assert path.bounds[2] > 10.0                       # the brake runs out of W
    assert region.contains(path)
    assert region.contains(Polygon([(-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)]))
