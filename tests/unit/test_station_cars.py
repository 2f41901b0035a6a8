"""The station behavior under two levels (Fig. 4.4): its safe region W, arrival and time-outs.

W is the disc of R plus the claim's reach about the station point, within the agent's
flocking cell (Voronoi ∩ S_i ∩ bounds, minus obstacles); see agents/station/behavior.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from commflock.agents.behavior import AgentContext, Observation
from commflock.agents.station.positioning import StationInputs, StationParams, StationState, station_step
from commflock.agents.station.behavior import RUN_ON_SLACK_M, Station
from commflock.agents.vehicles.twolevel import TwoLevel, brake_claim, claim_reach, vehicle_model
from commflock.agents.vehicles.models.poses import PoseState
from commflock.bus.errors import ScenarioError
from commflock.bus.messages import Link
from commflock.bus.scenario import parse_scenario

CAR = {"length_m": 0.3, "width_m": 0.15, "wheelbase_m": 0.2, "delta_max_rad": 0.6}
STATION = {"n_samples": 9, "spacing_m": 0.3, "allowed_deviation_m": 1.2, "pattern": "circle", "strategy": "best"}


def _scenario(vehicle: str = "kinematic-car", *, positions=((2.0, 2.0),), params=None, obstacles=(),
              bounds=(-1.0, -1.0, 12.0, 6.0), r_max: float = 8.0):
    group_params = {**STATION, **(CAR if vehicle in ("kinematic-car", "dynamic-car") else {}), **(params or {})}
    return parse_scenario({
        "name": "station-cars-unit", "seed": 1, "duration_s": 10.0, "dt_s": 0.1,
        "world": {"bounds": list(bounds), "obstacles": [{"name": f"o{i}", "polygon": o} for i, o in enumerate(obstacles)]},
        "radio": {"environment": "lab", "base_stations": [{"position": [6.0, 9.0], "tx_power_dbm": -10.0}]},
        "groups": [{"count": len(positions), "behavior": "station", "vehicle": vehicle, "radius_m": 0.2, "v_max": 0.3,
                    "r_max_m": r_max, "start": {"kind": "explicit", "positions": [list(p) for p in positions]},
                    "params": group_params}],
    }, source="test:station-cars")


def _ctx(scenario, i: int = 0) -> AgentContext:
    return AgentContext(i, scenario, scenario.agent_group(i))


def _obs(k: int, pose, neighbors=(), *, velocity=(0.0, 0.0), rssi: int | None = -70) -> Observation:
    nbrs = np.array(neighbors, dtype=float).reshape(-1, 2)
    link = None if rssi is None else Link(seq=k, k=k, t=k * 0.1, id=0, rssi_dbm=rssi, snr_db=20.0, prr=1.0,
                                          capacity_bps=19200.0, delivered_bytes=0)
    return Observation(k=k, t=k * 0.1, pose=np.array(pose, dtype=float), velocity=np.array([*velocity, 0.0]),
                       neighbor_ids=np.arange(1, 1 + len(nbrs)), neighbor_positions=nbrs,
                       neighbor_radii=np.full(len(nbrs), 0.2), neighbor_headings=np.zeros(len(nbrs)), link=link)


def _region(station: Station, pose, neighbors=()) -> Polygon:
    _, action = station.step(station.initial_state(), _obs(0, pose, neighbors))
    return Polygon(action.safe_region)


# ------------------------------------------------------------------- the region W
def test_a_car_gets_the_disc_of_R_plus_its_reach_and_every_sample_fits_at_any_heading():
    scenario = _scenario()
    ctx = _ctx(scenario)
    station = Station(ctx)
    w = _region(station, (2.0, 2.0, 0.0))
    reach = 1.2 + claim_reach(ctx)
    assert w.is_valid and w.area == pytest.approx(math.pi * reach ** 2, rel=0.01)
    assert w.contains(Point(2.0, 2.0).buffer(reach - 1e-9, quad_segs=64))
    assert Point(2.0, 2.0).buffer(reach * 1.002).contains(w)
    car = vehicle_model(ctx)
    params = station.params_for((2.0, 2.0))
    path = [(2.0 + params.radius * math.cos(a), 2.0 + params.radius * math.sin(a)) for a in np.linspace(0, 6.28, 9)]
    rim = [(2.0 + 1.2 * math.cos(a), 2.0 + 1.2 * math.sin(a)) for a in np.linspace(0, 6.28, 12)]
    for x, y in path + rim:                   # anywhere within R, in any heading: the claim fits
        for heading in np.linspace(-math.pi, math.pi, 8, endpoint=False):
            claim = brake_claim(car, (x, y, heading), 0.0, 0.0, 0.1, grow=0.05)
            assert w.contains(claim)


def test_the_region_keeps_to_the_bounds_and_off_the_obstacles():
    wall = [[2.8, 1.0], [3.5, 1.0], [3.5, 3.0], [2.8, 3.0]]
    station = Station(_ctx(_scenario(obstacles=[wall], bounds=(1.0, 0.5, 12.0, 6.0))))
    w = _region(station, (2.0, 2.0, 0.0))
    assert w.bounds[0] >= 1.0 - 1e-9 and w.bounds[1] >= 0.5 - 1e-9
    assert w.intersection(Polygon(wall)).area < 1e-9
    assert w.contains(Point(2.0, 2.0))


def test_neighbours_regions_do_not_overlap_where_their_discs_do():
    """Two stations 2 m apart: their discs of 1.5 m overlap, their W (Voronoi cells) do not."""
    scenario = _scenario(positions=((2.0, 2.0), (4.0, 2.0)))
    a = _region(Station(_ctx(scenario, 0)), (2.0, 2.0, 0.0), [(4.0, 2.0)])
    b = _region(Station(_ctx(scenario, 1)), (4.0, 2.0, 0.0), [(2.0, 2.0)])
    assert a.area > 1.0 and b.area > 1.0
    assert a.intersection(b).area < 1e-9
    assert a.bounds[2] == pytest.approx(3.0) and b.bounds[0] == pytest.approx(3.0)


def test_under_two_levels_the_car_is_handed_more_than_its_claim():
    """Under two levels station publishes a W beyond the car's claim, so the car can move."""
    scenario = _scenario()
    ctx = _ctx(scenario)
    agent = TwoLevel(ctx, Station(ctx))
    _, action = agent.step(agent.initial_state(), _obs(0, (2.0, 2.0, 0.0)))
    claim = brake_claim(vehicle_model(ctx), (2.0, 2.0, 0.0), 0.0, 0.0, 0.1, grow=agent.margin)
    region = Polygon(action.safe_region)
    assert region.area > 20 * claim.area
    assert region.contains(Point(action.waypoint))
    assert action.u[0] > 0.0                                 # it drives off towards the first point


