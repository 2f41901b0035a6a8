"""A fast kinematic car's claim holds its body's run-on after a stop.

In the model a kinematic car (4.16) stops at once; in the pymunk world its wheels do,
but the joint that pulls its body changes the body's velocity by at most
``drive_accel`` (100 m/s^2 by default) and a substep late, so from 6 m/s the body runs
on 0.21 m at any steering. A claim grown by the 0.05 m margin only (enough below about
2 m/s: fig4.16 drives at 1 m/s), and a neighbour's estimate of the footprint grown by
the margin, do not hold it. These tests use only what the two-level controller offers,
whatever the claim grows by, so they also fail on a claim grown by the margin alone. The run-on
they ask to be held is the world's own, measured here.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import shapely
from shapely.geometry import Polygon

from commflock.agents.behavior import AgentContext, Observation
from commflock.agents.vehicles.twolevel import TwoLevel, brake_claim, claim_growth, claim_radius, neighbour_claim
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar
from commflock.agents.vehicles.models.footprint import footprint_margin
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

from test_twolevel_fallback import _Box     # a high level whose W is a fixed box

DT = 0.1
LAG = 0.01               # one substep of the default 10 per tick
MARGIN = 0.05            # footprint_margin_m's default
V_MAX = 6.0
CAR = KinematicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=V_MAX)
STANDING = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=V_MAX, a_max=2.0)
PARAMS = {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "delta_max_rad": 0.6}


def _group(vehicle: str, origin: tuple[float, float], extra: dict) -> dict:
    return {"count": 1, "behavior": "hold", "vehicle": vehicle, "radius_m": 2.5, "v_max": V_MAX,
            "start": {"kind": "grid", "origin": list(origin), "spacing_m": 20.0},
            "params": {**PARAMS, "plan_period_s": 1.0, **extra}}


def _scenario(*groups: dict):
    return parse_scenario({"name": "kin-lag", "seed": 1, "duration_s": 60.0, "dt_s": DT,
                           "world": {"bounds": [-500.0, -500.0, 500.0, 500.0]}, "groups": list(groups)},
                          source="test:kin-lag")


def _driven(delta: float) -> World:
    """The pymunk world with one kinematic car driven at ``V_MAX`` along ``delta`` for 3 s."""
    world = World(_scenario(_group("kinematic-car", (0.0, 0.0), {})), [(0.0, 0.0)])
    for _ in range(30):
        world.step([("car", (V_MAX, delta))])
    return world


def _stop(world: World, delta: float):
    """Poses of the world's car over the 2 s after a stop command (the model stops at once)."""
    for _ in range(20):
        world.step([("car", (0.0, delta))])
        yield tuple(float(v) for v in world.poses()[0])


def _run_on(delta: float) -> float:
    """How far the world's footprint gets from where the stop was commanded, metres."""
    world = _driven(delta)
    start = CAR.footprint(world.poses()[0])
    worst = 0.0
    for pose in _stop(world, delta):
        corners = shapely.points(np.asarray(CAR.footprint(np.array(pose)).exterior.coords))
        worst = max(worst, float(np.max(shapely.distance(corners, start))))
    return worst


def _beside(pose, gap: float) -> tuple[float, float, float]:
    """A car of the same size beside ``pose``, on its left, ``gap`` metres between footprints."""
    side = CAR.width + gap
    return (pose[0] - side * math.sin(pose[2]), pose[1] + side * math.cos(pose[2]), pose[2])


def _published_region(pose, velocity, delta: float) -> Polygon:
    """The region the kinematic car 0 publishes at a replanning at ``pose`` with sensed
    ``velocity`` (its last command steering ``delta``), a standing dynamic car 1 beside it
    whose claim reaches to 0.08 m of its footprint."""
    x, y = pose[0] - 1.0, pose[1] - 1.0
    scenario = _scenario(_group("kinematic-car", (x, y), {}), _group("dynamic-car", (x + 50.0, y), {"a_max": 2.0}))
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _Box((x, y, x + 2.0, y + 2.0)))
    other = _beside(pose, 0.15)
    state = car.initial_state()
    action = None
    for k in (9, 10):                                  # the second tick replans, a tick after the first
        obs = Observation(k=k, t=k * DT, pose=np.array(pose), velocity=np.asarray(velocity, dtype=float),
                          neighbor_ids=np.array([1]), neighbor_positions=np.array([other[:2]]),
                          neighbor_radii=np.array([2.5]), neighbor_headings=np.array([other[2]]))
        state = replace(state, low=replace(state.low, last_command=(V_MAX, delta)))
        state, action = car.step(state, obs)
    assert obs.k % car.plan_every == 0
    # the neighbour's claim cuts what the body may sweep, not the footprint
    theirs = neighbour_claim(STANDING, other, other, DT, grow=MARGIN, lag_s=LAG)
    assert not CAR.footprint(np.array(pose)).intersects(theirs)
    assert CAR.footprint(np.array(pose), 0.1).intersects(theirs)
    return Polygon(action.safe_region)


@pytest.mark.parametrize("delta", [0.0, 0.6, -0.6])
def test_the_world_runs_on_after_a_stop(delta):
    """What the fix rests on: the body runs on far beyond the margin (0.21 m)."""
    assert 0.15 < _run_on(delta) < 0.25


