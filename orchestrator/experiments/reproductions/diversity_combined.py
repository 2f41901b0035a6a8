"""Group diversity under shadowing and multipath together (§3.2.4, the project's extension): a swarm run.

The ``shadowed-multipath`` field is the ``shadowed`` preset's shadowing (6 dB over 2 m) with
the lab's Rayleigh fading on top. Three ``diversity`` groups, N = 1, 3 and 7 robots in
lattices 0.3 m apart (past the multipath's decorrelation distance, 0.38 lambda = 4.8 cm;
the shadowing's correlation there is exp(-0.3 / 2) = 0.86), move along circles of 80, 81
and 82 m about the base station; one sample every 6 m (three shadowing decorrelation
distances), so the samples are independent in both parts. A member's gain is its SNR over
the path-loss mean (:func:`~commflock.orchestrator.experiments.reproductions.diversity.normalised_gains_db`),
and the group's outage at x the share of samples its best member is below x.

Expected: :func:`commflock.radio.diversity.composite_selection_outage`, the Monte Carlo of the
model's correlated shadowing plus independent Rayleigh branches. What the run shows is read
against the slow part alone at the same stops: the field's shadowing component evaluated at
the members' logged positions (the same realisation as the run's; the ``shadowed`` field
with this seed).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from commflock.bus.starts import hex_patch
from commflock.orchestrator.experiments.reproduce import ReproductionResult, pyplot, register, save_figure
from commflock.orchestrator.experiments.reproductions.diversity import (
    MIN_EXPECTED,
    SHADOW_HOP_M,
    SHADOW_SAMPLE_EVERY_M,
    SHADOW_SPACING_M,
    all_gains_db,
    diversity_scenario,
    draw_lattice,
    group_outage,
    measure_run,
    run_log,
)
from commflock.orchestrator.experiments.verdict import qualitative, sampled
from commflock.radio.channel import CompositeField, split_multipath
from commflock.radio.diversity import composite_selection_outage, shadowing_selection_outage
from commflock.radio.environments import PRESETS, make_field

__all__ = ["COMBINED_FIELD", "slow_part_db"]

COMBINED_FIELD = "shadowed-multipath"
#: 1000 ticks of 0.5 m: 500 m of track, inside one lap of the 80 m circle (503 m)
COMBINED_TICKS = 1000
SIZES = {1: 80.0, 3: 81.0, 7: 82.0}
COMBINED_THRESHOLDS_DB = (-6.0, 0.0)


def slow_part_db(scenario, positions: np.ndarray) -> np.ndarray:
    """The shadowing component [dB] of the run's field at ``(..., 2)`` positions [m]."""
    spec = scenario.radio
    seed = spec.settings.seed if spec.settings.seed is not None else scenario.seed
    _, slow = split_multipath(make_field(spec.environment, seed=seed))
    return CompositeField(slow).power_gain_db(positions.reshape(-1, 2)).reshape(positions.shape[:-1])


@register("sec3.2.4-combined", title="group diversity under shadowing and multipath together (swarm run)",
          ran_as="processes", extension=True,
          thesis="(The project's: §2.4.2, §3.2.4.) With shadowing and multipath fading together, a lattice of robots "
                 "past the multipath's decorrelation distance removes the fast fading by choosing its best member, "
                 "but not the slow part, which it shares.")
