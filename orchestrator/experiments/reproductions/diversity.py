"""Group antenna diversity (§3.2.4) measured from swarm runs of the ``diversity`` behavior.

Each lab run holds three groups, N = 1, 3 and 7 robots in a hexagonal lattice of one
spacing, on circles of 20, 21 and 22 m about the base station, hopping one wavelength
along them with two dwell ticks per stop (:mod:`commflock.agents.diversity.behavior`). The
multipath part is isolated by the field and a normalisation: the ``lab`` field has no
shadowing, and each member's SNR from its ``link`` messages is taken over the path-loss
mean at its logged position (the field's local mean, which path loss alone sets), so a
member's gain is ``|h|^2`` of eq. (2.1) with unit mean. One sample per stop, at its last
dwell tick (the bodies at rest); stops one wavelength apart, where the power correlation
J0^2 has fallen to 0.05, are counted as independent. The group's outage at a threshold x
over the mean is the share of stops at which its best member's gain is below x.

The ``shadowed`` run (6 dB log-normal shadowing over 2 m, no multipath) holds N = 1 and a
seven-robot lattice 0.3 m apart (bodies 0.1 m in radius) on circles of 80 and 81 m, one
sample every 6 m (three decorrelation distances).
"""

from __future__ import annotations

import functools
import math
from pathlib import Path

import numpy as np

from commflock.bus.log import read_log
from commflock.bus.messages import R2RFrames
from commflock.bus.scenario import Scenario, parse_scenario
from commflock.bus.starts import hex_patch
from commflock.orchestrator.experiments.reproduce import (ReproductionResult, pyplot, register, run_unless_finished,
                                                          save_figure)
from commflock.orchestrator.experiments.verdict import qualitative, sampled
from commflock.orchestrator.logs.diversity_log import DiversityTicks, diversity_groups
from commflock.radio.channel import path_loss_db
from commflock.radio.diversity import correlated_selection_outage, selection_outage, shadowing_selection_outage
from commflock.radio.environments import CARRIER_HZ, PRESETS
from commflock.radio.channel import wavelength_m

__all__ = ["all_gains_db", "diversity_scenario", "draw_lattice", "group_outage", "measure_run", "normalised_gains_db",
           "run_log"]

LAMBDA_M = wavelength_m(CARRIER_HZ)
SPACINGS_LAMBDA = (0.05, 0.1, 0.2, 0.5, 1.0, 2.0)
#: spacings at or past the decorrelation distance (J0^2's first zero, 0.38 lambda)
INDEPENDENT_FROM_LAMBDA = 0.38
THRESHOLDS_DB = (-3.0, 0.0, 3.0)
STOPS = 300
DWELL = 2
DT_S = 0.2
#: a part is judged only where n p >= 5, so that the binomial band is a fair 95 % band
MIN_EXPECTED = 5.0
SHADOW_SPACING_M = 0.3
SHADOW_SAMPLE_EVERY_M = 6.0
SHADOW_TICKS = 600
SHADOW_HOP_M = 0.5
SHADOW_THRESHOLDS_DB = (-6.0, 0.0)


def diversity_scenario(*, environment: str, spacing_m: float, sizes: dict[int, float], hop_m: float, dwell: int,
                       ticks: int, radius_m: float, v_max: float, name: str) -> Scenario:
    """A run of one ``diversity`` group per entry of ``sizes`` (N -> orbit radius [m]), base station at the origin."""
    groups = []
    reach = max(sizes.values()) + 5.0
    for n, orbit in sizes.items():
        groups.append({"count": n, "behavior": "diversity", "radius_m": radius_m, "v_max": v_max, "r_max_m": 3.0,
                       "start": {"kind": "hex", "origin": [orbit, 0.0], "spacing_m": spacing_m},
                       "params": {"spacing_m": spacing_m, "hop_m": hop_m, "dwell_ticks": dwell,
                                  "data_rate_bps": 800.0, "outage_snr_db": 9.5}})
    data = {"name": name, "seed": 1, "dt_s": DT_S, "duration_s": ticks * DT_S,
            "world": {"bounds": [-reach, -reach, reach, reach]},
            "radio": {"environment": environment, "robot_to_robot": "radio",
                      "base_stations": [{"position": [0.0, 0.0], "tx_power_dbm": -10.0}]},
            "groups": groups}
    return parse_scenario(data, source=f"diversity-rows:{name}")


