"""Fig. 3.14: the §3.4 experiment over the real radio process, as a multi-process run.

Each trial is one robot placed at a random position in its own 1 m square of the ``lab``
environment (so trials are independent, as the thesis's were, and do not collide).
Series 1 samples 9 points 5 cm apart on a circle and goes to the best; series 2 stays
put. The figure of merit is the final measured RSSI relative to the local average, which
(as in the thesis, §2.4.3) is estimated around each final position: here the mean in dB
of the noise-free received power over a 0.5 m disc, from the radio model itself.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from commflock.bus.log import read_log
from commflock.bus.messages import Link
from commflock.bus.scenario import Scenario, parse_scenario
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure
from commflock.orchestrator.experiments.verdict import bound, trials

__all__ = ["station_scenario", "station_experiment"]

LOCAL_RADIUS_M = 0.5


def station_scenario(behavior: str, *, trials: int, seed: int) -> Scenario:
    """``trials`` robots, each at a random point of its own 1 m cell, with ``behavior``."""
    rng = np.random.default_rng([seed, 314])
    cols = 5
    positions = []
    for i in range(trials):
        row, col = divmod(i, cols)
        positions.append([float(col * 1.5 + rng.uniform(0.2, 1.0)), float(row * 1.5 + rng.uniform(0.2, 1.0))])
    rows = (trials + cols - 1) // cols
    return parse_scenario({
        "name": f"fig3.14-{behavior}",
        "description": "The §3.4 experiment: sample 9 points 5 cm apart and go to the best (station) or stay (hold).",
        "seed": seed,
        "duration_s": 8.0,
        "dt_s": 0.1,
        "world": {"bounds": [-1.0, -1.0, cols * 1.5 + 1.0, rows * 1.5 + 1.0]},
        "radio": {"environment": "lab", "base_stations": [{"position": [cols * 1.5 + 0.5, rows * 1.5 + 0.5],
                                                           "tx_power_dbm": -10.0}]},
        "groups": [{"count": trials, "behavior": behavior, "radius_m": 0.05, "v_max": 0.2, "r_max_m": 0.5,
                    "start": {"kind": "explicit", "positions": positions},
                    # the staying-put series (hold) takes no parameters
                    "params": {"n_samples": 9, "spacing_m": 0.05, "allowed_deviation_m": 0.1,
                               "strategy": "best"} if behavior == "station" else {}}],
    }, source=f"reproduction:fig3.14-{behavior}")


def _final_gains(scenario: Scenario, out_dir: Path) -> np.ndarray:
    """Final measured RSSI (mean of the last 10 ticks) minus the local average, per robot [dB]."""
    from commflock.radio.model import RadioModel

    log = read_log(out_dir / "log.mcap")
    n = scenario.agent_count
    last_k = scenario.ticks
    model = RadioModel(scenario)
    from commflock.orchestrator.logs.summary import world_states

    final = np.array(world_states(log)[-1].poses)[:, :2]
    rng = np.random.default_rng(7)
    r = LOCAL_RADIUS_M * np.sqrt(rng.random(2000))
    a = rng.uniform(0, 2 * np.pi, 2000)
    disc = np.column_stack([r * np.cos(a), r * np.sin(a)])
    gains = np.full(n, np.nan)
    for i in range(n):
        readings = [msg.rssi_dbm for msg in log.decoded(f"commflock/*/agent/{i}/link", Link)
                    if msg.k > last_k - 10 and msg.rssi_dbm is not None]
        local = float(np.mean(model.rssi_at(final[i] + disc)))
        if readings:
            gains[i] = float(np.mean(readings)) - local
    return gains


def station_experiment(out_dir: Path, *, trials: int = 20, seed: int = 11) -> dict[str, Any]:
    """Run both series over real processes; return the gains [dB] of each."""
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    results = {}
    for behavior in ("station", "hold"):
        scenario = station_scenario(behavior, trials=trials, seed=seed)
        run_dir = out_dir / f"fig3.14-{behavior}"
        summary = run_scenario(scenario, RunOptions(out_dir=run_dir, quiet=True)).summary
        results[behavior] = {"gains_db": _final_gains(scenario, run_dir), "summary": summary}
    return results


@register("fig3.14", title="Stationary positioning experiment (§3.4) over the radio process", ran_as="processes",
          thesis="Fig. 3.14, §3.4: sampling 9 points 5 cm apart and going to the best gave >= 3 dB over the local "
                 "average in 80 % of 20 trials (95 % predicted), none below average; staying put: 7 of 20 "
                 "below average, one by 15 dB.")
def fig3_14(out_dir: Path) -> ReproductionResult:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    res = station_experiment(out_dir)
    s1 = res["station"]["gains_db"]
    s2 = res["hold"]["gains_db"]
    fig, axes = plt.subplots(2, 1, figsize=(6, 5), sharex=True)
    bins = np.arange(-20, 12, 1.0)
    for ax, gains, label in ((axes[0], s1, "series 1: sample 9 points, go to best"),
                             (axes[1], s2, "series 2: stay at the start")):
        ax.hist(gains[np.isfinite(gains)], bins=bins, color="tab:blue", edgecolor="k")
        ax.axvline(0.0, ls="--", color="k")
        ax.set_title(label)
        ax.set_ylabel("trials")
    axes[1].set_xlabel("final RSSI relative to the local average [dB]")
    save_figure(fig, out_dir, "fig3.14")
    figures = {
        "trials": int(len(s1)),
        "series1_fraction_ge_3db": float(np.mean(s1 >= 3.0)),
        "series1_fraction_below_average": float(np.mean(s1 < 0.0)),
        "series1_mean_gain_db": float(np.nanmean(s1)),
        "series2_fraction_ge_3db": float(np.mean(s2 >= 3.0)),
        "series2_fraction_below_average": float(np.mean(s2 < 0.0)),
        "series2_min_gain_db": float(np.nanmin(s2)),
        "collisions": res["station"]["summary"]["collisions"],
    }
    n = figures["trials"]
    # The thesis's measurement (20 trials each) is what is compared; its prediction (95 %)
    # is Prop. 3.2.1's, reproduced by fig3.4.
    parts = [
        trials("series 1: share >= 3 dB over the local average", 0.80, figures["series1_fraction_ge_3db"], n=20),
        trials("series 1: share below the local average", 0.0, figures["series1_fraction_below_average"], n=20),
        trials("series 2: share below the local average", 7 / 20, figures["series2_fraction_below_average"], n=20),
        bound("no collisions (world contacts)", sum(figures["collisions"].values()), at_most=0),
    ]
    note = (f"series 1: {figures['series1_fraction_ge_3db']:.0%} of trials >= 3 dB, "
            f"{figures['series1_fraction_below_average']:.0%} below average (thesis 80 %, 0 %); series 2: "
            f"{figures['series2_fraction_below_average']:.0%} below average, worst "
            f"{figures['series2_min_gain_db']:.1f} dB (thesis 35 %, -15 dB)")
    note += f" ({n} trials per series)"
    return ReproductionResult(figures=figures, parts=parts, note=note)
