"""Shared fixtures and helpers of the unit and integration tests (real processes, loopback only)."""

from __future__ import annotations

import copy
import csv
import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import psutil
import pytest
from shapely.geometry import Polygon, box

from commflock.agents.geometry import navigation_cache as navcache
from commflock.agents.geometry.navigation import NavigationFunction, cache_key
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


def run_login(state: Path, run_name: str, identity: str = "operator") -> tuple[tuple[str, str], ...] | None:
    """The zenoh login of ``identity`` in a live run of this user's on a closed bus, read
    from the run's credentials (listed in ``state``); None while the run is not listed yet."""
    import json

    from commflock.bus.security import read_password_file, usrpwd_client_settings

    listing = Path(state) / "runs" / f"{run_name}.json"
    try:
        info = json.loads(listing.read_text())
    except (OSError, ValueError):
        return None
    if not info.get("endpoints"):  # listed before its router opened
        return None
    folder = info.get("credentials")
    if not folder:  # an open bus (a run with remote agents): no login
        return ()
    return usrpwd_client_settings(identity, read_password_file(Path(folder) / f"{identity}.password"))


def open_client(endpoint: str, attempts: int = 300, *, run: str | None = None, state: Path | None = None,
                identity: str = "operator"):
    """A zenoh client session, once the router at ``endpoint`` (a run's, in a subprocess) is up.

    With ``run`` (and the ``state`` folder the run lists itself in) it logs in as
    ``identity`` of that run: a run's bus admits only its own logins.
    """
    import time

    import zenoh

    from commflock.bus.session import BusConfig, zenoh_config

    for _ in range(attempts):
        login: tuple = ()
        if run is not None:
            login = run_login(state, run, identity)
            if login is None:  # the run lists itself as soon as its router is open
                time.sleep(0.05)
                continue
        conf = BusConfig(mode="client", connect=(endpoint,), extra=(("connect/timeout_ms", "200"), *login))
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


# The field of the navigation cache tests (unit and integration alike).
BOUNDS = (0.0, 0.0, 12.0, 10.0)
GOAL = (10.0, 1.0)
XI = 0.25
# A wall, a U open away from the goal and a closed ring whose inside is unreachable: inf
# node values and unusable cells of both kinds (touching an obstacle, unreachable).
RING = Polygon([(9, 5), (11.5, 5), (11.5, 9), (9, 9)], [[(9.5, 5.5), (11, 5.5), (11, 8.5), (9.5, 8.5)]])
OBSTACLES = [box(2.0, 3.0, 3.0, 9.5), Polygon([(6, 2), (9, 2), (9, 6), (8, 6), (8, 3), (7, 3), (7, 6), (6, 6)]), RING]
FIELDS = ("values", "cell_ok", "_cell_vals", "origin", "goal", "requested_goal")


@pytest.fixture(scope="module")
def built() -> NavigationFunction:
    return NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, XI)


def load(folder: Path) -> NavigationFunction:
    return navcache.cached_navigation(OBSTACLES, BOUNDS, GOAL, XI, folder)


def entry_of(folder: Path) -> Path:
    return folder / f"{cache_key(OBSTACLES, BOUNDS, GOAL, XI)}{navcache.ENTRY_SUFFIX}"


def assert_same(a: NavigationFunction, b: NavigationFunction) -> None:
    """Equal bit for bit: every array (inf where the other has inf) and ξ."""
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        assert np.array_equal(x, y), name
    assert a.xi == b.xi


# The cars scenario of the sweep tests.
CARS_TOML = """\
name = "sweep-cars"
seed = 7
duration_s = 20.0
dt_s = 0.1
[world]
bounds = [0.0, 0.0, 60.0, 60.0]
[goal]
position = [24.0, 24.0]
radius_m = 10.0
[[groups]]
count = 3
behavior = "flocking"
vehicle = "kinematic-car"
radius_m = 1.0
v_max = 1.0
r_max_m = 15.0
start = { kind = "hex", origin = [12.0, 12.0], spacing_m = 5.0, jitter_m = 1.0 }
params = { d = 5.0, k_phi = 0.2, xi = 1.0, plan_period_s = 1.0, length_m = 2.5, width_m = 1.2, wheelbase_m = 1.6, reverse_budget = 8.0 }
"""


@pytest.fixture
def cars_file(tmp_path):
    path = tmp_path / "cars.toml"
    path.write_text(CARS_TOML)
    return path


# Parameter tests (unit and CLI): one valid scenario table per behavior
BASE = {"name": "params", "duration_s": 1.0, "dt_s": 0.1, "goal": {"position": [4.0, 4.0]},
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]}}
RADIO = {"environment": "lab", "base_stations": [{"position": [0.0, 0.0]}]}


