"""Cars under two-level control (§4.4.4, §4.5): Figs. 4.16, 4.20 and 4.21 as swarm runs."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from commflock.orchestrator.logs.car_pace import car_pace, scenario_route_m
from commflock.orchestrator.logs.checks import footprint_report
from commflock.orchestrator.logs.flock_metrics import convergence_tick, load_trajectories, nearest_neighbour_stats
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.verdict import Part, about, bound, printed, printed_over, qualitative

__all__ = ["run_cars", "car_figures", "implied_speed"]


def run_cars(name: str, out_dir: Path, **overrides) -> dict:
    """Run a built-in car scenario; contacts, footprint checks, goal time, spacing.

    ``footprint_violations`` counts every footprint check outside the last published
    region (not only the first few reported); ``goal_reached_s`` is the first time every
    car is within the goal radius, None when that never happened in the run; ``route_m``
    is the map's route from the starts to the goal and ``mean_speed_m_s`` the cars' mean
    speed to the goal (:mod:`commflock.orchestrator.logs.car_pace`).
    """
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(name).with_overrides(**overrides)
    summary = run_scenario(scenario, RunOptions(out_dir=out_dir, quiet=True)).summary
    return car_figures(scenario, out_dir, summary)


def car_figures(scenario, out_dir: Path, summary: dict) -> dict:
    """The figures of :func:`run_cars` from a finished run's folder."""
    tr = load_trajectories(out_dir / "log.mcap")
    report = footprint_report(out_dir / "log.mcap")
    goal = scenario.agent_goal(0)
    k = convergence_tick(tr, scenario.goal.radius_m, goal) if goal else None
    nn = nearest_neighbour_stats(tr.positions[-1])
    at_goal = 0
    if goal:
        at_goal = int(np.sum(np.hypot(*(tr.positions[-1][:, :2] - np.asarray(goal)).T) <= scenario.goal.radius_m))
    pace = car_pace(tr.positions, scenario.dt_s, goal, scenario.goal.radius_m) if goal else None
    return {
        "log": str(out_dir / "log.mcap"), "duration_s": scenario.duration_s,
        "route_m": scenario_route_m(scenario) if goal else None,
        "mean_speed_m_s": pace.mean_speed_m_s if pace else None,
        "arrival_s": [None if np.isnan(a) else round(float(a), 1) for a in pace.arrival_s] if pace else None,
        "contacts_agent_agent": tr.contacts[0], "contacts_agent_obstacle": tr.contacts[1],
        "min_gap_m": tr.min_gap_m, "footprint_checks": report.checks, "footprint_violations": report.violations,
        "footprint_worst_margin_m": report.worst_m,
        "goal_reached_s": None if k is None else k * scenario.dt_s,
        "at_goal_at_end": at_goal, "agents": scenario.agent_count,
        "final_nn_mean_m": nn[0], "final_nn_std_m": nn[1],
        "travel_m": float(np.linalg.norm(tr.positions[-1].mean(0) - tr.positions[0].mean(0))),
        "real_time_factor": summary["real_time_factor"],
    }


def _contacts(m: dict) -> int:
    return m["contacts_agent_agent"] + m["contacts_agent_obstacle"]


def _safety_note(m: dict) -> str:
    """Contacts (the world's count) and footprint checks, each said for what it is."""
    contacts = (f"{m['contacts_agent_agent']} car-car and {m['contacts_agent_obstacle']} car-obstacle contacts"
                if _contacts(m) else "no contacts")
    return (f"{contacts}; {m['footprint_violations']} of {m['footprint_checks']} footprint checks outside the "
            f"safe region")


