"""The corridor W a tracking car drives in, and how track is wrapped for each vehicle."""

import numpy as np
import pytest
from shapely.geometry import Polygon, box

from commflock.agents.process import make_behavior
from commflock.agents.tracking.behavior import Track, corridor, reference_points, reference_pose
from commflock.agents.vehicles.twolevel import TwoLevel
from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.scenarios import resolve_scenario

CAR = box(-0.3, -0.4, 1.3, 0.4)        # a 1.6 x 0.8 m footprint, rear axle at the origin


def test_corridor_is_the_path_buffered_and_holds_the_footprint():
    path = np.array([[0.0, 0.0], [5.0, 0.0], [8.0, 3.0]])
    w = corridor(path, 1.0, CAR, bounds=(-50, -50, 50, 50))
    assert w.geom_type == "Polygon" and w.is_valid and not w.interiors
    assert w.contains(CAR)
    assert w.contains(Polygon([(4.9, -0.9), (5.1, -0.9), (5.1, 0.9), (4.9, 0.9)]))
    assert not w.contains(box(2.0, 1.1, 2.2, 1.3))                       # beyond the width
    assert w.bounds[3] == pytest.approx(4.0, abs=0.05)                  # 1 m past the last point


def test_corridor_keeps_a_footprint_off_the_path_and_its_way_to_the_waypoint():
    far = box(-0.3, 2.6, 1.3, 3.4)                                      # 3 m to the side
    path = np.array([[0.0, 0.0], [6.0, 0.0]])
    w = corridor(path, 1.0, far, waypoint=(3.0, 0.0), position=(0.0, 3.0))
    assert w.geom_type == "Polygon" and w.contains(far)
    assert w.contains(box(1.4, 1.4, 1.6, 1.6))                          # on the way down


def test_corridor_inside_the_world_and_clear_of_obstacles():
    path = np.array([[0.0, 0.0], [10.0, 0.0]])
    rock = Polygon([(4.0, -3.0), (6.0, -3.0), (6.0, 0.3), (4.0, 0.3)])   # cuts across from below
    w = corridor(path, 1.0, CAR, bounds=(-0.5, -0.6, 20.0, 20.0), obstacles=[rock])
    assert w.bounds[0] >= -0.5 - 1e-9 and w.bounds[1] >= -0.6 - 1e-9
    assert w.intersection(rock).area < 1e-9
    assert w.contains(CAR) and w.contains(box(7.0, -0.5, 8.0, 0.5))
    # an obstacle across the whole width: the part beyond is not W (the car's part is)
    wall = Polygon([(4.0, -3.0), (5.0, -3.0), (5.0, 3.0), (4.0, 3.0)])
    cut = corridor(path, 1.0, CAR, obstacles=[wall])
    assert cut.contains(CAR) and cut.bounds[2] <= 4.0 + 1e-9


def test_reference_points_follow_the_reference_pose():
    start = (1.0, -2.0, 0.3)
    s = [0.0, 2.5, 10.0, 31.7]
    pts = reference_points(start, s, 1.0, 0.5, 0.8)
    for (px, py), si in zip(pts, s):
        x, y, _ = reference_pose(start, si, 1.0, 0.5, 0.8)
        assert (px, py) == pytest.approx((x, y), abs=1e-6)


@pytest.mark.parametrize("vehicle,two_levels", [("unicycle", False), ("kinematic-car", True),
                                                ("dynamic-car", True)])
def test_track_is_a_high_level_for_cars_only(vehicle, two_levels):
    base = resolve_scenario("track-car")
    params = {**base.groups[0].params, "policy": "never-stop"}
    if vehicle == "unicycle":  # a unicycle has no car geometry
        params = {k: v for k, v in params.items() if k not in ("length_m", "width_m", "wheelbase_m", "delta_max_rad")}
    if vehicle == "dynamic-car":
        params["a_max"] = 1.0
    group = {"count": 1, "behavior": "track", "vehicle": vehicle, "radius_m": 0.5, "v_max": 2.0, "params": params,
             "start": {"kind": "explicit", "positions": [[0.0, 0.0]]}}
    scenario = parse_scenario({"name": "t", "duration_s": 5.0, "world": {"bounds": [-20, -20, 20, 20]},
                               "groups": [group]}, source="test:track-vehicles")
    behavior = make_behavior(0, scenario.to_dict())
    assert isinstance(behavior, TwoLevel) is two_levels
    track = behavior.high if two_levels else behavior
    assert isinstance(track, Track) and track.drives_itself is (not two_levels)
    if two_levels:
        assert behavior.between is not None and behavior.plan_every == 5
