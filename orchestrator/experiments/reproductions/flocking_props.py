"""The flocking results without a figure of their own (§4.2.3–§4.4.3), each measured.

Fig. 4.3 and Fig. 4.6b are library computations (the navigation function, a library
simulation of a course); §4.3.4's third quadrant, Props. 4.3.1/4.3.2 and Thm. 4.4.1 are
measured from the logs of real runs of the swarm, reusing a run another row made in the
same output folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from scipy.spatial.distance import pdist

from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.verdict import bound, qualitative
from commflock.orchestrator.logs.flock_metrics import load_trajectories
from commflock.orchestrator.logs.flock_status import status_checks

__all__ = ["blocked_iterations"]

#: the flocking courses whose navigation functions fig4.3 checks
_COURSES = ("fig4.7", "passage", "fig4.6", "yield-gap")


@register("fig4.3", title="The navigation function has no local minimum but the goal (library)",
          thesis="NF of §4.2.3 (grid distance, bilinear between nodes) has only one local, and thus global, "
                 "minimum, at the goal; its local maxima have measure zero.")
def fig4_3(out_dir: Path) -> ReproductionResult:
    from commflock.agents.analysis.navigation_checks import check_descent
    from commflock.agents.geometry.navigation_cache import scenario_navigation
    from commflock.orchestrator.scenarios import resolve_scenario

    figures: dict[str, Any] = {}
    for name in _COURSES:
        sc = resolve_scenario(name)
        nav = scenario_navigation(sc, sc.agent_goal(0), sc.groups[0].settings.behavior.xi_m)
        c = check_descent(nav)
        figures[name] = {"xi_m": nav.xi, "free_nodes": c.free_nodes, "nodes_without_descent": c.nodes_without_descent,
                         "samples": c.samples, "sample_minima": c.sample_minima}
    parts = [
        bound("grid nodes but the goal without a lower neighbour (all courses)",
              sum(v["nodes_without_descent"] for v in figures.values()), at_most=0),
        bound("local minima among sample points inside cells (all courses)",
              sum(v["sample_minima"] for v in figures.values()), at_most=0),
    ]
    note = ("every free grid node but the goal has an edge neighbour one ξ lower, and no sample point inside a "
            "usable cell lacks a lower point within ξ/20: " + "; ".join(
                f"{k} {v['free_nodes']} nodes, {v['nodes_without_descent']} without descent, "
                f"{v['sample_minima']} minima in {v['samples']} samples" for k, v in figures.items()))
    return ReproductionResult(figures=figures, parts=parts, note=note)


def blocked_iterations(positions: np.ndarray, goal: tuple[float, float], radius: float, u_max: float
                       ) -> tuple[int, int]:
    """Iterations in which some agent outside the goal barely moves, and the longest run of them.

    Parameters
    ----------
    positions : (T+1, N, 2) ndarray
        Positions after each iteration, metres.
    goal : (2,) tuple
        Goal, metres.
    radius : float
        Goal radius, metres.
    u_max : float
        Step bound, metres; "barely" is under a tenth of it.

    Returns
    -------
    (int, int)
        The number of such iterations and the longest run of consecutive ones.
    """
    step = np.hypot(*np.diff(positions, axis=0).transpose(2, 0, 1))
    away = np.hypot(positions[1:, :, 0] - goal[0], positions[1:, :, 1] - goal[1]) > radius
    blocked = np.any(away & (step < 0.1 * u_max), axis=1)
    longest = run = 0
    for b in blocked.tolist():
        run = run + 1 if b else 0
        longest = max(longest, run)
    return int(blocked.sum()), longest


def _gap_course(width: float):
    """The ``yield-gap`` course with its gap ``width`` [m] wide (a reproduction's own copy)."""
    from commflock.bus.scenario import parse_scenario
    from commflock.orchestrator.scenarios import scenario_table

    data, source = scenario_table("yield-gap")
    south, north = data["world"]["obstacles"]
    mid = 0.5 * (max(y for _, y in south["polygon"]) + min(y for _, y in north["polygon"]))
    south["polygon"] = [[x, min(y, mid - width / 2)] for x, y in south["polygon"]]
    north["polygon"] = [[x, max(y, mid + width / 2)] for x, y in north["polygon"]]
    return parse_scenario(data, source=f"{source} (gap {width} m)")


#: a gap a little wider than one body's clearance on both sides, and one that lets two pass
_SLOW_GAP_M, _WIDE_GAP_M = 0.55, 1.2


@register("fig4.6b", title="A blocking that resolves slowly (library simulation)",
          thesis="Fig. 4.6b: agents following Algorithm 2 block each other; the situation is resolved eventually, "
                 "but it makes goal convergence very slow.")
def fig4_6b(out_dir: Path) -> ReproductionResult:
    from commflock.agents.analysis.flocking_sim import convergence_iteration, simulate_scenario

    figures: dict[str, Any] = {}
    for width in (_SLOW_GAP_M, _WIDE_GAP_M):
        sc = _gap_course(width)
        res = simulate_scenario(sc)
        u_max = sc.groups[0].v_max * sc.dt_s
        total, longest = blocked_iterations(res.positions, sc.agent_goal(0), sc.goal.radius_m, u_max)
        figures[f"gap_{width}_m"] = {"converged_iteration": convergence_iteration(res, sc.agent_goal(0),
                                                                                  sc.goal.radius_m),
                                     "blocked_iterations": total, "longest_blocking": longest,
                                     "min_separation_m": float(res.min_separation.min())}
        figures["iterations_run"] = len(res.positions) - 1
    slow, wide = figures[f"gap_{_SLOW_GAP_M}_m"], figures[f"gap_{_WIDE_GAP_M}_m"]
    resolved = slow["converged_iteration"] is not None
    delay = (slow["converged_iteration"] - wide["converged_iteration"]
             if resolved and wide["converged_iteration"] is not None else None)
    figures["delay_iterations"] = delay
    note = (f"yield-gap with a {_SLOW_GAP_M} m gap: agents block each other in its mouth for "
            f"{slow['longest_blocking']} iterations in a row ({slow['blocked_iterations']} with someone stuck), then "
            f"pass; all at the goal after {slow['converged_iteration']} iterations against "
            f"{wide['converged_iteration']} with a {_WIDE_GAP_M} m gap ({wide['longest_blocking']} in a row stuck)"
            + (f": {delay} iterations lost" if delay is not None else ""))
    ratio = (slow["converged_iteration"] / wide["converged_iteration"]
             if resolved and wide["converged_iteration"] else None)
    figures["ratio_to_wide_gap"] = ratio
    parts = [
        qualitative("agents block each other", "longest stuck run minus the wide gap's",
                    slow["longest_blocking"] - wide["longest_blocking"], at_least=1, unit="iterations",
                    why="'blocking': agents stuck longer than where two pass abreast"),
        bound("resolved eventually: iterations to goal convergence", slow["converged_iteration"],
              at_most=figures["iterations_run"]),
        qualitative("goal convergence very slow", "iterations / with the wide gap", ratio, at_least=2.0,
                    why="'very slow': at least twice the iterations of the same course without the blocking"),
    ]
    return ReproductionResult(figures=figures, parts=parts, note=note)


def _log_of(row: str, out_dir: Path) -> Path:
    """The log of the run row ``row`` makes in ``out_dir``, running it when absent."""
    if row == "fig4.14":
        log = out_dir / "fig4.14-run" / "log.mcap"
        if not log.exists():
            from commflock.orchestrator.experiments.reproductions.formation_runs import run_formation

            run_formation("fig4.14", log.parent)
        return log
    log = out_dir / f"{row}-run" / "log.mcap"
    if not log.exists():
        from commflock.orchestrator.experiments.reproductions.flocking import run_and_measure
        from commflock.orchestrator.scenarios import resolve_scenario

        run_and_measure(resolve_scenario(row), log.parent)
    return log


@register("sec4.3.4", title="Agents gather only in the third quadrant around the goal (fig4.7 run)", ran_as="processes",
          thesis="§4.3.4: due to the constraint NF(k+1) < NF(k) - ε, the agents of Fig. 4.7 are distributed only in "
                 "the third quadrant around the goal.")
def sec4_3_4(out_dir: Path) -> ReproductionResult:
    tr = load_trajectories(_log_of("fig4.7", out_dir))
    goal = np.asarray(tr.scenario.agent_goal(0))
    final = tr.positions[-1]
    rel = final - goal
    third = (rel[:, 0] <= 0.0) & (rel[:, 1] <= 0.0)
    figures = {"agents": int(len(final)), "in_third_quadrant": int(third.sum()),
               "share": float(third.mean()), "largest_x_past_goal_m": float(rel[:, 0].max()),
               "largest_y_past_goal_m": float(rel[:, 1].max())}
    note = (f"after {int(tr.ticks[-1])} iterations {figures['in_third_quadrant']} of {figures['agents']} agents "
            f"are left of and below the goal (share {figures['share']:.0%}); farthest past it "
            f"{figures['largest_x_past_goal_m']:+.2f} m in x, {figures['largest_y_past_goal_m']:+.2f} m in y")
    parts = [bound("agents outside the third quadrant at the end", figures["agents"] - figures["in_third_quadrant"],
                   at_most=0)]
    return ReproductionResult(figures=figures, parts=parts, note=note)


def _epsilon(tr) -> float:
    p = tr.scenario.groups[0].settings.behavior
    return p.epsilon if p.epsilon is not None else 0.01 * p.d


@register("prop4.3.1", title="Safety of Algorithm 2: no collisions, every waypoint in its safe region (fig4.7 run)",
          ran_as="processes",
          thesis="Prop. 4.3.1: if all agents follow the Voronoi Flocking Algorithm there are no collisions with "
                 "obstacles or between agents (each waypoint lies in W = V_i ∩ L_i ∩ S_i).")
def prop4_3_1(out_dir: Path) -> ReproductionResult:
    log = _log_of("fig4.7", out_dir)
    tr = load_trajectories(log)
    checks = status_checks(log, _epsilon(tr))
    radius = tr.scenario.groups[0].radius_m
    closest = min(float(pdist(p).min()) for p in tr.positions)
    figures = {"contacts_agent_agent": tr.contacts[0], "contacts_agent_obstacle": tr.contacts[1],
               "min_center_distance_m": closest, "two_radii_m": 2 * radius, "min_gap_m": tr.min_gap_m,
               "steps": checks.steps, "waypoints_outside_region": checks.outside_region,
               "largest_outside_m": checks.largest_outside_m}
    parts = [
        bound("no collisions (contacts)", sum(tr.contacts), at_most=0),
        bound("smallest gap to a body or the map", tr.min_gap_m, at_least=0.0, unit="m"),
        bound("waypoints outside W", checks.outside_region, at_most=0),
    ]
    note = (f"{sum(tr.contacts)} contacts; closest centres {closest:.3f} m (2 r = {2 * radius:.2f} m); smallest gap "
            f"to a body or the map {tr.min_gap_m:.3f} m; {checks.outside_region} of {checks.steps} waypoints "
            f"outside their safe region (largest {checks.largest_outside_m:.1e} m)")
    return ReproductionResult(figures=figures, parts=parts, note=note)


@register("prop4.3.2", title="Goal convergence of Algorithm 2: NF falls by ε a step until no step is feasible (fig4.7 run)",
          ran_as="processes",
          thesis="Prop. 4.3.2: agents move towards the goal (NF decreases by more than ε at every step, (4.5)) until "
                 "(4.4)-(4.9) has no feasible solution for any agent.")
def prop4_3_2(out_dir: Path) -> ReproductionResult:
    log = _log_of("fig4.7", out_dir)
    tr = load_trajectories(log)
    eps = _epsilon(tr)
    checks = status_checks(log, eps)
    # the end state the proposition names: no agent has a feasible step left
    still_moving = sum(mode in ("moving", "mirrored") for mode in checks.last_mode.values())
    figures = {"epsilon_m": eps, "steps": checks.steps, "stayed": checks.stayed,
               "nf_violations": checks.nf_violations, "least_nf_decrease_m": checks.least_nf_decrease_m,
               "agents_moving_at_end": still_moving, "agents": len(checks.last_mode),
               "final_nf_max_m": float(np.nanmax(tr.nf[-1])), "initial_nf_max_m": float(np.nanmax(tr.nf[0]))}
    parts = [
        bound("planned steps failing NF(k+1) < NF(k) - ε (4.5)", checks.nf_violations, at_most=0),
        bound("agents with a feasible step at the run's end", still_moving, at_most=0),
    ]
    note = (f"{checks.nf_violations} of {checks.steps} steps planned without lowering NF by ε = {eps} m "
            f"(smallest planned decrease {checks.least_nf_decrease_m:.4f} m); {checks.stayed} statuses with no "
            f"feasible step, {still_moving} of {len(checks.last_mode)} agents still moving at the end; largest NF "
            f"{figures['initial_nf_max_m']:.1f} m at the start, {figures['final_nf_max_m']:.1f} m at the end")
    return ReproductionResult(figures=figures, parts=parts, note=note)


@register("thm4.4.1", title="Collision safety over real runs (formation fig4.14, flocking fig4.7)", ran_as="processes",
          thesis="Thm. 4.4.1: an agent moving on a straight line to the centroid of its Voronoi region (or, Remark 2, "
                 "to any waypoint inside it, at most R_max/2 away) collides with no other agent.")
def thm4_4_1(out_dir: Path) -> ReproductionResult:
    figures: dict[str, Any] = {}
    for row in ("fig4.14", "fig4.7"):
        tr = load_trajectories(_log_of(row, out_dir))
        radius = max(g.radius_m for g in tr.scenario.groups)
        figures[row] = {"ticks": int(tr.ticks[-1]), "min_center_distance_m": min(float(pdist(p).min())
                                                                                  for p in tr.positions),
                        "two_radii_m": 2 * radius, "contacts_agent_agent": tr.contacts[0]}
    parts = [p for row, v in figures.items() for p in (
        bound(f"{row}: agent-agent contacts", v["contacts_agent_agent"], at_most=0),
        bound(f"{row}: closest centres, at least 2 r", v["min_center_distance_m"], at_least=v["two_radii_m"],
              unit="m"))]
    note = "; ".join(f"{k}: closest centres {v['min_center_distance_m']:.3f} m over {v['ticks']} ticks "
                     f"(2 r = {v['two_radii_m']:.2f} m), {v['contacts_agent_agent']} contacts"
                     for k, v in figures.items())
    return ReproductionResult(figures=figures, parts=parts, note=note)
