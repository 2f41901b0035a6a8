"""Line of sight between chosen pairs (§5.2, the project's extension): runs of the swarm.

The course is ``los``: eight agents flock round the end of a long wall to a goal behind
it, with two pairs named in ``params.los_pairs``. It runs twice, with the pairs and
without (``los_pairs`` removed), and from each log measures, per pair and up to the tick
all agents were in the goal (the whole run if they never were): the share of ticks the
partners saw each other, the received power of their robot-to-robot link (the scenario's
budget with 6 dB per wall crossed; median and 5th percentile), the time to the goal and
the contacts. The picture is the run with the pairs: their segments every few ticks,
red where they were blocked, next to the run without.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from commflock.bus.scenario import Scenario
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure
from commflock.orchestrator.experiments.verdict import bound, qualitative
from commflock.orchestrator.logs.flock_metrics import Trajectories, convergence_tick, load_trajectories
from commflock.orchestrator.logs.sight_metrics import pair_sight

__all__ = ["LOS_COURSE", "without_pairs"]

#: the built-in scenario the row runs
LOS_COURSE = "los"


def without_pairs(scenario: Scenario) -> Scenario:
    """``scenario`` with every group's ``los_pairs`` removed (plain Algorithm 2)."""
    groups = tuple(replace(g, params={k: v for k, v in g.params.items() if k != "los_pairs"}) for g in scenario.groups)
    return replace(scenario, groups=groups)


def _pairs(scenario: Scenario) -> list[tuple[int, int]]:
    return [(int(i), int(j)) for g in scenario.groups for i, j in (g.params.get("los_pairs") or ())]


def _run(scenario: Scenario, folder: Path) -> Trajectories:
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    if not (folder / "log.mcap").exists():
        run_scenario(scenario, RunOptions(out_dir=folder, quiet=True))
    return load_trajectories(folder / "log.mcap")


def _measure(tr: Trajectories, pairs: list[tuple[int, int]]) -> dict[str, Any]:
    """Sight share, power quantiles, goal tick and contacts of one run, up to the goal tick."""
    sc = tr.scenario
    k_goal = convergence_tick(tr, sc.goal.radius_m, sc.goal.position)
    upto = len(tr.ticks) if k_goal is None else int(np.searchsorted(tr.ticks, k_goal)) + 1
    sights = pair_sight(Trajectories(sc, tr.ticks[:upto], tr.positions[:upto], tr.alive[:upto], tr.nf[:upto],
                                     tr.contacts, tr.min_gap_m), pairs)
    m = {"goal_tick": k_goal, "goal_s": None if k_goal is None else round(k_goal * sc.dt_s, 2),
         "ticks_measured": upto, "contacts": tr.contacts[0] + tr.contacts[1], "min_gap_m": round(tr.min_gap_m, 4),
         "pairs": {f"{a}-{b}": {"sight_share": round(s.sight_share, 4), "blocked_ticks": s.blocked_ticks,
                                "power_median_dbm": round(s.power_quantile(0.5), 2),
                                "power_p5_dbm": round(s.power_quantile(0.05), 2)}
                   for (a, b), s in zip(pairs, sights)}}
    return m


