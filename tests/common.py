"""Shared fixtures and helpers for the tests (real processes, loopback only)."""

from __future__ import annotations

import csv
from pathlib import Path

import psutil

from bus.scenario import Scenario, parse_scenario
from orchestrator.run import RunOptions, RunResult, run_scenario
from orchestrator.scenarios import resolve_scenario


def run(scenario: Scenario | str, out: Path, **overrides) -> RunResult:
    """Run a scenario (object or built-in name) quietly into ``out``."""
    if isinstance(scenario, str):
        scenario = resolve_scenario(scenario)
    if overrides:
        scenario = scenario.with_overrides(**overrides)
    return run_scenario(scenario, RunOptions(out_dir=out, quiet=True))


def processes_of_run(run_name: str) -> list[psutil.Process]:
    """Processes whose title names the run (``commflock <role> <id> run=<run>``)."""
    found = []
    for proc in psutil.process_iter(["cmdline"]):
        try:
            cmdline = " ".join(proc.info["cmdline"] or [])
        except (psutil.NoSuchProcess, psutil.AccessDenied):
            continue
        if f"run={run_name}" in cmdline:
            found.append(proc)
    return found


def read_trajectories(path: Path) -> list[dict]:
    with open(path) as fh:
        return list(csv.DictReader(fh))


def small_scenario(name: str = "six", *, agents: int = 6, ticks: int = 50, behavior: str = "hold",
                   extra: dict | None = None) -> Scenario:
    """A small open-field scenario of ``agents`` agents on a grid for ``ticks`` ticks."""
    data = {
        "name": name,
        "seed": 3,
        "duration_s": ticks * 0.1,
        "dt_s": 0.1,
        "world": {"bounds": [-6.0, -6.0, 6.0, 6.0]},
        "goal": {"position": [4.0, 4.0], "radius_m": 0.5},
        "groups": [{"count": agents, "behavior": behavior, "radius_m": 0.2,
                    "start": {"kind": "grid", "origin": [-3.0, -3.0], "spacing_m": 1.0, "columns": 3}}],
    }
    if extra:
        data.update(extra)
    return parse_scenario(data, source=f"test:{name}")


def open_client(endpoint: str, attempts: int = 300):
    """A zenoh client session, once the router at ``endpoint`` (a run's, in a subprocess) is up."""
    import zenoh

    from bus.session import BusConfig, zenoh_config

    conf = BusConfig(mode="client", connect=(endpoint,), extra=(("connect/timeout_ms", "200"),))
    for _ in range(attempts):
        try:
            return zenoh.open(zenoh_config(conf))
        except zenoh.ZError:
            continue
    raise AssertionError(f"no router at {endpoint}")
