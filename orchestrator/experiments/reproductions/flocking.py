"""Figs. 4.6–4.10 (§4.3): real multi-process runs, measured from their logs."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from commflock.agents.analysis.lattice import (
    NEIGHBOUR_CUTOFF,
    best_six_neighbour_count,
    hexatic_order,
    six_neighbour_share,
)
from commflock.bus.scenario import Scenario
from commflock.orchestrator.logs.flock_metrics import (
    convergence_tick,
    elongation,
    flocking_bound_violations,
    load_trajectories,
    nearest_neighbour_stats,
)
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.verdict import Part, about, bound, qualitative

__all__ = ["measure_run", "run_and_measure"]


def _run(scenario: Scenario, out_dir: Path) -> Path:
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    run_scenario(scenario, RunOptions(out_dir=out_dir, quiet=True))
    return out_dir / "log.mcap"


def run_and_measure(scenario: Scenario, out_dir: Path) -> dict[str, Any]:
    """Run ``scenario`` and measure safety, Prop. 4.3.3, goal convergence and spacing."""
    return measure_run(scenario, _run(scenario, out_dir))


def measure_run(scenario: Scenario, log: Path) -> dict[str, Any]:
    """What :func:`run_and_measure` measures, from the log of a run of ``scenario``."""
    tr = load_trajectories(log)
    goal = scenario.agent_goal(0)
    violations, worst, bound = flocking_bound_violations(tr)
    k_conv = convergence_tick(tr, scenario.goal.radius_m, goal) if goal else None
    final = tr.positions[-1]
    nn_mean, nn_std = nearest_neighbour_stats(final)
    return {
        "log": str(log),
        "contacts_agent_agent": tr.contacts[0],
        "contacts_agent_obstacle": tr.contacts[1],
        "min_gap_m": tr.min_gap_m,
        "prop_4_3_3_violations": violations,
        "max_pairwise_m": worst,
        "prop_4_3_3_bound_m": bound,
        "converged_tick": k_conv,
        "converged_s": None if k_conv is None else k_conv * scenario.dt_s,
        "goal_radius_m": scenario.goal.radius_m,
        "final_nn_mean_m": nn_mean,
        "final_nn_std_m": nn_std,
    }


def _snapshots(log: str, out_dir: Path, repro_id: str, title: str) -> None:
    from commflock.orchestrator.views.navigation import navigation_for_log
    from commflock.orchestrator.views.render import render_snapshots

    render_snapshots(Path(log), out_dir / f"{repro_id}.png", nav=navigation_for_log(Path(log)), title=title)


def _course(repro_id: str, out_dir: Path, *, against: str | None = None) -> ReproductionResult:
    """Run a Fig. 4.7-course scenario; with ``against``, compare with that run (same out dir)."""
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(repro_id)
    m = run_and_measure(scenario, out_dir / f"{repro_id}-run")
    tr = load_trajectories(Path(m["log"]))
    corridor = _corridor_spacing(tr)
    m["corridor_nn_mean_m"] = corridor
    _snapshots(m["log"], out_dir, repro_id, f"{repro_id}: k_phi = {scenario.groups[0].settings.behavior.k_phi}")
    safe = m["contacts_agent_agent"] == 0 and m["contacts_agent_obstacle"] == 0
    parts = [_no_contacts(m), bound("Prop. 4.3.3 at every tick (ticks violated)", m["prop_4_3_3_violations"], at_most=0)]
    note = (f"{'no' if safe else 'SOME'} contacts (min gap {m['min_gap_m']:.3f} m); Prop. 4.3.3 held at every "
            f"tick (max spread {m['max_pairwise_m']:.1f} m <= {m['prop_4_3_3_bound_m']:.1f} m)"
            if m["prop_4_3_3_violations"] == 0 else f"Prop. 4.3.3 violated at {m['prop_4_3_3_violations']} ticks")
    if m["converged_tick"] is not None:
        note += f"; all within {m['goal_radius_m']} m of the goal after {m['converged_tick']} iterations"
    else:
        note += "; did not converge within the run"
    note += f"; spacing in the corridor {corridor:.2f} m"
    if against is not None:
        # The thesis's claims for k_phi = 0 are relative to its k_phi = 1 run: slower, and
        # wider in the corridor. The other run is reused when `reproduce all` made it.
        other_scenario = resolve_scenario(against)
        other_log = out_dir / f"{against}-run" / "log.mcap"
        if not other_log.exists():
            run_and_measure(other_scenario, out_dir / f"{against}-run")
        other = load_trajectories(other_log)
        other_tick = convergence_tick(other, other_scenario.goal.radius_m, other_scenario.agent_goal(0))
        other_corridor = _corridor_spacing(other)
        m[f"{against}_converged_tick"] = other_tick
        m[f"{against}_corridor_nn_mean_m"] = other_corridor
        slower = other_tick is not None and (m["converged_tick"] is None or m["converged_tick"] > other_tick)
        wider = corridor > other_corridor
        ratio = None if other_tick is None or m["converged_tick"] is None else m["converged_tick"] / other_tick
        parts += [
            qualitative("much slower than k_phi = 1", f"iterations / {against}'s", ratio, at_least=2.0,
                        why="'much slower': at least twice the iterations"),
            qualitative("somewhat wider in the corridor", f"corridor spacing / {against}'s",
                        corridor / other_corridor, at_least=1.0, why="'somewhat wider': wider at all"),
        ]
        note += (f" against {other_corridor:.2f} m with {against} ({'wider' if wider else 'NOT wider'}); "
                 f"{m['converged_tick']} iterations against {other_tick} ({'slower' if slower else 'NOT slower'})")
    else:
        # §4.3.3: about 500 iterations to goal convergence on this course without yielding.
        parts.append(about("iterations to goal convergence", 500, m["converged_tick"]))
    return ReproductionResult(figures=m, parts=parts, note=note)


def _no_contacts(m: dict[str, Any]) -> Part:
    return bound("no collisions (contacts)", m["contacts_agent_agent"] + m["contacts_agent_obstacle"], at_most=0)


def _corridor_spacing(tr) -> float:
    """Mean nearest-neighbour distance [m] of agents while they are in the corridor band y 13–17.5 m."""
    values = []
    for p in tr.positions:
        inside = (p[:, 1] > 13.0) & (p[:, 1] < 17.5)
        if inside.sum() >= 3:
            values.append(nearest_neighbour_stats(p[inside])[0])
    return float(np.mean(values)) if values else float("nan")


@register("fig4.7", title="Voronoi flocking around non-convex obstacles, k_phi = 1", ran_as="processes",
          thesis="Fig. 4.7, §4.3.4: 20 agents split and rejoin around obstacles, squeeze through the corridor and "
                 "gather at the goal, without collisions (Prop. 4.3.2) and within the bound of Prop. 4.3.3; "
                 "§4.3.3: about 500 iterations to goal convergence without yielding.")
def fig4_7(out_dir: Path) -> ReproductionResult:
    return _course("fig4.7", out_dir)


@register("fig4.8", title="The same course with k_phi = 0", ran_as="processes",
          thesis="Fig. 4.8, §4.3.4: with k_phi = 0 only constraint (4.5) drives the agents: much slower, and "
                 "the spacing in the corridor somewhat wider.")
def fig4_8(out_dir: Path) -> ReproductionResult:
    return _course("fig4.8", out_dir, against="fig4.7")


def _field(repro_id: str, out_dir: Path) -> dict[str, Any]:
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(repro_id)
    m = run_and_measure(scenario, out_dir / f"{repro_id}-run")
    tr = load_trajectories(Path(m["log"]))
    final = tr.positions[-1]
    motion = final.mean(axis=0) - tr.positions[0].mean(axis=0)
    m["elongation_along_motion"] = elongation(final, motion)
    d = scenario.groups[0].settings.behavior.d
    m["d_m"] = d
    m["nn_mean_over_d"] = m["final_nn_mean_m"] / d
    m["nn_cv"] = m["final_nn_std_m"] / m["final_nn_mean_m"]
    n = len(final)
    m["neighbour_cutoff_m"] = NEIGHBOUR_CUTOFF * d
    m["psi6"] = hexatic_order(final, d)
    m["six_neighbour_share"] = six_neighbour_share(final, d)
    m["best_six_neighbour_share"] = best_six_neighbour_count(n) / n
    m["agents"] = n
    _snapshots(m["log"], out_dir, repro_id, f"{repro_id}: open field, k_phi = {scenario.groups[0].settings.behavior.k_phi}")
    return m


#: "almost perfect" hexagonal order: |psi6| within 10 % of the perfect lattice's 1
ALMOST_PERFECT_PSI6 = 0.9


def _lattice_parts(m: dict[str, Any]) -> list[Part]:
    best, n = m["best_six_neighbour_share"], m["agents"]
    return [
        qualitative("almost perfect hexagonal lattice: order", "hexatic order |psi6|", m["psi6"],
                    at_least=ALMOST_PERFECT_PSI6, why="'almost perfect': within 10 % of a perfect lattice's 1"),
        qualitative("almost perfect hexagonal lattice: six-neighbour agents", "six-neighbour share",
                    m["six_neighbour_share"], at_least=best - 1.0 / n,
                    why=f"'almost perfect': at most one agent short of the best compact patch of {n} ({best:.2f})"),
    ]


def _field_note(m: dict[str, Any]) -> str:
    return (f"nearest-neighbour distance {m['final_nn_mean_m']:.2f} ± {m['final_nn_std_m']:.2f} m (d = {m['d_m']}); "
            f"|psi6| {m['psi6']:.2f}; {m['six_neighbour_share']:.0%} of agents have six neighbours within "
            f"{m['neighbour_cutoff_m']:.2f} m (best for {m['agents']} agents: {m['best_six_neighbour_share']:.0%}); "
            f"elongation along the motion {m['elongation_along_motion']:.2f}")


@register("fig4.9", title="Open field, k_phi = 1: a near-hexagonal lattice", ran_as="processes",
          thesis="Fig. 4.9, §4.3.4: the group attains an almost perfect hexagonal lattice; the distance between "
                 "agents agrees well with the preferred distance d = 2.")
def fig4_9(out_dir: Path) -> ReproductionResult:
    m = _field("fig4.9", out_dir)
    # "Agrees well with d" read as "about d".
    parts = [about("nearest-neighbour distance", m["d_m"], m["final_nn_mean_m"], unit="m"),
             *_lattice_parts(m), _no_contacts(m)]
    return ReproductionResult(figures=m, parts=parts, note=_field_note(m))


@register("fig4.10", title="Open field, k_phi = 0: the lattice is disturbed", ran_as="processes",
          thesis="Fig. 4.10, §4.3.4: with k_phi = 0 the hexagonal lattice formation is disturbed, the flock "
                 "drifting apart along its motion.")
def fig4_10(out_dir: Path) -> ReproductionResult:
    m = _field("fig4.10", out_dir)
    # "Disturbed" is relative to fig4.9's lattice; its run is reused when `reproduce all` made it.
    k1_log = out_dir / "fig4.9-run" / "log.mcap"
    if not k1_log.exists():
        from commflock.orchestrator.scenarios import resolve_scenario

        run_and_measure(resolve_scenario("fig4.9"), out_dir / "fig4.9-run")
    m["fig4.9_psi6"] = hexatic_order(load_trajectories(k1_log).positions[-1], m["d_m"])
    parts = [
        qualitative("lattice disturbed", "|psi6| / fig4.9's", m["psi6"] / m["fig4.9_psi6"], at_most=1.0,
                    why="'disturbed': less hexatic order than with k_phi = 1"),
        qualitative("drifts apart along the motion", "elongation along / across the motion",
                    m["elongation_along_motion"], at_least=1.0 + 0.2,
                    why="longer along the motion than across by more than an 'about' band (20 %)"),
        _no_contacts(m),
    ]
    return ReproductionResult(figures=m, parts=parts, note=f"{_field_note(m)}; fig4.9's |psi6| {m['fig4.9_psi6']:.2f}")


def _with_yielding(scenario: Scenario, flag: bool) -> Scenario:
    group = scenario.groups[0]
    return replace(scenario, groups=(replace(group, params={**group.params, "yielding": flag}),))


@register("fig4.6", title="The blocking of Fig. 4.6a, and the yielding variant giving way", ran_as="processes",
          thesis="Fig. 4.6a, §4.3.3: two agents whose NF is less than ε above that at the corner both stop "
                 "moving; with the yielding variant one gives way and both pass.")
def fig4_6(out_dir: Path) -> ReproductionResult:
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario("fig4.6")
    wall_top = max(y for o in base.world.obstacles for _, y in o.polygon)
    figures: dict[str, Any] = {}
    for flag in (False, True):
        tag = "on" if flag else "off"
        m = run_and_measure(_with_yielding(base, flag), out_dir / f"fig4.6-{tag}")
        tr = load_trajectories(Path(m["log"]))
        m["through_at_end"] = int((tr.positions[-1][:, 1] > wall_top).sum())
        m["moved_last_half_m"] = float(np.abs(tr.positions[-1] - tr.positions[len(tr.positions) // 2]).max())
        figures[tag] = m
    _snapshots(figures["on"]["log"], out_dir, "fig4.6", "fig4.6: two agents before a gap one body wide, yielding on")
    off, on = figures["off"], figures["on"]
    safe = all(v["contacts_agent_agent"] == 0 and v["contacts_agent_obstacle"] == 0 for v in figures.values())
    note = (f"without yielding both stop before the gap for good ({off['through_at_end']} of {base.agent_count} "
            f"through after {base.ticks} iterations, largest move in the second half "
            f"{off['moved_last_half_m']:.1e} m); with yielding the higher id steps back and gives way: "
            f"{on['through_at_end']} through, all at the goal after {on['converged_tick']} iterations; "
            f"{'no contacts' if safe else 'CONTACTS'}")
    parts = [
        bound("without yielding: agents through the gap", off["through_at_end"], at_most=0),
        qualitative("without yielding: both stop moving", "largest move over the run's second half",
                    off["moved_last_half_m"], at_most=1e-3, unit="m", why="'stop': under 1 mm in half the run"),
        bound("with yielding: agents through the gap", on["through_at_end"], at_least=base.agent_count),
        bound("no collisions (contacts, both runs)",
              sum(v["contacts_agent_agent"] + v["contacts_agent_obstacle"] for v in figures.values()), at_most=0),
    ]
    return ReproductionResult(figures={k: {kk: v[kk] for kk in ("converged_tick", "through_at_end", "moved_last_half_m",
                                                                "contacts_agent_agent", "contacts_agent_obstacle")}
                                       for k, v in figures.items()},
                              parts=parts, note=note)
