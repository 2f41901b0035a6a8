"""Cars under two-level control (§4.4.4, §4.5): Figs. 4.16, 4.20 and 4.21 as swarm runs."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from orchestrator.checks import footprint_violations
from orchestrator.flock_metrics import convergence_tick, load_trajectories, nearest_neighbour_stats
from orchestrator.reproduce import ReproductionResult, register

__all__ = ["run_cars"]


def run_cars(name: str, out_dir: Path, **overrides) -> dict:
    """Run a built-in car scenario; contacts, footprint checks, goal time, spacing."""
    from orchestrator.run import RunOptions, run_scenario
    from orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(name).with_overrides(**overrides)
    summary = run_scenario(scenario, RunOptions(out_dir=out_dir, quiet=True)).summary
    tr = load_trajectories(out_dir / "log.mcap")
    checks, bad = footprint_violations(out_dir / "log.mcap")
    goal = scenario.agent_goal(0)
    k = convergence_tick(tr, scenario.goal.radius_m, goal) if goal else None
    nn = nearest_neighbour_stats(tr.positions[-1])
    return {
        "log": str(out_dir / "log.mcap"),
        "contacts_agent_agent": tr.contacts[0], "contacts_agent_obstacle": tr.contacts[1],
        "min_gap_m": tr.min_gap_m, "footprint_checks": checks, "footprint_violations": len(bad),
        "goal_reached_s": None if k is None else k * scenario.dt_s,
        "final_nn_mean_m": nn[0], "final_nn_std_m": nn[1],
        "travel_m": float(np.linalg.norm(tr.positions[-1].mean(0) - tr.positions[0].mean(0))),
        "real_time_factor": summary["real_time_factor"],
    }


def _safe(m: dict) -> bool:
    return m["contacts_agent_agent"] == 0 and m["contacts_agent_obstacle"] == 0 and m["footprint_violations"] == 0


def _snap(m: dict, out_dir: Path, rid: str, title: str) -> None:
    from orchestrator.render import render_log

    render_log(Path(m["log"]), out_dir / f"{rid}.png")


@register("fig4.16", title="13 kinematic cars in formation through a labyrinth (two-level control)",
          thesis="Steered by the linear weight (4.14), d = 5 m, at most 1 m/s, with waypoint noise; the cars "
                 "sometimes park to turn inside their regions; about 2.5 min.")
def fig4_16(out_dir: Path) -> ReproductionResult:
    m = run_cars("fig4.16", out_dir / "fig4.16-run")
    _snap(m, out_dir, "fig4.16", "fig4.16")
    note = (f"{'no' if _safe(m) else 'SOME'} contacts, {m['footprint_violations']} of {m['footprint_checks']} "
            f"footprint checks outside the safe region; travelled {m['travel_m']:.0f} m in the run")
    return ReproductionResult(figures=m, verdict="reproduced" if _safe(m) else "differs", note=note)


@register("fig4.20", title="10 dynamic cars over a narrow bridge to the goal (yielding on)",
          thesis="Ten cars from start A cross the bridge at C and reach the goal after 2 min 45 s, no collisions.")
def fig4_20(out_dir: Path) -> ReproductionResult:
    m = run_cars("fig4.20", out_dir / "fig4.20-run")
    _snap(m, out_dir, "fig4.20", "fig4.20")
    ok = _safe(m) and m["goal_reached_s"] is not None
    note = (f"{'no' if _safe(m) else 'SOME'} contacts; all cars at the goal after "
            f"{m['goal_reached_s']} s (thesis 165 s); {m['footprint_violations']} footprint violations")
    return ReproductionResult(figures=m, verdict="reproduced" if ok else "differs", note=note)


@register("fig4.21", title="20 dynamic cars in loose formation: long vs short planning period (§4.5.3)",
          thesis="With long planning intervals the cars reach their waypoints and stay well collected; short "
                 "intervals smooth the motion but disturb the formation.")
def fig4_21(out_dir: Path) -> ReproductionResult:
    long = run_cars("fig4.21", out_dir / "fig4.21-long")
    short = run_cars("fig4.21-short", out_dir / "fig4.21-short")
    _snap(long, out_dir, "fig4.21", "fig4.21")
    figures = {"long_4s": long, "short_0.5s": short}
    ok = _safe(long) and _safe(short)
    note = (f"nearest-neighbour spacing {long['final_nn_mean_m']:.1f} ± {long['final_nn_std_m']:.1f} m with 4 s "
            f"planning vs {short['final_nn_mean_m']:.1f} ± {short['final_nn_std_m']:.1f} m with 0.5 s; "
            f"{'no' if ok else 'SOME'} contacts in either")
    return ReproductionResult(figures=figures, verdict="reproduced" if ok else "differs", note=note)
