"""Shared fixtures and helpers for the tests (real processes, loopback only)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
import threading
from pathlib import Path

import psutil

from commflock.bus import keys
from commflock.bus.messages import Clock, decode_as
from commflock.bus.scenario import Scenario, parse_scenario
from commflock.bus.session import free_loopback_endpoint
from commflock.orchestrator.runtime.run import RunOptions, RunResult, run_scenario
from commflock.orchestrator.scenarios import resolve_scenario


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


SITES_TOML = (
    'name = "sites"\nseed = 3\nduration_s = 3.0\n[world]\nbounds = [-6.0, -6.0, 6.0, 6.0]\n'
    '[goal]\nposition = [4.0, 4.0]\nradius_m = 0.5\n[[groups]]\ncount = 6\nbehavior = "goto"\n'
    'radius_m = 0.2\nstart = { kind = "grid", origin = [-3.0, -3.0], spacing_m = 1.0, columns = 3 }\n')


def sites_scenario(folder: Path) -> tuple[Scenario, Path]:
    """Six 'goto' agents for runs across routers: the scenario and the file remote agents load."""
    from commflock.bus.scenario import load_scenario_file

    path = folder / "sites.toml"
    path.write_text(SITES_TOML)
    return load_scenario_file(path), path


def open_client(endpoint: str, attempts: int = 300):
    """A zenoh client session, once the router at ``endpoint`` (a run's, in a subprocess) is up."""
    import zenoh

    from commflock.bus.session import BusConfig, zenoh_config

    conf = BusConfig(mode="client", connect=(endpoint,), extra=(("connect/timeout_ms", "200"),))
    for _ in range(attempts):
        try:
            return zenoh.open(zenoh_config(conf))
        except zenoh.ZError:
            continue
    raise AssertionError(f"no router at {endpoint}")


def start_cli_run(tmp_path: Path, text: str, run_name: str):
    """Start ``commflock run`` on scenario ``text`` in a subprocess; return it and its router endpoint."""
    path = tmp_path / "s.toml"
    path.write_text(text)
    endpoint = free_loopback_endpoint()
    env = {**os.environ, "COMMFLOCK_STATE_DIR": str(tmp_path / "state")}
    proc = subprocess.Popen([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(path), "--quiet", "--listen",
                             endpoint, "--run-name", run_name, "--out", str(tmp_path / "out")],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    return proc, endpoint


def wait_tick(session, run_name: str, k: int) -> None:
    """Block until the run's clock reaches tick ``k`` (60 s at most)."""
    seen = threading.Event()
    sub = session.declare_subscriber(keys.clock(run_name), lambda s: decode_as(
        s.payload.to_bytes(), Clock).k >= k and seen.set())
    assert seen.wait(60), f"tick {k} never came"
    sub.undeclare()
