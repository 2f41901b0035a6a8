"""Problem A and B of thesis §3.2: sample counts, sampling patterns and their paths."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist
from shapely.geometry import LineString, Point, box

from commflock.agents.station.sampling import (
    RAYLEIGH_DB_MEAN_OFFSET_DB,
    circle_points,
    circle_radius,
    empirical_gain_cdf,
    empirical_samples_needed,
    hex_lattice_min_radius,
    hex_lattice_points,
    hex_lattice_radius,
    local_average,
    probability_of_gain,
    samples_needed,
)
from commflock.agents.station.sampling_paths import circle_path, hex_sweep_path, plan_sampling_path, sampling_radius

SPACING = 0.38 * 0.125  # 0.38 λ at 2.4 GHz, m


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]


def _min_distance(points: np.ndarray) -> float:
    return float(pdist(points).min()) if len(points) > 1 else math.inf


# ------------------------------------------------------------------ Proposition 3.2.1


@pytest.mark.parametrize("gain_db, n", [(-3.0, 2), (0.0, 1), (0.0, 4), (3.0, 9), (3.0, 21), (5.0, 30)])
def test_probability_of_gain_matches_monte_carlo_on_rayleigh_power(gain_db: float, n: int) -> None:
    trials = 20000
    rng = np.random.default_rng(3210 + n)
    power = rng.exponential(1.0, size=(trials, n))  # Rayleigh amplitude: exponential power, P_r = 1
    hits = np.count_nonzero(power.max(axis=1) > 10.0 ** (gain_db / 10.0))
    p = probability_of_gain(gain_db, n)
    sigma = math.sqrt(p * (1.0 - p) / trials)
    assert abs(hits / trials - p) <= 4.0 * sigma + 1e-4


def test_samples_needed_for_3_db_at_95_percent_by_hand() -> None:
    # 10**0.3 = 1.995262; exp(-1.995262) = 0.135978; ln(1 - 0.135978) = -0.146157;
    # ln(0.05) = -2.995732; N = 20.4967 -> 21 samples against the nominal power P_r.
    # (The thesis's 9 is read off the lab's empirical cdf against the dB local average;
    # the Rayleigh closed form against that reference gives 8, see below.)
    by_hand = math.log(0.05) / math.log(1.0 - math.exp(-(10.0**0.3)))
    assert by_hand == pytest.approx(20.4967, abs=1e-4)
    assert samples_needed(3.0, 0.95) == 21
    assert probability_of_gain(3.0, 20) < 0.95 <= probability_of_gain(3.0, 21)


def test_rayleigh_against_db_local_average_matches_thesis_lab_figures() -> None:
    # The mean of dB readings lies 10*gamma/ln(10) = 2.507 dB below P_r.
    assert RAYLEIGH_DB_MEAN_OFFSET_DB == pytest.approx(-2.5068, abs=1e-4)
    assert samples_needed(3.0 + RAYLEIGH_DB_MEAN_OFFSET_DB, 0.95) == 8
    # "at least equal to the local average ... greater than 99.9 %" with 9 samples:
    assert probability_of_gain(RAYLEIGH_DB_MEAN_OFFSET_DB, 9) > 0.999


@settings(max_examples=80, deadline=None)
@given(st.floats(-15.0, 9.0), st.floats(0.01, 0.999))
def test_samples_needed_is_the_smallest_sufficient_count(gain_db: float, probability: float) -> None:
    n = samples_needed(gain_db, probability)
    assert n >= 1
    assert probability_of_gain(gain_db, n) >= probability
    if n > 1:
        assert probability_of_gain(gain_db, n - 1) < probability


def test_probability_of_gain_broadcasts() -> None:
    out = probability_of_gain(np.arange(8.0)[:, None], np.arange(1, 31)[None, :])
    assert out.shape == (8, 30)
    assert np.all(np.diff(out, axis=1) > 0) and np.all(np.diff(out, axis=0) < 0)


@pytest.mark.parametrize(
    "call, name",
    [
        (lambda: samples_needed(3.0, 1.0), "probability"),
        (lambda: samples_needed(3.0, 0.0), "probability"),
        (lambda: samples_needed(math.nan, 0.5), "gain_db"),
        (lambda: probability_of_gain(3.0, -1), "n"),
        (lambda: circle_radius(0, 0.05), "n"),
        (lambda: circle_radius(3, 0.0), "spacing"),
        (lambda: hex_lattice_radius(2.5, 0.05), "n"),
        (lambda: hex_lattice_points(-1.0, 0.05), "radius"),
        (lambda: circle_points(3, -0.1), "radius"),
        (lambda: local_average([1.0], scale="dbm"), "scale"),
        (lambda: empirical_gain_cdf([]), "samples_db"),
        (lambda: empirical_gain_cdf([1.0, math.inf]), "samples_db"),
    ],
)
def test_bad_arguments_name_the_parameter(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()


# ------------------------------------------------------------------ Proposition 3.2.2


@pytest.mark.parametrize("n", [2, 3, 4, 9, 14, 50, 1000])
def test_circle_radius_gives_chord_equal_to_spacing(n: int) -> None:
    r = circle_radius(n, SPACING)
    thesis_form = SPACING / (math.sqrt(2.0) * math.sqrt(1.0 - math.cos(2.0 * math.pi / n)))
    assert r == pytest.approx(thesis_form, rel=1e-9)
    pts = circle_points(n, r, center=(1.0, -2.0), start_angle=0.3)
    chords = np.hypot(*(np.roll(pts, -1, axis=0) - pts).T)
    np.testing.assert_allclose(chords, SPACING, rtol=1e-12)
    np.testing.assert_allclose(np.hypot(*(pts - (1.0, -2.0)).T), r, rtol=1e-12)


def test_circle_radius_for_the_thesis_nine_samples() -> None:
    # §3.2.3: "Taking 9 samples in the lab room can be done by going in a circle of radius 8 cm."
    assert circle_radius(9, 0.05) == pytest.approx(0.0731, abs=5e-5)  # 5 cm spacing (§3.4)
    assert circle_radius(9, SPACING) == pytest.approx(0.0694, abs=5e-5)  # 0.38 λ
    assert circle_radius(1, SPACING) == 0.0


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 300), st.floats(0.005, 2.0), st.floats(-math.pi, math.pi), st.booleans())
def test_circle_samples_keep_the_spacing(n: int, spacing: float, start: float, clockwise: bool) -> None:
    pts = circle_points(n, circle_radius(n, spacing), start_angle=start, clockwise=clockwise)
    assert len(pts) == n
    assert _min_distance(pts) >= spacing - 1e-9


# ------------------------------------------------------------------ Proposition 3.2.3


def test_hex_lattice_radius_holds_at_least_n_points_for_n_up_to_200() -> None:
    for n in range(1, 201):
        r = hex_lattice_radius(n, SPACING)
        assert len(hex_lattice_points(r, SPACING)) >= n, n
        exact = hex_lattice_min_radius(n, SPACING)
        assert exact <= r
        assert len(hex_lattice_points(exact, SPACING)) >= n
        if n > 1:
            assert len(hex_lattice_points(exact * (1.0 - 1e-9), SPACING)) < n


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 200), st.floats(0.005, 2.0))
def test_lattice_samples_keep_the_spacing(n: int, spacing: float) -> None:
    pts = hex_lattice_points(hex_lattice_radius(n, spacing), spacing)
    assert len(pts) >= n
    assert _min_distance(pts) >= spacing - 1e-9


def test_lattice_is_the_thesis_lattice_centred_on_the_origin() -> None:
    pts = hex_lattice_points(0.5, SPACING)
    ell = pts[:, 1] / (SPACING * math.sqrt(3.0) / 2.0)
    np.testing.assert_allclose(ell, np.rint(ell), atol=1e-9)
    a = np.where(np.rint(ell).astype(int) % 2, 0.5, 0.0)
    k = pts[:, 0] / SPACING - a
    np.testing.assert_allclose(k, np.rint(k), atol=1e-9)
    assert np.any(np.all(np.abs(pts) < 1e-12, axis=1))
    assert np.all(np.hypot(pts[:, 0], pts[:, 1]) <= 0.5 * (1 + 1e-12))
    assert len(hex_lattice_points(0.0, SPACING)) == 1
    assert len(hex_lattice_points(SPACING, SPACING)) == 7


# ------------------------------------------------------------------ §3.2.3 empirical cdf


def test_empirical_estimator_reproduces_the_closed_form_on_exponential_samples() -> None:
    rng = np.random.default_rng(2007)
    samples_db = 10.0 * np.log10(rng.exponential(1.0, size=100_000)) - 60.0  # dBm, P_r = -60 dBm
    nominal = empirical_gain_cdf(samples_db, local_average_db=-60.0)
    gains = np.arange(-3.0, 8.0)
    miss = 1.0 - probability_of_gain(gains, 1)  # the Rayleigh cdf at G dB over P_r
    sigma = np.sqrt(miss * (1.0 - miss) / samples_db.size)
    assert np.all(np.abs(nominal(gains) - miss) <= 4.0 * sigma)
    ns = np.array([1, 3, 9, 14, 30])
    np.testing.assert_allclose(
        nominal.probability(gains[:, None], ns[None, :]),
        probability_of_gain(gains[:, None], ns[None, :]),
        atol=0.02,
    )
    assert abs(empirical_samples_needed(samples_db, 3.0, 0.95, local_average_db=-60.0) - 21) <= 1
    # Default reference: the mean of the dB samples, 2.51 dB below the nominal power.
    local = empirical_gain_cdf(samples_db)
    assert local.local_average_db == pytest.approx(-60.0 + RAYLEIGH_DB_MEAN_OFFSET_DB, abs=0.05)
    offset = local.local_average_db + 60.0  # the estimated reference, dB over P_r
    np.testing.assert_allclose(
        local.probability(gains[:, None], ns[None, :]),
        probability_of_gain(gains[:, None] + offset, ns[None, :]),
        atol=0.02,
    )
    assert empirical_samples_needed(samples_db, 3.0, 0.95) == 8
    # Linear-mean local average recovers the nominal reference.
    assert local_average(samples_db, scale="linear") == pytest.approx(-60.0, abs=0.05)


def test_empirical_cdf_counts_strictly_below() -> None:
    cdf = empirical_gain_cdf([-62.0, -60.0, -58.0])
    assert cdf.local_average_db == -60.0
    assert cdf(np.array([-2.0, -1.9, 0.0, 2.0, 2.1])).tolist() == pytest.approx([0, 1 / 3, 1 / 3, 2 / 3, 1])
    assert cdf.probability(0.0, 2) == pytest.approx(1 - 1 / 9)
    assert cdf.samples_needed(-5.0, 0.99) == 1
    with pytest.raises(ValueError, match="gain_db"):
        cdf.samples_needed(2.5, 0.9)
    with pytest.raises(ValueError, match="probability"):
        empirical_samples_needed([-60.0, -61.0], 0.0, 1.5)


# ------------------------------------------------------------------ sampling paths


def test_circle_path_starts_nearest_the_robot_and_turns_the_way_it_heads() -> None:
    center = (2.0, 1.0)
    r = circle_radius(9, SPACING)
    # Robot south of the centre heading east: nearest point is due south, go counter-clockwise.
    path = circle_path((2.0, 0.9, 0.0), center, 9, r)
    pts = path.as_array()
    np.testing.assert_allclose(pts[0], (2.0, 1.0 - r), atol=1e-12)
    assert _cross(pts[0] - center, pts[1] - center) > 0
    assert not any(path.reverse) and len(path) == 9
    # Heading west from the same place: clockwise.
    pts_cw = circle_path((2.0, 0.9, math.pi), center, 9, r).as_array()
    assert _cross(pts_cw[0] - center, pts_cw[1] - center) < 0
    # On the centre: the first point is straight ahead.
    ahead = circle_path((2.0, 1.0, math.pi / 2), center, 9, r).as_array()
    np.testing.assert_allclose(ahead[0], (2.0, 1.0 + r), atol=1e-12)
    assert _min_distance(pts) >= SPACING - 1e-9


def test_circle_path_leaves_out_blocked_points() -> None:
    r = circle_radius(12, SPACING)
    wall = box(0.0, -1.0, 1.0, 1.0)  # everything east of the centre
    path = circle_path((0.0, 0.0, math.pi), (0.0, 0.0), 12, r, obstacle=wall, clearance=1e-3)
    assert 0 < len(path) < 12
    assert all(x < 0 for x, _ in path.points)
    same = circle_path((0.0, 0.0, math.pi), (0.0, 0.0), 12, r, obstacle=lambda q: q[0] >= -1e-3)
    assert same.points == path.points


@pytest.mark.parametrize("theta", [0.0, 0.7, -2.5])
def test_hex_sweep_visits_the_whole_lattice_line_by_line(theta: float) -> None:
    center = np.array([1.0, -1.0])
    radius = hex_lattice_min_radius(30, SPACING)
    robot = center + 0.01 * np.array([math.cos(theta + 2.0), math.sin(theta + 2.0)])
    path = hex_sweep_path((*robot, theta), center, radius, SPACING)
    pts = path.as_array()
    assert len(pts) == len(hex_lattice_points(radius, SPACING)) >= 30
    assert _min_distance(pts) >= SPACING - 1e-9
    assert np.all(np.hypot(*(pts - center).T) <= radius + 1e-12)
    heading = np.array([math.cos(theta), math.sin(theta)])
    lines = np.array(path.lines)
    assert np.all(np.diff(lines) >= 0) and lines[0] == 0
    for line in np.unique(lines):
        on = np.flatnonzero(lines == line)
        steps = np.diff(pts[on], axis=0)
        if len(steps):
            # Along the heading, one spacing at a time; forward on even lines, reverse on odd.
            np.testing.assert_allclose(steps @ heading, SPACING * (1 if line % 2 == 0 else -1), atol=1e-12)
            np.testing.assert_allclose(_cross(steps, heading), 0.0, atol=1e-12)
        assert all(path.reverse[i] == (line % 2 == 1) for i in on[1:])
    # Sweep starts on the outermost line on the robot's side (left of the heading here).
    left = np.array([-heading[1], heading[0]])
    assert (pts[0] - center) @ left == pytest.approx(((pts - center) @ left).max())


def test_hex_sweep_turns_early_at_an_obstacle_ahead() -> None:
    d = 1.0
    h = d * math.sqrt(3.0) / 2.0
    block = box(0.8, -h - 0.1, 5.0, -h + 0.1)  # across line y = -h, east of x = 0.8
    clear = hex_sweep_path((0.0, 0.0, 0.0), (0.0, 0.0), 3.0, d)
    path = hex_sweep_path((0.0, 0.0, 0.0), (0.0, 0.0), 3.0, d, obstacle=block)
    pts = path.as_array()
    assert len(path) < len(clear)
    assert not any(block.intersects(Point(p)) for p in pts)
    legs = [LineString([a, b]) for a, b in zip(pts[:-1], pts[1:])]
    assert not any(block.intersects(leg) for leg in legs)
    on_blocked_line = pts[np.isclose(pts[:, 1], -h)]
    assert on_blocked_line[:, 0].max() == pytest.approx(0.5)  # turned before the block
    nxt = pts[np.isclose(pts[:, 1], 0.0)]
    assert nxt[0, 0] == pytest.approx(1.0)  # the next line is taken back from the turn
    assert np.all(np.diff(nxt[:, 0]) < 0)
    # Lines beyond it are swept in full again.
    assert np.isclose(pts[:, 1], h).sum() == np.isclose(clear.as_array()[:, 1], h).sum()


def test_plan_sampling_path_fits_n_samples_in_the_pattern_radius() -> None:
    for pattern in ("circle", "hex"):
        for n in (1, 5, 9, 14, 40):
            path = plan_sampling_path(pattern, (0.0, 0.0, 0.4), (0.0, 0.0), n, SPACING)
            pts = path.as_array()
            assert len(pts) >= n
            assert np.all(np.hypot(*pts.T) <= sampling_radius(pattern, n, SPACING) + 1e-12)
            assert _min_distance(pts) >= SPACING - 1e-9
    with pytest.raises(ValueError, match="pattern"):
        sampling_radius("spiral", 3, SPACING)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="pose"):
        circle_path((0.0, 0.0), (0.0, 0.0), 3, 0.1)
    with pytest.raises(ValueError, match="obstacle"):
        hex_sweep_path((0.0, 0.0, 0.0), (0.0, 0.0), 0.1, SPACING, obstacle=3)  # type: ignore[arg-type]
