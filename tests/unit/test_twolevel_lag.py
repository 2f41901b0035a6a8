"""Claims grow by the body's lag clearance, and neighbours' estimates by as much.

A car's claim grows by the margin or, if more, the lag clearance of its brake
(:func:`commflock.agents.vehicles.twolevel.claim_growth`); a neighbour estimating that claim from two
sensed poses grows its estimate by the same bound at the upper speed and curvature it
estimates, so the estimate still contains the claim and the regions stay disjoint.
"""

from __future__ import annotations

import numpy as np
import pytest
from shapely.geometry import Polygon

from commflock.agents.vehicles.twolevel import brake_claim, claim_growth, claim_radius, lag_clearance, neighbour_claim
from commflock.agents.vehicles.models.bodies import DynamicCar
from commflock.agents.vehicles.models.poses import PoseState
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

DT = 0.1
LAG = 0.01               # one substep of the default 10 per tick
MARGIN = 0.05            # footprint_margin_m's default
HMMWV = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=8.0, a_max=2.0)


def _world() -> World:
    """The pymunk world with one HMMWV-sized dynamic car at the origin."""
    scenario = parse_scenario({
        "name": "lag", "seed": 1, "duration_s": 60.0, "dt_s": DT,
        "world": {"bounds": [-500.0, -500.0, 500.0, 500.0]},
        "groups": [{"count": 1, "behavior": "hold", "vehicle": "dynamic-car", "radius_m": 2.5, "v_max": 8.0,
                    "start": {"kind": "grid", "origin": [0.0, 0.0], "spacing_m": 20.0},
                    "params": {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "a_max": 2.0}}]},
        source="test:lag")
    return World(scenario, [(0.0, 0.0)])


@pytest.mark.parametrize("speed,delta,accel", [(7.9, 0.0, 2.0), (8.0, 0.6, -2.0), (8.0, -0.6, 0.0),
                                               (5.0, 0.25, 2.0), (-2.0, 0.6, -1.0), (0.3, 0.6, -2.0)])
def test_a_neighbours_estimate_contains_a_fast_cars_claim(speed, delta, accel):
    """What a neighbour estimates from two sensed poses contains the car's claim grown by
    its lag clearance, and stays within the radius used to skip far neighbours."""
    before = PoseState(10.0, -4.0, 1.0, speed)
    now = HMMWV.step(before, (accel, delta), DT)
    pose, seen = (now.x, now.y, now.theta), (before.x, before.y, before.theta)
    kappa = HMMWV.curvature_of(delta)
    own = brake_claim(HMMWV, pose, now.speed, kappa, DT, grow=claim_growth(HMMWV, MARGIN, LAG, now.speed, kappa, DT))
    estimate = neighbour_claim(HMMWV, pose, seen, DT, grow=MARGIN, lag_s=LAG)
    assert own.difference(estimate).area < 1e-9
    _assert_within(estimate, pose, claim_radius(HMMWV, pose, seen, DT, grow=MARGIN, lag_s=LAG))
    unknown = neighbour_claim(HMMWV, pose, None, DT, grow=MARGIN, lag_s=LAG)
    assert unknown.contains(own)
    _assert_within(unknown, pose, claim_radius(HMMWV, pose, None, DT, grow=MARGIN, lag_s=LAG))


def test_the_estimate_from_the_worlds_poses_contains_the_claim():
    """Poses sensed in the pymunk world, the car's own speed from its wheels."""
    world = _world()
    for _ in range(40):
        world.step([("accel", (HMMWV.a_max, 0.6))])
    before = tuple(float(v) for v in world.poses()[0])
    world.step([("accel", (0.0, 0.6))])
    pose = tuple(float(v) for v in world.poses()[0])
    speed, kappa = float(world.speed[0]), HMMWV.curvature_of(0.6)
    own = brake_claim(HMMWV, pose, speed, kappa, DT, grow=claim_growth(HMMWV, MARGIN, LAG, speed, kappa, DT))
    assert own.difference(neighbour_claim(HMMWV, pose, before, DT, grow=MARGIN, lag_s=LAG)).area < 1e-9


def _assert_within(claim: Polygon, pose, radius: float) -> None:
    """A polygon's farthest point from ``pose`` is one of its vertices."""
    coords = np.asarray(claim.exterior.coords)
    assert float(np.max(np.hypot(coords[:, 0] - pose[0], coords[:, 1] - pose[1]))) <= radius


def test_the_claim_grows_by_the_margin_or_the_lag_clearance():
    assert claim_growth(HMMWV, MARGIN, LAG, 3.0, 0.0, DT) == MARGIN               # slow: the margin
    assert claim_growth(HMMWV, MARGIN, LAG, 8.0, 0.0, DT) == pytest.approx(0.08)  # the lag's travel
    assert claim_growth(HMMWV, MARGIN, 0.0, 8.0, 0.0, DT) == MARGIN               # no lag
    # the world clips speed and steering: so does the clearance, and it grows with both
    assert lag_clearance(HMMWV, LAG, 9.0, 1.0, DT) == lag_clearance(HMMWV, LAG, 8.0, HMMWV.kappa_max, DT)
    assert lag_clearance(HMMWV, LAG, -4.0, -0.1, DT) == lag_clearance(HMMWV, LAG, 4.0, 0.1, DT)
    speeds, kappas = np.linspace(0.0, 8.0, 9), np.linspace(0.0, HMMWV.kappa_max, 5)
    grid = np.array([[lag_clearance(HMMWV, LAG, v, k, DT) for k in kappas] for v in speeds])
    assert np.all(np.diff(grid, axis=0) >= 0.0) and np.all(np.diff(grid, axis=1) >= 0.0)


