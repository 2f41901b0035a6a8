"""Rows for the sampling results of thesis §3.2 and the direction claim of §2.4.3.

Propositions 3.2.1-3.2.3 against Monte Carlo and the lattice itself (Figs. 3.2, 3.3),
§3.2.3's "9 samples on a circle of radius 8 cm", Fig. 3.7's "almost everywhere a few cm
from a +4 dB point", §2.4.3's direction independence, and Fig. 4.19 (a map that cannot
be reproduced). Every gain is over the local average taken as the mean of dB values,
the reference level of :mod:`commflock.orchestrator.experiments.reproductions.radio`.
"""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scipy import stats  # noqa: E402

from commflock.agents.station.sampling import (  # noqa: E402
    circle_points,
    circle_radius,
    hex_lattice_points,
    hex_lattice_radius,
    local_average,
    probability_of_gain,
    samples_needed,
)
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402
from commflock.orchestrator.experiments.reproductions.radio import (  # noqa: E402
    decorrelation_lag,
    local_average_normalise,
    measure_line,
    unbiased_autocorrelation,
)
from commflock.orchestrator.experiments.verdict import about, bound, qualitative  # noqa: E402
from commflock.radio.environments import PRESETS, make_field  # noqa: E402

__all__ = ["nearest_level_distance"]

_GAINS_DB = tuple(range(8))
_P = 0.95
_MC_TRIALS = 200_000
_LAB_DELTA_M = PRESETS["lab"].decorrelation_m


def nearest_level_distance(z_db: NDArray[np.float64], level_db: float, step_m: float) -> NDArray[np.float64]:
    """Distance along a sampled line from each sample to the nearest sample at or above ``level_db``, metres.

    Examples
    --------
    >>> nearest_level_distance(np.array([0.0, 5.0, 0.0, 0.0]), 4.0, 0.01).round(3)
    array([0.01, 0.  , 0.01, 0.02])
    """
    z = np.asarray(z_db, dtype=float)
    hits = np.flatnonzero(z >= level_db)
    if hits.size == 0:
        return np.full(z.size, np.inf)
    idx = np.arange(z.size)
    return step_m * np.min(np.abs(idx[:, None] - hits[None, :]), axis=1)


@register("prop3.2.1", title="Prop. 3.2.1: samples for a gain over the nominal power, against Monte Carlo",
          thesis="Prop. 3.2.1, §3.2.2: under Rayleigh fading N = ln(1 - P) / ln(1 - exp(-10^(G/10))) independent "
                 "samples reach G dB over the nominal power with probability P.")
