"""Formation control over real processes (§4.4.4): Figs. 4.13 and 4.14 as runs of the swarm."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.spatial.distance import pdist

from commflock.agents.formation.control import hexagonal_lattice_defects
from commflock.orchestrator.logs.flock_metrics import load_trajectories
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.verdict import bound, qualitative

__all__ = ["run_formation"]


def run_formation(name: str, out_dir: Path, **overrides) -> dict:
    """Run a built-in formation scenario; measure contacts, separations and lattice defects."""
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(name).with_overrides(**overrides)
    run_scenario(scenario, RunOptions(out_dir=out_dir, quiet=True))
    tr = load_trajectories(out_dir / "log.mcap")
    d = scenario.groups[0].settings.behavior.d
    final = tr.positions[-1]
    defects = hexagonal_lattice_defects(final, d, 0.2 * d)
    spacing = [float(pdist(p).min()) for p in tr.positions]
    return {
        "log": str(out_dir / "log.mcap"),
        "iterations": int(tr.ticks[-1]),
        "contacts_agent_agent": tr.contacts[0],
        "contacts_agent_obstacle": tr.contacts[1],
        "min_gap_m": tr.min_gap_m,
        "min_center_distance_m": min(spacing),
        "final_lattice_defects": len(defects),
        "travel_m": float(np.linalg.norm(final.mean(axis=0) - tr.positions[0].mean(axis=0))),
        "positions": tr.positions,
    }


@register("fig4.14", title="29 agents in formation steered around obstacles (multi-process run)", ran_as="processes",
          thesis="Fig. 4.14, §4.4.4: the linear weight (4.14), its slope turned over time, steers a 29-agent "
                 "formation around obstacles in 160 iterations, with control noise (4.15); no collisions "
                 "(Thm. 4.4.1).")
def fig4_14(out_dir: Path) -> ReproductionResult:
    from commflock.orchestrator.views.navigation import navigation_for_log  # noqa: F401  (no goal: no contours)
    from commflock.orchestrator.views.render import render_snapshots

    m = run_formation("fig4.14", out_dir / "fig4.14-run")
    render_snapshots(Path(m["log"]), out_dir / "fig4.14.png", ticks=[0, 50, 100, 160],
                     title="fig4.14: formation steered by the linear weight")
    m.pop("positions")
    safe = m["contacts_agent_agent"] == 0 and m["contacts_agent_obstacle"] == 0
    note = (f"{m['iterations']} iterations, travelled {m['travel_m']:.1f} m around both blocks; "
            f"{'no' if safe else 'SOME'} contacts (smallest centre distance {m['min_center_distance_m']:.2f} m); "
            f"{m['final_lattice_defects']} agents off the hexagonal lattice at the end (noise on)")
    parts = [
        bound("no collisions (contacts)", m["contacts_agent_agent"] + m["contacts_agent_obstacle"], at_most=0),
        qualitative("the formation is kept", "agents off the hexagonal lattice at the end (Def. 5, tol 0.2 d)",
                    m["final_lattice_defects"], at_most=0,
                    why="'the formation being steered': a hexagonal lattice formation at the end"),
    ]
    return ReproductionResult(figures=m, parts=parts, note=note)
