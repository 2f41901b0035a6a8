"""Reproductions of the radio figures of thesis §2.4 (Figures 2.7-2.9, 2.11-2.17).

The thesis's measurements (a CC2420 radio on a robot, a TMote base station) are
replaced by the models of :mod:`radio`: the path loss from a base station a few metres
away, a static realisation of the ``lab`` or ``corridor`` environment
(:mod:`commflock.radio.environments`), and the CC2420 receiver (whole-dB RSSI, noise, four packets
averaged per sample). The analysis is the thesis's: the unbiased autocorrelation estimate
of §2.4.3 over 200-sample series at 1 cm, the decorrelation distance where the estimates
reach the noise floor, histograms of widely spaced samples normalised by the local
average and compared with the Rayleigh dB pdf (2.2).

The reference level
-------------------
Every radio and sampling row takes the *local average* as the arithmetic mean of the dB
readings (:func:`commflock.agents.station.sampling.local_average`, ``scale="db"``): the
thesis averages RSSI readings in dBm (§2.4.3), and with that reference its sample counts
(9 in the lab, > 99.9 % of at least the average) follow from Rayleigh fading, where a
linear-mean reference would need 21. A histogram is compared with (2.2) at a *fitted*
nominal power: the maximum-likelihood ``P_r`` of exponential power, the mean of the
linear values relative to the local average (about +2.5 dB for Rayleigh fading), and a
Kolmogorov-Smirnov test against (2.2) at that ``P_r``.

The noise floor of a normalised autocorrelation estimate is taken as ``2/sqrt(N)``
(the 95 % band of an uncorrelated series); a series' decorrelation lag is the first lag
at which its estimate falls to that floor, and the environment's ``Delta`` is the
largest over the series ("all estimates have reached the noise floor").
"""

from __future__ import annotations

import math
from functools import lru_cache
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402
from scipy import stats  # noqa: E402

from commflock.agents.station.sampling import RAYLEIGH_DB_MEAN_OFFSET_DB  # noqa: E402
from commflock.orchestrator.experiments.verdict import Part, bound, plot, printed, qualitative  # noqa: E402
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402
from commflock.radio.channel import (  # noqa: E402
    GainField,
    MultipathField,
    j0_squared,
    rayleigh_db_autocorrelation,
    rayleigh_db_cdf,
    rayleigh_db_pdf,
)
from commflock.radio.environments import PRESETS, make_field  # noqa: E402
from commflock.radio.link import LinkBudget, effective_rate_bps, packet_reception_ratio  # noqa: E402
from commflock.radio.receiver import Receiver  # noqa: E402

__all__ = [
    "decorrelation_lag",
    "fitted_rayleigh_ks",
    "local_average_normalise",
    "measure_line",
    "unbiased_autocorrelation",
]

_LAMBDA = PRESETS["lab"].wavelength_m
_BASE = (0.0, 0.0)
_PACKETS = 4
_SERIES_N = 200
_STEP_M = 0.01
_MAX_LAG = 60
_RAYLEIGH_DB_STD = math.pi / math.sqrt(6.0) * 10.0 / math.log(10.0)  # 5.57 dB


# --------------------------------------------------------------------------- analysis


def unbiased_autocorrelation(z: ArrayLike, max_lag: int) -> NDArray[np.float64]:
    """Unbiased autocorrelation estimate of §2.4.3.

    ``R(k) = 1/(N - k) sum_{m=0}^{N-k-1} (z(m) - zbar)(z(m+k) - zbar)``.

    Parameters
    ----------
    z : (N,) array_like
        Samples (signal strength in dBm).
    max_lag : int
        Largest lag k, samples (< N).

    Returns
    -------
    (max_lag + 1,) ndarray
        ``R(0) ... R(max_lag)``, in the squared unit of ``z``.
    """
    x = np.asarray(z, dtype=float).reshape(-1)
    n = x.size
    if not (0 <= max_lag < n):
        raise ValueError(f"max_lag must be in [0, {n - 1}], got {max_lag!r}")
    x = x - x.mean()
    return np.array([np.dot(x[: n - k], x[k:]) / (n - k) for k in range(max_lag + 1)])