def div_combined(out_dir: Path) -> ReproductionResult:
    plt = pyplot()
    env = PRESETS[COMBINED_FIELD]
    sc = diversity_scenario(environment=COMBINED_FIELD, spacing_m=SHADOW_SPACING_M, sizes=SIZES, hop_m=SHADOW_HOP_M,
                            dwell=0, ticks=COMBINED_TICKS, radius_m=0.1, v_max=3.0, name="diversity-combined")
    log = run_log(sc, out_dir / "diversity-runs" / "combined")
    every, first = int(round(SHADOW_SAMPLE_EVERY_M / SHADOW_HOP_M)), 1
    _, groups = measure_run(log, every, first)
    groups = sorted(groups, key=lambda t: len(t[0].members))
    std, dc = env.shadowing_std_db, env.shadowing_decorrelation_m
    figs, parts, slow = {}, [], {}
    for g, gains in groups:
        n = len(g.members)
        keep = (g.ticks >= first) & ((g.ticks - first) % every == 0)
        slow[n] = slow_part_db(sc, g.positions[keep])
        offsets = hex_patch(n, SHADOW_SPACING_M, (0.0, 0.0))
        expected = composite_selection_outage(np.array(COMBINED_THRESHOLDS_DB), offsets, std, dc, draws=400_000, seed=n)
        for x, p in zip(COMBINED_THRESHOLDS_DB, expected):
            m = group_outage(gains, x)
            figs[f"N={n} x={x:+g}dB"] = {"n": n, "x_db": float(x), "measured": m, "expected": float(p), "slow_part_alone": group_outage(slow[n], x),
                                         "slow_part_expected": float(shadowing_selection_outage(x, offsets, std, dc,
                                                                                                draws=400_000, seed=n)),
                                         "samples": len(gains)}
            if len(gains) * min(p, 1 - p) >= MIN_EXPECTED:
                parts.append(sampled(f"N = {n}, x = {x:+g} dB", float(p), m, n=len(gains),
                                     formula="Monte Carlo of shadowing correlated exp(-d/d_c) plus independent "
                                             "Rayleigh branches (4e5 draws)"))
    one, seven = figs["N=1 x=-6dB"], figs["N=7 x=+0dB"]
    independent7 = figs["N=1 x=+0dB"]["expected"] ** 7
    parts += [
        qualitative("one robot suffers the fast fading (outage with both parts / with the slow part alone, same stops, "
                    "x = -6 dB)", "outage ratio", one["measured"] / max(one["slow_part_alone"], 1e-9), at_least=1.2,
                    why="above the slow part's own outage by more than an 'about' band (20 %): the Monte Carlo gives "
                        f"{one['expected'] / one['slow_part_expected']:.1f}"),
        qualitative("seven remove the fast fading (outage with both parts / with the slow part alone, same stops, "
                    "x = 0 dB)", "outage ratio", seven["measured"] / max(seven["slow_part_alone"], 1e-9), at_most=1.2,
                    why="no more than the slow part's own outage, within an 'about' band (20 %): the Monte Carlo gives "
                        f"{seven['expected'] / seven['slow_part_expected']:.2f}"),
        qualitative("but not the slow part (outage of seven / of seven independent branches of both parts, x = 0 dB)",
                    "outage ratio", seven["measured"] / independent7, at_least=2.0,
                    why=f"several times what independent branches would leave ({independent7:.3f}): the shadowing, "
                        f"correlated {np.exp(-SHADOW_SPACING_M / dc):.2f} over 0.3 m, is shared"),
    ]
    _picture(plt, log, groups, slow, figs, std, dc, out_dir)
    note = (f"{len(groups[0][1])} samples 6 m apart along 500 m of track per group, in 6 dB shadowing over 2 m with "
            "Rayleigh fading on top: "
            + "; ".join(f"N = {v['n']} at {v['x_db']:+g} dB: {v['measured']:.3f} (Monte Carlo {v['expected']:.3f}; the slow "
                        f"part alone at the same stops {v['slow_part_alone']:.3f}, its Monte Carlo "
                        f"{v['slow_part_expected']:.3f})" for v in figs.values())
            + f". Seven robots at 0 dB are in outage {seven['measured'] / max(seven['slow_part_alone'], 1e-9):.2f} times "
            f"as often as the slow part alone leaves them at the same stops (Monte Carlo "
            f"{seven['expected'] / seven['slow_part_expected']:.2f}: the best of seven Rayleigh draws averages 4 dB over "
            f"their mean), one robot at -6 dB {one['measured'] / max(one['slow_part_alone'], 1e-9):.1f} times (Monte "
            f"Carlo {one['expected'] / one['slow_part_expected']:.1f}): the lattice removes the fast fading. The shared "
            f"shadowing keeps seven's outage at 0 dB {seven['measured'] / independent7:.0f} times that of seven "
            f"independent branches of both parts ({independent7:.3f}).")
    return ReproductionResult(figures=figs, parts=parts, note=note)


def _picture(plt, log: Path, groups, slow: dict, figs: dict, std: float, dc: float, out_dir: Path) -> None:
    """The seven-robot lattice at one stop (relays by PRR, the carrier starred) and the outage curves."""
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.8))
    g7 = groups[-1][0]
    every = int(round(SHADOW_SAMPLE_EVERY_M / SHADOW_HOP_M))
    draw_lattice(ax0, log, g7, all_gains_db(log, g7), int(g7.ticks[5 * every + 1]))
    xs = np.linspace(-18, 12, 61)
    for c, (g, gains) in enumerate(groups):
        n = len(g.members)
        offsets = hex_patch(n, SHADOW_SPACING_M, (0.0, 0.0))
        ax1.plot(xs, composite_selection_outage(xs, offsets, std, dc, draws=50_000, seed=n), f"C{c}-", lw=1,
                 label=f"N = {n}: both parts (Monte Carlo)")
        ax1.plot(xs, shadowing_selection_outage(xs, offsets, std, dc, draws=50_000, seed=n), f"C{c}:", lw=1,
                 label=f"N = {n}: the slow part alone (Monte Carlo)")
        ax1.plot(xs, [group_outage(gains, x) for x in xs], f"C{c}o", ms=3, label=f"N = {n}: measured")
        ax1.plot(xs, [group_outage(slow[n], x) for x in xs], f"C{c}x", ms=3, alpha=0.6,
                 label=f"N = {n}: the slow part at the same stops")
    ax1.set_xlabel("threshold x over the path-loss mean [dB]")
    ax1.set_ylabel("group outage P(best < x)")
    ax1.legend(fontsize=6, ncol=2)
    ax1.set_title(f"{COMBINED_FIELD}: {figs['N=1 x=+0dB']['samples']} samples 6 m apart per group", fontsize=9)
    save_figure(fig, out_dir, "sec3.2.4-combined")