def run_log(scenario: Scenario, folder: Path) -> Path:
    """The log of ``scenario`` run into ``folder`` (run unless a finished run is there: rows share runs)."""
    return run_unless_finished(scenario, folder) / "log.mcap"


def normalised_gains_db(scenario: Scenario, g: DiversityTicks) -> np.ndarray:
    """Each member's SNR over the path-loss mean at its position [dB], ``(T, N)``."""
    spec = scenario.radio
    base = spec.base_stations[0]
    d = np.maximum(np.hypot(g.positions[..., 0] - base.position[0], g.positions[..., 1] - base.position[1]), 0.1)
    nominal = base.tx_power_dbm - path_loss_db(d, pl0_db=spec.pl0_db, exponent=spec.path_loss_exponent)
    return g.snr_db - (nominal - spec.noise_floor_dbm)


def all_gains_db(log_path: Path, g: DiversityTicks) -> np.ndarray:
    """The normalised gains [dB] of group ``g`` at every tick of the run logged at ``log_path``, ``(T, N)``."""
    from commflock.orchestrator.logs.flock_metrics import load_trajectories

    return normalised_gains_db(load_trajectories(log_path).scenario, g)


def measure_run(log_path: Path, every: int, first: int) -> tuple[Scenario, list[tuple[DiversityTicks, np.ndarray]]]:
    """Each group of a run with its normalised gains [dB] at the ticks ``first, first + every, ...``."""
    from commflock.orchestrator.logs.flock_metrics import load_trajectories

    scenario = load_trajectories(log_path).scenario
    out = []
    for g in diversity_groups(scenario, read_log(log_path)):
        keep = (g.ticks >= first) & ((g.ticks - first) % every == 0)
        out.append((g, normalised_gains_db(scenario, g)[keep]))
    return scenario, out


def _lab_runs(out_dir: Path) -> dict[float, list[tuple[DiversityTicks, np.ndarray]]]:
    runs = {}
    for s in SPACINGS_LAMBDA:
        sc = diversity_scenario(environment="lab", spacing_m=s * LAMBDA_M, sizes={1: 20.0, 3: 21.0, 7: 22.0},
                                hop_m=LAMBDA_M, dwell=DWELL, ticks=(DWELL + 1) * STOPS, radius_m=min(0.02, 0.3 * s * LAMBDA_M),
                                v_max=1.0, name=f"diversity-{s:g}lambda")
        log = run_log(sc, out_dir / "diversity-runs" / f"lab-{s:g}lambda")
        runs[s] = measure_run(log, DWELL + 1, DWELL)[1]
    return runs


def group_outage(gains_db: np.ndarray, x_db: float) -> float:
    """The share of samples (rows of ``(T, N)`` gains [dB]) at which the group's best member is below ``x_db`` [dB]."""
    return float(np.mean(gains_db.max(axis=1) < x_db))


def _parts_against(expected: dict, measured: dict, formula: str, n_of: dict) -> list:
    parts = []
    for key, p in expected.items():
        n = n_of[key]
        if n * min(p, 1 - p) >= MIN_EXPECTED:
            label = f"N = {key[0]}, {key[1]:g} lambda, x = {key[2]:+g} dB"
            parts.append(sampled(label, p, measured[key], n=n, formula=formula))
    return parts