def param_table(behavior: str = "hold", vehicle: str = "disc", params: dict | None = None,
          radio_params: dict | None = None) -> dict:
    """A small valid scenario table: one group of two agents (a radio for station and track)."""
    data = copy.deepcopy(BASE)
    data["groups"] = [{"count": 2, "behavior": behavior, "vehicle": vehicle, "radius_m": 0.1,
                       "start": {"kind": "line", "origin": [-2.0, -2.0], "spacing_m": 1.0},
                       "params": dict(params or {})}]
    if behavior in ("station", "track") or radio_params is not None:
        data["radio"] = dict(RADIO, params=dict(radio_params or {}))
    if behavior == "track":
        data["groups"][0]["params"].update(rate_bps=11500.0, c_d_expected_bps=7000.0, c_s_expected_bps=16000.0)
    return data


def param_case_table(behavior: str, vehicle: str, where: str, params: dict) -> dict:
    """``param_table`` with ``params`` put where a case puts its key: "group" or "radio"."""
    if where == "radio":
        return param_table(behavior, vehicle, radio_params=params)
    data = param_table(behavior, vehicle)
    data["groups"][0]["params"].update(params)
    return data


# A small valid scenario file, the base of the scenario tests' broken variants.
VALID_SCENARIO = """
name = "ok"
duration_s = 2.0
[world]
bounds = [-5.0, -5.0, 5.0, 5.0]
[goal]
position = [4.0, 4.0]
[[groups]]
count = 3
behavior = "goto"
start = { kind = "line", origin = [-2.0, 0.0], spacing_m = 1.0 }
"""


def write_synthetic_log(path: Path, *, agents: int = 3, ticks: int = 4, run_name: str = "synth") -> Scenario:
    """A log as a run writes one, built with the project's own writer and messages: per tick a
    clock, a world state, and per agent a sense, a status and a link; a launch and an end event.

    Agent i sits at (i, -i) turning at 0.1 rad per tick; agent 1 has no link at odd ticks and
    no waypoint. Publish times are the ticks' simulated times, as the recorder stamps them.
    """
    from commflock.bus.log import LogWriter
    from commflock.bus.messages import Event, Link, Sense, Status, WorldState, encode

    scenario = small_scenario("synth", agents=agents, ticks=ticks)
    dt = scenario.dt_s
    ids = tuple(range(agents))
    with LogWriter(path, metadata={"scenario_json": json.dumps(scenario.to_dict()), "run": run_name}) as log:
        def put(key: str, message, k: int) -> None:
            t_ns = int(round(k * dt * 1e9))
            log.write(key, encode(message), log_time_ns=10**18 + t_ns, publish_time_ns=t_ns, sequence=k)

        put(keys.events(run_name), Event(seq=0, wall_s=0.0, k=0, kind="launch", target="run", detail={"agents": agents}), 0)
        for k in range(ticks):
            t = k * dt
            poses = tuple((float(i), float(-i), 0.1 * k) for i in ids)
            put(keys.clock(run_name), Clock(seq=k, k=k, t=t, dt=dt), k)
            put(keys.world_state(run_name), WorldState(
                seq=k, k=k, t=t, ids=ids, poses=poses, velocities=tuple((0.5, 0.0, 0.1) for _ in ids),
                alive=tuple(True for _ in ids), contacts_agent_agent=0, contacts_agent_obstacle=0,
                min_gap_m=0.6, deadline_misses=0), k)
            for i in ids:
                others = [j for j in ids if j != i]
                put(keys.sense(run_name, i), Sense(
                    seq=k, k=k, t=t, id=i, pose=poses[i], velocity=(0.5, 0.0, 0.1), neighbor_ids=tuple(others),
                    neighbor_positions=tuple(poses[j][:2] for j in others), neighbor_radii=tuple(0.2 for _ in others),
                    neighbor_yielding=tuple(j == 0 for j in others), neighbor_silent=tuple(False for _ in others)), k)
                put(keys.status(run_name, i), Status(
                    seq=k, k=k, t=t, id=i, cmd_kind="velocity", u=(0.5, 0.0), yield_until=-1, offered_bytes=10 * i,
                    behavior="hold", mode=f"mode{k % 2}", waypoint=None if i == 1 else (i + 0.5, -i + 0.25),
                    safe_region=((i - 0.3, -i - 0.3), (i + 0.3, -i - 0.3), (i, -i + 0.3)), buffer_bytes=100 * k + i,
                    lag_m=0.01 * k), k)
                put(keys.link(run_name, i), Link(
                    seq=k, k=k, t=t, id=i, rssi_dbm=None if (i == 1 and k % 2) else -60 - i, snr_db=30.0 - i,
                    prr=0.9, capacity_bps=19200.0, delivered_bytes=5 * k), k)
        put(keys.events(run_name), Event(seq=1, wall_s=1.5, k=ticks - 1, kind="end", target="run",
                                         detail={"reason": "completed"}), ticks - 1)
    return scenario
