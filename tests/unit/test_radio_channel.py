"""Tests of commflock.radio.channel and commflock.radio.environments against the closed forms of thesis §2.4."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, special, stats

from commflock.radio.channel import (
    CompositeField,
    GainField,
    MultipathField,
    NoFading,
    ShadowingField,
    j0_squared,
    path_loss_db,
    rayleigh_db_autocorrelation,
    rayleigh_db_cdf,
    rayleigh_db_pdf,
    received_power_dbm,
    wavelength_m,
)
from commflock.radio.environments import PRESETS, Environment, make_field

LAM = wavelength_m(2.4e9)


def _random_points(seed: int, m: int, half_width: float = 200.0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-half_width, half_width, (m, 2))


def _pair_correlation(field, lag_m: float, seed: int, m: int = 8000, linear: bool = True) -> float:
    """Correlation of the field between random points and points ``lag_m`` away."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-200.0, 200.0, (m, 2))
    ang = rng.uniform(0.0, 2.0 * np.pi, m)
    y = x + lag_m * np.column_stack([np.cos(ang), np.sin(ang)])
    if linear:
        a, b = field.power_gain(x), field.power_gain(y)
    else:
        a, b = field.power_gain_db(x), field.power_gain_db(y)
    return float(np.corrcoef(a, b)[0, 1])


# ------------------------------------------------------------------------ path loss


def test_path_loss_log_distance_law():
    np.testing.assert_allclose(path_loss_db([1.0, 10.0, 100.0]), [40.0, 65.0, 90.0])
    np.testing.assert_allclose(path_loss_db(10.0, pl0_db=30.0, exponent=4.0), 70.0)
    # +10 n dB per decade
    d = np.array([2.0, 20.0])
    assert np.diff(path_loss_db(d, exponent=3.0))[0] == pytest.approx(30.0)


def test_received_power_is_tx_minus_path_loss():
    d = np.array([1.0, 4.0, 8.0])
    np.testing.assert_allclose(
        received_power_dbm(d, tx_power_dbm=-5.0, pl0_db=40.0, exponent=2.5),
        -5.0 - path_loss_db(d, pl0_db=40.0, exponent=2.5),
    )


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(distance_m=0.0), "distance_m"),
        (dict(distance_m=[1.0, -2.0]), "distance_m"),
        (dict(distance_m=1.0, exponent=0.0), "exponent"),
        (dict(distance_m=1.0, pl0_db=float("nan")), "pl0_db"),
    ],
)
def test_path_loss_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        path_loss_db(**kwargs)


def test_wavelength():
    assert wavelength_m(2.4e9) == pytest.approx(0.1249, abs=1e-4)
    with pytest.raises(ValueError, match="frequency_hz"):
        wavelength_m(0.0)


# ---------------------------------------------------------------------- closed forms


def test_rayleigh_db_pdf_is_a_density_and_matches_cdf():
    total, _ = integrate.quad(lambda y: float(rayleigh_db_pdf(y)), -200.0, 30.0)
    assert total == pytest.approx(1.0, abs=1e-6)
    y = np.linspace(-30.0, 8.0, 50)
    h = 1e-5
    numeric = (rayleigh_db_cdf(y + h) - rayleigh_db_cdf(y - h)) / (2 * h)
    np.testing.assert_allclose(numeric, rayleigh_db_pdf(y), rtol=1e-5, atol=1e-10)
    # with mean power P_r the pdf is shifted by 10 log10 P_r
    np.testing.assert_allclose(rayleigh_db_pdf(y + 3.0, mean_power=10**0.3), rayleigh_db_pdf(y))


def test_j0_squared_first_zero_and_db_version():
    assert float(j0_squared(0.0, LAM)) == pytest.approx(1.0)
    zero = special.jn_zeros(0, 1)[0] / (2 * np.pi)
    assert zero == pytest.approx(0.3827, abs=1e-4)
    assert float(j0_squared(zero * LAM, LAM)) == pytest.approx(0.0, abs=1e-12)
    d = np.linspace(0.0, 0.5, 101)
    db = rayleigh_db_autocorrelation(d, LAM)
    assert db[0] == pytest.approx(1.0)
    assert np.all(db <= j0_squared(d, LAM) + 1e-12)
    assert np.all(db >= 0.0)


# -------------------------------------------------------------------- multipath


@pytest.fixture(scope="module")
def rayleigh_samples():
    field = MultipathField(LAM, seed=11)
    return field.power_gain_db(_random_points(1, 20000))