def draw_lattice(ax, log_path: Path, g: DiversityTicks, gains: np.ndarray, k: int) -> None:
    """Draw on ``ax`` the lattice at tick ``k``: members by gain, the relays of tick k by PRR, the carrier starred."""
    import matplotlib.pyplot as plt

    from commflock.orchestrator.views.links import draw_links, frame_links, prr_colorbar

    row = int(np.flatnonzero(g.ticks == k)[0])
    pos = g.positions[row]
    frames = next((f for f in read_log(log_path).decoded("commflock/*/radio/r2r", R2RFrames) if f.k == k + 1), None)
    if frames is not None:
        by_id = np.zeros((max(g.members) + 1, 2))
        by_id[list(g.members)] = pos
        links = frame_links(frames, by_id, families=("relay",), members=g.members)
        prr_colorbar(ax.figure, draw_links(ax, links, arrows=True), ax, what="relay frame PRR", orientation="horizontal")
        # a relay of several frames is one label
        for key in {(tuple(a), tuple(b), float(prr)) for a, b, prr in zip(links.a, links.b, links.prr)}:
            mid = (np.array(key[0]) + np.array(key[1])) / 2
            ax.text(mid[0], mid[1], f"{key[2]:.3f}", fontsize=6, color="0.3")
    sc = ax.scatter(pos[:, 0], pos[:, 1], c=gains[row], cmap="coolwarm_r", s=220, edgecolors="k", zorder=3)
    # the carrier is the relays' receiver (named from the reports of the tick before); with no relay, the best now
    to = [r for fam, r in zip(frames.family, frames.receiver) if fam == "relay" and r in g.members] if frames else []
    best = g.members.index(max(set(to), key=to.count)) if to else int(np.argmax(g.snr_db[row]))
    ax.plot(*pos[best], marker="*", color="gold", ms=22, mec="k", zorder=4, label="best member (carrier, relays to it)")
    for j, p in enumerate(pos):
        ax.text(p[0], p[1], str(g.members[j]), ha="center", va="center", fontsize=7, zorder=5)
    plt.colorbar(sc, ax=ax, label="gain over the local mean [dB]")
    ax.figure.subplots_adjust(wspace=0.45)  # room for the gain bar's label beside the next panel
    ax.set_aspect("equal")
    ax.set_title(f"tick {k}: relays to the carrier, arrows coloured and sized by PRR", fontsize=9)
    ax.legend(loc="lower left", fontsize=7)
    ax.margins(0.3)


def _lab_figures(out_dir: Path) -> dict:
    runs = _lab_runs(out_dir)
    measured, n_of, offsets = {}, {}, {}
    for s, groups in runs.items():
        for g, gains in groups:
            n = len(g.members)
            offsets[(n, s)] = hex_patch(n, s * LAMBDA_M, (0.0, 0.0))
            for x in THRESHOLDS_DB:
                measured[(n, s, x)] = group_outage(gains, x)
                n_of[(n, s, x)] = len(gains)
    return {"runs": runs, "measured": measured, "n_of": n_of, "offsets": offsets}


def _lab(out_dir: Path) -> dict:
    """The lab runs' figures, read once per folder: the indep and corr rows share them."""
    return _lab_read(out_dir.resolve())


@functools.lru_cache(maxsize=4)
def _lab_read(out_dir: Path) -> dict:
    return _lab_figures(out_dir)


@register("sec3.2.4-indep", title="group selection diversity at spacings past decorrelation (swarm runs)", ran_as="processes",
          extension=True,
          thesis="(The project's: §3.2.4 with §2.4.2.) A lattice of N robots at least the decorrelation distance apart "
                 "is in outage only when every member fades: (1 - exp(-gamma_th/gamma_bar))^N, the proof of Prop. 3.2.1.")
