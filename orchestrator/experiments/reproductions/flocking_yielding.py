"""Deadlock yielding (§4.3.3) on a course where agents block each other: runs of the swarm.

The course is ``yield-pairs``: six agents in three pairs abreast, mirrored about a gap one
body wide, so that the front pair blocks its mouth as in Fig. 4.6a. Three runs of it
are compared: without yielding, with the thesis's trigger alone (a step that raises NF
while a lower id is in range, ``yield_on_stall = false``) and with the project's stall
trigger as well (a blocked agent yields too, the default ``yield_on_stall = true``).
The yielding row also runs the course at the smaller ε of :data:`EPSILON_STEPS`, without
yielding and with the thesis's trigger, to show where its no-yield blocking sets in.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from commflock.agents.flocking.behavior import group_flocking_params
from commflock.bus.scenario import Scenario
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register
from commflock.orchestrator.experiments.reproductions.flocking import measure_run, run_and_measure
from commflock.orchestrator.experiments.reproductions.flocking_props import blocked_iterations
from commflock.orchestrator.experiments.verdict import ABOUT_RELATIVE, about, about_ratio, bound, qualitative
from commflock.orchestrator.logs.flock_metrics import load_trajectories

__all__ = ["EPSILON_STEPS", "YIELD_COURSE", "epsilon_table_text", "yield_variant"]

#: the built-in scenario both yielding rows run
YIELD_COURSE = "yield-pairs"

#: the thesis's iterations to goal convergence without and with yielding (§4.3.3, "approximately")
THESIS_OFF, THESIS_ON = 500, 200

#: ε below the course's own at which the yielding row measures both counts [m]: about the
#: tracking errors' size the blocking sets in (0.010 m passes, 0.011 m blocks)
EPSILON_STEPS = (0.010, 0.0105, 0.011)

_VARIANTS = {
    "off": {"yielding": False},
    "thesis": {"yielding": True, "yield_on_stall": False},
    "stall": {"yielding": True, "yield_on_stall": True},
}


def yield_variant(scenario: Scenario, variant: str, *, epsilon: float | None = None) -> Scenario:
    """``scenario`` with yielding ``"off"``, the ``"thesis"`` trigger alone, or the ``"stall"`` trigger too.

    ``epsilon`` [m], when given, replaces the group's ε of constraint (4.5).
    """
    group = scenario.groups[0]
    eps = {} if epsilon is None else {"epsilon": float(epsilon)}
    return replace(scenario, groups=(replace(group, params={**group.params, **_VARIANTS[variant], **eps}),))


def _measure(variant: str, out_dir: Path, *, epsilon: float | None = None) -> dict[str, Any]:
    """Run the course in ``variant`` (reusing a run already in ``out_dir``) and measure it."""
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario(YIELD_COURSE)
    run_dir = out_dir / (f"{YIELD_COURSE}-{variant}" if epsilon is None else f"{YIELD_COURSE}-{variant}-eps{epsilon:g}")
    scenario = yield_variant(base, variant, epsilon=epsilon)
    log = run_dir / "log.mcap"
    m = measure_run(scenario, log) if log.exists() else run_and_measure(scenario, run_dir)
    tr = load_trajectories(Path(m["log"]))
    goal = np.asarray(base.agent_goal(0))
    m["through_at_end"] = int((np.hypot(*(tr.positions[-1] - goal).T) <= base.goal.radius_m).sum())
    m["moved_last_half_m"] = float(np.abs(tr.positions[-1] - tr.positions[len(tr.positions) // 2]).max())
    u_max = group_flocking_params(scenario.groups[0], scenario.dt_s).u_max
    m["stuck_iterations"], m["longest_stuck"] = blocked_iterations(np.asarray(tr.positions), base.agent_goal(0),
                                                                   base.goal.radius_m, u_max)
    m["ticks"] = base.ticks
    m["agents"] = base.agent_count
    m["epsilon_m"] = group_flocking_params(scenario.groups[0], scenario.dt_s).epsilon
    return m


def epsilon_table_text(rows: list[dict[str, Any]]) -> str:
    """``rows`` (``epsilon_m``, ``off``, ``thesis``: converged ticks or None) as one line of text.

    Examples
    --------
    >>> epsilon_table_text([{"epsilon_m": 0.01, "off": 130, "thesis": 120}, {"epsilon_m": 0.03, "off": None, "thesis": 172}])
    'ε 0.01 m: 130 / 120, ε 0.03 m: never / 172'
    """
    def tick(k: int | None) -> str:
        return "never" if k is None else str(k)

    return ", ".join(f"ε {r['epsilon_m']:g} m: {tick(r['off'])} / {tick(r['thesis'])}" for r in rows)


def _transition_text(rows: list[dict[str, Any]]) -> str:
    """Where along ``rows`` (ascending ε) the no-yield count turns into 'never', and whether one is near ~500."""
    lo, hi = (1 - ABOUT_RELATIVE) * THESIS_OFF, (1 + ABOUT_RELATIVE) * THESIS_OFF
    near = [r for r in rows if r["off"] is not None and lo <= r["off"] <= hi]
    first_never = next((i for i, r in enumerate(rows) if r["off"] is None), None)
    if first_never is None or first_never == 0:
        jump = "no jump to 'never' among these ε"
    else:
        a, b = rows[first_never - 1], rows[first_never]
        jump = (f"the no-yield count jumps from {a['off']} at ε {a['epsilon_m']:g} m to never at "
                f"{b['epsilon_m']:g} m")
    return jump + ("; none of these ε gives a blocking that resolves near the thesis's ~500" if not near else
                   f"; ε {near[0]['epsilon_m']:g} m gives {near[0]['off']}, near the thesis's ~500")


def _epsilon_table(out_dir: Path, off: dict[str, Any], on: dict[str, Any]) -> list[dict[str, Any]]:
    """Both counts at each ε of :data:`EPSILON_STEPS` and at the course's own (the runs ``off``, ``on``)."""
    rows = []
    for eps in EPSILON_STEPS:
        a, b = _measure("off", out_dir, epsilon=eps), _measure("thesis", out_dir, epsilon=eps)
        rows.append({"epsilon_m": eps, "off": a["converged_tick"], "thesis": b["converged_tick"],
                     "off_moved_last_half_m": a["moved_last_half_m"]})
    rows.append({"epsilon_m": off["epsilon_m"], "off": off["converged_tick"], "thesis": on["converged_tick"],
                 "off_moved_last_half_m": off["moved_last_half_m"]})
    return rows


