"""fig4.7 (yielding) and fig4.14 (steered) with robot-to-robot messages by radio, against ideal.

The runs behind rows ``r2r-fig4.7`` and ``r2r-fig4.14``
(:mod:`commflock.orchestrator.experiments.reproductions.r2r`): each built-in scenario as it
is with ``[radio] robot_to_robot`` ideal, then by radio in the lab and the corridor
environments (no base station), lock-step, each into ``OUT/r2r-runs/<figure>-<delivery>-<env>``
(a finished run there is reused, so the rows and this table read the same runs).

Usage: ``python -m commflock.orchestrator.experiments.r2r_rows OUT [fig4.7|fig4.14 ...]``
prints the markdown table of docs/reproduction.md ("Extension: robot-to-robot messages by
radio"): contacts, iterations (fig4.7: the tick all agents were in the goal; fig4.14: ticks
run), the formation error (mean and spread of the nearest-neighbour distance minus d at the
end [m]) and the robot-to-robot frames sent/delivered/lost per family.
"""

from __future__ import annotations

import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from commflock.bus.log import read_log
from commflock.bus.messages import R2RFrames
from commflock.bus.scenario import Scenario, parse_scenario
from commflock.orchestrator.experiments.reproduce import run_unless_finished
from commflock.orchestrator.logs.flock_metrics import load_trajectories, nearest_neighbour_stats

__all__ = ["FIGURES", "VARIANTS", "row", "run_folder", "table_lines", "variant"]

#: the figures run, and each one's deliveries: (delivery, environment)
FIGURES = ("fig4.7", "fig4.14")
VARIANTS: tuple[tuple[str, str | None], ...] = (("ideal", None), ("radio", "lab"), ("radio", "corridor"))


def variant(name: str, delivery: str, environment: str | None) -> Scenario:
    """The built-in scenario ``name`` (fig4.7 with yielding) with ``delivery`` in ``environment``."""
    data = tomllib.loads(resources.files("commflock.scenarios").joinpath(f"{name}.toml").read_text())
    if name == "fig4.7":
        data["groups"][0]["params"]["yielding"] = True
    if delivery == "radio":
        data["radio"] = {"environment": environment, "robot_to_robot": "radio"}
    return parse_scenario(data, source=f"bench:{name}:{delivery}:{environment}")


def run_folder(name: str, delivery: str, environment: str | None, out: Path, *, again: bool = False) -> Path:
    """Run one variant into its folder under ``out/r2r-runs`` unless a finished run is there.

    ``again`` runs it a second time into a folder of its own (the reproducibility check).
    """
    folder = out / "r2r-runs" / f"{name}-{delivery}-{environment or 'none'}{'-again' if again else ''}"
    return run_unless_finished(variant(name, delivery, environment), folder)


def frame_records(folder: Path) -> list[R2RFrames]:
    """The radio's robot-to-robot record of every tick of the run in ``folder`` (empty under ideal delivery)."""
    return list(read_log(folder / "log.mcap").decoded("commflock/*/radio/r2r", R2RFrames))


def row(name: str, delivery: str, environment: str | None, out: Path) -> dict[str, Any]:
    """One variant's figures (running it if needed); ``expected_lost`` is the sum of 1 - PRR over the frames sent."""
    import json

    folder = run_folder(name, delivery, environment, out)
    s = json.loads((folder / "summary.json").read_text())
    tr = load_trajectories(folder / "log.mcap")
    mean, std = nearest_neighbour_stats(tr.positions[-1])
    reached = s["goal"]["all_reached_at_s"] if s.get("goal") else None
    d = tr.scenario.groups[0].params.get("d", 1.0)
    records = frame_records(folder)
    return {"figure": name, "delivery": delivery, "environment": environment, "folder": str(folder),
            "contacts": s["collisions"], "min_gap_m": s["min_separation_m"],
            "iterations": round(reached / tr.scenario.dt_s) if reached is not None else None,
            "ticks": s["ticks"], "d_m": d, "nn_error_m": round(mean - d, 4), "nn_std_m": round(std, 4),
            "centroid_end_m": [round(float(c), 3) for c in tr.positions[-1].mean(axis=0)],
            "frames": s["radio"]["robot_to_robot"]["frames"],
            "expected_lost": round(sum(1.0 - p for r in records for p in r.prr), 2) if records else None}


def _frames_cell(frames: dict | None) -> str:
    if not frames:
        return "—"
    return ", ".join(f"{fam} {c['sent']} / {c['delivered']} / {c['lost']}" for fam, c in frames.items() if c["sent"])


def table_lines(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown table of ``rows`` (from :func:`row`)."""
    lines = ["| figure | delivery | contacts (agent, obstacle) | min gap [m] | iterations | formation error [m] (spread) "
             "| frames sent / delivered / lost (1 - PRR summed) |", "|---|---|---|---|---|---|---|"]
    for r in rows:
        c = r["contacts"]
        fig = r["figure"] + (" (yielding)" if r["figure"] == "fig4.7" else "")
        how = r["delivery"] + (f", {r['environment']}" if r["environment"] else "")
        its = str(r["iterations"]) if r["iterations"] is not None else f"{r['ticks']} ticks run"
        frames = _frames_cell(r["frames"]) + (f" ({r['expected_lost']:.1f})" if r["expected_lost"] is not None else "")
        lines.append(f"| {fig} | {how} | {c['agent_agent']}, {c['agent_obstacle']} | {r['min_gap_m']:.3f} | {its} "
                     f"| {r['nn_error_m']:+.3f} ({r['nn_std_m']:.3f}) | {frames} |")
    return lines


def main() -> None:
    out = Path(sys.argv[1])
    rows = [row(name, delivery, env, out) for name in sys.argv[2:] or FIGURES for delivery, env in VARIANTS]
    print("\n".join(table_lines(rows)))


if __name__ == "__main__":
    main()