def test_rayleigh_mean_power_is_one(rayleigh_samples):
    lin = 10 ** (rayleigh_samples / 10)
    assert lin.mean() == pytest.approx(1.0, abs=0.04)


def test_rayleigh_probability_above_mean_is_e_inverse(rayleigh_samples):
    lin = 10 ** (rayleigh_samples / 10)
    assert np.mean(lin > 1.0) == pytest.approx(math.exp(-1.0), abs=0.015)
    # and the whole exponential law (2.1): P(power > x) = exp(-x)
    for x in (0.1, 0.5, 2.0, 3.0):
        assert np.mean(lin > x) == pytest.approx(math.exp(-x), abs=0.015)


def test_rayleigh_db_pdf_goodness_of_fit(rayleigh_samples):
    ks = stats.kstest(rayleigh_samples, rayleigh_db_cdf)
    assert ks.pvalue > 0.01
    # dB standard deviation of Rayleigh fading: pi/sqrt(6) * 10/ln10 = 5.57 dB
    assert rayleigh_samples.std() == pytest.approx(5.57, abs=0.2)


@pytest.mark.parametrize("lag_wavelengths", [0.1, 0.2, 0.3827, 0.5, 0.62, 1.0])
def test_power_autocorrelation_is_j0_squared(lag_wavelengths):
    field = MultipathField(LAM, seed=5)
    est = _pair_correlation(field, lag_wavelengths * LAM, seed=int(100 * lag_wavelengths))
    assert est == pytest.approx(float(j0_squared(lag_wavelengths * LAM, LAM)), abs=0.05)


def test_power_decorrelates_at_first_zero_of_j0():
    field = MultipathField(LAM, seed=6)
    est = _pair_correlation(field, 0.3827 * LAM, seed=3, m=12000)
    assert abs(est) < 0.04


def test_db_autocorrelation_matches_dilogarithm_form():
    field = MultipathField(LAM, seed=8)
    for lag in (0.1, 0.2):
        est = _pair_correlation(field, lag * LAM, seed=9, linear=False)
        assert est == pytest.approx(float(rayleigh_db_autocorrelation(lag * LAM, LAM)), abs=0.05)


def test_field_is_static_and_seeded():
    pts = _random_points(2, 500, half_width=3.0)
    a = MultipathField(LAM, seed=42)
    b = MultipathField(LAM, seed=42)
    c = MultipathField(LAM, seed=43)
    np.testing.assert_array_equal(a.power_gain_db(pts), a.power_gain_db(pts))
    np.testing.assert_array_equal(a.power_gain_db(pts), b.power_gain_db(pts))
    assert np.mean(np.abs(a.power_gain_db(pts) - c.power_gain_db(pts))) > 2.0
    # each point independently of the batch it is evaluated in (chunking, order)
    rev = a.power_gain_db(pts[::-1])[::-1]
    np.testing.assert_allclose(rev, a.power_gain_db(pts), atol=1e-9)
    np.testing.assert_allclose(a.power_gain_db(pts[7]), a.power_gain_db(pts)[7:8], atol=1e-9)


def test_large_batches_equal_small_batches():
    field = MultipathField(LAM, seed=4, n_waves=64)
    pts = _random_points(3, 20000, half_width=5.0)  # several internal chunks
    big = field.power_gain_db(pts)
    small = np.concatenate([field.power_gain_db(pts[i : i + 999]) for i in range(0, len(pts), 999)])
    np.testing.assert_allclose(big, small, atol=1e-9)


def test_ricean_k_factor_follows_noncentral_chi_square():
    k = 5.0
    field = MultipathField(LAM, seed=12, k_factor=k, los_angle_rad=0.3)
    lin = field.power_gain(_random_points(4, 20000))
    assert lin.mean() == pytest.approx(1.0, abs=0.03)
    ks = stats.kstest(2 * (k + 1) * lin, stats.ncx2(df=2, nc=2 * k).cdf)
    assert ks.pvalue > 0.01
    # fewer deep fades and less spread than Rayleigh
    rayleigh = MultipathField(LAM, seed=12).power_gain(_random_points(4, 20000))
    assert np.mean(lin < 0.1) < 0.2 * np.mean(rayleigh < 0.1)
    assert np.std(10 * np.log10(lin)) < 0.6 * np.std(10 * np.log10(rayleigh))


