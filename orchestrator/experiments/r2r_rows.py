"""fig4.7 (yielding) and fig4.14 (steered) with robot-to-robot messages by radio, against ideal.

Usage: ``python -m commflock.orchestrator.experiments.r2r_rows OUT [fig4.7|fig4.14 ...]``. For each figure it runs the
built-in scenario with ``[radio] robot_to_robot`` ideal, then by radio in the lab and the
corridor environments (no base station), lock-step, and prints one row per run: contacts,
iterations (fig4.7: the tick all agents were in the goal; fig4.14: ticks run), the
formation error (mean and spread of the nearest-neighbour distance minus d at the end
[m]) and the robot-to-robot frames sent/delivered/lost per family.
"""

from __future__ import annotations

import json
import sys
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np

from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.logs.flock_metrics import load_trajectories, nearest_neighbour_stats
from commflock.orchestrator.runtime.run import RunOptions, run_scenario


def variant(name: str, delivery: str, environment: str | None):
    data = tomllib.loads(resources.files("commflock.scenarios").joinpath(f"{name}.toml").read_text())
    if name == "fig4.7":
        data["groups"][0]["params"]["yielding"] = True
    if delivery == "radio":
        data["radio"] = {"environment": environment, "robot_to_robot": "radio"}
    return parse_scenario(data, source=f"bench:{name}:{delivery}:{environment}")


def row(name: str, delivery: str, environment: str | None, out: Path) -> dict:
    folder = out / f"{name}-{delivery}-{environment or 'none'}"
    result = run_scenario(variant(name, delivery, environment), RunOptions(out_dir=folder, quiet=True))
    s = result.summary
    tr = load_trajectories(folder / "log.mcap")
    mean, std = nearest_neighbour_stats(tr.positions[-1])
    reached = s["goal"]["all_reached_at_s"]
    return {"figure": name, "delivery": delivery, "environment": environment,
            "contacts": s["collisions"], "min_gap_m": s["min_separation_m"],
            "iterations": round(reached / tr.scenario.dt_s) if reached is not None else None,
            "ticks": s["ticks"], "nn_error_m": round(mean - 1.0, 4), "nn_std_m": round(std, 4),
            "centroid_end_m": [round(float(c), 3) for c in tr.positions[-1].mean(axis=0)],
            "frames": s["radio"]["robot_to_robot"]["frames"]}


def main() -> None:
    out = Path(sys.argv[1])
    for name in sys.argv[2:] or ["fig4.7", "fig4.14"]:
        for delivery, env in (("ideal", None), ("radio", "lab"), ("radio", "corridor")):
            print(json.dumps(row(name, delivery, env, out)), flush=True)


if __name__ == "__main__":
    main()