@pytest.mark.parametrize("vehicle", ["kinematic-car", "unicycle"])
def test_a_car_under_two_levels_samples_all_points_and_parks_at_the_best(vehicle):
    """The closed loop in one process (the vehicle's own model as the world), with a field."""
    scenario = _scenario(vehicle)
    ctx = _ctx(scenario)
    agent = TwoLevel(ctx, Station(ctx))
    car = vehicle_model(ctx)
    rng = np.random.default_rng(4)
    waves = rng.uniform(0, 2 * math.pi, (2, 30))

    def rssi(x: float, y: float) -> int:
        s = np.exp(1j * (2 * math.pi / 0.125 * (x * np.cos(waves[0]) + y * np.sin(waves[0])) + waves[1])).sum()
        return int(round(-70.0 + 10.0 * math.log10(max(abs(s) ** 2 / 30.0, 1e-9))))

    state, pose, speed = agent.initial_state(), PoseState(2.0, 2.0, 0.0), 0.0
    taken, action = [], None
    for k in range(900):
        r = rssi(pose.x, pose.y)
        velocity = (speed * math.cos(pose.theta), speed * math.sin(pose.theta))
        state, action = agent.step(state, _obs(k, (pose.x, pose.y, pose.theta), velocity=velocity, rssi=r))
        assert Polygon(action.safe_region).buffer(1e-6).contains(car.footprint(pose))
        if len(taken) < action.extra["samples"]:
            taken.append(((pose.x, pose.y), r))
        if action.mode == "done":
            break
        new = car.step(pose, action.u, 0.1)
        speed = math.dist((new.x, new.y), (pose.x, pose.y)) / 0.1
        pose = new
    assert action.mode == "done" and len(taken) == 9 and action.extra["skipped"] == 0
    best = max(taken, key=lambda t: t[1])
    assert action.waypoint == pytest.approx(best[0])
    assert action.extra["best_sample_dbm"] == best[1]
    assert math.dist((pose.x, pose.y), best[0]) <= Station(ctx).options["tolerance"]