def div_indep(out_dir: Path) -> ReproductionResult:
    plt = pyplot()
    f = _lab(out_dir)
    spacings = [s for s in SPACINGS_LAMBDA if s >= INDEPENDENT_FROM_LAMBDA]
    expected = {}
    for n in (1, 3, 7):
        for s in (spacings[:1] if n == 1 else spacings):
            for x in THRESHOLDS_DB:
                expected[(n, s, x)] = float(selection_outage(10 ** (x / 10), n))
    parts = _parts_against(expected, f["measured"], "(1 - exp(-10^(x/10)))^N", f["n_of"])
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.8))
    s0 = 0.5
    g7, gains7 = next((g, gn) for g, gn in f["runs"][s0] if len(g.members) == 7)
    log = out_dir / "diversity-runs" / f"lab-{s0:g}lambda" / "log.mcap"
    draw_lattice(ax0, log, g7, all_gains_db(log, g7), int(g7.ticks[(DWELL + 1) * 40 + DWELL]))
    xs = np.linspace(-15, 6, 85)
    for c, n in enumerate((1, 3, 7)):
        ax1.semilogy(xs, selection_outage(10 ** (xs / 10), n), color=f"C{c}", lw=1, label=f"(1-e^-x)^{n}")
        for s, marker in zip(spacings, "os^D"):
            if n == 1 and s != spacings[0]:
                continue
            gains = next(gn for g, gn in f["runs"][s] if len(g.members) == n)
            ax1.semilogy(xs, [group_outage(gains, x) for x in xs], marker, color=f"C{c}", ms=3, alpha=0.7,
                         label=f"N = {n}, {s:g} lambda" if n > 1 or s == spacings[0] else None)
    ax1.set_xlabel("threshold x over the mean [dB]")
    ax1.set_ylabel("group outage P(best < x)")
    ax1.set_ylim(1e-3, 1.1)
    ax1.legend(fontsize=6, ncol=2)
    ax1.set_title(f"measured over {STOPS} stops per group, lab field", fontsize=9)
    save_figure(fig, out_dir, "sec3.2.4-indep")
    held = sum(p.holds for p in parts)
    worst = max(parts, key=lambda p: abs((p.ours or 0) - p.thesis) / max(p.hi - p.thesis, 1e-9))
    note = (f"{len(parts)} (N, spacing, threshold) outages against the closed form, {STOPS} stops each (one per "
            f"wavelength travelled; parts only where n p >= {MIN_EXPECTED:g}): {held} within 1.96 binomial s.e. "
            f"The furthest out: {worst.name}, {worst.ours:.4f} against {worst.thesis:.4f}. "
            "A hexagonal lattice keeps amplitude correlation J0(2 pi d/lambda) = -0.30 at 0.5 lambda and 0.22 at "
            "1 lambda, so seven branches there are not quite independent: the Monte Carlo of correlated branches "
            "(row sec3.2.4-corr's model) gives "
            + ", ".join(f"{s:g} lambda {float(correlated_selection_outage(1.0, f['offsets'][(7, s)], LAMBDA_M)):.4f}"
                        for s in spacings) + f" at x = 0 dB for N = 7 (independent: {float(selection_outage(1.0, 7)):.4f}).")
    return ReproductionResult(figures={"measured": _keyed(f["measured"]), "expected": _keyed(expected), "stops": STOPS},
                              parts=parts, note=note)


def _keyed(d: dict) -> dict:
    return {f"N={k[0]} s={k[1]:g}lambda x={k[2]:+g}dB": round(v, 5) for k, v in d.items()}


@register("sec3.2.4-corr", title="group selection diversity below the decorrelation distance (swarm runs)",
          ran_as="processes", extension=True,
          thesis="(The project's: §3.2.4 with §2.4.2.) Below the decorrelation distance the members' fades are "
                 "correlated (amplitude correlation J0(2 pi d / lambda)), and the group's gain shrinks as that says.")