def _counts(off: dict[str, Any], on: dict[str, Any]) -> tuple[str, float | None]:
    """The two counts as text and their ratio (None when either run never converged)."""
    a, b = off["converged_tick"], on["converged_tick"]
    text_a = str(a) if a is not None else f"never within {off['ticks']} ({off['through_at_end']} of {off['agents']} at the goal)"
    text_b = str(b) if b is not None else f"never within {on['ticks']}"
    return f"{text_a} -> {text_b}", (a / b if a is not None and b is not None else None)


_KEEP = ("converged_tick", "through_at_end", "moved_last_half_m", "stuck_iterations", "longest_stuck",
         "contacts_agent_agent", "contacts_agent_obstacle", "min_gap_m")

#: the blocking yielding removes costs about THESIS_OFF - THESIS_ON iterations; the about band's low end
_BLOCKING_BAR = (1 - 0.2) * (THESIS_OFF - THESIS_ON)


def _saved(off: dict[str, Any], on: dict[str, Any]) -> int | None:
    """Iterations ``on`` saved over ``off``; a run that never converged counts as its length (a lower bound)."""
    if on["converged_tick"] is None:
        return None
    return (off["converged_tick"] if off["converged_tick"] is not None else off["ticks"]) - on["converged_tick"]


def _contacts(*runs: dict[str, Any]) -> int:
    return sum(v["contacts_agent_agent"] + v["contacts_agent_obstacle"] for v in runs)


@register("yielding", title="Deadlock yielding with the thesis's trigger (§4.3.3): iterations with and without",
          ran_as="processes",
          thesis="§4.3.3: a step that raises NF near a lower-id neighbour makes the agent stand still while the "
                 "others take 95 % towards it; under the conditions of Fig. 4.7 yielding decreased the iterations "
                 f"to goal convergence approximately from 500 to 200 (run here on the {YIELD_COURSE} course).")