def prop3_2_1(out_dir: Path) -> ReproductionResult:
    rng = np.random.default_rng(321)
    ns = np.arange(1, 41)
    power = rng.exponential(size=(_MC_TRIALS, ns[-1]))
    best = np.maximum.accumulate(power, axis=1)  # best of the first n samples
    err = 0.0
    rows = []
    for g in _GAINS_DB:
        mc = np.mean(best >= 10.0 ** (g / 10.0), axis=0)
        closed = np.asarray(probability_of_gain(float(g), ns))
        err = max(err, float(np.max(np.abs(mc - closed))))
        rows.extend((g, int(n), float(a), float(b)) for n, a, b in zip(ns, mc, closed))
    # N from the proposition reaches P in Monte Carlo, N - 1 does not
    n3 = samples_needed(3.0, _P)
    reach = float(np.mean(best[:, n3 - 1] >= 10.0 ** 0.3))
    short = float(np.mean(best[:, n3 - 2] >= 10.0 ** 0.3))
    bar = 4.0 * math.sqrt(0.25 / _MC_TRIALS)

    fig, ax = plt.subplots(figsize=(6, 4))
    for g in _GAINS_DB:
        ax.plot(ns, probability_of_gain(float(g), ns), lw=1)
    ax.plot(ns, np.mean(best >= 10.0 ** 0.3, axis=0), "k.", ms=3, label="Monte Carlo, 3 dB")
    ax.axhline(_P, color="0.6", lw=0.8)
    ax.set(xlabel="independent samples N", ylabel="Prob(G) over P_r", title="Prop. 3.2.1, G = 0 ... 7 dB")
    ax.legend()
    save_figure(fig, out_dir, "prop3.2.1")

    parts = [
        qualitative("Monte Carlo follows the closed form", "largest |Monte Carlo - Prop. 3.2.1| over G, N", err,
                    at_most=bar, why=f"4 standard errors of a share over {_MC_TRIALS} trials"),
        bound(f"N = {n3} reaches 95 % for +3 dB (Monte Carlo)", reach, at_least=_P - bar),
        bound(f"N - 1 = {n3 - 1} falls short of 95 % (Monte Carlo)", short, at_most=_P + bar),
    ]
    figures = {"max_abs_error": round(err, 5), "n_for_3db_95pct": n3, "mc_share_at_n": reach,
               "mc_share_at_n_minus_1": short, "trials": _MC_TRIALS}
    note = (f"{_MC_TRIALS} Monte Carlo trials of exponential power: largest deviation from Prop. 3.2.1 over "
            f"G = 0-7 dB, N = 1-40 is {err:.4f}; for +3 dB at 95 % the proposition gives N = {n3}, and Monte "
            f"Carlo reaches {reach:.3f} with {n3} samples and {short:.3f} with {n3 - 1}.")
    return ReproductionResult(figures, parts, note, ("gain_db", "n", "monte_carlo", "closed_form"), rows)


def _min_spacing(points: NDArray[np.float64]) -> float:
    d = np.linalg.norm(points[:, None, :] - points[None, :, :], axis=2)
    d[np.diag_indices_from(d)] = np.inf
    return float(d.min())


@register("prop3.2.2", title="Prop. 3.2.2 and Fig. 3.2: N samples on a circle, spaced at least Delta",
          thesis="Prop. 3.2.2, Fig. 3.2a: N samples on a circle at least Delta apart need r >= Delta / (sqrt 2 "
                 "sqrt(1 - cos(2 pi / N))).")
def prop3_2_2(out_dir: Path) -> ReproductionResult:
    delta = 0.05
    worst_gap = 0.0
    worst_below = 0.0
    for n in range(2, 61):
        r = circle_radius(n, delta)
        formula = delta / (math.sqrt(2.0) * math.sqrt(1.0 - math.cos(2.0 * math.pi / n)))
        worst_gap = max(worst_gap, abs(r - formula))
        # at the radius the samples are exactly Delta apart; 0.1 % inside, they are closer
        worst_below = max(worst_below, _min_spacing(circle_points(n, 0.999 * r)) - delta)
        if n >= 3:
            worst_gap = max(worst_gap, abs(_min_spacing(circle_points(n, r)) - delta))

    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 4.4))
    pts = circle_points(9, circle_radius(9, delta))
    a.plot(*np.vstack([pts, pts[:1]]).T, "k-", lw=0.8)
    a.plot(*pts.T, "bo")
    a.set_title(f"a: 9 samples on a circle, r = {100 * circle_radius(9, delta):.1f} cm")
    hexp = hex_lattice_points(hex_lattice_radius(9, delta), delta)
    b.plot(*hexp.T, "bo")
    b.add_patch(plt.Circle((0, 0), hex_lattice_radius(9, delta), fill=False, ls="--"))
    b.set_title(f"b: hexagonal lattice, r = {100 * hex_lattice_radius(9, delta):.1f} cm (3.2)")
    for ax in (a, b):
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
    save_figure(fig, out_dir, "prop3.2.2")

    parts = [
        bound("largest |radius - formula|, |spacing at that radius - Delta| (N = 2-60)", worst_gap, at_most=1e-12,
              unit="m"),
        bound("inside the radius the spacing drops below Delta (largest spacing - Delta)", worst_below, at_most=0.0,
              unit="m"),
    ]
    figures = {"delta_m": delta, "max_abs_error_m": worst_gap, "max_spacing_excess_inside_m": worst_below,
               "radius_m_for_9": round(circle_radius(9, delta), 5)}
    note = (f"Delta = {100 * delta:g} cm, N = 2-60: the radius equals Prop. 3.2.2's bound to {worst_gap:.1e} m, "
            "neighbouring samples are then exactly Delta apart, and on any smaller circle they are closer.")
    return ReproductionResult(figures, parts, note)