def test_clustered_arrivals_keep_rayleigh_marginal():
    field = MultipathField(LAM, seed=13, cluster_angles_rad=(0.0, np.pi, 1.0, -1.0), cluster_spread_rad=0.25)
    g = field.power_gain_db(_random_points(5, 20000))
    assert np.mean(10 ** (g / 10)) == pytest.approx(1.0, abs=0.05)
    assert stats.kstest(g, rayleigh_db_cdf).statistic < 0.03


def test_temporal_variation_off_by_default_and_continuous_from_static():
    pts = _random_points(6, 300, half_width=2.0)
    static = MultipathField(LAM, seed=14)
    np.testing.assert_array_equal(static.power_gain_db(pts, t=0.0), static.power_gain_db(pts, t=100.0))
    moving = MultipathField(LAM, seed=14, doppler_hz=0.5, moving_fraction=0.5)
    np.testing.assert_allclose(moving.power_gain_db(pts, t=0.0), static.power_gain_db(pts), atol=1e-9)
    later = moving.power_gain_db(pts, t=20.0)
    assert np.mean(np.abs(later - static.power_gain_db(pts))) > 1.0
    np.testing.assert_array_equal(later, moving.power_gain_db(pts, t=20.0))
    assert np.mean(10 ** (later / 10)) == pytest.approx(1.0, abs=0.25)


def test_antenna_orientation_dependence():
    pts = _random_points(7, 2000, half_width=2.0)
    omni = MultipathField(LAM, seed=15)
    np.testing.assert_array_equal(omni.power_gain_db(pts, heading=0.0), omni.power_gain_db(pts, heading=2.0))
    directional = MultipathField(LAM, seed=15, orientation_depth=0.8)
    a = directional.power_gain_db(pts, heading=0.0)
    np.testing.assert_array_equal(a, directional.power_gain_db(pts, heading=np.zeros(len(pts))))
    b = directional.power_gain_db(pts, heading=np.pi)
    assert np.mean(np.abs(a - b)) > 1.0
    assert np.mean(10 ** (a / 10)) == pytest.approx(1.0, abs=0.1)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(wavelength_m=0.0, seed=1), "wavelength_m"),
        (dict(wavelength_m=LAM, seed=1, n_waves=0), "n_waves"),
        (dict(wavelength_m=LAM, seed=1, k_factor=-1.0), "k_factor"),
        (dict(wavelength_m=LAM, seed=1.5), "seed"),
        (dict(wavelength_m=LAM, seed=1, orientation_depth=1.0), "orientation_depth"),
        (dict(wavelength_m=LAM, seed=1, moving_fraction=2.0), "moving_fraction"),
        (dict(wavelength_m=LAM, seed=1, n_clusters=0), "n_clusters"),
    ],
)
def test_multipath_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        MultipathField(**kwargs)


def test_points_shape_validation():
    field = MultipathField(LAM, seed=1)
    with pytest.raises(ValueError, match="points"):
        field.power_gain_db(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="heading"):
        MultipathField(LAM, seed=1, orientation_depth=0.5).power_gain_db(np.zeros((3, 2)), heading=[0.0, 1.0])


# -------------------------------------------------------------------- shadowing


def test_shadowing_std_and_gaussian_marginal():
    s = ShadowingField(4.0, 2.0, seed=21)
    v = s.power_gain_db(_random_points(8, 20000, half_width=2000.0))
    assert v.std() == pytest.approx(4.0, rel=0.06)
    assert abs(v.mean()) < 0.25
    assert stats.kstest(v / 4.0, "norm").statistic < 0.03


@pytest.mark.parametrize("lag_over_dc", [0.25, 0.5, 1.0, 2.0])
def test_shadowing_exponential_correlation(lag_over_dc):
    dc = 2.0
    est = np.mean(
        [
            _pair_correlation(
                ShadowingField(3.0, dc, seed=30 + i), lag_over_dc * dc, seed=40 + i, linear=False
            )
            for i in range(3)
        ]
    )
    assert est == pytest.approx(math.exp(-lag_over_dc), abs=0.06)
    model = ShadowingField(3.0, dc, seed=1).correlation(lag_over_dc * dc)
    assert model == pytest.approx(math.exp(-lag_over_dc))


