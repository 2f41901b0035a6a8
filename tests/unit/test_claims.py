"""Brake claims of the two-level architecture and the world's ground noise (§4.5.2)."""

import math

import numpy as np
import pytest

from commflock.agents.vehicles.twolevel import brake_claim, neighbour_claim
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar
from commflock.agents.vehicles.models.poses import PoseState
from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import World

HMMWV = DynamicCar(length=4.6, width=2.2, wheelbase=3.3, delta_max=0.6, v_max=8.0, a_max=2.0)
DT = 0.1


def test_claim_holds_the_brake_path():
    start = PoseState(0.0, 0.0, 0.3, 6.0)
    claim = brake_claim(HMMWV, (start.x, start.y, start.theta), start.speed, HMMWV.curvature_of(0.4), DT)
    pose = start
    for _ in range(60):                                  # brake to rest keeping the steering
        pose = HMMWV.step(pose, HMMWV.stop_command(pose, DT)[:1] + (0.4,), DT)
        assert claim.buffer(1e-6).contains(HMMWV.footprint(pose))
    assert pose.speed == 0.0


def test_standing_or_kinematic_claim_is_the_footprint():
    car = KinematicCar(length=2.5, width=1.2, wheelbase=1.6, delta_max=0.6, v_max=1.0)
    assert brake_claim(car, (1.0, 2.0, 0.5), 1.0, 0.3, DT).equals(car.footprint(PoseState(1.0, 2.0, 0.5)))
    assert brake_claim(HMMWV, (1.0, 2.0, 0.5), 0.0, 0.3, DT).equals(HMMWV.footprint(PoseState(1.0, 2.0, 0.5)))


@pytest.mark.parametrize("speed,delta,accel", [(7.5, 0.0, 0.0), (3.2, 0.6, 2.0), (-2.0, -0.3, -1.0), (5.0, 0.2, -2.0)])
def test_neighbours_estimate_contains_the_claim(speed, delta, accel):
    """What a neighbour estimates from two sensed poses contains the car's own claim,
    so a region that removes the estimate never overlaps one that adds the claim."""
    before = PoseState(10.0, -4.0, 1.0, speed)
    now = HMMWV.step(before, (accel, delta), DT)
    own = brake_claim(HMMWV, (now.x, now.y, now.theta), now.speed, HMMWV.curvature_of(delta), DT, grow=0.05)
    seen = neighbour_claim(HMMWV, (now.x, now.y, now.theta), (before.x, before.y, before.theta), DT, grow=0.05)
    assert own.difference(seen).area < 1e-9
    unknown = neighbour_claim(HMMWV, (now.x, now.y, now.theta), None, DT)
    assert unknown.contains(own.buffer(-0.051))


