"""§4.5.3: fig4.20's cars started from different positions around the world.

The thesis "tried starting the group from different positions around the world and the
obstacle avoidance worked well, except for some rare cases" of cars waiting long at the
bridge. :data:`START_SETS` are five such positions on every side of the ditches: the
thesis's A (south of the long ditch, through the bridge), south-east (round the east end
of the ditch or over the bridge), west and east (past the ditch's ends) and north-west
(no ditch between it and the goal). Each is fig4.20 with only its start moved (the same
10 cars lined up ten metres apart); the reproduction returns one row per start set.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

from commflock.bus.scenario import Scenario
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.verdict import bound, qualitative
from commflock.orchestrator.logs.car_pace import scenario_route_m

__all__ = ["START_SETS", "START_TABLE_HEADER", "start_set_scenario", "start_table_row", "run_start_sets"]

#: name -> origin [m] of the 5 x 2 grid at 10 m (the first car; the others to its east and north)
START_SETS: dict[str, tuple[float, float]] = {
    "A": (820.0, 600.0),
    "south-east": (1500.0, 450.0),
    "west": (150.0, 1150.0),
    "east": (1820.0, 990.0),
    "north-west": (350.0, 1750.0),
}

START_TABLE_HEADER = ("start", "origin_x_m", "origin_y_m", "route_m", "all_through", "at_goal", "time_s",
                      "mean_speed_m_s", "contacts", "footprints_outside", "footprint_checks")


def start_set_scenario(base: Scenario, origin: tuple[float, float]) -> Scenario:
    """``base`` with its (single) group's start grid moved to ``origin`` [m]."""
    (group,) = base.groups
    moved = replace(group, start=replace(group.start, origin=(float(origin[0]), float(origin[1]))))
    return replace(base, groups=(moved,))


def start_table_row(name: str, origin: tuple[float, float], route_m: float, figures: dict[str, Any]) -> tuple:
    """One row of the start-set table from a run's :func:`commflock.orchestrator.experiments.reproductions.cars.car_figures`."""
    t = figures["goal_reached_s"]
    return (name, origin[0], origin[1], round(route_m, 1), t is not None, figures["at_goal_at_end"],
            None if t is None else round(t, 1), round(figures["mean_speed_m_s"], 2),
            figures["contacts_agent_agent"] + figures["contacts_agent_obstacle"], figures["footprint_violations"],
            figures["footprint_checks"])


def run_start_sets(out_dir: Path, *, base: str = "fig4.20", names: tuple[str, ...] | None = None,
                   duration_s: float | None = None) -> list[tuple]:
    """Run ``base`` from each start set (all of :data:`START_SETS` unless ``names``); the table's rows.

    ``duration_s`` [s] shortens the runs (the scenario's own by default).
    """
    from commflock.orchestrator.experiments.reproductions.cars import car_figures
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario
    from commflock.bus.scenario_checks import check_scenario

    rows = []
    for name in names or tuple(START_SETS):
        origin = START_SETS[name]
        scenario = start_set_scenario(resolve_scenario(base).with_overrides(duration_s=duration_s), origin)
        check_scenario(scenario)
        run_dir = out_dir / f"{base}-start-{name}"
        summary = run_scenario(scenario, RunOptions(out_dir=run_dir, quiet=True)).summary
        rows.append(start_table_row(name, origin, scenario_route_m(scenario), car_figures(scenario, run_dir, summary)))
    return rows


@register("sec4.5.3-starts", title="fig4.20's ten cars from five start sets around the world (§4.5.3)",
          ran_as="processes",
          thesis="Started from different positions around the world the obstacle avoidance worked well, except "
                 "for rare cases of cars waiting long for their turn at a narrow bridge.")
def sec4_5_3_starts(out_dir: Path) -> ReproductionResult:
    rows = run_start_sets(out_dir)
    through = [r for r in rows if r[4]]
    note = (f"{len(through)} of {len(rows)} start sets all at the goal "
            f"({', '.join(f'{r[0]} {r[6]:.0f} s' for r in through) or 'none'}); "
            f"{sum(r[8] for r in rows)} contacts and {sum(r[9] for r in rows)} footprints outside their region "
            f"over all runs")
    n = len(rows)
    parts = [
        qualitative("worked well from every side", "share of start sets with every car at the goal",
                    len(through) / n, at_least=(n - 1) / n,
                    why=f"'worked well, except for some rare cases': at most one of the {n} start sets short"),
        bound("no collisions (contacts, all start sets)", sum(r[8] for r in rows), at_most=0),
        bound("footprints outside the safe region (checks, all start sets)", sum(r[9] for r in rows), at_most=0),
    ]
    figures = {"rows": [dict(zip(START_TABLE_HEADER, r)) for r in rows]}
    return ReproductionResult(figures=figures, parts=parts, note=note, csv_header=START_TABLE_HEADER,
                              csv_rows=rows)
