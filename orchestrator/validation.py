"""The one check of a scenario before a run: what ``commflock validate`` and every run call.

A scenario that passes can be launched: its fields parse (:func:`commflock.bus.scenario.parse_scenario`),
the scenario as a whole holds together (:func:`commflock.bus.scenario_checks.check_scenario`: names,
ticks, the agent cap, map, goals, starts, fault targets), and each group's behavior accepts
it (:func:`commflock.agents.behavior.prepare_run`: the behavior exists and is one, has the
goal it needs, and its own ``prepare`` finds nothing wrong, e.g. a goal walled off on its
navigation grid). The behaviors' ``prepare`` builds what the agents will load (the
navigation functions, into their cache), so validating first costs a run nothing.
"""

from __future__ import annotations

from commflock.bus.errors import CommflockError
from commflock.bus.keys import validate_run_name
from commflock.bus.scenario import Scenario
from commflock.bus.scenario_checks import check_scenario

__all__ = ["validate_for_run"]


def validate_for_run(scenario: Scenario, *, run_name: str | None = None, cache_dir: str | None = None) -> None:
    """Raise if ``scenario`` (overrides applied) cannot be run; build what its behaviors prepare.

    Parameters
    ----------
    scenario : Scenario
        The scenario as it will run.
    run_name : str, optional
        The run's name on the bus, if one is given (``--run-name``).
    cache_dir : str, optional
        The behaviors' cache folder (default: theirs, as the agents use).

    Raises
    ------
    ScenarioError
        Naming the file, the dotted field and the problem.
    CommflockError
        For a run name that is not one.
    """
    from commflock.agents.behavior import prepare_run

    if run_name is not None:
        try:
            validate_run_name(run_name)
        except ValueError as exc:
            raise CommflockError(f"--run-name: {exc}") from None
    check_scenario(scenario)
    prepare_run(scenario, cache_dir)