# -------------------------------------------------------------- params, discs unchanged
def test_discs_that_plan_every_tick_are_as_before():
    station = Station(_ctx(_scenario("disc")))
    assert station.options["tolerance"] == 0.01
    assert "point_timeout" not in station.options and "return_to" not in station.options
    _, action = station.step(station.initial_state(), _obs(0, (2.0, 2.0, 0.0)))
    assert action.safe_region == () and "skipped" not in action.extra


def test_cars_arrive_within_the_low_levels_tolerance_and_skip_what_they_cannot_reach():
    station = Station(_ctx(_scenario(params={"goal_tol_m": 0.02})))
    assert station.options["tolerance"] == pytest.approx(0.02 + RUN_ON_SLACK_M)
    assert station.options["return_to"] == "position"
    assert station.options["point_timeout"] > 0.0
    assert Station(_ctx(_scenario(params={"point_timeout_s": 7.0}))).options["point_timeout"] == 7.0


def test_a_car_spacing_below_twice_its_arrival_tolerance_is_refused_before_launch():
    with pytest.raises(ScenarioError, match="tolerance"):
        Station.prepare(_ctx(_scenario(params={"spacing_m": 0.1})))
    Station.prepare(_ctx(_scenario()))
    Station.prepare(_ctx(_scenario("disc", params={"spacing_m": 0.05})))   # one level: as before


# ------------------------------------------------------------------ the time-out
def _stuck(params: StationParams, ticks: int):
    """A robot that never moves from (0.4, 0): every sample point (0.14 m about the
    origin) and the station point are out of its reach."""
    state, outs = StationState(), []
    for k in range(ticks):
        state, out = station_step(state, StationInputs((0.4, 0.0, 0.0), -70, k * 0.1, speed=0.0), params)
        outs.append(out)
    return state, outs


def test_without_a_timeout_a_robot_waits_at_an_unreachable_point_for_good():
    state, outs = _stuck(StationParams(station=(0.0, 0.0), allowed_deviation=0.5, n_samples=4, spacing=0.2), 400)
    assert {o.mode for o in outs} == {"sampling"} and state.index == 0 and state.skipped == ()


def test_a_timeout_skips_each_unreachable_point_then_ends_the_way_back():
    params = StationParams(station=(0.0, 0.0), allowed_deviation=0.5, n_samples=4, spacing=0.2, point_timeout=2.05)
    state, outs = _stuck(params, 120)
    assert state.samples == () and state.skipped == state.path
    modes = [o.mode for o in outs]
    # 4 legs of 2.1 s each skipped (ticks 21, 42, 63, 84), then 2 s back to the station point
    assert modes.index("returning") == 84 and modes.index("done") == 105
    assert outs[-1].target == params.station and len(outs[-1].skipped) == 4


def test_a_skipped_point_does_not_stop_the_others_being_sampled():
    params = StationParams(station=(0.0, 0.0), allowed_deviation=0.5, n_samples=4, spacing=0.2, point_timeout=2.0,
                           tolerance=0.02)
    state, t = StationState(), 0.0
    state, out = station_step(state, StationInputs((0.0, 0.0, 0.0), -70, t), params)
    path = state.path
    # stand still past the time-out (point 0 is skipped), then jump onto points 1..3
    for k in range(1, 22):
        state, out = station_step(state, StationInputs((0.0, 0.0, 0.0), -70, k * 0.1, speed=0.0), params)
    assert state.skipped == (path[0],) and out.target == path[1]
    for j, rssi in zip((1, 2, 3), (-75, -60, -80)):
        t = state.last_time + 0.1
        state, out = station_step(state, StationInputs((*path[j], 0.0), rssi, t, speed=0.0), params)
    assert [s.point for s in state.samples] == list(path[1:])
    assert out.mode == "returning" and out.target == path[2]


def test_return_to_position_goes_where_the_best_sample_was_taken():
    params = StationParams(station=(0.0, 0.0), allowed_deviation=0.5, n_samples=2, spacing=0.2, tolerance=0.05,
                           return_to="position")
    state, _ = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -70, 0.0), params)
    off = [(p[0] + 0.03, p[1]) for p in state.path]
    for k, (xy, rssi) in enumerate(zip(off, (-60, -70))):
        state, out = station_step(state, StationInputs((*xy, 0.0), rssi, 0.1 * (k + 1), speed=0.0), params)
    assert out.mode == "returning" and out.target == off[0] != state.path[0]
    with pytest.raises(ValueError, match="return_to"):
        StationParams(station=(0.0, 0.0), allowed_deviation=0.5, n_samples=2, spacing=0.2, return_to="start")
