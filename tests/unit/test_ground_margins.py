"""Claims and low-level margins designed for uneven ground hold the noisy outcome (§4.5.2)."""

import numpy as np
import pytest
from shapely.geometry import box

from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
from commflock.agents.vehicles.lowlevel.state import LowLevelParams, initial_state
from commflock.agents.vehicles.twolevel import Ground, brake_claim
from commflock.agents.vehicles.models.bodies import DynamicCar
from commflock.agents.vehicles.models.footprint import footprint_margin
from commflock.agents.vehicles.models.poses import GroundNoise, PoseState

HMMWV = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=8.0, a_max=2.0)
DT = 0.1
#: the noise of the fig4.20-ground scenario
NOISE = GroundNoise(position_std=0.02, heading_std=0.005)


def _noisy_brakes(start: PoseState, delta: float, seed: int, trials: int) -> list[list[PoseState]]:
    """Footprint poses of ``trials`` full brakes keeping ``delta`` over noisy ground."""
    rng = np.random.default_rng(seed)
    runs = []
    for _ in range(trials):
        pose, poses = start, []
        while abs(pose.speed) > 0.0:
            pose = HMMWV.step(pose, (HMMWV.stop_command(pose, DT)[0], delta), DT, noise=NOISE, rng=rng)
            poses.append(pose)
        runs.append(poses)
    return runs


@pytest.mark.parametrize("speed,delta", [(8.0, 0.0), (3.2, 0.5), (-2.0, -0.3)])
def test_a_claim_for_the_ground_holds_its_noisy_brakes(speed, delta):
    start = PoseState(5.0, -2.0, 0.7, speed)
    kappa = HMMWV.curvature_of(delta)
    designed = brake_claim(HMMWV, (start.x, start.y, start.theta), speed, kappa, DT, ground=Ground(NOISE)).buffer(1e-6)
    flat = brake_claim(HMMWV, (start.x, start.y, start.theta), speed, kappa, DT)
    worst_flat = 0.0
    for poses in _noisy_brakes(start, delta, seed=3, trials=60):
        for pose in poses:
            foot = HMMWV.footprint(pose)
            assert designed.contains(foot)
            worst_flat = min(worst_flat, footprint_margin(foot, flat))
    assert worst_flat < -0.01                       # a flat-ground claim does not hold them


def _corridor_run(params: LowLevelParams, seed: int) -> tuple[float, float]:
    """A car drives for 40 s towards a waypoint 60 m down a corridor 1 m wider than
    itself over noisy ground; the worst footprint margin in W (m) and how far it got (m)."""
    W = box(-3.0, -1.6, 70.0, 1.6)
    rng = np.random.default_rng(seed)
    state, pose = initial_state(HMMWV, params), PoseState(0.0, 0.0, 0.0)
    worst = np.inf
    for _ in range(400):
        state, cmd = lowlevel_step(state, pose, (60.0, 0.0), W, DT)
        pose = HMMWV.step(pose, cmd, DT, noise=NOISE, rng=rng)
        worst = min(worst, footprint_margin(HMMWV.footprint(pose), W))
    return worst, pose.x


def test_the_low_level_designed_for_the_ground_keeps_a_noisy_car_in_w():
    designed = LowLevelParams(carry_speed=True, ground=NOISE)
    for seed in (1, 2):
        worst, reached = _corridor_run(designed, seed)
        assert worst >= 0.0 and reached > 45.0
