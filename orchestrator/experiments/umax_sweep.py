"""How the flocking figures depend on the step bound u_max (§4.3, constraint (4.9)).

The thesis states ``||u_i|| <= u_max`` but no value for its simulations, so u_max is a
calibrated parameter here: this sweep runs the swarm (real processes) for fig4.7 and
fig4.9 at several u_max and measures fig4.7's iterations to goal convergence and
fig4.9's final spacing and lattice order. A step of u_max per tick needs
``v_max = u_max / dt``, so both are set together.

``python -m commflock.orchestrator.experiments.umax_sweep OUT --fig4.7 0.05 0.1 0.2
--fig4.9 0.5 1.0 1.5`` writes ``OUT/umax.json``; the report turns it into a section of
docs/reproduction.md (``--umax OUT/umax.json``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path
from typing import Any, Sequence

from commflock.bus.scenario import Scenario

__all__ = ["umax_lines", "with_u_max", "sweep"]


def with_u_max(scenario: Scenario, u_max: float) -> Scenario:
    """``scenario`` whose first group steps at most ``u_max`` [m] per tick (``v_max = u_max / dt``)."""
    group = scenario.groups[0]
    group = replace(group, v_max=u_max / scenario.dt_s, params={**group.params, "u_max": u_max})
    return replace(scenario, groups=(group, *scenario.groups[1:]))


def _measure(name: str, u_max: float, out_dir: Path) -> dict[str, Any]:
    from commflock.agents.analysis.lattice import best_six_neighbour_count, hexatic_order, six_neighbour_share
    from commflock.orchestrator.experiments.reproductions.flocking import run_and_measure
    from commflock.orchestrator.logs.flock_metrics import load_trajectories
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = with_u_max(resolve_scenario(name), u_max)
    m = run_and_measure(scenario, out_dir / f"{name}-umax-{u_max:g}")
    final = load_trajectories(Path(m["log"])).positions[-1]
    d = scenario.groups[0].settings.behavior.d
    n = len(final)
    return {
        "scenario": name, "u_max_m": u_max, "u_max_over_d": u_max / d, "dt_s": scenario.dt_s,
        "converged_tick": m["converged_tick"], "final_nn_mean_m": m["final_nn_mean_m"],
        "nn_mean_over_d": m["final_nn_mean_m"] / d, "psi6": hexatic_order(final, d),
        "six_neighbour_share": six_neighbour_share(final, d), "best_six_neighbour_share": best_six_neighbour_count(n) / n,
        "contacts": m["contacts_agent_agent"] + m["contacts_agent_obstacle"],
    }


def sweep(out_dir: Path, plan: dict[str, Sequence[float]]) -> list[dict[str, Any]]:
    """Run every ``(scenario, u_max)`` of ``plan`` one after the other; write ``out_dir/umax.json``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = [_measure(name, u, out_dir) for name, values in plan.items() for u in values]
    (out_dir / "umax.json").write_text(json.dumps(rows, indent=2) + "\n")
    return rows


def umax_lines(rows: Sequence[dict[str, Any]], *, command: str) -> list[str]:
    """The sweep as a markdown section: one table per scenario."""
    lines = ["## u_max: a calibrated parameter", "",
             "The thesis bounds each step by u_max (4.9) without giving its value. The flocking scenarios set",
             "it through `v_max · dt` (scenarios/fig4.7.toml: d/10; fig4.9.toml: d/2; each file says why).",
             "How fig4.7's iterations and fig4.9's spacing and lattice order depend on it, one run each",
             f"(`{command}`):", ""]
    for name, what in (("fig4.7", "iterations to goal convergence (thesis: about 500)"),
                       ("fig4.9", "final spacing and lattice (thesis: close to d, almost perfect lattice)")):
        mine = [r for r in rows if r["scenario"] == name]
        if not mine:
            continue
        lines += [f"**{name}**: {what}", "",
                  "| u_max [m] | u_max / d | iterations to the goal | final nn spacing / d | ψ6 | six-neighbour share "
                  "(best) | contacts |",
                  "|---|---|---|---|---|---|---|"]
        for r in mine:
            tick = "not within the run" if r["converged_tick"] is None else str(r["converged_tick"])
            lines.append(f"| {r['u_max_m']:g} | {r['u_max_over_d']:.2f} | {tick} | {r['nn_mean_over_d']:.3f} | "
                         f"{r['psi6']:.2f} | {r['six_neighbour_share']:.2f} ({r['best_six_neighbour_share']:.2f}) | "
                         f"{r['contacts']} |")
        lines.append("")
        if name == "fig4.7":
            band = [r["u_max_m"] for r in mine if r["converged_tick"] is not None
                    and 400 <= r["converged_tick"] <= 600]
            lines += [f"In the thesis's band (about 500: 400 to 600 iterations): "
                      f"{', '.join(f'u_max = {u:g} m' for u in band) or 'none of these u_max'}. The spacing and "
                      "order are those of the group gathered at the goal.", ""]
        else:
            same = [(a["u_max_m"], b["u_max_m"]) for a, b in zip(mine, mine[1:])
                    if (a["final_nn_mean_m"], a["psi6"]) == (b["final_nn_mean_m"], b["psi6"])]
            lines += ["The goal lies beyond the run (200 s): the figures are the group's at the end of its "
                      "open-field motion." + "".join(f" u_max = {a:g} m and {b:g} m give the same figures to "
                                                     "every digit." for a, b in same), ""]
    return lines


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("out", type=Path)
    parser.add_argument("--fig4.7", dest="fig47", type=float, nargs="*", default=[])
    parser.add_argument("--fig4.9", dest="fig49", type=float, nargs="*", default=[])
    args = parser.parse_args()
    for row in sweep(args.out, {"fig4.7": args.fig47, "fig4.9": args.fig49}):
        print(json.dumps(row))


if __name__ == "__main__":
    main()
