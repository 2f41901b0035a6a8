"""The station behavior (thesis §3.2, §3.4) as a pure state machine, driven by a point robot."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Callable

import numpy as np
import pytest
from shapely.geometry import Point, box

from commflock.agents.station.sampling import circle_radius, hex_lattice_min_radius
from commflock.agents.station.positioning import (
    DEFAULT_SPACING_M,
    StationInputs,
    StationOutput,
    StationParams,
    StationState,
    station_step,
)

Field = Callable[[tuple[float, float]], "int | None"]


def rayleigh_field(seed: int, *, mean_dbm: float = -70.0, sensitivity_dbm: float = -95.0) -> Field:
    """Static multipath: a sum of 40 plane waves at 2.4 GHz from random directions (whole dBm)."""
    rng = np.random.default_rng(seed)
    angles = rng.uniform(0.0, 2.0 * math.pi, 40)
    phases = rng.uniform(0.0, 2.0 * math.pi, 40)
    k = 2.0 * math.pi / 0.125

    def rssi(xy: tuple[float, float]) -> int | None:
        phase = k * (xy[0] * np.cos(angles) + xy[1] * np.sin(angles)) + phases
        s = np.exp(1j * phase).sum() / math.sqrt(40)
        dbm = mean_dbm + 10.0 * math.log10(max(abs(s) ** 2, 1e-12))
        return None if dbm < sensitivity_dbm else int(round(dbm))

    return rssi


def drive(
    params: StationParams,
    field: Field,
    pose: tuple[float, float, float],
    *,
    dt: float = 0.1,
    v_max: float = 0.2,
    max_ticks: int = 3000,
) -> tuple[StationState, list[tuple[StationInputs, StationOutput]], tuple[float, float]]:
    """A point robot that keeps its heading and drives at most v_max toward the waypoint."""
    state, log, t = StationState(), [], 0.0
    x, y, theta = pose
    for _ in range(max_ticks):
        inputs = StationInputs((x, y, theta), field((x, y)), t)
        state, out = station_step(state, inputs, params)
        log.append((inputs, out))
        if out.mode == "done":
            break
        dx, dy = out.target[0] - x, out.target[1] - y
        dist = math.hypot(dx, dy)
        step = v_max * dt
        if dist <= step:
            x, y = out.target
        else:
            x, y = x + step * dx / dist, y + step * dy / dist
        t += dt
    return state, log, (x, y)


def _field_at(field: Field, point: tuple[float, float]) -> float | None:
    value = field(point)
    return None if value is None else float(value)


@pytest.mark.parametrize("pattern, n", [("circle", 9), ("hex", 14)])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_best_strategy_ends_at_the_best_sampled_point(pattern: str, n: int, seed: int) -> None:
    field = rayleigh_field(seed)
    params = StationParams(station=(0.3, 0.2), allowed_deviation=0.1, n_samples=n, pattern=pattern)
    state, log, end = drive(params, field, (0.31, 0.2, 0.4))
    out = log[-1][1]
    assert out.mode == "done"
    assert len(out.samples) == len(state.path) >= n
    valued = [s for s in out.samples if s.rssi_dbm is not None]
    best = max(valued, key=lambda s: s.rssi_dbm)
    assert math.dist(end, best.point) <= params.tolerance
    assert _field_at(field, end) == best.rssi_dbm
    points = np.array([s.point for s in out.samples])
    assert np.all(np.hypot(*(points - params.station).T) <= params.allowed_deviation)
    gaps = np.hypot(*(points[:, None] - points[None, :]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(len(points), 1)].min() >= params.spacing - 1e-9
    # Each sample was taken standing on its point.
    assert all(math.dist(s.point, s.position) <= params.tolerance for s in out.samples)
    assert [m for m in dict.fromkeys(o.mode for _, o in log)] == ["sampling", "returning", "done"]


def test_first_above_stops_at_the_first_later_point_beating_the_local_average() -> None:
    gain = 3.0
    stopped_early = returned = 0
    for seed in range(20):
        field = rayleigh_field(100 + seed)
        params = StationParams(
            station=(0.0, 0.0), allowed_deviation=0.1, n_samples=9, gain_db=gain, strategy="first-above"
        )
        assert params.baseline == 3
        state, log, end = drive(params, field, (0.0, 0.0, 1.0))
        out = log[-1][1]
        assert out.mode == "done"
        # What the robot would read at every planned point (it stops exactly on them).
        values = [_field_at(field, p) for p in state.path]
        baseline = [v for v in values[: params.baseline] if v is not None]
        average = sum(baseline) / len(baseline)
        assert out.local_average_db == pytest.approx(average)
        later = [
            i
            for i in range(params.baseline, len(values))
            if values[i] is not None and values[i] >= average + gain
        ]
        if later:
            first = later[0]
            assert len(out.samples) == first + 1
            assert math.dist(end, state.path[first]) <= params.tolerance
            assert out.samples[-1].rssi_dbm >= out.local_average_db + gain
            stopped_early += 1
        else:
            assert len(out.samples) == len(state.path)
            best = max((s for s in out.samples if s.rssi_dbm is not None), key=lambda s: s.rssi_dbm)
            assert math.dist(end, best.point) <= params.tolerance
            returned += 1
    assert stopped_early > 0 and returned > 0


def test_replay_reproduces_every_output() -> None:
    params = StationParams(
        station=(0.0, 0.0), allowed_deviation=0.15, gain_db=2.0, probability=0.9, pattern="hex",
        strategy="first-above", readings_per_sample=2,
    )
    _, log, _ = drive(params, rayleigh_field(7), (0.02, -0.01, -0.3))
    state = StationState()
    for inputs, recorded in log:
        state, out = station_step(state, inputs, params)
        assert out == recorded


def test_samples_follow_from_gain_and_probability() -> None:
    params = StationParams(station=(0.0, 0.0), allowed_deviation=0.2, gain_db=3.0, probability=0.95)
    assert params.n == 21
    assert params.radius == pytest.approx(circle_radius(21, DEFAULT_SPACING_M))
    assert DEFAULT_SPACING_M == pytest.approx(0.0475)
    hexed = replace(params, pattern="hex")
    assert hexed.radius == pytest.approx(hex_lattice_min_radius(21, DEFAULT_SPACING_M))


def _params(**kw) -> StationParams:
    return StationParams(**{"station": (0.0, 0.0), "allowed_deviation": 0.1, "n_samples": 4, **kw})


def test_no_sample_while_moving_and_the_mean_of_several_readings() -> None:
    params = _params(readings_per_sample=3)
    state, out = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -60, 0.0), params)
    first = out.target
    # Passing through the point at 0.5 m/s takes nothing.
    state, out = station_step(state, StationInputs((first[0], first[1], 0.0), -50, 0.1), params)
    assert out.samples == () and state.readings == ()
    # Standing on it: three readings, one without a link, averaged in dB.
    for t, rssi in ((0.2, -50), (0.3, None), (0.4, -57)):
        state, out = station_step(state, StationInputs((first[0], first[1], 0.0), rssi, t), params)
    assert len(out.samples) == 1
    assert out.samples[0].rssi_dbm == pytest.approx(-53.5)
    assert out.target != first


def test_leaving_a_point_restarts_its_readings() -> None:
    params = _params(readings_per_sample=2)
    state, out = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -60, 0.0), params)
    x, y = out.target
    state, _ = station_step(state, StationInputs((x, y, 0.0), -60, 1.0), params)
    state, _ = station_step(state, StationInputs((x, y, 0.0), -61, 2.0), params)
    assert state.readings == (-61,)
    state, _ = station_step(state, StationInputs((x + 0.02, y, 0.0), -62, 3.0), params)
    assert state.readings == ()
    state, out = station_step(state, StationInputs((x + 0.02, y, 0.0), -62, 4.0), params, )
    assert out.samples == ()


def test_measured_speed_overrides_the_estimate() -> None:
    params = _params(n_samples=2)
    state, out = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -60, 0.0), params)
    x, y = out.target
    state, out = station_step(state, StationInputs((x, y, 0.0), -60, 0.1, speed=0.0), params)
    assert len(out.samples) == 1
    state, out = station_step(state, StationInputs(out.target + (0.0,), -60, 0.2, speed=0.3), params)
    assert len(out.samples) == 1


def test_without_any_link_best_goes_back_to_the_station_point() -> None:
    params = _params(station=(1.0, 1.0))
    _, log, end = drive(params, lambda xy: None, (1.0, 1.0, 0.0))
    out = log[-1][1]
    assert out.mode == "done" and len(out.samples) == 4
    assert all(s.rssi_dbm is None for s in out.samples)
    assert math.dist(end, (1.0, 1.0)) <= params.tolerance


def _path_field(params: StationParams, pose: tuple[float, float, float], values: list) -> Field:
    """A field that reads ``values[i]`` on the i-th planned point (and -90 dBm elsewhere)."""
    state, _ = station_step(StationState(), StationInputs(pose, None, 0.0), params)
    path = state.path

    def field(xy: tuple[float, float]) -> int | None:
        near = [i for i, p in enumerate(path) if math.dist(p, xy) <= params.tolerance]
        return values[near[0]] if near else -90

    return field


def test_first_above_without_a_baseline_falls_back_to_best() -> None:
    params = _params(n_samples=6, gain_db=3.0, strategy="first-above", n_baseline=3)
    pose = (0.0, 0.0, 0.0)
    field = _path_field(params, pose, [None, None, None, -70, -60, -80])
    state, log, end = drive(params, field, pose)
    out = log[-1][1]
    assert out.mode == "done" and out.local_average_db is None
    assert len(out.samples) == 6
    assert math.dist(end, state.path[4]) <= params.tolerance


def test_first_above_ignores_the_baseline_points_themselves() -> None:
    params = _params(n_samples=6, gain_db=3.0, strategy="first-above", n_baseline=3)
    pose = (0.0, 0.0, 0.0)
    # The second baseline point is far above the average, but only later points may stop it.
    field = _path_field(params, pose, [-70, -50, -72, -66, -58, -80])
    state, log, end = drive(params, field, pose)
    out = log[-1][1]
    assert out.local_average_db == pytest.approx(-64.0)
    assert out.mode == "done" and len(out.samples) == 5
    assert math.dist(end, state.path[4]) <= params.tolerance
    assert [o.mode for _, o in log].count("returning") == 0


def test_hex_station_avoids_an_obstacle_and_reports_reverse_legs() -> None:
    block = box(0.02, -0.2, 0.3, -0.03)
    params = _params(n_samples=19, pattern="hex", allowed_deviation=0.12, obstacle=block, clearance=0.005)
    state, log, _ = drive(params, rayleigh_field(5), (0.0, 0.0, 0.0))
    assert log[-1][1].mode == "done"
    assert 0 < len(state.path) < 19
    assert not any(block.distance(Point(p)) <= 0.005 for p in state.path)
    assert any(state.path_reverse) and not all(state.path_reverse)
    sampling = [o for _, o in log if o.mode == "sampling"]
    for out in sampling:
        i = state.path.index(out.target)
        assert out.reverse == state.path_reverse[i]


@pytest.mark.parametrize(
    "kw, name",
    [
        ({"n_samples": None}, "n_samples"),
        ({"n_samples": 0}, "n_samples"),
        ({"n_samples": 40}, "allowed_deviation"),
        ({"tolerance": 0.03}, "tolerance"),
        ({"pattern": "spiral"}, "pattern"),
        ({"strategy": "greedy"}, "strategy"),
        ({"strategy": "first-above"}, "gain_db"),
        ({"strategy": "first-above", "gain_db": 3.0, "n_baseline": 4}, "n_baseline"),
        ({"n_samples": None, "gain_db": 3.0, "probability": 1.2}, "probability"),
        ({"spacing": -1.0}, "spacing"),
        ({"readings_per_sample": 0}, "readings_per_sample"),
        ({"station": (0.0, math.nan)}, "station"),
    ],
)
def test_bad_parameters_name_themselves(kw: dict, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        _params(**kw)


def test_bad_inputs_name_themselves() -> None:
    params = _params()
    state, _ = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -60, 1.0), params)
    with pytest.raises(ValueError, match="inputs.time"):
        station_step(state, StationInputs((0.0, 0.0, 0.0), -60, 0.5), params)
    with pytest.raises(ValueError, match="inputs.rssi_dbm"):
        station_step(state, StationInputs((0.0, 0.0, 0.0), -60.5, 2.0), params)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="inputs.pose"):
        station_step(state, StationInputs((0.0, 0.0), -60, 2.0), params)  # type: ignore[arg-type]