def div_corr(out_dir: Path) -> ReproductionResult:
    plt = pyplot()
    f = _lab(out_dir)
    expected = {}
    for n in (3, 7):
        for s in SPACINGS_LAMBDA:
            p = correlated_selection_outage(10 ** (np.array(THRESHOLDS_DB) / 10), f["offsets"][(n, s)], LAMBDA_M,
                                            draws=400_000, seed=n)
            for x, v in zip(THRESHOLDS_DB, p):
                if s < INDEPENDENT_FROM_LAMBDA:
                    expected[(n, s, x)] = float(v)
    parts = _parts_against(expected, f["measured"], "Monte Carlo of branches correlated J0(2 pi d/lambda) (4e5 draws)",
                           f["n_of"])
    n1 = f["measured"][(1, SPACINGS_LAMBDA[0], 0.0)]
    parts.append(qualitative("the gain shrinks as the lattice closes (N = 7, x = 0 dB: outage at 0.05 / at 1 lambda)",
                             "outage ratio", f["measured"][(7, 0.05, 0.0)] / max(f["measured"][(7, 1.0, 0.0)], 1e-9),
                             at_least=2.0, why="J0^2 = 0.98 at 0.05 lambda: the branches fade almost together, "
                                               "so the outage is several times that of decorrelated ones"))
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.8))
    g7 = next(g for g, _ in f["runs"][0.1] if len(g.members) == 7)
    log = out_dir / "diversity-runs" / "lab-0.1lambda" / "log.mcap"
    draw_lattice(ax0, log, g7, all_gains_db(log, g7), int(g7.ticks[(DWELL + 1) * 40 + DWELL]))
    fine = np.geomspace(0.03, 4.5, 40)
    for c, n in enumerate((3, 7)):
        mc = [float(correlated_selection_outage(1.0, hex_patch(n, s * LAMBDA_M, (0.0, 0.0)), LAMBDA_M, draws=50_000))
              for s in fine]
        ax1.semilogx(fine, mc, "-", color=f"C{c + 1}", lw=1, label=f"N = {n}: correlated branches (Monte Carlo)")
        ax1.axhline(float(selection_outage(1.0, n)), color=f"C{c + 1}", ls=":", lw=1)
        ax1.semilogx(SPACINGS_LAMBDA, [f["measured"][(n, s, 0.0)] for s in SPACINGS_LAMBDA], "o", color=f"C{c + 1}",
                     label=f"N = {n}: measured")
    ax1.axhline(n1, color="C0", ls="--", lw=1, label=f"N = 1: measured ({n1:.3f})")
    ax1.axvline(INDEPENDENT_FROM_LAMBDA, color="0.6", lw=0.8)
    ax1.set_xlabel("lattice spacing [lambda]")
    ax1.set_ylabel("group outage at x = 0 dB")
    ax1.legend(fontsize=7)
    ax1.set_title("dotted: independent branches (1 - 1/e)^N; grey: J0^2's first zero", fontsize=9)
    save_figure(fig, out_dir, "sec3.2.4-corr")
    held = sum(p.holds for p in parts[:-1])
    note = (f"{len(parts) - 1} outages at spacings below 0.38 lambda against correlated branches, {STOPS} stops each: "
            f"{held} within 1.96 binomial s.e. At x = 0 dB N = 7 measures "
            + ", ".join(f"{s:g} lambda {f['measured'][(7, s, 0.0)]:.3f}" for s in SPACINGS_LAMBDA)
            + f"; one robot {n1:.3f}, seven independent {float(selection_outage(1.0, 7)):.3f}.")
    return ReproductionResult(figures={"measured": _keyed(f["measured"]), "expected": _keyed(expected), "stops": STOPS},
                              parts=parts, note=note)


@register("sec3.2.4-shadow", title="a lattice of robot-sized spacing does not diversify shadowing (swarm run)",
          ran_as="processes", extension=True,
          thesis="(The project's: §2.4.2, §3.2.4.) Shadowing varies over distances of the obstructions' size, so a "
                 "lattice of robots 0.3 m apart is shadowed as one: its outage is about that of one robot.")