@register("prop3.2.3", title="Prop. 3.2.3 and Fig. 3.3: hexagonal-lattice vertices within eq. (3.2)'s radius",
          thesis="Prop. 3.2.3, Fig. 3.3: a hexagonal lattice with vertex distance Delta has at least N vertices "
                 "within r = [sqrt(sqrt 3 (N + 1) / (2 pi)) + 1/sqrt 3] Delta of the origin.")
def prop3_2_3(out_dir: Path) -> ReproductionResult:
    delta = 1.0
    ns = np.arange(1, 201)
    counts = np.array([hex_lattice_points(hex_lattice_radius(int(n), delta), delta).shape[0] for n in ns])
    surplus = counts - ns

    fig, ax = plt.subplots(figsize=(6, 4))
    ax.plot(ns, counts, "b.", ms=3, label="vertices within r(N)")
    ax.plot(ns, ns, "k-", lw=0.8, label="N")
    ax.set(xlabel="N", ylabel="vertices", title="Prop. 3.2.3: eq. (3.2) is sufficient")
    ax.legend()
    save_figure(fig, out_dir, "prop3.2.3")

    parts = [bound("fewest vertices within r(N) minus N (N = 1-200)", int(surplus.min()), at_least=0)]
    figures = {"min_surplus": int(surplus.min()), "max_surplus": int(surplus.max()),
               "mean_ratio_count_over_n": round(float(np.mean(counts / ns)), 3)}
    note = (f"For N = 1-200 the lattice has {int(surplus.min())} to {int(surplus.max())} vertices more than N "
            "within eq. (3.2)'s radius: the proposition's radius is sufficient (and generous).")
    rows = [(int(n), int(c)) for n, c in zip(ns, counts)]
    return ReproductionResult(figures, parts, note, ("n", "vertices_within_r"), rows)


@register("sec3.2.3", title="§3.2.3: 9 samples on a circle of radius 8 cm in the lab",
          thesis="§3.2.3: taking 9 samples in the lab room can be done by going in a circle of radius 8 cm, and "
                 "gives a 95 % chance of +3 dB over the local average.")