def test_shadowing_static_and_seeded():
    pts = _random_points(9, 200, half_width=10.0)
    a, b = ShadowingField(3.0, 1.0, seed=1), ShadowingField(3.0, 1.0, seed=2)
    np.testing.assert_array_equal(a.power_gain_db(pts), a.power_gain_db(pts))
    assert np.mean(np.abs(a.power_gain_db(pts) - b.power_gain_db(pts))) > 1.0
    np.testing.assert_array_equal(ShadowingField(0.0, 1.0, seed=1).power_gain_db(pts), 0.0)
    with pytest.raises(ValueError, match="decorrelation_m"):
        ShadowingField(3.0, 0.0, seed=1)
    with pytest.raises(ValueError, match="std_db"):
        ShadowingField(-1.0, 1.0, seed=1)


def test_composite_field_sums_components():
    pts = _random_points(10, 100, half_width=3.0)
    m, s = MultipathField(LAM, seed=1), ShadowingField(2.0, 1.0, seed=2)
    comp = CompositeField([m, s, NoFading()])
    np.testing.assert_allclose(comp.power_gain_db(pts), m.power_gain_db(pts) + s.power_gain_db(pts))
    assert isinstance(comp, GainField) and isinstance(m, GainField) and isinstance(s, GainField)


# ------------------------------------------------------------------ environments


def test_presets_and_make_field():
    assert {"lab", "corridor", "free-space"} <= set(PRESETS)
    for name, env in PRESETS.items():
        assert isinstance(env, Environment) and env.name == name
        with pytest.raises(dataclasses.FrozenInstanceError):
            env.n_waves = 3  # type: ignore[misc]
    pts = _random_points(11, 50, half_width=2.0)
    np.testing.assert_array_equal(make_field("free-space", seed=0).power_gain_db(pts), 0.0)
    lab1, lab2 = make_field("lab", seed=5), make_field("lab", seed=5)
    np.testing.assert_array_equal(lab1.power_gain_db(pts), lab2.power_gain_db(pts))
    assert np.mean(np.abs(lab1.power_gain_db(pts) - make_field("lab", seed=6).power_gain_db(pts))) > 2.0
    with pytest.raises(ValueError, match="name"):
        make_field("moon", seed=0)
    with pytest.raises(ValueError, match="seed"):
        make_field("lab", seed="x")  # type: ignore[arg-type]


def test_lab_is_rayleigh_with_half_wavelength_decorrelation():
    field = make_field("lab", seed=3)
    g = field.power_gain_db(_random_points(12, 20000))
    assert stats.kstest(g, rayleigh_db_cdf).pvalue > 0.01
    assert PRESETS["lab"].decorrelation_m == pytest.approx(LAM / 2, abs=0.01)


def _along_x_db_correlation(field, lag_m: float, seed: int, m: int = 6000) -> float:
    x = np.random.default_rng(seed).uniform([0.0, -1.0], [200.0, 1.0], (m, 2))
    return float(np.corrcoef(field.power_gain_db(x), field.power_gain_db(x + [lag_m, 0.0]))[0, 1])


def test_corridor_rayleigh_like_marginal_but_slower_decorrelation():
    corridor, lab = make_field("corridor", seed=3), make_field("lab", seed=3)
    pts = _random_points(13, 20000)
    g = corridor.power_gain_db(pts)
    # relative to the (unknown) local mean the fading is still nearly Rayleigh: the
    # weak shadowing only widens it a little
    assert np.std(g) == pytest.approx(5.57, abs=1.0)
    lognormal_mean = math.exp((PRESETS["corridor"].shadowing_std_db * math.log(10) / 10) ** 2 / 2)
    assert np.mean(10 ** (g / 10)) == pytest.approx(lognormal_mean, rel=0.15)
    slow_c = np.mean([_along_x_db_correlation(corridor, lag, 50) for lag in (0.10, 0.15, 0.20)])
    slow_l = np.mean([_along_x_db_correlation(lab, lag, 50) for lag in (0.10, 0.15, 0.20)])
    assert slow_c > slow_l + 0.05
    assert _along_x_db_correlation(corridor, 0.5, 51) > 0.05  # shadowing-like long tail


def test_float32_trigonometry_is_accurate_far_from_origin():
    field = MultipathField(LAM, seed=16)
    pts = np.random.default_rng(17).uniform(900.0, 1100.0, (500, 2))
    waves = field.waves  # a float64 reference from the field's own wave table
    arg = np.outer(pts[:, 0], waves.kx) + np.outer(pts[:, 1], waves.ky) + waves.phase
    h = np.exp(1j * arg).sum(axis=1) * waves.amplitude
    ref = 10 * np.log10(np.abs(h) ** 2)
    keep = ref > -40.0
    np.testing.assert_allclose(field.power_gain_db(pts)[keep], ref[keep], atol=1e-3)