def _picture(tr: Trajectories, off: Trajectories, pairs: list[tuple[int, int]], out_dir: Path, repro_id: str) -> None:
    """Both runs side by side: each pair's segment every 5 ticks, red where it was blocked, and at the tick
    of the weakest pair link of the run without the pairs both runs' pair links drawn by PRR; below, the
    pairs' PRR over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from commflock.orchestrator.views.links import Links, draw_links, prr_colorbar
    from commflock.orchestrator.views.render import draw_map

    sights = {"with los_pairs": pair_sight(tr, pairs), "without": pair_sight(off, pairs)}
    weakest = np.nanmin(np.stack([s.prr for s in sights["without"]]), axis=0)
    k = int(off.ticks[int(np.nanargmin(weakest))])
    fig = plt.figure(figsize=(13, 10))
    grid = fig.add_gridspec(2, 2, height_ratios=[1.6, 1])
    trend = fig.add_subplot(grid[1, :])
    for col, (run, (title, sight)) in enumerate(zip((tr, off), sights.items())):
        ax = fig.add_subplot(grid[0, col])
        draw_map(ax, run.scenario)
        for n, s in enumerate(sight):
            i, j = s.pair
            for t in range(0, len(run.ticks), 5):
                a, b = run.positions[t, i], run.positions[t, j]
                ax.plot([a[0], b[0]], [a[1], b[1]], color=f"C{n}" if s.clear[t] else "red",
                        lw=0.6 if s.clear[t] else 1.2, alpha=0.35)
            trend.plot(run.ticks * run.scenario.dt_s, s.prr, color=f"C{n}", ls="-" if col == 0 else "--", lw=0.9,
                       label=f"pair {i}-{j}, {title}")
        t = min(int(np.searchsorted(run.ticks, k)), len(run.ticks) - 1)
        ends = np.array([[run.positions[t, s.pair[0]], run.positions[t, s.pair[1]]] for s in sight])
        links = Links(ends[:, 0], ends[:, 1], np.array([s.prr[t] for s in sight]), np.zeros(len(sight), dtype=bool))
        prr_colorbar(fig, draw_links(ax, links, width=1.5), ax, what="pair link PRR (the radio's budget)")
        ax.plot(*run.positions[0].T, "k.", ms=5)
        ax.plot(*run.positions[t].T, "ko", ms=4, mfc="none")
        ax.plot(*run.positions[-1].T, "k*", ms=7)
        ax.set_title(f"{run.scenario.name} {title}: pair segments every 5 ticks (red: blocked); "
                     f"tick {k}: pair links by PRR (circles)", fontsize=8)
    trend.axvline(k * off.scenario.dt_s, color="0.5", lw=0.8)
    trend.set_xlabel("time [s]")
    trend.set_ylabel("pair link PRR")
    trend.legend(fontsize=7, ncol=2)
    trend.set_title("the pairs' link PRR over the runs (solid: with los_pairs, dashed: without; grey: the tick drawn); "
                    "no relays in this mission", fontsize=8)
    save_figure(fig, out_dir, repro_id)


@register("los-pairs", title="Line of sight kept between chosen pairs while flocking (extension of §5.2)",
          ran_as="processes", extension=True,
          thesis="§5.2 (future work): maintain a line of sight between selected pairs of agents among obstacles, "
                 "as a constraint compatible with the planning; not measured in the thesis.")
def los_pairs(out_dir: Path) -> ReproductionResult:
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario(LOS_COURSE)
    pairs = _pairs(base)
    on_tr = _run(base, out_dir / f"{LOS_COURSE}-pairs")
    off_tr = _run(without_pairs(base), out_dir / f"{LOS_COURSE}-none")
    on, off = _measure(on_tr, pairs), _measure(off_tr, pairs)
    _picture(on_tr, off_tr, pairs, out_dir, "los-pairs")
    share_on = min(v["sight_share"] for v in on["pairs"].values())
    blocked_off = sum(v["blocked_ticks"] for v in off["pairs"].values())
    p5_gain = min(on["pairs"][k]["power_p5_dbm"] - off["pairs"][k]["power_p5_dbm"] for k in on["pairs"])
    cost = None if on["goal_tick"] is None or off["goal_tick"] is None else on["goal_tick"] - off["goal_tick"]
    parts = [
        bound("with the pairs: line of sight on every tick (least share over the pairs)", share_on, at_least=1.0),
        qualitative("without the pairs sight is lost", "blocked ticks, both pairs", blocked_off, at_least=1,
                    why="the course is built so that partners round the wall's end apart"),
        qualitative("kept sight lifts the pair's weak tail", "least gain of the 5th-percentile power [dB]",
                    p5_gain, at_least=0.0, unit="dB",
                    why="a blocked link pays two walls (12 dB) that a seen one does not"),
        bound("with the pairs the flock still reaches the goal (tick)", on["goal_tick"], at_least=0),
        bound("no collisions (contacts, both runs)", on["contacts"] + off["contacts"], at_most=0),
    ]
    note = (f"{LOS_COURSE}: pairs {', '.join(on['pairs'])}; sight on "
            + ", ".join(f"{v['sight_share']:.1%}" for v in on["pairs"].values()) + " of the ticks with los_pairs, "
            + ", ".join(f"{v['sight_share']:.1%}" for v in off["pairs"].values()) + " without; 5th-percentile power "
            + ", ".join(f"{on['pairs'][k]['power_p5_dbm']:.1f}" for k in on["pairs"]) + " dBm against "
            + ", ".join(f"{off['pairs'][k]['power_p5_dbm']:.1f}" for k in off["pairs"]) + " dBm; all in the goal at "
            + f"{on['goal_s']} s against {off['goal_s']} s (cost {cost if cost is not None else 'undefined'} ticks); "
            + ("no contacts" if on["contacts"] + off["contacts"] == 0 else "CONTACTS"))
    return ReproductionResult(figures={"with_pairs": on, "without": off, "goal_cost_ticks": cost}, parts=parts,
                              note=note)