def sec3_2_3(out_dir: Path) -> ReproductionResult:
    r9 = circle_radius(9, _LAB_DELTA_M)
    rng = np.random.default_rng(323)
    trials = 2000
    shares = []
    for seed in range(20):
        field = make_field("lab", seed=3230 + seed)
        for _ in range(trials // 20):
            c = rng.uniform(-50.0, 50.0, 2)
            disc = c + 0.5 * np.sqrt(rng.random((300, 1))) * _unit(rng.uniform(0, 2 * np.pi, 300))
            local = local_average(field.power_gain_db(disc))
            ring = field.power_gain_db(circle_points(9, 0.08, center=c, start_angle=float(rng.uniform(0, 6.3))))
            shares.append(float(ring.max()) - local >= 3.0)
    share = float(np.mean(shares))
    parts = [about("radius of a circle of 9 samples Delta = 6 cm apart", 8.0, 100.0 * r9, unit="cm"),
             about("P(+3 dB over the local average) with 9 samples on the 8 cm circle", 0.95, share)]
    figures = {"delta_cm": 100 * _LAB_DELTA_M, "radius_cm": round(100 * r9, 2),
               "spacing_on_8cm_circle_cm": round(200 * 0.08 * math.sin(math.pi / 9), 2),
               "share_ge_3db": share, "trials": len(shares)}
    fig, ax = plt.subplots(figsize=(4, 4))
    pts = circle_points(9, 0.08)
    ax.plot(*pts.T, "bo")
    ax.add_patch(plt.Circle((0, 0), 0.08, fill=False))
    ax.set_aspect("equal")
    ax.set_title(f"9 samples, r = 8 cm: {share:.0%} reach +3 dB")
    save_figure(fig, out_dir, "sec3.2.3")
    note = (f"Prop. 3.2.2 with the lab's Delta = 6 cm gives r = {100 * r9:.1f} cm for 9 samples (thesis 8 cm; the "
            f"8 cm circle spaces them {figures['spacing_on_8cm_circle_cm']:.1f} cm apart); in {len(shares)} lab "
            f"trials 9 samples on it reach +3 dB over the local average (dB mean over 0.5 m) in {share:.1%}.")
    return ReproductionResult(figures, parts, note)


def _unit(angles: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.column_stack([np.cos(angles), np.sin(angles)])


_FEW_CM = 0.05  # "a few cm": up to 5 cm, under half a wavelength


@register("fig3.7", title="Fig. 3.7: almost everywhere a few cm from a +4 dB point",
          thesis="Fig. 3.7, §3.2.4: along a lab line the average RSS is -58 dBm, and almost everywhere the robot is "
                 "only a few cm from a peak at -54 dBm (+4 dB).")
def fig3_7(out_dir: Path) -> ReproductionResult:
    rng = np.random.default_rng(37)
    shares = []
    distances = []
    for seed in range(20):
        field = make_field("lab", seed=370 + seed)
        start = rng.uniform([4.0, -1.0], [5.0, 1.0])
        _, z = measure_line(field, start, float(rng.uniform(0, 2 * np.pi)), 200, 0.01, rng)
        d = nearest_level_distance(z, float(np.mean(z)) + 4.0, 0.01)
        distances.append(d)
        shares.append(float(np.mean(d <= _FEW_CM)))
    d_all = np.concatenate(distances)
    share = float(np.mean(d_all <= _FEW_CM))
    z0 = distances[0]

    fig, ax = plt.subplots(figsize=(7, 3.4))
    ax.plot(np.arange(200), 100 * z0, "b-", lw=0.8)
    ax.axhline(100 * _FEW_CM, color="0.5", ls="--")
    ax.set(xlabel="position [cm]", ylabel="to the nearest +4 dB point [cm]",
           title=f"Fig 3.7: {share:.0%} of positions within {100 * _FEW_CM:.0f} cm of +4 dB")
    save_figure(fig, out_dir, "fig3.7")

    parts = [qualitative("almost everywhere a few cm from a +4 dB point", f"share of positions within "
                         f"{100 * _FEW_CM:.0f} cm of a sample >= the line's dB mean + 4 dB", share, at_least=0.9,
                         why="'almost everywhere': nine positions in ten; 'a few cm': up to 5 cm")]
    figures = {"share_within_5cm": share, "share_per_line": [round(s, 3) for s in shares],
               "median_distance_cm": float(100 * np.median(d_all)),
               "p90_distance_cm": float(100 * np.percentile(d_all, 90))}
    note = (f"20 lab lines of 200 cm (1 cm, 4-packet samples): {share:.0%} of positions lie within 5 cm of a "
            f"sample 4 dB over the line's dB mean (per line {min(shares):.0%}-{max(shares):.0%}); median distance "
            f"{figures['median_distance_cm']:.0f} cm, 90th percentile {figures['p90_distance_cm']:.0f} cm. Under "
            "Rayleigh fading only a quarter of the points are 4 dB over the dB mean, and a straight line misses "
            "the peaks of the plane beside it: the thesis's hand-drawn level holds for its one line, not for "
            "nine positions in ten of ours.")
    return ReproductionResult(figures, parts, note)


_DIRECTIONS_DEG = (0.0, 45.0, 90.0)


@register("sec2.4.3", title="§2.4.3: the direction of travel does not change the fading's statistics",
          thesis="§2.4.3: the angle between the line of movement and the line to the transmitter did not affect "
                 "the distribution or the spatial correlation (measured in several directions in the lab).")
def sec2_4_3(out_dir: Path) -> ReproductionResult:
    rng = np.random.default_rng(243)
    rel: dict[float, list[NDArray[np.float64]]] = {a: [] for a in _DIRECTIONS_DEG}
    lags: dict[float, list[int]] = {a: [] for a in _DIRECTIONS_DEG}
    for seed in range(20):
        field = make_field("lab", seed=2430 + seed)
        for a in _DIRECTIONS_DEG:
            start = rng.uniform([4.0, -1.0], [5.0, 1.0])
            bearing = math.atan2(start[1], start[0])  # from the base station at the origin
            _, z = measure_line(field, start, bearing + math.radians(a), 200, 0.01, rng)
            r = unbiased_autocorrelation(z, 60)
            lags[a].append(decorrelation_lag(r / r[0], 200))
            rel[a].append(local_average_normalise(z[::10], half_window=10))  # 10 cm apart: independent
    pooled = {a: np.concatenate(v) for a, v in rel.items()}
    pvals = [float(stats.ks_2samp(pooled[a], pooled[b]).pvalue)
             for i, a in enumerate(_DIRECTIONS_DEG) for b in _DIRECTIONS_DEG[i + 1:]]
    med = {a: float(np.median(v)) for a, v in lags.items()}
    spread = max(med.values()) - min(med.values())

    fig, ax = plt.subplots(figsize=(6, 4))
    for a in _DIRECTIONS_DEG:
        ax.hist(pooled[a], bins=np.arange(-30, 10, 2.0), histtype="step", density=True, label=f"{a:g} deg")
    ax.set(xlabel="relative to the local average [dB]", ylabel="density",
           title="§2.4.3: lines at 0, 45, 90 deg to the transmitter")
    ax.legend()
    save_figure(fig, out_dir, "sec2.4.3")

    parts = [
        qualitative("the distribution does not depend on the direction", "smallest two-sample KS p between "
                    "directions", min(pvals), at_least=0.05, why="not rejected at the 5 % level"),
        qualitative("the spatial correlation does not depend on the direction", "spread of the median "
                    "decorrelation lag between directions", spread, at_most=1.0, unit="cm",
                    why="the 1 cm lag step of the estimates"),
    ]
    figures = {"ks_2samp_pvalues": [round(p, 4) for p in pvals],
               "median_decorrelation_cm": {f"{a:g}": m for a, m in med.items()}, "lines_per_direction": 20}
    note = (f"20 lab lines per direction (0, 45, 90 deg to the transmitter): two-sample KS p between directions "
            f"{', '.join(f'{p:.2f}' for p in pvals)}; median decorrelation lags "
            f"{', '.join(f'{m:g}' for m in med.values())} cm.")
    return ReproductionResult(figures, parts, note)


@register("fig4.19", title="Fig. 4.19: the height map of the thesis's simulated world (not reproducible)",
          thesis="Fig. 4.19, §4.5.2: a 2 x 2 km height map with ditches (about 15 m deep) as obstacles, the goal, "
                 "starting points A and B and a narrow passage C.")
def fig4_19(out_dir: Path) -> ReproductionResult:
    fig, ax = plt.subplots(figsize=(5, 2))
    ax.axis("off")
    ax.text(0.5, 0.5, "Fig. 4.19: the thesis's height map is not published;\nno reproduction", ha="center",
            va="center")
    save_figure(fig, out_dir, "fig4.19")
    parts = [qualitative("the 2 x 2 km height map with its ditches", "the thesis's height field, available",
                         None, at_least=1.0, why="a map can only be compared with the map itself")]
    note = ("Not reproducible: Fig. 4.19 shows the terrain of the thesis's 3-D vehicle simulator (a height field "
            "with ditches, uneven ground); the thesis gives neither its data nor its generator, and the project's "
            "world is planar (pymunk, no heights). The cars rows (fig4.18 and the car runs) use obstacles of "
            "their own instead.")
    return ReproductionResult({"reproducible": False}, parts, note)