def decorrelation_lag(rho: ArrayLike, n_samples: int) -> int:
    """First lag at which a normalised autocorrelation reaches the noise floor ``2/sqrt(N)``.

    Parameters
    ----------
    rho : array_like
        Normalised autocorrelation ``R(k)/R(0)``, k = 0, 1, ...
    n_samples : int
        Length N of the series it was estimated from.

    Returns
    -------
    int
        The lag, samples (``len(rho)`` if it never reaches the floor).
    """
    r = np.asarray(rho, dtype=float)
    below = np.flatnonzero(r <= 2.0 / math.sqrt(n_samples))
    return int(below[0]) if below.size else int(r.size)


def local_average_normalise(z_dbm: ArrayLike, half_window: int = 10) -> NDArray[np.float64]:
    """Signal strength relative to its local average, dB (the thesis's nominal estimate).

    The local average is the mean of the dB values over ``2 half_window + 1`` samples
    (truncated at the ends): the reference level of every radio row (module docstring).

    Parameters
    ----------
    z_dbm : (N,) array_like
        Samples along one line, dBm.
    half_window : int, default 10
        Half width of the averaging window, samples.

    Returns
    -------
    (N,) ndarray
        Each sample minus its local average, dB.

    Examples
    --------
    >>> local_average_normalise([-60.0, -70.0, -60.0], half_window=1).round(2)
    array([ 5.  , -6.67,  5.  ])
    """
    z = np.asarray(z_dbm, dtype=float).reshape(-1)
    c = np.concatenate([[0.0], np.cumsum(z)])
    idx = np.arange(z.size)
    lo = np.maximum(idx - half_window, 0)
    hi = np.minimum(idx + half_window + 1, z.size)
    return z - (c[hi] - c[lo]) / (hi - lo)


def fitted_rayleigh_ks(gains_db: ArrayLike) -> tuple[float, float, float]:
    """Kolmogorov-Smirnov test of dB gains against (2.2) at a fitted nominal power.

    Parameters
    ----------
    gains_db : (M,) array_like
        Samples relative to their local average, dB.

    Returns
    -------
    (float, float, float)
        The fitted ``P_r`` relative to the local average [dB] (the maximum-likelihood
        mean of the linear power), the KS statistic and its p-value.

    Examples
    --------
    >>> import numpy as np
    >>> g = 10 * np.log10(np.random.default_rng(1).exponential(size=4000))
    >>> offset, d, p = fitted_rayleigh_ks(g - g.mean())
    >>> round(offset, 1), p > 0.05
    (2.5, True)
    """
    g = np.asarray(gains_db, dtype=float).reshape(-1)
    mean_power = float(np.mean(np.power(10.0, g / 10.0)))
    ks = stats.kstest(g, lambda y: rayleigh_db_cdf(y, mean_power=mean_power))
    return 10.0 * math.log10(mean_power), float(ks.statistic), float(ks.pvalue)