@pytest.mark.parametrize("delta", [0.0, 0.6, -0.3])
def test_the_fallback_region_holds_the_run_on(delta):
    """Fails before the claim grew by the run-on: the region held the footprint grown by
    0.05 m (and 0.07 m beside the neighbour), the body runs on 0.21 m."""
    pose = (1.0, 2.0, 0.4)
    velocity = (V_MAX * math.cos(pose[2]), V_MAX * math.sin(pose[2]), V_MAX * CAR.curvature_of(delta))
    region = _published_region(pose, velocity, delta)
    assert region.buffer(1e-6).contains(CAR.footprint(np.array(pose), _run_on(delta)))


@pytest.mark.parametrize("delta", [0.0, 0.6])
def test_the_world_stops_inside_the_published_region(delta):
    """In the pymunk world: stopping from 6 m/s, the whole footprint stays inside the
    region published at the replanning (the car's claim)."""
    world = _driven(delta)
    pose = tuple(float(v) for v in world.poses()[0])
    velocity = world.velocities()[0]
    assert math.hypot(velocity[0], velocity[1]) == pytest.approx(V_MAX)
    region = _published_region(pose, velocity, delta)
    worst = min(footprint_margin(CAR.footprint(np.array(p)), region) for p in _stop(world, delta))
    assert worst >= 0.0


@pytest.mark.parametrize("speed,delta", [(6.0, 0.0), (6.0, 0.6), (-6.0, -0.6), (3.0, 0.3), (1.0, 0.0)])
def test_a_neighbours_estimate_holds_a_fast_kinematic_cars_claim(speed, delta):
    """A neighbour's estimate contains the car's own claim and what its body may sweep
    stopping from 6 m/s, and stays within the radius used to skip far neighbours."""
    pose = (10.0, -4.0, 1.0)
    seen = (pose[0] - speed * DT * math.cos(pose[2]), pose[1] - speed * DT * math.sin(pose[2]), pose[2])
    kappa = CAR.curvature_of(delta)
    own = brake_claim(CAR, pose, speed, kappa, DT, grow=claim_growth(CAR, MARGIN, LAG, speed, kappa, DT))
    swept = CAR.footprint(np.array(pose), _run_on(0.6))
    for before in (seen, None):
        estimate = neighbour_claim(CAR, pose, before, DT, grow=MARGIN, lag_s=LAG)
        assert own.difference(estimate).area < 1e-9
        assert estimate.buffer(1e-9).contains(swept)
        coords = np.asarray(estimate.exterior.coords)
        radius = claim_radius(CAR, pose, before, DT, grow=MARGIN, lag_s=LAG)
        # a footprint's radius is exact: its corners reach it up to rounding
        assert float(np.max(np.hypot(coords[:, 0] - pose[0], coords[:, 1] - pose[1]))) <= radius + 1e-9


def test_fast_kinematic_cars_planned_at_the_same_tick_get_disjoint_regions():
    """Two kinematic cars at 6 m/s side by side, their cells split between them: what
    each adds (its claim) the other removes, and each region holds its run-on."""
    scenario = _scenario({**_group("kinematic-car", (0.0, 0.0), {}), "count": 2})
    cars = [TwoLevel(AgentContext(i, scenario, scenario.agent_group(i)), _Box(b))
            for i, b in enumerate([(-40.0, -40.0, 40.0, 1.2), (-40.0, 1.2, 40.0, 40.0)])]
    now = [(0.0, 0.0, 0.0), _beside((0.0, 0.0, 0.0), 0.6)]
    before = [(x - V_MAX * DT, y, t) for x, y, t in now]
    regions = []
    for i, car in enumerate(cars):
        j, state = 1 - i, car.initial_state()
        for k, poses in ((9, before), (10, now)):
            obs = Observation(k=k, t=k * DT, pose=np.array(poses[i]), velocity=np.array([V_MAX, 0.0, 0.0]),
                              neighbor_ids=np.array([j]), neighbor_positions=np.array([poses[j][:2]]),
                              neighbor_radii=np.array([2.5]), neighbor_headings=np.array([poses[j][2]]))
            state = replace(state, low=replace(state.low, last_command=(V_MAX, 0.0)))
            state, action = car.step(state, obs)
        regions.append(Polygon(action.safe_region))
    run_on = _run_on(0.0)
    for pose, region in zip(now, regions):
        assert region.buffer(1e-6).contains(CAR.footprint(np.array(pose), run_on))
    assert regions[0].intersection(regions[1]).area < 1e-9


def test_slow_kinematic_cars_claim_the_margin():
    """fig4.16's cars (1 m/s): the run-on's bound is below the margin at any steering, so
    their claims and the estimates of them are as before."""
    car = KinematicCar(length=1.6, width=0.8, wheelbase=1.0, delta_max=0.6, v_max=1.0)
    assert claim_growth(car, MARGIN, LAG, 1.0, car.kappa_max, DT) == MARGIN
    pose = (3.0, 4.0, 0.5)
    assert neighbour_claim(car, pose, None, DT, grow=MARGIN, lag_s=LAG).equals(car.footprint(np.array(pose), MARGIN))
