"""Seed and parameter sweeps: one scenario run over seeds × swept values, one folder per run.

A sweep changes the scenario's TOML table, not the parsed :class:`~commflock.bus.scenario.Scenario`,
so every swept value goes through :func:`commflock.bus.scenario.parse_scenario` exactly as a value in
a file would; group params, which the parser passes through untouched, are then checked
by building each group's behavior as its agent process will, so a value the agents would
reject fails here, before any run starts, with a :class:`~commflock.bus.errors.ScenarioError`
naming the field. Each run's figures are :func:`commflock.orchestrator.experiments.reproductions.cars.car_figures`
(the world's contact counts, footprint checks, goal time), the same as the reproductions'.
"""

from __future__ import annotations

import difflib
import copy
import itertools
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Sequence

from commflock.bus.errors import CommflockError, ScenarioError
from commflock.bus.scenario import Scenario, parse_scenario
from commflock.bus.settings import group_param_names

__all__ = ["Setting", "SweepRun", "parse_setting", "apply_setting", "plan_sweep", "run_sweep"]


@dataclass(frozen=True)
class Setting:
    """One swept key and its values, in the order given.

    Attributes
    ----------
    key : str
        A params key of the groups (``reverse_budget``); ``groups.PATH`` for a field of
        every group's table (``groups.params.reverse_budget`` also where the scenario does
        not set it, ``groups.start.jitter_m``); or a field of the scenario table, dotted
        for nested tables (``duration_s``, ``world.ground_noise.position_std``).
    values : tuple
        TOML values (numbers, booleans, strings, arrays).
    """

    key: str
    values: tuple


@dataclass(frozen=True)
class SweepRun:
    """One run of a sweep: its folder name, seed, swept values and validated scenario."""

    label: str
    seed: int
    values: dict[str, Any]
    scenario: Scenario


def parse_setting(text: str) -> Setting:
    """Parse ``KEY=V1,V2,...`` (each value a TOML value; a bare word is a string).

    Commas inside brackets belong to an array value: ``noise=[0,0.1],[0,0.2]`` has two.

    Raises
    ------
    CommflockError
        If there is no ``=``, no key, or an empty value, naming the ``--set`` text.
    """
    key, eq, rest = text.partition("=")
    key = key.strip()
    if not eq or not key:
        raise CommflockError(f"--set {text!r}: expected KEY=V1,V2,... (e.g. reverse_budget=4,8,12)")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*", key):
        raise CommflockError(f"--set {text!r}: {key!r} is not a field name (letters, digits, _ and dots)")
    if key == "seed":
        raise CommflockError("--set seed=...: give the seeds with --seeds")
    parts = _split_top_level(rest)
    if not parts or any(not p for p in parts):
        raise CommflockError(f"--set {text!r}: field '{key}' has an empty value")
    return Setting(key, tuple(_toml_value(p) for p in parts))


def _split_top_level(text: str) -> list[str]:
    """Split on the commas that are not inside brackets or quotes."""
    parts, depth, quote, start = [], 0, "", 0
    for i, ch in enumerate(text):
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            parts.append(text[start:i].strip())
            start = i + 1
    parts.append(text[start:].strip())
    return parts


def _toml_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string, as `weight=linear`


def apply_setting(table: dict, key: str, value: Any, source: str) -> dict:
    """A copy of the scenario ``table`` with ``key`` set to ``value`` (see :class:`Setting`).

    Raises
    ------
    ScenarioError
        If ``key`` names no params key of any group and the path runs through a value
        that is not a table. (An unknown field is found by :func:`parse_scenario`.)
    """
    out = copy.deepcopy(table)
    groups = out.get("groups", [])
    if key.startswith("groups."):
        # a path inside every group's table: groups.params.reverse_budget, groups.start.jitter_m
        for i, g in enumerate(groups):
            _set_path(g, key.split(".")[1:], value, source, f"groups[{i}]")
        return out
    setting_groups = [g for g in groups if key in g.get("params", {})]
    if setting_groups:
        # a params key goes to every group that sets it (a mixed scenario's other groups keep theirs)
        for g in setting_groups:
            g["params"][key] = value
        return out
    _set_path(out, key.split("."), value, source, "")
    return out


def _set_path(node: dict, path: list[str], value: Any, source: str, where: str) -> None:
    """Set ``node[path[0]][path[1]]... = value``, making the tables on the way."""
    for part in path[:-1]:
        where = f"{where}.{part}" if where else part
        node = node.setdefault(part, {})
        if not isinstance(node, dict):
            raise ScenarioError(source, where, "--set: not a table")
    node[path[-1]] = value


def _check_key(table: dict, key: str, source: str) -> None:
    """Fail early on a plain key that is neither a group param nor a scenario field."""
    scenario_fields = set(table) | _TOP_LEVEL
    params = sorted({p for g in table.get("groups", []) for p in g.get("params", {})})
    if "." not in key and key not in scenario_fields and key not in params:
        known = set()
        for g in table.get("groups", []):
            if isinstance(g, dict):
                known |= group_param_names(str(g.get("behavior", "hold")), str(g.get("vehicle", "disc")))
        if key in known:
            hint = f"to add a group param the scenario does not set, write groups.params.{key}"
        else:
            near = difflib.get_close_matches(key, sorted(known | scenario_fields), n=1)
            hint = f"did you mean '{near[0]}'?" if near else "see docs/scenarios.md"
        raise ScenarioError(source, key, "--set: not a field of the scenario and not a params key of its groups "
                                         f"(they set: {', '.join(params) or 'none'}); {hint}")