def measure_line(
    field: GainField,
    start: ArrayLike,
    direction_rad: float,
    n: int,
    step_m: float,
    rng: np.random.Generator,
    *,
    reverse: bool = False,
    position_error_m: float = 0.0,
    receiver: Receiver = Receiver(),
    packets: int = _PACKETS,
    base_station: tuple[float, float] = _BASE,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Drive along a straight line, sampling the RSSI (averaged over ``packets``).

    Parameters
    ----------
    field : GainField
        The environment realisation.
    start : (2,) array_like
        First sampling point, metres.
    direction_rad : float
        Direction of travel, radians.
    n, step_m : int, float
        Number of samples and their spacing, metres.
    rng : numpy.random.Generator
        Receiver noise and positioning errors.
    reverse : bool, default False
        Visit the points from the last to the first (the results stay in position
        order).
    position_error_m : float, default 0.0
        Standard deviation of the robot's positioning error per coordinate, metres.
    receiver, packets, base_station
        Receiver model, packets per sample and base station position (metres).

    Returns
    -------
    s_m : (n,) ndarray
        Distance along the line of each sample, metres.
    rssi_dbm : (n,) ndarray
        Averaged RSSI, dBm, in position order.
    """
    s = np.arange(n) * step_m
    pts = np.asarray(start, dtype=float) + np.outer(s, [math.cos(direction_rad), math.sin(direction_rad)])
    order = np.arange(n)[::-1] if reverse else np.arange(n)
    visited = pts[order] + position_error_m * rng.standard_normal((n, 2))
    power = LinkBudget(base_station, field=field).received_power_dbm(visited)
    z = np.empty(n)
    z[order] = receiver.measure_average(power, rng, packets=packets)
    return s, z


def _rms(a: NDArray[np.float64], b: NDArray[np.float64]) -> float:
    return float(np.sqrt(np.mean((a - b) ** 2)))


# ------------------------------------------------------------------------- Fig 2.7


@register(
    "fig2.7",
    title="Packet reception ratio and effective rate vs SNR (MICA2)",
    thesis="Fig. 2.7, §2.4.1: PRR = (1 - BER)^(8f), f = 50; SNR 7 dB gives 1.8 % (350 bit/s), 10 dB 17.7 kbit/s; "
    "+4 dB at 7 dB multiplies the rate by 54, at 11 dB by 1.01.",
)
def fig2_7(out_dir: Path) -> ReproductionResult:
    snr = np.linspace(0.0, 15.0, 301)
    prr = packet_reception_ratio(snr)
    rate = effective_rate_bps(snr)
    r7, r10, r11, r15 = (float(effective_rate_bps(v)) for v in (7.0, 10.0, 11.0, 15.0))
    prr7 = float(packet_reception_ratio(7.0))
    gain7, gain11 = r11 / r7, r15 / r11

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(snr, prr, "b-")
    ax.set_xlabel("SNR [dB]")
    ax.set_ylabel("packet reception ratio")
    ax.set_ylim(0, 1.05)
    ax2 = ax.twinx()
    ax2.set_ylim(0, 1.05 * 19.2)
    ax2.set_ylabel("effective rate [kbit/s]")
    ax.axvline(7.0, color="0.6", ls=":")
    ax.axvline(11.0, color="0.6", ls=":")
    ax.set_title("Fig 2.7: MICA2 PRR (f = 50 bytes) and rate")
    ax.grid(alpha=0.3)
    save_figure(fig, out_dir, "fig2.7")

    parts = [
        printed("PRR at 7 dB", "1.8", 100.0 * prr7, unit="%"),
        printed("rate at 7 dB", "350", r7, unit="bit/s"),
        printed("rate at 10 dB", "17.7", r10 / 1000.0, unit="kbit/s"),
        printed("rate factor for +4 dB at 7 dB", "54", gain7),
        printed("rate gain for +4 dB at 11 dB", "1", 100.0 * (gain11 - 1.0), unit="%"),
    ]
    figures = {
        "prr_at_7db": round(prr7, 5),
        "rate_bps_at_7db": round(r7, 1),
        "rate_bps_at_10db": round(r10, 1),
        "rate_gain_7_to_11db": round(gain7, 2),
        "rate_gain_11_to_15db": round(gain11, 4),
    }
    note = (
        f"SNR 7 dB: PRR {100 * prr7:.2f} %, {r7:.0f} bit/s (thesis 1.8 %, 350 bit/s); 10 dB: "
        f"{r10 / 1000:.2f} kbit/s (thesis 17.7); +4 dB at 7 dB: x{gain7:.1f} (thesis 54), "
        f"at 11 dB: x{gain11:.3f} (thesis 1 %)."
    )
    rows = [(round(float(a), 3), float(b), float(c)) for a, b, c in zip(snr[::10], prr[::10], rate[::10])]
    return ReproductionResult(figures, parts, note, ("snr_db", "prr", "rate_bps"), rows)


# ------------------------------------------------------------------------- Fig 2.8


@register(
    "fig2.8",
    title="Simulated Rayleigh fading along a 3 m line and its dB pdf",
    thesis="Fig. 2.8, §2.4.2: static Rayleigh fading at 2.4 GHz sampled every cm over 3 m; the dB power follows (2.2).",
)
def fig2_8(out_dir: Path) -> ReproductionResult:
    field = MultipathField(_LAMBDA, seed=28)
    s = np.arange(301) * 0.01
    line_db = field.power_gain_db(np.column_stack([s, np.zeros_like(s)]))
    rng = np.random.default_rng(2008)
    sample_db = field.power_gain_db(rng.uniform(-200.0, 200.0, (20000, 2)))
    lin = np.power(10.0, sample_db / 10.0)
    ks = stats.kstest(sample_db, rayleigh_db_cdf)
    mean_lin = float(lin.mean())
    frac_above = float(np.mean(lin > 1.0))
    std_db = float(sample_db.std())

    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.8))
    a.plot(100 * s, line_db, "b-", lw=0.9)
    a.set_xlabel("position [cm]")
    a.set_ylabel("power relative to mean [dB]")
    a.set_title("a: simulated Rayleigh fading, 2.4 GHz")
    y = np.linspace(-40, 10, 400)
    b.hist(sample_db, bins=np.arange(-40, 11, 1.0), density=True, color="0.8", label="simulated")
    b.plot(y, rayleigh_db_pdf(y), "r-", label="pdf (2.2)")
    b.set_xlabel("power relative to mean [dB]")
    b.set_ylabel("density [1/dB]")
    b.legend()
    b.set_title("b: dB pdf")
    save_figure(fig, out_dir, "fig2.8")

    parts = [_ks_part("the dB power follows (2.2)", float(ks.pvalue))]
    figures = {
        "ks_pvalue": round(float(ks.pvalue), 4),
        "ks_statistic": round(float(ks.statistic), 4),
        "mean_linear_power": round(mean_lin, 4),
        "fraction_above_mean": round(frac_above, 4),
        "std_db": round(std_db, 3),
        "std_db_theory": round(_RAYLEIGH_DB_STD, 3),
        "line_range_db": round(float(line_db.max() - line_db.min()), 2),
    }
    note = (
        f"20000 samples of one static field: KS p = {ks.pvalue:.2f} against (2.2), mean linear "
        f"power {mean_lin:.3f} (1), P(power > mean) {frac_above:.3f} (e^-1 = 0.368), dB std "
        f"{std_db:.2f} dB (5.57)."
    )
    rows = [(round(100 * float(a_), 1), round(float(b_), 3)) for a_, b_ in zip(s, line_db)]
    return ReproductionResult(figures, parts, note, ("position_cm", "gain_db"), rows)


# ------------------------------------------------------------------------- Fig 2.9


@register(
    "fig2.9",
    title="Spatial autocorrelation of Rayleigh fading vs J0^2",
    thesis="Fig. 2.9, §2.4.2: R(delta) = k J0^2(2 pi delta / lambda); first zero at 0.38 lambda (4.75 cm at 2.4 GHz).",
)
def fig2_9(out_dir: Path) -> ReproductionResult:
    field = MultipathField(_LAMBDA, seed=29)
    rng = np.random.default_rng(2009)
    m = 4000
    x0 = rng.uniform(-200.0, 200.0, (m, 2))
    ang = rng.uniform(0.0, 2.0 * np.pi, m)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    lags = np.arange(0.0, 1.5001, 0.02)  # in wavelengths
    p0 = field.power_gain(x0)
    est = np.array([np.corrcoef(p0, field.power_gain(x0 + (lag * _LAMBDA) * e))[0, 1] for lag in lags])
    theory = j0_squared(lags * _LAMBDA, _LAMBDA)
    window = (lags > 0.2) & (lags < 0.6)
    first_zero = float(lags[window][np.argmin(est[window])])
    max_err = float(np.max(np.abs(est - theory)))

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(lags, theory, "r-", label=r"$J_0^2(2\pi\delta/\lambda)$")
    ax.plot(lags, est, "b.", ms=4, label="simulated field")
    ax.axvline(0.3827, color="0.5", ls="--")
    ax.set_xlabel(r"separation $\delta / \lambda_c$")
    ax.set_ylabel("normalised autocorrelation")
    ax.legend()
    ax.set_title("Fig 2.9: spatial power autocorrelation")
    save_figure(fig, out_dir, "fig2.9")

    parts = [
        printed("first zero of the autocorrelation (on a 0.02 lambda grid)", "0.38", first_zero, unit="lambda"),
        qualitative("the autocorrelation follows J0^2", "largest |estimate - J0^2|", max_err, at_most=0.05,
                    why=f"the sampling error of {m} pairs, about 3/sqrt({m})"),
    ]
    figures = {
        "first_zero_wavelengths": round(first_zero, 3),
        "first_zero_theory_wavelengths": 0.383,
        "first_zero_cm": round(100 * first_zero * _LAMBDA, 2),
        "max_abs_error": round(max_err, 4),
    }
    note = (
        f"Estimated power autocorrelation over {m} random point pairs per lag: minimum near "
        f"{first_zero:.2f} lambda ({100 * first_zero * _LAMBDA:.2f} cm; thesis 0.38 lambda, "
        f"4.75 cm), largest deviation from J0^2 {max_err:.3f}."
    )
    rows = [
        (round(float(a), 3), round(float(b), 4), round(float(c), 4)) for a, b, c in zip(lags, est, theory)
    ]
    return ReproductionResult(figures, parts, note, ("lag_wavelengths", "estimate", "j0_squared"), rows)


# --------------------------------------------------- lab and corridor measurements

_ENV_SEED = {"lab": 211, "corridor": 214}
_N_SERIES = {"lab": 5, "corridor": 8}
_ENSEMBLE_SETS = 40
_HIST_HALF_WINDOW_M = 1.0


def _series_layout(env: str, rng: np.random.Generator, count: int) -> list[tuple[NDArray[np.float64], float]]:
    """Start points and directions of measurement lines (base station at the origin)."""
    if env == "lab":  # random directions in a room 4-6 m from the base station
        return [
            (rng.uniform([3.0, -2.0], [6.0, 2.0]), float(rng.uniform(0, 2 * np.pi))) for _ in range(count)
        ]
    # corridor along x from the entrance; lines along the corridor
    return [(rng.uniform([3.0, -0.8], [9.0, 0.8]), float(rng.normal(0.0, 0.05))) for _ in range(count)]


def _measure_series(env: str, seed: int) -> tuple[NDArray[np.float64], ...]:
    """One set of 200-sample series (5 in the lab, 8 in the corridor) in one field."""
    field = make_field(env, seed=seed)
    rng = np.random.default_rng(seed + 1)
    return tuple(
        measure_line(field, start, direction, _SERIES_N, _STEP_M, rng)[1]
        for start, direction in _series_layout(env, rng, _N_SERIES[env])
    )


def _normalised_autocorrelations(series: tuple[NDArray[np.float64], ...]) -> NDArray[np.float64]:
    return np.array([r / r[0] for r in (unbiased_autocorrelation(z, _MAX_LAG) for z in series)])


@lru_cache(maxsize=4)
def _autocorrelation_series(env: str) -> tuple[tuple[NDArray[np.float64], ...], NDArray[np.float64]]:
    """The plotted set of series of one environment and their normalised autocorrelations."""
    series = _measure_series(env, _ENV_SEED[env])
    return series, _normalised_autocorrelations(series)


@lru_cache(maxsize=4)
def _delta_ensemble(env: str, sets: int = _ENSEMBLE_SETS) -> NDArray[np.int64]:
    """Delta (largest per-series decorrelation lag, cm) of ``sets`` independent measurement sets."""
    out = []
    for i in range(sets):
        rho = _normalised_autocorrelations(_measure_series(env, 10_000 * (i + 1) + _ENV_SEED[env]))
        out.append(max(decorrelation_lag(r, _SERIES_N) for r in rho))
    return np.array(out)


def _series_figure(env: str, repro_id: str, out_dir: Path) -> ReproductionResult:
    series, rho = _autocorrelation_series(env)
    lags_each = [decorrelation_lag(r, _SERIES_N) for r in rho]
    pick = 0 if env == "lab" else int(np.argmax(lags_each))  # corridor: the slowest decaying
    z = series[pick]
    s_cm = np.arange(z.size)
    span = float(z.max() - z.min())
    floor = Receiver().noise_floor_dbm
    lost = int(np.sum(z <= floor + 0.5))
    slow = np.convolve(z, np.ones(25) / 25, mode="valid")  # 25 cm running mean

    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(s_cm, z, "b.-", ms=3, lw=0.8)
    if env == "corridor":
        ax.plot(s_cm[12:-12], slow, "r-", lw=1.2, label="25 cm running mean")
        ax.legend()
    ax.set_xlabel("position [cm]")
    ax.set_ylabel("RSSI [dBm]")
    ax.set_title(f"Fig {repro_id[3:]}: {env}, RSSI along 200 cm (4-packet averages)")
    save_figure(fig, out_dir, repro_id)

    figures = {
        "range_db": round(span, 2),
        "min_dbm": round(float(z.min()), 2),
        "max_dbm": round(float(z.max()), 2),
        "samples_at_noise_floor": lost,
        "slow_variation_std_db": round(float(slow.std()), 2),
        "series_decorrelation_cm": lags_each[pick],
    }
    if env == "lab":
        # Fig. 2.11: "varies over 30 dB", and a deep fade where the connection was lost.
        parts = [bound("RSSI range along 200 cm", span, at_least=30.0, unit="dB"),
                 bound("a deep fade to the noise floor (samples)", lost, at_least=1)]
    else:
        lab_slow = _slow_std(_autocorrelation_series("lab")[0][0])
        figures["lab_slow_variation_std_db"] = round(lab_slow, 2)
        parts = [qualitative("fluctuates also over longer distances, like shadowing",
                             "25 cm running-mean std, corridor / lab", float(slow.std()) / lab_slow,
                             at_least=1.0 + 0.2, why="more slow variation than the lab by more than an 'about' "
                                                     "band (20 %)")]
    thesis = "30 dB in the lab" if env == "lab" else "fast fading on top of a slower, shadowing-like variation"
    note = (
        f"Simulated {env} series: the RSSI spans {span:.1f} dB (thesis: {thesis}); "
        f"25 cm running mean varies with std {slow.std():.1f} dB; {lost} samples at the noise floor."
    )
    rows = [(int(a), float(b)) for a, b in zip(s_cm, z)]
    return ReproductionResult(figures, parts, note, ("position_cm", "rssi_dbm"), rows)


def _slow_std(z: NDArray[np.float64]) -> float:
    """Standard deviation [dB] of the 25 cm running mean of a 1 cm series."""
    return float(np.convolve(z, np.ones(25) / 25, mode="valid").std())


def _ks_part(name: str, pvalue: float) -> Part:
    return qualitative(name, "Kolmogorov-Smirnov p against (2.2)", pvalue, at_least=0.05,
                       why="not rejected at the 5 % level")


def _autocorrelation_figure(env: str, repro_id: str, out_dir: Path, thesis_cm: float) -> ReproductionResult:
    _, rho = _autocorrelation_series(env)
    lags_each = [decorrelation_lag(r, _SERIES_N) for r in rho]
    delta = max(lags_each)
    mean_lag = decorrelation_lag(rho.mean(axis=0), _SERIES_N)
    ensemble = _delta_ensemble(env)
    p5, p25, p50, p75, p95 = (int(v) for v in np.percentile(ensemble, [5, 25, 50, 75, 95], method="nearest"))
    k = np.arange(_MAX_LAG + 1)

    fig, ax = plt.subplots(figsize=(7, 4))
    for r in rho:
        ax.plot(k, r, lw=0.9)
    if env == "lab":
        theory = rayleigh_db_autocorrelation(k * _STEP_M, _LAMBDA)
        ax.plot(k, theory, "k:", lw=1.5, label="Rayleigh (dB), theory")
        ax.legend()
    ax.axhline(2 / math.sqrt(_SERIES_N), color="0.6", lw=0.8)
    ax.axvline(delta, color="k", ls="--")
    ax.set_xlabel("lag [cm]")
    ax.set_ylabel("normalised autocorrelation")
    ax.set_title(f"Fig {repro_id[3:]}: {env}, {len(rho)} series, Delta = {delta} cm")
    save_figure(fig, out_dir, repro_id)

    # Delta from one set of series is a noisy statistic (the slowest of 5 or 8 series): the
    # model's typical Delta (the median over independent sets) is compared, to the 1 cm
    # lag step on which the thesis's estimates are plotted.
    parts = [plot(f"Delta (median over {ensemble.size} sets of series)", thesis_cm, float(p50), resolution=1.0,
                  unit="cm", where=f"Fig. {repro_id[3:]}'s 1 cm lags")]
    figures = {
        "decorrelation_cm": delta,
        "decorrelation_cm_per_series": lags_each,
        "decorrelation_cm_of_mean_estimate": mean_lag,
        "ensemble_sets": int(ensemble.size),
        "ensemble_decorrelation_cm_percentiles_5_25_50_75_95": [p5, p25, p50, p75, p95],
        "thesis_decorrelation_cm": thesis_cm,
        "noise_floor": round(2 / math.sqrt(_SERIES_N), 4),
    }
    note = (
        f"All {len(rho)} estimates reach the noise floor 2/sqrt(N) by Delta = {delta} cm "
        f"(per series {lags_each}); over {ensemble.size} independent sets Delta has median "
        f"{p50} cm, interquartile range {p25}-{p75} cm (5-95 %: {p5}-{p95}); thesis {thesis_cm:g} cm"
        + (" (lambda/2 = 6.25 cm)." if env == "lab" else ".")
    )
    rows = [(int(i), *(round(float(v), 4) for v in rho[:, i])) for i in k]
    header = ("lag_cm", *(f"series_{j + 1}" for j in range(len(rho))))
    return ReproductionResult(figures, parts, note, header, rows)


def _histogram_figure(env: str, repro_id: str, out_dir: Path, spacing_m: float) -> ReproductionResult:
    field = make_field(env, seed=_ENV_SEED[env])
    rng = np.random.default_rng(_ENV_SEED[env] + 2)
    n_lines, per_line = (10, 40) if env == "lab" else (4, 100)
    half = int(round(_HIST_HALF_WINDOW_M / spacing_m))
    rel = []
    for start, direction in _series_layout(env, rng, n_lines):
        _, z = measure_line(field, start, direction, per_line, spacing_m, rng)
        rel.append(local_average_normalise(z, half_window=half))
    x = np.concatenate(rel)
    offset_db, ks_d, ks_p = fitted_rayleigh_ks(x)
    mean_power = 10.0 ** (offset_db / 10.0)
    edges = np.arange(-35.0, 11.0, 2.5)

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.hist(x, bins=edges, color="0.75", edgecolor="0.4", label=f"{x.size} samples")
    y = np.linspace(-35, 10, 300)
    ax.plot(y, x.size * (edges[1] - edges[0]) * rayleigh_db_pdf(y, mean_power=mean_power), "r-",
            label=f"(2.2), fitted P_r = {offset_db:+.1f} dB")
    ax.set_xlabel("signal strength relative to local average (dB mean) [dB]")
    ax.set_ylabel("count")
    ax.legend()
    ax.set_title(f"Fig {repro_id[3:]}: {env}, samples {100 * spacing_m:.0f} cm apart")
    save_figure(fig, out_dir, repro_id)

    parts = [_ks_part(f"the histogram {'closely resembles' if env == 'lab' else 'is similar to'} (2.2)", ks_p)]
    figures = {
        "n_samples": int(x.size),
        "spacing_cm": round(100 * spacing_m, 1),
        "reference_level": "mean of dB",
        "fitted_nominal_over_local_average_db": round(offset_db, 3),
        "rayleigh_nominal_over_db_mean_db": round(-RAYLEIGH_DB_MEAN_OFFSET_DB, 3),
        "ks_pvalue": round(ks_p, 4),
        "ks_statistic": round(ks_d, 4),
        "std_db": round(float(x.std()), 3),
        "std_db_rayleigh": round(_RAYLEIGH_DB_STD, 3),
        "local_average_samples": 2 * half + 1,
    }
    resembles = "closely resembles" if env == "lab" else "is similar to"
    note = (
        f"{x.size} samples {100 * spacing_m:.0f} cm apart, relative to the local average (mean of dB over "
        f"{2 * half + 1} samples, +-{_HIST_HALF_WINDOW_M:g} m): fitted P_r {offset_db:+.2f} dB over it "
        f"(Rayleigh {-RAYLEIGH_DB_MEAN_OFFSET_DB:+.2f}), KS p = {ks_p:.2f} against (2.2) at that P_r, std "
        f"{x.std():.2f} dB (Rayleigh 5.57); thesis: the histogram {resembles} (2.2)."
    )
    return ReproductionResult(figures, parts, note)


@register(
    "fig2.11",
    title="Lab room: RSSI along 200 cm",
    thesis="Fig. 2.11, §2.4.3: the lab RSSI varies over 30 dB along 200 cm, with a deep fade where the connection "
    "was temporarily lost.",
)
def fig2_11(out_dir: Path) -> ReproductionResult:
    return _series_figure("lab", "fig2.11", out_dir)


@register(
    "fig2.12",
    title="Lab room: autocorrelation estimates of five series",
    thesis="Fig. 2.12, §2.4.3: the estimates reach the noise floor at Delta = 6 cm in all series (lambda/2 = 6.25 cm).",
)
def fig2_12(out_dir: Path) -> ReproductionResult:
    return _autocorrelation_figure("lab", "fig2.12", out_dir, 6.0)


@register(
    "fig2.13",
    title="Lab room: histogram of 400 samples 10 cm apart",
    thesis="Fig. 2.13, §2.4.3: the histogram closely resembles the Rayleigh dB pdf (2.2).",
)
def fig2_13(out_dir: Path) -> ReproductionResult:
    return _histogram_figure("lab", "fig2.13", out_dir, PRESETS["lab"].sample_spacing_m)


@register(
    "fig2.14",
    title="Corridor: RSSI along 200 cm (slowest-decaying series)",
    thesis="Fig. 2.14, §2.4.3: the corridor RSS fluctuates as in the lab, but also over longer distances, much "
    "like shadowing.",
)
def fig2_14(out_dir: Path) -> ReproductionResult:
    return _series_figure("corridor", "fig2.14", out_dir)


@register(
    "fig2.15",
    title="Corridor: autocorrelation estimates of eight series",
    thesis="Fig. 2.15, §2.4.3: at Delta = 15 cm all estimates seem to have reached the noise floor.",
)
def fig2_15(out_dir: Path) -> ReproductionResult:
    return _autocorrelation_figure("corridor", "fig2.15", out_dir, 15.0)


@register(
    "fig2.16",
    title="Corridor: histogram of 400 samples 15 cm apart",
    thesis="Fig. 2.16, §2.4.3: the distribution is similar to the Rayleigh dB pdf (2.2).",
)
def fig2_16(out_dir: Path) -> ReproductionResult:
    return _histogram_figure("corridor", "fig2.16", out_dir, PRESETS["corridor"].sample_spacing_m)


# ------------------------------------------------------------------------ Fig 2.17

_POSITION_ERROR_M = 0.002


@register(
    "fig2.17",
    title="Static fading: forward and back along the same 100 cm line",
    thesis="Fig. 2.17, §2.4.3: two series along the same trajectory nearly coincide; RMS deviation 1.2 dB, "
    "within the measurement accuracy.",
)
def fig2_17(out_dir: Path) -> ReproductionResult:
    field = make_field("lab", seed=217)
    rng = np.random.default_rng(2017)
    start, direction = np.array([4.5, 0.5]), 0.7
    kw = dict(position_error_m=_POSITION_ERROR_M)
    s, fwd = measure_line(field, start, direction, 101, _STEP_M, rng, **kw)
    _, back = measure_line(field, start, direction, 101, _STEP_M, rng, reverse=True, **kw)
    _, other = measure_line(field, start + [0.0, 1.0], direction, 101, _STEP_M, rng, **kw)
    rms = _rms(fwd, back)
    rms_other = _rms(fwd - fwd.mean(), other - other.mean())

    fig, ax = plt.subplots(figsize=(7, 3.6))
    ax.plot(100 * s, fwd, "b.-", ms=3, lw=0.8, label="forward")
    ax.plot(100 * s, back, "r.--", ms=3, lw=0.8, label="back")
    ax.set_xlabel("position [cm]")
    ax.set_ylabel("RSSI [dBm]")
    ax.legend()
    ax.set_title(f"Fig 2.17: forward and back, RMS difference {rms:.2f} dB")
    save_figure(fig, out_dir, "fig2.17")

    parts = [
        printed("forward/back RMS deviation", "1.2", rms, unit="dB"),
        qualitative("a function of position, not of time", "RMS deviation / that of a line 1 m away",
                    rms / rms_other, at_most=0.3, why="'clearly a function of the position': under a third of "
                                                      "an unrelated line's"),
    ]
    figures = {
        "rms_difference_db": round(rms, 3),
        "thesis_rms_difference_db": 1.2,
        "rms_difference_unrelated_line_db": round(rms_other, 3),
        "position_error_mm": 1000 * _POSITION_ERROR_M,
        "receiver_noise_std_db": Receiver().noise_std_db,
    }
    note = (
        f"Static lab field, receiver noise {Receiver().noise_std_db} dB per packet (4 packets, whole dB) "
        f"and {1000 * _POSITION_ERROR_M:.0f} mm positioning error: forward/back RMS difference "
        f"{rms:.2f} dB (thesis 1.2 dB), against {rms_other:.1f} dB for a line 1 m away."
    )
    rows = [(round(100 * float(a), 1), float(b), float(c)) for a, b, c in zip(s, fwd, back)]
    return ReproductionResult(figures, parts, note, ("position_cm", "forward_dbm", "back_dbm"), rows)