def div_shadow(out_dir: Path) -> ReproductionResult:
    from scipy.stats import norm

    plt = pyplot()
    env = PRESETS["shadowed"]
    sc = diversity_scenario(environment="shadowed", spacing_m=SHADOW_SPACING_M, sizes={1: 80.0, 7: 81.0},
                            hop_m=SHADOW_HOP_M, dwell=0, ticks=SHADOW_TICKS, radius_m=0.1, v_max=3.0,
                            name="diversity-shadowed")
    log = run_log(sc, out_dir / "diversity-runs" / "shadowed")
    every = int(round(SHADOW_SAMPLE_EVERY_M / SHADOW_HOP_M))
    _, groups = measure_run(log, every, 1)
    (g1, one), (g7, seven) = sorted(groups, key=lambda t: len(t[0].members))
    offsets = hex_patch(7, SHADOW_SPACING_M, (0.0, 0.0))
    parts, figs = [], {}
    for x in SHADOW_THRESHOLDS_DB:
        p1 = float(norm.cdf(x / env.shadowing_std_db))
        p7 = float(shadowing_selection_outage(x, offsets, env.shadowing_std_db, env.shadowing_decorrelation_m,
                                              draws=400_000, seed=7))
        m1, m7 = group_outage(one, x), group_outage(seven, x)
        figs[f"x={x:+g}dB"] = {"one": m1, "seven": m7, "one_expected": p1, "seven_expected": p7,
                               "seven_independent": p1 ** 7}
        parts.append(sampled(f"one robot, x = {x:+g} dB", p1, m1, n=len(one), formula="Phi(x / sigma)"))
        parts.append(sampled(f"seven 0.3 m apart, x = {x:+g} dB", p7, m7, n=len(seven),
                             formula="Monte Carlo of Gaussians correlated exp(-d/d_c) (4e5 draws)"))
    x0 = SHADOW_THRESHOLDS_DB[0]
    parts.append(qualitative(f"no diversity against shadowing (outage of seven / of one, x = {x0:+g} dB)", "outage ratio",
                             figs[f"x={x0:+g}dB"]["seven"] / max(figs[f"x={x0:+g}dB"]["one"], 1e-9), at_least=0.5,
                             why="'about that of one robot': at least half of it, where independent robots would have "
                                 f"{figs[f'x={x0:+g}dB']['seven_independent'] / figs[f'x={x0:+g}dB']['one_expected']:.1e} of it"))
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4.8))
    draw_lattice(ax0, log, g7, all_gains_db(log, g7), int(g7.ticks[5 * every + 1]))
    xs = np.linspace(-18, 12, 61)
    ax1.plot(xs, norm.cdf(xs / env.shadowing_std_db), "C0-", lw=1, label="one robot: Phi(x/6 dB)")
    ax1.plot(xs, shadowing_selection_outage(xs, offsets, 6.0, 2.0, draws=50_000), "C2-", lw=1,
             label="seven, correlated (Monte Carlo)")
    ax1.plot(xs, norm.cdf(xs / 6.0) ** 7, "C2:", lw=1, label="seven independent")
    ax1.plot(xs, [group_outage(one, x) for x in xs], "C0o", ms=3, label="one robot: measured")
    ax1.plot(xs, [group_outage(seven, x) for x in xs], "C2s", ms=3, label="seven: measured")
    ax1.set_xlabel("threshold x over the path-loss mean [dB]")
    ax1.set_ylabel("outage")
    ax1.legend(fontsize=7)
    ax1.set_title(f"shadowed field, {len(seven)} samples {SHADOW_SAMPLE_EVERY_M:g} m apart", fontsize=9)
    save_figure(fig, out_dir, "sec3.2.4-shadow")
    note = (f"{len(seven)} samples 6 m apart along an 80 m orbit ({SHADOW_TICKS * SHADOW_HOP_M:.0f} m of track) in 6 dB shadowing over 2 m: "
            + "; ".join(f"x = {k[2:]}: one robot {v['one']:.3f} (Phi {v['one_expected']:.3f}), seven {v['seven']:.3f} "
                        f"(correlated {v['seven_expected']:.3f}, independent {v['seven_independent']:.2e})"
                        for k, v in figs.items())
            + ". The model's correlation exp(-d/d_c) falls linearly from d = 0: 0.3 m apart it is "
            f"{math.exp(-SHADOW_SPACING_M / env.shadowing_decorrelation_m):.2f}, so each member keeps a part of its own "
            "(about sqrt(1 - 0.86) sigma, 2.2 dB) and the best of seven gains about 3 dB: robot-sized spacing "
            "diversifies the modelled shadowing in part, far less than independence would.")
    return ReproductionResult(figures=figs, parts=parts, note=note)
