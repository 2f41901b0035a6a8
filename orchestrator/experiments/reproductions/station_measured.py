"""The §3.4 experiment as measured: the two causes the thesis names, modelled in-process.

The thesis predicted that sampling 9 points 5 cm apart and going back to the best gives
>= 3 dB over the local average in 95 % of trials; it measured 80 %. It names why a robot
may not get back the value it sampled (§2.4.3, §3.2): the point must be found again
(*position error on return*) and with the same orientation, since the robot's antenna
is directional (*antenna directivity*). :func:`experiment` runs the experiment with both
causes in a static ``lab`` field (:mod:`commflock.radio.environments`) whose
:class:`commflock.radio.channel.MultipathField` has ``orientation_depth``:

- a trial starts at a random point and heading in a 1 m square 4-5 m from the base
  station; the robot drives the circle of Prop. 3.2.2 (9 samples 5 cm apart, radius
  7.3 cm) around its start, heading along the circle, and takes a 4-packet sample at
  each point;
- it drives straight from the last sample point back to the best one: it arrives with
  the heading of that leg, not the one it sampled with, and with a position error of
  standard deviation ``position_error_m`` per coordinate;
- the staying-put series takes one 4-packet sample at the start pose;
- the local average is the mean in dB (the reference level of every radio row, see
  :mod:`commflock.orchestrator.experiments.reproductions.radio`) of the noise-free power
  over a 0.5 m disc around the start, at random headings.

The parameters come from the thesis's numbers: the position error is the one for which
the forward/back RMS deviation of Fig. 2.17 (same line, same heading, so directivity
does not enter) is its printed 1.2 dB; the directivity is the one for which series 1
reaches 80 %. The staying-put series and "no trial below average" are then checks, and
with both causes off the model gives the prediction.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from commflock.agents.station.sampling import circle_points, circle_radius
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure
from commflock.orchestrator.experiments.verdict import about
from commflock.orchestrator.experiments.verdict import trials as trials_part
from commflock.radio.channel import GainField
from commflock.radio.environments import PRESETS
from commflock.radio.link import LinkBudget
from commflock.radio.receiver import Receiver

__all__ = ["ExperimentResult", "experiment", "return_rms_db"]

N_SAMPLES = 9
SPACING_M = 0.05
LOCAL_RADIUS_M = 0.5
_LOCAL_POINTS = 300
_PACKETS = 4
_BASE = (0.0, 0.0)


@dataclass(frozen=True)
class ExperimentResult:
    """Final gains over the local average of both series, dB, one entry a trial.

    Attributes
    ----------
    series1_db : (T,) ndarray
        Sample 9 points on the circle, go back to the best, measure there [dB].
    series2_db : (T,) ndarray
        Stay at the start pose and measure [dB].
    """

    series1_db: NDArray[np.float64]
    series2_db: NDArray[np.float64]


def _lab(orientation_depth: float, seed: int) -> GainField:
    return replace(PRESETS["lab"], orientation_depth=orientation_depth).make_field(seed=seed)


def experiment(*, trials: int, position_error_m: float, orientation_depth: float, seed: int = 34,
               trials_per_field: int = 20) -> ExperimentResult:
    """Run both series of the §3.4 experiment, ``trials`` trials each.

    Parameters
    ----------
    trials : int
        Trials per series (the thesis: 20).
    position_error_m : float
        Standard deviation of the return position error per coordinate, metres.
    orientation_depth : float
        Antenna directivity ``d`` of the field, in [0, 1) (0: omnidirectional).
    seed : int, default 34
        Seed of the fields, start poses and receiver noise.
    trials_per_field : int, default 20
        Trials in one room realisation (the thesis's 20 trials shared one room).

    Returns
    -------
    ExperimentResult
        Both series' final gains over the local average, dB.

    Examples
    --------
    >>> r = experiment(trials=4, position_error_m=0.0, orientation_depth=0.0)
    >>> r.series1_db.shape, bool(np.all(r.series1_db > r.series2_db - 30))
    ((4,), True)
    """
    if trials < 1:
        raise ValueError(f"trials must be >= 1, got {trials!r}")
    rng = np.random.default_rng([seed, 314])
    receiver = Receiver()
    radius = circle_radius(N_SAMPLES, SPACING_M)
    r_disc = LOCAL_RADIUS_M * np.sqrt(rng.random(_LOCAL_POINTS))
    a_disc = rng.uniform(0.0, 2.0 * np.pi, _LOCAL_POINTS)
    disc = np.column_stack([r_disc * np.cos(a_disc), r_disc * np.sin(a_disc)])
    s1 = np.empty(trials)
    s2 = np.empty(trials)
    budget = None
    for t in range(trials):
        if t % trials_per_field == 0:
            budget = LinkBudget(_BASE, field=_lab(orientation_depth, seed * 1000 + t // trials_per_field))
        start = rng.uniform([4.0, -0.5], [5.0, 0.5])
        heading = float(rng.uniform(0.0, 2.0 * np.pi))
        local = float(np.mean(budget.received_power_dbm(start + disc,
                                                        heading=rng.uniform(0.0, 2.0 * np.pi, _LOCAL_POINTS))))
        # series 2: stay put
        stay = budget.received_power_dbm(start[None, :], heading=np.array([heading]))
        s2[t] = float(receiver.measure_average(stay, rng, packets=_PACKETS)[0]) - local
        # series 1: the circle around the start, heading along it
        start_angle = heading - 0.5 * np.pi
        pts = circle_points(N_SAMPLES, radius, center=start, start_angle=start_angle)
        angles = start_angle + 2.0 * np.pi * np.arange(N_SAMPLES) / N_SAMPLES
        sampled = receiver.measure_average(budget.received_power_dbm(pts, heading=angles + 0.5 * np.pi), rng,
                                           packets=_PACKETS)
        best = int(np.argmax(sampled))
        leg = pts[best] - pts[-1]
        back_heading = float(math.atan2(leg[1], leg[0])) if best != N_SAMPLES - 1 else float(angles[-1] + 0.5 * np.pi)
        final = pts[best] + position_error_m * rng.standard_normal(2)
        power = budget.received_power_dbm(final[None, :], heading=np.array([back_heading]))
        s1[t] = float(receiver.measure_average(power, rng, packets=_PACKETS)[0]) - local
    return ExperimentResult(s1, s2)


def return_rms_db(position_error_m: float, *, lines: int = 30, seed: int = 217) -> float:
    """Mean forward/back RMS deviation along 100 cm lines in the lab (Fig. 2.17's measure), dB.

    Both passes keep the same heading, so only the position error and the receiver's
    noise separate them.

    Parameters
    ----------
    position_error_m : float
        Standard deviation of the position error per coordinate, metres.
    lines : int, default 30
        Independent lines averaged over.
    seed : int, default 217
        Seed of the fields and noise.
    """
    from commflock.orchestrator.experiments.reproductions.radio import measure_line

    rng = np.random.default_rng([seed, 2017])
    out = []
    for i in range(lines):
        field = PRESETS["lab"].make_field(seed=seed * 100 + i)
        start = rng.uniform([4.0, -0.5], [5.0, 0.5])
        direction = float(rng.uniform(0.0, 2.0 * np.pi))
        _, fwd = measure_line(field, start, direction, 101, 0.01, rng, position_error_m=position_error_m)
        _, back = measure_line(field, start, direction, 101, 0.01, rng, reverse=True,
                               position_error_m=position_error_m)
        out.append(math.sqrt(float(np.mean((fwd - back) ** 2))))
    return float(np.mean(out))


@lru_cache(maxsize=1)
def calibrated_position_error_m(target_rms_db: float = 1.2) -> float:
    """Position error [m] (on a 0.5 mm grid up to 1 cm) whose Fig. 2.17 RMS deviation is nearest ``target_rms_db``."""
    grid = np.arange(0.0, 0.01001, 0.0005)
    rms = np.array([return_rms_db(float(s)) for s in grid])
    return float(grid[int(np.argmin(np.abs(rms - target_rms_db)))])


_DEPTH_GRID = tuple(round(0.5 + 0.05 * i, 2) for i in range(9))  # 0.50 ... 0.90
_FIT_TRIALS = 1000
_TRIALS = 2000
_SERIES = 20  # the thesis's trials per series


@lru_cache(maxsize=1)
def calibrated_orientation_depth(position_error_m: float, target_share: float = 0.80) -> float:
    """Directivity on :data:`_DEPTH_GRID` whose series-1 share >= 3 dB is nearest ``target_share``.

    Fitted on its own seed (35), so the row's shares (seed 34) are not the fitted ones.
    """
    shares = [float(np.mean(experiment(trials=_FIT_TRIALS, position_error_m=position_error_m,
                                       orientation_depth=d, seed=35).series1_db >= 3.0)) for d in _DEPTH_GRID]
    return _DEPTH_GRID[int(np.argmin(np.abs(np.array(shares) - target_share)))]


def _worst_per_series(gains: NDArray[np.float64]) -> NDArray[np.float64]:
    return gains[: gains.size // _SERIES * _SERIES].reshape(-1, _SERIES).min(axis=1)


@register("sec3.4", title="The §3.4 experiment as measured: return position error and antenna directivity",
          thesis="§3.4, Fig. 3.14: 9 samples 5 cm apart, back to the best: >= 3 dB over the local average in 80 % "
                 "of 20 trials (95 % predicted), none below average; staying put: 7 of 20 below average, the "
                 "worst by 15 dB. Causes named in §2.4.3: returning to a point needs the same position and "
                 "orientation (the antenna is directional).")
def sec3_4(out_dir: Path) -> ReproductionResult:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sigma = calibrated_position_error_m()
    depth = calibrated_orientation_depth(sigma)
    measured = experiment(trials=_TRIALS, position_error_m=sigma, orientation_depth=depth)
    predicted = experiment(trials=_TRIALS, position_error_m=0.0, orientation_depth=0.0)
    s1, s2 = measured.series1_db, measured.series2_db
    share = float(np.mean(s1 >= 3.0))
    below1 = float(np.mean(s1 < 0.0))
    below2 = float(np.mean(s2 < 0.0))
    worst = float(np.median(_worst_per_series(s2)))
    share_pred = float(np.mean(predicted.series1_db >= 3.0))

    fig, axes = plt.subplots(3, 1, figsize=(6, 6.5), sharex=True)
    bins = np.arange(-25, 13, 1.0)
    for ax, gains, label in ((axes[0], predicted.series1_db, "series 1, causes off (the prediction)"),
                             (axes[1], s1, f"series 1, return error {1000 * sigma:.1f} mm, directivity {depth:g}"),
                             (axes[2], s2, "series 2: stay at the start")):
        ax.hist(gains, bins=bins, color="tab:blue", edgecolor="k", density=True)
        ax.axvline(0.0, ls="--", color="k")
        ax.axvline(3.0, ls=":", color="0.5")
        ax.set_title(label, fontsize=9)
        ax.set_ylabel("share / dB")
    axes[2].set_xlabel("final RSSI relative to the local average (dB mean) [dB]")
    save_figure(fig, out_dir, "sec3.4")

    parts = [
        trials_part("series 1: share >= 3 dB over the local average (measured)", 0.80, share, n=_SERIES),
        trials_part("series 1: share below the local average", 0.0, below1, n=_SERIES),
        trials_part("series 2: share below the local average", 7 / 20, below2, n=_SERIES),
        about("series 2: worst of 20 trials (median over series)", -15.0, worst, unit="dB"),
        trials_part("series 1 with both causes off: share >= 3 dB (the prediction)", 0.95, share_pred, n=_SERIES),
    ]
    figures = {
        "trials_per_series": _TRIALS,
        "position_error_mm": round(1000 * sigma, 2),
        "position_error_from": "Fig. 2.17: forward/back RMS 1.2 dB",
        "fig2_17_rms_db_at_position_error": round(return_rms_db(sigma), 3),
        "orientation_depth": depth,
        "orientation_depth_from": "series 1 share >= 3 dB = 80 % (fitted on seed 35)",
        "front_to_back_db": round(20 * math.log10((1 + depth) / (1 - depth)), 2),
        "series1_share_ge_3db": share,
        "series1_share_below_average": below1,
        "series2_share_below_average": below2,
        "series2_worst_of_20_median_db": round(worst, 2),
        "series2_worst_of_20_percentiles_10_50_90_db":
            [round(float(v), 2) for v in np.percentile(_worst_per_series(s2), [10, 50, 90])],
        "prediction_share_ge_3db": share_pred,
        "prediction_share_below_average": float(np.mean(predicted.series1_db < 0.0)),
    }
    note = (
        f"{_TRIALS} trials per series in the lab field. Return position error {1000 * sigma:.1f} mm (Fig. 2.17's "
        f"1.2 dB forward/back RMS) and antenna directivity d = {depth:g} ({figures['front_to_back_db']:.0f} dB "
        f"front to back, fitted to the 80 %): series 1 {share:.0%} >= 3 dB, {below1:.0%} below average (thesis "
        f"80 %, 0 of 20); series 2 {below2:.0%} below average, worst of 20 {worst:.1f} dB (median; thesis 7 of 20, "
        f"-15 dB). With both causes off: {share_pred:.0%} >= 3 dB (the thesis's prediction, 95 %)."
    )
    rows = [(i, float(a), float(b), float(c)) for i, (a, b, c) in
            enumerate(zip(predicted.series1_db, s1, s2))]
    return ReproductionResult(figures, parts, note, ("trial", "series1_causes_off_db", "series1_db", "series2_db"),
                              rows)