def _arrival_note(m: dict, thesis_s: float, band_s: float | None = None) -> str:
    """When the cars arrived; with ``band_s`` [s] also the first, the median and how many
    cars arrived within it (the part's upper bound)."""
    t = m["goal_reached_s"]
    if t is None:
        note = (f"{m['at_goal_at_end']} of {m['agents']} at the goal at the end of the {m['duration_s']:.0f} s "
                f"run, not all (thesis: all after {thesis_s:.0f} s)")
    else:
        note = f"all at the goal after {t:.0f} s (thesis {thesis_s:.0f} s, x{t / thesis_s:.2f})"
    arrivals = [a for a in (m.get("arrival_s") or []) if a is not None]
    if band_s is not None and arrivals:
        within = sum(a <= band_s for a in arrivals)
        note += (f"; the first car after {min(arrivals):.0f} s, the median {np.median(arrivals):.0f} s, "
                 f"{within} of {m['agents']} within {band_s:.0f} s")
    return note


def _safety_parts(m: dict, label: str = "") -> list[Part]:
    """No collisions, and every footprint inside its car's safe region (§4.4.4's two levels)."""
    return [bound(f"{label}no collisions (contacts)", _contacts(m), at_most=0),
            bound(f"{label}footprints outside the safe region (checks)", m["footprint_violations"], at_most=0)]


def implied_speed(name: str, route_m: float, thesis_s: str, ours: float | None) -> Part:
    """The speed a printed time implies over our route: ``route_m / thesis_s`` [m/s].

    The thesis gives the time (``thesis_s`` seconds, printed to its last digit), not a
    speed; the band is the route over the time's band (± half its last digit).

    >>> p = implied_speed("mean speed", 873.0, "165", 5.0)
    >>> round(p.thesis, 3), round(p.lo, 3), round(p.hi, 3), p.holds
    (5.291, 5.275, 5.307, False)
    """
    return printed_over(name, route_m, thesis_s, ours, what=f"s over the route {route_m:.0f} m", unit="m/s")


def _pace_note(m: dict, thesis_s: float) -> str:
    if m["route_m"] is None or m["mean_speed_m_s"] is None or not np.isfinite(m["mean_speed_m_s"]):
        return "no car reached the goal"
    return (f"mean speed {m['mean_speed_m_s']:.2f} m/s over the {m['route_m']:.0f} m route (the thesis's "
            f"{thesis_s:.0f} s imply {m['route_m'] / thesis_s:.2f} m/s)")


def _snap(m: dict, out_dir: Path, rid: str, title: str) -> None:
    from commflock.orchestrator.views.render import render_log

    render_log(Path(m["log"]), out_dir / f"{rid}.png")


@register("fig4.16", title="13 kinematic cars in formation through a labyrinth (two-level control)",
          ran_as="processes",
          thesis="Fig. 4.16, §4.4.4: steered by the linear weight (4.14), d = 5 m, at most 1 m/s, with waypoint "
                 "noise, the cars sometimes park to turn inside their regions; the trajectory takes about 2.5 min.")
def fig4_16(out_dir: Path) -> ReproductionResult:
    return _arrival_run("fig4.16", out_dir, about("time to the exit", 150.0, None, unit="s"),
                        "{arrival} (the goal: the labyrinth's exit)")


def _arrival_run(rid: str, out_dir: Path, time_part: Part, arrival: str, *, speed_from: str | None = None,
                 ) -> ReproductionResult:
    """One seeded run of scenario ``rid``, judged by its arrival time against ``time_part``
    (its ``ours`` filled in here) and its safety; ``arrival`` frames the arrival note.
    With ``speed_from`` (the thesis's printed time [s]) the cars' mean speed is also
    judged against what that time implies over the route (:func:`implied_speed`)."""
    m = run_cars(rid, out_dir / f"{rid}-run")
    _snap(m, out_dir, rid, rid)
    arrived = _arrival_note(m, time_part.thesis, time_part.hi)
    if speed_from is not None:
        arrived = f"{arrived}, {_pace_note(m, float(speed_from))}"
    note = f"{arrival.format(arrival=arrived)}; {_safety_note(m)}"
    parts = [replace(time_part, ours=m["goal_reached_s"])]
    if speed_from is not None:
        parts.append(implied_speed("mean speed to the goal", m["route_m"], speed_from, m["mean_speed_m_s"]))
    parts += _safety_parts(m)
    return ReproductionResult(figures=m, parts=parts, note=note)