def _noisy(seed: int, noise: dict | None) -> dict:
    world = {"bounds": [0.0, 0.0, 100.0, 100.0]}
    if noise is not None:
        world["ground_noise"] = noise
    return {"name": "ground", "seed": seed, "duration_s": 3.0, "dt_s": 0.1, "world": world,
            "groups": [{"count": 2, "behavior": "hold", "vehicle": "dynamic-car", "radius_m": 2.5, "v_max": 8.0,
                        "start": {"kind": "grid", "origin": [20.0, 20.0], "spacing_m": 20.0},
                        "params": {"length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "a_max": 2.0}}]}


def _drive(data: dict, ticks: int = 30) -> np.ndarray:
    scenario = parse_scenario(data, source="test:ground")
    world = World(scenario, [(20.0, 20.0), (40.0, 20.0)])
    for k in range(ticks):
        world.step([("accel", (2.0, 0.2)), ("accel", (0.0, 0.0))], k=k)
    return world.poses()


def test_ground_noise_is_seeded_and_off_by_default():
    noise = {"position_std": 0.05, "heading_std": 0.01}
    flat = _drive(_noisy(1, None))
    a, b, c = _drive(_noisy(1, noise)), _drive(_noisy(1, noise)), _drive(_noisy(2, noise))
    assert np.array_equal(a, b)                        # same seed: bit for bit
    assert not np.allclose(a[0], c[0])                 # another seed: another ground
    assert 1e-4 < np.abs(a[0] - flat[0]).max() < 1.0   # a disturbance, not a jump
    assert np.array_equal(a[1], flat[1])               # a body at rest is not disturbed
    assert np.array_equal(flat, _drive(_noisy(2, None)))


def test_ground_noise_field_is_validated_by_name():
    with pytest.raises(ScenarioError, match=r"world\.ground_noise\.position_std"):
        parse_scenario(_noisy(1, {"position_std": -0.1}), source="test:ground")
    with pytest.raises(ScenarioError, match=r"world\.ground_noise\.slope"):
        parse_scenario(_noisy(1, {"slope": 0.1}), source="test:ground")
    spec = parse_scenario(_noisy(1, {"heading_std": 0.02}), source="test:ground").world.ground_noise
    assert spec.enabled and spec.position_std == 0.0 and math.isclose(spec.heading_std, 0.02)


class _FixedHighLevel:
    """A stateless high level whose plan depends only on where the car is (``plan``)."""

    needs_radio = False

    def initial_state(self):
        return None

    def step(self, state, obs):
        return None, self.plan(float(obs.pose[0]), float(obs.pose[1]))


class _ShortRegion(_FixedHighLevel):
    """A high level whose W ends 3 m ahead of the car: shorter than its braking distance."""

    name = "short-region"

    def plan(self, x, y):
        from commflock.agents.behavior import Action

        box = ((x - 2.0, y - 3.0), (x + 7.0, y - 3.0), (x + 7.0, y + 3.0), (x - 2.0, y + 3.0))
        return Action("velocity", (0.0, 0.0), waypoint=(x + 2.0, y), safe_region=box)


def test_a_replanned_region_holds_the_moving_cars_claim_and_not_its_neighbours():
    from shapely.geometry import Polygon

    from commflock.agents.behavior import AgentContext, Observation
    from commflock.agents.vehicles.twolevel import TwoLevel

    data = _noisy(1, None)
    data["groups"][0]["params"].update({"plan_period_s": 1.0, "delta_max_rad": 0.6})
    scenario = parse_scenario(data, source="test:claims")
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _ShortRegion())
    state = car.initial_state()
    # we drive east at 7 m/s (12 m to stop); neighbour 1 comes west at 5 m/s, 30 m ahead
    for k, (x, nx) in enumerate([(20.0, 50.5), (20.7, 50.0)]):
        obs = Observation(k=k + 9, t=(k + 9) * DT, pose=np.array([x, 20.0, 0.0]), velocity=np.array([7.0, 0.0, 0.0]),
                          neighbor_ids=np.array([1]), neighbor_positions=np.array([[nx, 20.0]]),
                          neighbor_radii=np.array([2.5]), neighbor_headings=np.array([math.pi]))
        state, action = car.step(state, obs)
    assert obs.k % car.plan_every == 0                       # the second tick replanned
    region = Polygon(action.safe_region)
    mine = brake_claim(HMMWV, (20.7, 20.0, 0.0), 7.0, 0.0, DT)
    assert region.buffer(1e-6).contains(mine)                # footprint and brake path, past the short W
    theirs = neighbour_claim(HMMWV, (50.0, 20.0, math.pi), (50.5, 20.0, math.pi), DT)
    assert region.intersection(theirs).area < 1e-9


class _Stuck(_FixedHighLevel):
    """A high level that stays put: its shrunk region W_δ lies 3 m to the car's left."""

    name = "stuck"

    def plan(self, x, y):
        from commflock.agents.behavior import Action

        cell = ((x - 8.0, y - 8.0), (x + 8.0, y - 8.0), (x + 8.0, y + 8.0), (x - 8.0, y + 8.0))
        shrunk = ((x - 4.0, y + 3.0), (x + 4.0, y + 3.0), (x + 4.0, y + 6.0), (x - 4.0, y + 6.0))
        return Action("velocity", (0.0, 0.0), mode="stayed", waypoint=(x, y), safe_region=shrunk,
                     extra_region=cell)


def test_a_car_outside_its_shrunk_region_is_sent_back_into_it():
    from commflock.agents.behavior import AgentContext, Observation
    from commflock.agents.vehicles.twolevel import TwoLevel

    scenario = parse_scenario(_noisy(1, None), source="test:unstick")
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _Stuck())
    obs = Observation(k=0, t=0.0, pose=np.array([20.0, 20.0, 0.0]), velocity=np.zeros(3), neighbor_ids=np.array([1]),
                      neighbor_positions=np.array([[40.0, 20.0]]), neighbor_radii=np.array([2.5]),
                      neighbor_headings=np.array([0.0]))
    _, action = car.step(car.initial_state(), obs)
    assert action.waypoint[1] == pytest.approx(23.0 + car.margin) and action.waypoint[0] == pytest.approx(20.0)


def test_a_neighbour_that_cuts_the_brake_path_leaves_the_car_its_whole_claim():
    """Not only the footprint: a moving car published a region that held its footprint
    but not its brake path and rolled 1.2 cm out of it (fig4.20, start jitter 2 m, seed
    2: car 5 braking at 0.4 m/s at k = 5260, the claim of car 9, 9.4 m off and coming
    towards it at 2.2 m/s, cut its 4 cm brake path). Here a standing neighbour does."""
    from shapely.geometry import Polygon

    from commflock.agents.behavior import AgentContext, Observation
    from commflock.agents.vehicles.twolevel import TwoLevel

    data = _noisy(1, None)
    data["groups"][0]["params"].update({"plan_period_s": 1.0, "delta_max_rad": 0.6})
    scenario = parse_scenario(data, source="test:claims")
    car = TwoLevel(AgentContext(0, scenario, scenario.agent_group(0)), _ShortRegion())
    state = car.initial_state()
    # we drive east at 4 m/s (4 m to stop, our front 3.95 m ahead of the rear axle);
    # neighbour 1 stands 7 m ahead: its claim starts 6.35 m ahead, inside our brake path
    for k, x in enumerate([20.0, 20.4]):
        obs = Observation(k=k + 9, t=(k + 9) * DT, pose=np.array([x, 20.0, 0.0]), velocity=np.array([4.0, 0.0, 0.0]),
                          neighbor_ids=np.array([1]), neighbor_positions=np.array([[27.4, 20.0]]),
                          neighbor_radii=np.array([2.5]), neighbor_headings=np.array([0.0]), wheel_speed=4.0)
        state, action = car.step(state, obs)
    assert obs.k % car.plan_every == 0
    theirs = neighbour_claim(HMMWV, (27.4, 20.0, 0.0), (27.4, 20.0, 0.0), DT)
    mine = brake_claim(HMMWV, (20.4, 20.0, 0.0), 4.0, 0.0, DT)
    assert mine.intersects(theirs) and not HMMWV.footprint(PoseState(20.4, 20.0, 0.0)).intersects(theirs)
    assert Polygon(action.safe_region).buffer(1e-6).contains(mine)
