"""Reproductions of thesis §3.2.3 and §3.4: samples needed per environment, gain in bandwidth.

Figures 3.4 and 3.5 (Problem A for real environments): the thesis estimates the cdf Ĉ of
the gain of one sample over the local average from 400 independent RSS samples (lab
room, 10 cm apart; corridor, 15 cm apart) and plots ``Prob(G, N) = 1 - Ĉ(G)**N``. Here
the measurements are replaced by static realisations of the ``lab`` and ``corridor``
environments of :mod:`commflock.radio.environments` (``make_field(name, seed=...)``), sampled on
patches of 400 points at the thesis's spacing, ten realisations per environment; each
patch's gains are taken over its own local average (the mean of its dB values, see
:mod:`commflock.agents.station.sampling`) and the ten patches pooled into one Ĉ.

The corridor's 14 samples: the ``corridor`` preset's near-Rayleigh marginal needs about 8.
No parameter set reaches 14 while the Fig. 2.16 histogram stays similar to (2.2); what
fig3.5 reports instead is the measured trade-off over a Ricean K factor added to the
preset (:func:`corridor_tradeoff`): a line-of-sight wave lightens the upper tail (more
samples needed) and pulls the histogram away from (2.2) (a larger KS distance).

Figure 3.15: the MICA2 effective rate against the SNR (:func:`commflock.radio.link.effective_rate_bps`)
with the thesis's example of a 10 kbyte (80,000 bit) camera image at 7 dB and at 10 dB.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from commflock.agents.station.sampling import (  # noqa: E402
    RAYLEIGH_DB_MEAN_OFFSET_DB,
    circle_radius,
    empirical_gain_cdf,
    empirical_samples_needed,
    local_average,
    probability_of_gain,
    samples_needed,
)
from commflock.orchestrator.experiments.verdict import about, bound, printed  # noqa: E402
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402
from dataclasses import replace  # noqa: E402

from commflock.orchestrator.experiments.reproductions.radio import fitted_rayleigh_ks  # noqa: E402
from commflock.radio.environments import PRESETS, make_field  # noqa: E402
from commflock.radio.link import effective_rate_bps  # noqa: E402

__all__ = ["corridor_tradeoff", "environment_gains_db"]

#: Ricean K factors (linear) of the corridor trade-off
TRADEOFF_K = (0.0, 0.5, 1.0, 1.5, 2.0, 3.0, 4.0)

_GAINS_DB = tuple(range(8))  # 0..7 dB, the thesis's curves
_N_MAX = 40
_SEEDS = tuple(range(10))
_TARGET_GAIN_DB = 3.0
_TARGET_P = 0.95


def _patch(environment: str, spacing: float) -> NDArray[np.float64]:
    """400 sample positions at ``spacing``: a 20 x 20 grid in the lab, 5 lines of 80 along the corridor."""
    if environment == "corridor":
        xs, ys = np.arange(80) * spacing, np.arange(5) * 0.3
    else:
        xs = ys = np.arange(20) * spacing
    gx, gy = np.meshgrid(xs, ys)
    return np.column_stack([gx.ravel(), gy.ravel()])


def environment_gains_db(
    environment: str, spacing: float, seeds: tuple[int, ...] = _SEEDS
) -> list[NDArray[np.float64]]:
    """Per realisation, the gains (dB) of 400 independent samples over their local average.

    Parameters
    ----------
    environment : str
        ``"lab"`` or ``"corridor"`` (a :mod:`commflock.radio.environments` preset).
    spacing : float
        Sample spacing, metres (beyond the environment's decorrelation distance).
    seeds : tuple of int
        One field realisation per seed.

    Returns
    -------
    list of ndarray
        One array of 400 gains per seed, each over its own mean in dB.
    """
    points = _patch(environment, spacing)
    out = []
    for seed in seeds:
        g = make_field(environment, seed=seed).power_gain_db(points)
        out.append(g - local_average(g))
    return out


def corridor_tradeoff(k_factors: tuple[float, ...] = TRADEOFF_K) -> list[dict[str, float]]:
    """Samples needed (+3 dB, 95 %) against the distance of the histogram from (2.2), over K.

    Parameters
    ----------
    k_factors : tuple of float
        Ricean K factors (linear) added to the ``corridor`` preset.

    Returns
    -------
    list of dict
        Per K: ``k_factor``, ``n_for_3db_95pct`` (pooled over the ten realisations),
        ``ks_statistic_median`` and ``ks_pvalue_median`` of the ten 400-sample sets
        against (2.2) at a fitted ``P_r`` (the Fig. 2.16 test).
    """
    points = _patch("corridor", PRESETS["corridor"].sample_spacing_m)
    table = []
    for k in k_factors:
        env = replace(PRESETS["corridor"], k_factor=float(k))
        gains = []
        for seed in _SEEDS:
            g = env.make_field(seed=seed).power_gain_db(points)
            gains.append(g - local_average(g))
        ks = np.array([fitted_rayleigh_ks(g)[1:] for g in gains])
        n = empirical_gain_cdf(np.concatenate(gains), local_average_db=0.0).samples_needed(_TARGET_GAIN_DB, _TARGET_P)
        table.append({"k_factor": float(k), "n_for_3db_95pct": int(n),
                      "ks_statistic_median": round(float(np.median(ks[:, 0])), 4),
                      "ks_pvalue_median": round(float(np.median(ks[:, 1])), 4)})
    return table


def _environment(
    out_dir: Path, repro_id: str, environment: str, spacing: float, thesis_n: int
) -> ReproductionResult:
    per_seed = environment_gains_db(environment, spacing)
    pooled = np.concatenate(per_seed)
    cdf = empirical_gain_cdf(pooled, local_average_db=0.0)
    n_needed = cdf.samples_needed(_TARGET_GAIN_DB, _TARGET_P)
    n_per_seed = [empirical_samples_needed(g, _TARGET_GAIN_DB, _TARGET_P) for g in per_seed]
    # The same question against the linear-mean local average, for comparison.
    n_linear = [
        empirical_samples_needed(
            g, _TARGET_GAIN_DB, _TARGET_P, local_average_db=local_average(g, scale="linear")
        )
        for g in per_seed
    ]
    ns = np.arange(1, _N_MAX + 1)
    curves = {g: np.asarray(cdf.probability(g, ns)) for g in _GAINS_DB}
    rayleigh_nominal = np.asarray(probability_of_gain(_TARGET_GAIN_DB, ns))
    rayleigh_local = np.asarray(probability_of_gain(_TARGET_GAIN_DB + RAYLEIGH_DB_MEAN_OFFSET_DB, ns))

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(_GAINS_DB)))
    for color, g in zip(colors, _GAINS_DB):
        ax.plot(ns, curves[g], color=color, label=f"G = {g} dB")
    ax.plot(ns, rayleigh_nominal, "k--", label="Rayleigh 3 dB over P_r (Prop. 3.2.1)")
    ax.plot(ns, rayleigh_local, "k:", label="Rayleigh 3 dB over dB mean")
    ax.axhline(_TARGET_P, color="0.6", lw=0.8)
    ax.axvline(n_needed, color="0.6", lw=0.8)
    ax.set(
        xlabel="number of independent samples N",
        ylabel="Prob(G, N)",
        ylim=(0.0, 1.01),
        xlim=(1, _N_MAX),
        title=f"{environment}: gain over the local average ({pooled.size} samples, {spacing * 100:.0f} cm)",
    )
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    save_figure(fig, out_dir, repro_id)

    p_avg_thesis_n = float(cdf.probability(0.0, thesis_n))
    rayleigh_nominal_n = samples_needed(_TARGET_GAIN_DB, _TARGET_P)
    rayleigh_local_n = samples_needed(_TARGET_GAIN_DB + RAYLEIGH_DB_MEAN_OFFSET_DB, _TARGET_P)
    p_avg_our_n = float(cdf.probability(0.0, n_needed))
    figures = {
        "environment": environment,
        "samples": int(pooled.size),
        "spacing_m": spacing,
        "n_for_3db_95pct": n_needed,
        "n_for_3db_95pct_per_400_sample_realisation": n_per_seed,
        "n_for_3db_95pct_linear_mean_reference_per_realisation": n_linear,
        "thesis_n": thesis_n,
        "prob_3db_with_thesis_n": float(cdf.probability(_TARGET_GAIN_DB, thesis_n)),
        "prob_at_least_average_with_thesis_n": p_avg_thesis_n,
        "prob_at_least_average_with_n": p_avg_our_n,
        "rayleigh_n_for_3db_95pct_over_nominal": rayleigh_nominal_n,
        "rayleigh_n_for_3db_95pct_over_db_mean": rayleigh_local_n,
        "cdf_at_3db": float(cdf(_TARGET_GAIN_DB)),
        "circle_radius_m_for_n_at_5cm": circle_radius(n_needed, 0.05),
        "n_for_gain_at_95pct": {g: cdf.samples_needed(g, _TARGET_P) for g in _GAINS_DB},
    }
    parts = [
        about("independent samples for +3 dB with 95 %", thesis_n, n_needed),
        bound(f"P(at least the local average) with {thesis_n} samples", p_avg_thesis_n, at_least=0.999),
    ]
    close = parts[0].holds
    note = (
        f"{environment}: {n_needed} independent samples reach +3 dB over the local average (mean of dB) "
        f"with 95 % (per 400-sample realisation {min(n_per_seed)}-{max(n_per_seed)}; thesis {thesis_n}); "
        f"{thesis_n} samples reach at least the local average with {p_avg_thesis_n:.4f} (thesis > 0.999). "
        f"The Rayleigh closed form gives {rayleigh_local_n} against the dB mean "
        f"and {rayleigh_nominal_n} against the linear mean P_r (Prop. 3.2.1)."
    )
    if not close:
        implied = (1.0 - _TARGET_P) ** (1.0 / thesis_n)
        note += (
            f" Here {1.0 - figures['cdf_at_3db']:.2f} of the samples beat the local average by 3 dB, as for "
            f"Rayleigh fading; the thesis's N implies only {1.0 - implied:.2f} did in its measurements, "
            "a lighter upper tail than the modelled field's near-Rayleigh marginal."
        )
    if environment == "corridor":
        tradeoff = corridor_tradeoff()
        figures["tradeoff_over_ricean_k"] = tradeoff
        ok = [row for row in tradeoff if row["ks_pvalue_median"] >= 0.05]
        most = max(ok, key=lambda row: row["n_for_3db_95pct"]) if ok else None
        note += (" Trade-off over a Ricean K added to the preset (samples needed / median KS p against (2.2)): "
                 + ", ".join(f"K {row['k_factor']:g}: {row['n_for_3db_95pct']} / {row['ks_pvalue_median']:.2f}"
                             for row in tradeoff)
                 + (f"; the most samples with the histogram in tolerance (p >= 0.05) is {most['n_for_3db_95pct']} "
                    f"(K = {most['k_factor']:g}), short of 14." if most else "."))
    header = ["n"] + [f"prob_g{g}db" for g in _GAINS_DB] + ["rayleigh_3db_nominal", "rayleigh_3db_db_mean"]
    table = np.column_stack([ns] + [curves[g] for g in _GAINS_DB] + [rayleigh_nominal, rayleigh_local])
    rows = [[int(row[0])] + [float(v) for v in row[1:]] for row in table]
    return ReproductionResult(figures, parts, note, header, rows)


@register(
    "fig3.4",
    title="Lab room: samples needed for a gain over the local average",
    thesis="Fig. 3.4, §3.2.3: approximately 9 independent samples give a 95 % chance of +3 dB over the local "
    "average in the lab, and a > 99.9 % chance of at least the local average.",
)
def fig3_4(out_dir: Path) -> ReproductionResult:
    """Prob(G, N) for the ``lab`` environment, samples 10 cm apart."""
    return _environment(out_dir, "fig3.4", "lab", 0.10, 9)


@register(
    "fig3.5",
    title="Corridor: samples needed for a gain over the local average",
    thesis="Fig. 3.5, §3.2.3: approximately 14 independent samples give a 95 % chance of +3 dB over the local "
    "average in the corridor, and a > 99.9 % chance of at least the local average.",
)
def fig3_5(out_dir: Path) -> ReproductionResult:
    """Prob(G, N) for the ``corridor`` environment, samples 15 cm apart."""
    return _environment(out_dir, "fig3.5", "corridor", 0.15, 14)


_IMAGE_BITS = 10_000 * 8  # a 10 kbyte camera image


@register(
    "fig3.15",
    title="MICA2 link capacity against SNR: what 3 dB buys",
    thesis="Fig. 3.15, §3.4: at SNR 7 dB a MICA2 gets 1.8 % of its packets, 350 bit/s: a 10 kbyte image takes 3 min 49 s; "
    "3 dB more gives 17.7 kbit/s and 4.5 s.",
)
def fig3_15(out_dir: Path) -> ReproductionResult:
    """The effective rate of :func:`commflock.radio.link.effective_rate_bps`, with the thesis's example."""
    snr = np.linspace(0.0, 15.0, 301)
    rate = effective_rate_bps(snr)
    low, high = (float(effective_rate_bps(s)) for s in (7.0, 10.0))
    t_low, t_high = _IMAGE_BITS / low, _IMAGE_BITS / high

    fig, ax = plt.subplots(figsize=(6.0, 4.0))
    ax.plot(snr, rate / 1000.0, "k-")
    for s, r, t in ((7.0, low, t_low), (10.0, high, t_high)):
        ax.plot([s], [r / 1000.0], "o", color="tab:red")
        ax.annotate(f"{s:.0f} dB: {r / 1000.0:.2f} kbit/s, image {t:.1f} s", (s, r / 1000.0),
                    textcoords="offset points", xytext=(8, -4), fontsize=8)
    ax.set(xlabel="SNR [dB]", ylabel="effective rate [kbit/s]", title="MICA2 (19.2 kbit/s, 50-byte frames)")
    ax.grid(alpha=0.3)
    save_figure(fig, out_dir, "fig3.15")

    figures = {
        "rate_bps_at_7db": low,
        "rate_bps_at_10db": high,
        "prr_at_7db": low / 19200.0,
        "image_seconds_at_7db": t_low,
        "image_seconds_at_10db": t_high,
        "rate_ratio": high / low,
    }
    parts = [
        printed("PRR at 7 dB", "1.8", 100.0 * low / 19200.0, unit="%"),
        printed("rate at 7 dB", "350", low, unit="bit/s"),
        printed("10 kbyte image at 7 dB", "229", t_low, unit="s"),
        printed("rate at 10 dB", "17.7", high / 1000.0, unit="kbit/s"),
        printed("10 kbyte image at 10 dB", "4.5", t_high, unit="s"),
    ]
    minutes, seconds = divmod(round(t_low), 60)
    note = (
        f"7 dB: {low:.0f} bit/s (PRR {low / 19200.0:.3f}), a 10 kbyte image in {minutes} min {seconds} s; "
        f"10 dB: {high / 1000.0:.2f} kbit/s, {t_high:.2f} s "
        "(thesis: 350 bit/s, 3 min 49 s; 17.7 kbit/s, 4.5 s)."
    )
    header = ["snr_db", "rate_bps"]
    rows = [[float(s), float(r)] for s, r in zip(snr, rate)]
    return ReproductionResult(figures, parts, note, header, rows)