#: top-level scalar fields of a scenario table (commflock.bus.scenario.parse_scenario reads them)
_TOP_LEVEL = {"name", "description", "duration_s", "dt_s", "mode", "deadline_s"}


def plan_sweep(table: dict, source: str, seeds: Sequence[int], settings: Sequence[Setting]) -> list[SweepRun]:
    """Every run of the sweep, validated: the cross product of the settings' values and the seeds.

    Runs are ordered by the settings' values (first setting outermost), seeds innermost.

    Raises
    ------
    ScenarioError
        If a setting's key or value is rejected by the scenario's checks or by the agents'
        behaviors, naming the field.
    CommflockError
        If there are no seeds, or a seed or key is given twice.
    """
    if not seeds:
        raise CommflockError("--seeds: give at least one seed")
    if len(set(seeds)) != len(seeds) or any(s < 0 for s in seeds):
        raise CommflockError(f"--seeds {' '.join(map(str, seeds))}: seeds must be distinct integers >= 0")
    keys = [s.key for s in settings]
    if len(set(keys)) != len(keys):
        raise CommflockError(f"--set: a key is given twice ({', '.join(keys)})")
    for s in settings:
        _check_key(table, s.key, source)
    runs = []
    for values in itertools.product(*(s.values for s in settings)):
        point = dict(zip(keys, values))
        data = table
        for key, value in point.items():
            data = apply_setting(data, key, value, source)
        scenario = parse_scenario(data, source=source)
        _check_behaviors(scenario, point)
        for seed in seeds:
            runs.append(SweepRun(_label(point, seed), int(seed), point, scenario.with_overrides(seed=int(seed))))
    return runs


def _check_behaviors(scenario: Scenario, point: dict[str, Any]) -> None:
    """Build the first agent of each group as its process will: group params are read there."""
    from commflock.agents.process import make_behavior

    first = 0
    data = scenario.to_dict()
    for index, group in enumerate(scenario.groups):
        try:
            make_behavior(first, data).initial_state()
        except (ValueError, TypeError, KeyError) as exc:
            swept = [k for k in point if k in group.params or k.startswith("groups.params.")]
            name = swept[0].removeprefix("groups.params.") if len(swept) == 1 else None
            field = f"groups[{index}].params" + (f".{name}" if name else "")
            problem = str(exc.args[0]) if exc.args else type(exc).__name__
            values = ", ".join(f"{k}={v!r}" for k, v in point.items())
            raise ScenarioError(scenario.source, field, f"{problem} (with --set {values})") from None
        first += group.count


def _label(point: dict[str, Any], seed: int) -> str:
    """A folder name: ``reverse_budget=8-seed1``; characters a path dislikes become ``_``."""
    parts = [f"{k.rsplit('.', 1)[-1]}={v}" for k, v in point.items()] + [f"seed{seed}"]
    return re.sub(r"[^A-Za-z0-9._=+-]", "_", "-".join(parts))


def run_sweep(runs: Sequence[SweepRun], out_dir: Path, *,
              on_run: Callable[[int, dict], None] | None = None) -> tuple[list[dict], bool]:
    """Run ``runs`` one after the other into ``out_dir/<label>/``; their rows and whether interrupted.

    A row holds the label, seed, swept values, ``status`` (``"ok"``, or ``"failed"``
    with ``error`` when the run did not start or ended before its planned ticks) and the figures of
    :func:`commflock.orchestrator.experiments.reproductions.cars.car_figures` plus ``wall_time_s`` and
    ``agents_alive_at_end``. ``on_run(i, row)`` is called after each run.
    """
    from commflock.orchestrator.experiments.reproductions.cars import car_figures
    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    rows: list[dict] = []
    for i, r in enumerate(runs):
        folder = Path(out_dir) / r.label
        row: dict[str, Any] = {"label": r.label, "seed": r.seed, "values": r.values, "out_dir": str(folder)}
        try:
            result = run_scenario(r.scenario, RunOptions(out_dir=folder, quiet=True))
        except (CommflockError, RuntimeError, OSError) as exc:
            row.update(status="failed", error=str(exc))
        else:
            if result.interrupted:
                return rows, True
            s = result.summary
            if result.exit_status != 0:  # ended early: its figures would describe a part of the run
                row.update(status="failed", error=f"{s['ended']['reason']}: {s['ended']['detail']}")
                rows.append(row)
                if on_run is not None:
                    on_run(i, row)
                continue
            figures = car_figures(r.scenario, folder, s)
            # JSON has no inf: a run with nothing to measure (no regions, one agent) has None
            figures = {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in figures.items()}
            row.update(status="ok", **figures, wall_time_s=s["wall_time_s"],
                       agents_alive_at_end=s["agents"]["alive_at_end"])
        rows.append(row)
        if on_run is not None:
            on_run(i, row)
    return rows, False