@register("fig4.20", title="10 dynamic cars over a narrow bridge to the goal (yielding on)", ran_as="processes",
          thesis="Fig. 4.20, §4.5.3: ten cars from start A cross the bridge at C and reach the goal after "
                 "2 min 45 s, no collisions, never all standing still.")
def fig4_20(out_dir: Path) -> ReproductionResult:
    m = run_cars("fig4.20", out_dir / "fig4.20-run")
    off = run_cars("fig4.20-noyield", out_dir / "fig4.20-noyield")
    _snap(m, out_dir, "fig4.20", "fig4.20")
    note = (f"yielding on: {_arrival_note(m, 165.0)}, {_pace_note(m, 165.0)}; {_safety_note(m)}. Yielding off: "
            f"{_arrival_note(off, 165.0)}, {_pace_note(off, 165.0)}; {_safety_note(off)}")
    # "2 min 45 s" is printed to the second.
    parts = [printed("yielding on: time to the goal", "165", m["goal_reached_s"], unit="s"),
             implied_speed("yielding on: mean speed to the goal", m["route_m"], "165", m["mean_speed_m_s"]),
             *_safety_parts(m, "yielding on: "), *_safety_parts(off, "yielding off: ")]
    return ReproductionResult(figures={"yielding": m, "no_yielding": off}, parts=parts, note=note)


@register("fig4.20-ground", title="fig4.20 on uneven ground: cars designed for the ground they drive on (§4.5.2)",
          ran_as="processes",
          thesis="§4.5.2-4.5.3: the Fenix surface is modelled as uneven ground, which adds noise to each car's position "
                 "and heading; on it the ten cars of Fig. 4.20 reach the goal after 2 min 45 s, no collisions.")
def fig4_20_ground(out_dir: Path) -> ReproductionResult:
    return _arrival_run("fig4.20-ground", out_dir, printed("time to the goal", "165", None, unit="s"),
                        "ground noise 0.02 m and 0.005 rad per sqrt(m) driven, seed 2: {arrival}",
                        speed_from="165")


@register("fig4.21", title="20 dynamic cars in loose formation: long vs short planning period (§4.5.3)",
          ran_as="processes",
          thesis="Fig. 4.21, §4.5.3: with long planning intervals the cars reach their waypoints and stay well "
                 "collected; short intervals smooth the motion but disturb the formation.")
def fig4_21(out_dir: Path) -> ReproductionResult:
    long = run_cars("fig4.21", out_dir / "fig4.21-long")
    short = run_cars("fig4.21-short", out_dir / "fig4.21-short")
    _snap(long, out_dir, "fig4.21", "fig4.21")
    figures = {"long_4s": long, "short_0.5s": short}
    spread = short["final_nn_std_m"] > long["final_nn_std_m"]
    parts = [
        qualitative("short intervals disturb the formation", "spacing std, 0.5 s / 4 s planning",
                    short["final_nn_std_m"] / long["final_nn_std_m"], at_least=1.0 + 0.2,
                    why="more spread than with 4 s by more than an 'about' band (20 %)"),
        *_safety_parts(long, "4 s: "), *_safety_parts(short, "0.5 s: "),
    ]
    note = (f"nearest-neighbour spacing {long['final_nn_mean_m']:.1f} ± {long['final_nn_std_m']:.1f} m with 4 s "
            f"planning vs {short['final_nn_mean_m']:.1f} ± {short['final_nn_std_m']:.1f} m with 0.5 s "
            f"({'the short period disturbs the formation' if spread else 'the short period does not disturb it more'}"
            "); "
            f"4 s: {_safety_note(long)}; 0.5 s: {_safety_note(short)}")
    return ReproductionResult(figures=figures, parts=parts, note=note)