def yielding(out_dir: Path) -> ReproductionResult:
    off, on = _measure("off", out_dir), _measure("thesis", out_dir)
    counts, ratio = _counts(off, on)
    blocked = off["converged_tick"] is None and off["moved_last_half_m"] < 1e-3
    table = _epsilon_table(out_dir, off, on)
    figures = {"off": {k: off[k] for k in _KEEP}, "thesis_trigger": {k: on[k] for k in _KEEP},
               "ratio_off_over_on": ratio, "thesis_ratio": THESIS_OFF / THESIS_ON, "epsilon_table": table}
    a, b = off["converged_tick"], on["converged_tick"]
    parts = [
        qualitative("without yielding agents block each other", "iterations with an agent outside the goal stuck "
                    "(step < u_max/10)", off["stuck_iterations"], at_least=_BLOCKING_BAR,
                    why=f"the blocking yielding removes costs about {THESIS_OFF} - {THESIS_ON} iterations "
                        "(the about band's low end)"),
        about("iterations to goal convergence without yielding", THESIS_OFF, a),
        about("iterations to goal convergence with yielding", THESIS_ON, b),
        about_ratio("iterations without / with yielding", THESIS_OFF, THESIS_ON, ratio),
        # "decreased": at least one iteration fewer with yielding, as stated
        bound("yielding decreases the iterations (iterations saved)", _saved(off, on), at_least=1,
              thesis=THESIS_OFF - THESIS_ON),
        bound("no collisions (contacts, both runs)", _contacts(off, on), at_most=0),
    ]
    note = (f"{YIELD_COURSE}: {counts} iterations without / with yielding (thesis ~{THESIS_OFF} -> ~{THESIS_ON}, "
            f"ratio {THESIS_OFF / THESIS_ON:.1f}; ours {'undefined' if ratio is None else f'{ratio:.2f}'}); "
            + ("without yielding two agents block the gap's mouth for good (nobody moves in the run's second half), "
               "so the blocking is permanent where the thesis's resolved slowly; " if blocked else "")
            + f"stuck (an agent outside the goal stepping under u_max/10) in {off['stuck_iterations']} iterations "
              f"without yielding (longest run {off['longest_stuck']}), {on['stuck_iterations']} with "
              f"(longest {on['longest_stuck']}); "
            + f"{'no contacts' if _contacts(off, on) == 0 else 'CONTACTS'}; "
            + f"iterations without / with the thesis's trigger over ε: {epsilon_table_text(table)} "
              "(no-yield 'never': nobody moves in the run's second half"
            + ("" if all(r["off"] is not None or r["off_moved_last_half_m"] < 1e-3 for r in table) else ", BUT SOME DO")
            + "); " + _transition_text(table)
            + (f"; yielding drops (4.5), so ε does not enter the thesis-trigger run: {table[0]['thesis']} at every ε"
               if len({r["thesis"] for r in table}) == 1 else ""))
    return ReproductionResult(figures=figures, parts=parts, note=note)


@register("yielding-stall", title="Deadlock yielding with the project's stall trigger too (extension of §4.3.3)",
          ran_as="processes", extension=True,
          thesis="Not in the thesis: a blocked agent (a step under u_max/10 that fails to lower NF by ε) also "
                 "yields, stepping back first; it resolves blockings the thesis's trigger cannot see, as in "
                 "Fig. 4.6a nobody moves.")
def yielding_stall(out_dir: Path) -> ReproductionResult:
    off, thesis, stall = _measure("off", out_dir), _measure("thesis", out_dir), _measure("stall", out_dir)
    counts, ratio = _counts(off, stall)
    figures = {"off": {k: off[k] for k in _KEEP}, "stall_trigger": {k: stall[k] for k in _KEEP},
               "thesis_trigger_converged_tick": thesis["converged_tick"], "ratio_off_over_on": ratio}
    parts = [
        bound("stall trigger: agents at the goal at the end", stall["through_at_end"], at_least=stall["agents"]),
        qualitative("stall trigger: faster than without yielding", "iterations saved over no yielding",
                    _saved(off, stall), at_least=1, why="resolving a blocking saves iterations"),
        bound("no collisions (contacts, three runs)", _contacts(off, thesis, stall), at_most=0),
    ]
    note = (f"{YIELD_COURSE}: {counts} iterations without / with the stall trigger (thesis's trigger alone: "
            f"{thesis['converged_tick']}); {'no contacts' if _contacts(off, thesis, stall) == 0 else 'CONTACTS'}; "
            "row fig4.6 has the two-agent blocking that only this trigger resolves")
    return ReproductionResult(figures=figures, parts=parts, note=note)
