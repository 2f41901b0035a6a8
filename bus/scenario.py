"""The typed scenario every process reads, and its TOML loader.

A scenario file is parsed into frozen dataclasses; any problem raises
:class:`commflock.bus.errors.ScenarioError` naming the file, the field (dotted path, e.g.
``groups[1].start.spacing_m``) and what is wrong. Unknown fields are errors too, so a
typo never silently falls back to a default. A group's ``params`` and the radio's are
read into the typed records of :mod:`commflock.bus.settings` and :mod:`commflock.bus.vehicles`
by the same check (:func:`commflock.bus.params.parse_record`). The field reference with
units and defaults is ``docs/scenarios.md``.

The orchestrator resolves a scenario once (seeded start positions, CLI overrides) and
hands each process the same plain dict (:meth:`Scenario.to_dict`), so every process sees
identical numbers.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from pathlib import Path
from typing import Any

from commflock.bus.errors import ScenarioError
from commflock.bus.faults import FAULT_ACTIONS, SINGLE_ROLES
from commflock.bus.params import parse_record
from commflock.bus.grow import grown_scenario
from commflock.bus.scenario_checks import MAX_AGENTS, check_scenario
from commflock.bus.starts import start_positions
from commflock.bus.settings import (GroupSettings, RadioSettings, TwoLevelSettings, behavior_settings_type,
                                    parse_group_settings)
from commflock.bus.vehicles import VehicleKind, VehicleSpec

__all__ = [
    "Obstacle",
    "WorldSpec",
    "GroundNoiseSpec",
    "GoalSpec",
    "StartSpec",
    "GroupSpec",
    "FaultSpec",
    "SupervisionSpec",
    "RadioSpec",
    "BaseStation",
    "Scenario",
    "parse_scenario",
    "check_scenario",
    "MAX_AGENTS",
    "load_scenario_file",
    "read_scenario_table",
    "scenario_from_dict",
    "start_positions",
]

MODES = ("lockstep", "realtime")
VEHICLES = tuple(kind.value for kind in VehicleKind)
START_KINDS = ("grid", "line", "explicit", "random", "hex")



@dataclass(frozen=True)
class Obstacle:
    """A polygonal obstacle: vertices [m] in order (the polygon is closed implicitly)."""

    polygon: tuple[tuple[float, float], ...]
    name: str = ""


@dataclass(frozen=True)
class GroundNoiseSpec:
    """Uneven ground (thesis §4.5.2): random pose disturbances of every moving body.

    Standard deviations accumulated over one metre driven (a random walk in distance, as
    :class:`commflock.agents.vehicles.models.poses.GroundNoise`): ``position_std`` [m per sqrt(m)] on each axis,
    ``heading_std`` [rad per sqrt(m)]. Both 0 (the default): flat ground.
    """

    position_std: float = 0.0
    heading_std: float = 0.0

    @property
    def enabled(self) -> bool:
        return self.position_std > 0.0 or self.heading_std > 0.0


@dataclass(frozen=True)
class WorldSpec:
    """World bounds (xmin, ymin, xmax, ymax) [m], obstacles, physics substeps per tick, ground noise."""

    bounds: tuple[float, float, float, float] = (-10.0, -10.0, 10.0, 10.0)
    obstacles: tuple[Obstacle, ...] = ()
    substeps: int = 10
    walls: bool = True
    ground_noise: GroundNoiseSpec = GroundNoiseSpec()


@dataclass(frozen=True)
class GoalSpec:
    """The global goal [m] and the radius [m] within which an agent counts as arrived."""

    position: tuple[float, float] | None = None
    radius_m: float = 1.0


@dataclass(frozen=True)
class StartSpec:
    """Where a group starts. ``kind``: grid, line, explicit or random (seeded).

    ``jitter_m`` [m] moves each start by a seeded uniform draw in a disc of that radius,
    so the seed varies a run whose starts and behaviors draw nothing else.
    """

    kind: str = "grid"
    origin: tuple[float, float] = (0.0, 0.0)
    spacing_m: float = 1.0
    columns: int = 5
    direction_rad: float = 0.0
    positions: tuple[tuple[float, float], ...] = ()
    box: tuple[float, float, float, float] = (0.0, 0.0, 1.0, 1.0)
    min_separation_m: float = 0.5
    heading_rad: float = 0.0
    jitter_m: float = 0.0


@dataclass(frozen=True)
class GroupSpec:
    """A group of identical agents: how many, their behavior, body and start.

    ``params`` is the table as written (validated by :func:`parse_scenario`); the typed
    records read from it are :attr:`settings`, :attr:`two_level` and :attr:`vehicle_spec`.
    """

    count: int
    behavior: str = "hold"
    vehicle: VehicleKind = VehicleKind.DISC
    radius_m: float = 0.1
    v_max: float = 1.0
    r_max_m: float = 3.0
    start: StartSpec = field(default_factory=StartSpec)
    goal: tuple[float, float] | None = None
    params: dict[str, Any] = field(default_factory=dict)
    name: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "vehicle", VehicleKind(self.vehicle))  # a plain string is accepted too

    @cached_property
    def settings(self) -> GroupSettings:
        """The behavior's, the vehicle's and the two levels' records of ``params``
        (``settings.behavior`` is None for a plug-in that declares none)."""
        return parse_group_settings(self.behavior, self.vehicle, self.params)

    @cached_property
    def _body_settings(self) -> GroupSettings:
        # the vehicle's and the two levels' records alone: the world and the radio read
        # them without importing a plug-in behavior
        return parse_group_settings(self.behavior, self.vehicle, self.params, behavior_type=None)

    @property
    def two_level(self) -> TwoLevelSettings:
        """The planning period and the low level's tuning (:class:`~commflock.bus.settings.TwoLevelSettings`)."""
        return self._body_settings.two_level

    @cached_property
    def vehicle_spec(self) -> VehicleSpec:
        """The vehicle with every number resolved: the world's body and the agents' model."""
        return VehicleSpec.of(self.vehicle, self._body_settings.vehicle, radius_m=self.radius_m, v_max=self.v_max)


@dataclass(frozen=True)
class BaseStation:
    position: tuple[float, float]
    tx_power_dbm: float = 0.0


@dataclass(frozen=True)
class RadioSpec:
    """The radio process: environment preset and link budget (thesis §2.4)."""

    enabled: bool = False
    environment: str = "lab"
    base_stations: tuple[BaseStation, ...] = ()
    path_loss_exponent: float = 2.5
    pl0_db: float = 40.0
    noise_floor_dbm: float = -95.0
    params: dict[str, Any] = field(default_factory=dict)
    #: how robot-to-robot messages travel (docs/messages.md): "ideal" (the world relays them
    #: to every neighbour) or "radio" (each frame through the radio's link model)
    robot_to_robot: str = "ideal"

    @property
    def r2r_by_radio(self) -> bool:
        """Whether robot-to-robot frames go through the radio (``robot_to_robot = "radio"``)."""
        return self.enabled and self.robot_to_robot == "radio"

    @cached_property
    def settings(self) -> RadioSettings:
        """``params`` as its record (validated by :func:`parse_scenario`)."""
        return parse_record(RadioSettings, self.params, source="<scenario>", path="radio.params")


@dataclass(frozen=True)
class FaultSpec:
    """One planned fault: at a sim time [s] or a tick, an action on a target."""

    action: str
    target: str
    at_s: float | None = None
    at_tick: int | None = None
    fraction: float | None = None
    seed: int | None = None


RESTART_POLICIES = ("never", "on-failure")
#: ``[radio] robot_to_robot``: how robot-to-robot messages are delivered
ROBOT_TO_ROBOT = ("ideal", "radio")


@dataclass(frozen=True)
class SupervisionSpec:
    """Restart policy per role (``never`` or ``on-failure``), the back-off [s], the
    restart limit (a process restarted ``max_restarts`` times within ``restart_window_s``
    [s] that dies again ends the run) and the launch's stall limit [s]. An agent is taken
    for frozen when it has missed its deadline ``freeze_after_misses`` ticks in a row and
    sent nothing for ``freeze_after_s`` [s] of wall time (or when its session's lease runs
    out, whichever comes first)."""

    agent: str = "never"
    world: str = "on-failure"
    radio: str = "on-failure"
    recorder: str = "never"
    backoff_s: float = 0.5
    max_restarts: int = 3
    restart_window_s: float = 30.0
    #: a launch whose local agents are not all up this long [s] after the last came up ends the run
    launch_stall_s: float = 30.0
    freeze_after_s: float = 1.0
    freeze_after_misses: int = 1

    def policy(self, role: str) -> str:
        return getattr(self, role, "never")


@dataclass(frozen=True)
class Scenario:
    """A whole run's description (see docs/scenarios.md for every field)."""

    name: str
    description: str = ""
    seed: int = 0
    duration_s: float = 10.0
    dt_s: float = 0.1
    mode: str = "lockstep"
    deadline_s: float = 2.0
    world: WorldSpec = field(default_factory=WorldSpec)
    goal: GoalSpec = field(default_factory=GoalSpec)
    groups: tuple[GroupSpec, ...] = ()
    radio: RadioSpec = field(default_factory=RadioSpec)
    faults: tuple[FaultSpec, ...] = ()
    supervision: SupervisionSpec = field(default_factory=SupervisionSpec)
    source: str = "<scenario>"

    @property
    def ticks(self) -> int:
        """Number of ticks the run integrates: ``round(duration / dt)``."""
        return int(round(self.duration_s / self.dt_s))

    @property
    def agent_count(self) -> int:
        return sum(g.count for g in self.groups)

    def agent_group(self, agent_id: int) -> GroupSpec:
        """The group of agent ``agent_id`` (ids run 0..N-1 in group order)."""
        first = 0
        for group in self.groups:
            if agent_id < first + group.count:
                return group
            first += group.count
        raise KeyError(f"no agent {agent_id} in scenario {self.name!r} ({self.agent_count} agents)")

    def agent_goal(self, agent_id: int) -> tuple[float, float] | None:
        group = self.agent_group(agent_id)
        return group.goal if group.goal is not None else self.goal.position

    def to_dict(self) -> dict[str, Any]:
        """Plain nested dict (picklable, msgpack-able) that :func:`scenario_from_dict` inverts."""
        return asdict(self)

    def with_overrides(
        self, *, seed: int | None = None, agents: int | None = None, duration_s: float | None = None,
        mode: str | None = None,
    ) -> "Scenario":
        """The same scenario with CLI overrides applied (``agents`` rescales the groups and grows
        their starts and the map as :mod:`commflock.bus.grow` says)."""
        out = self
        if seed is not None:
            out = replace(out, seed=int(seed))  # seeded starts (random, jittered) move with the seed
        if duration_s is not None:
            if not duration_s > 0:
                raise ScenarioError(self.source, "duration_s", f"--duration must be > 0, got {duration_s}")
            out = replace(out, duration_s=float(duration_s))
        if mode is not None:
            out = replace(out, mode=mode)
        if agents is not None:
            if not 1 <= agents <= MAX_AGENTS:
                raise ScenarioError(self.source, "groups", f"--agents must be 1 to {MAX_AGENTS} (MAX_AGENTS: one OS "
                                                           f"process each), got {agents}")
            # more agents than written: their starts (and the map, if they leave it) grow (bus/grow.py)
            out = grown_scenario(out, _rescale_groups(out.groups, agents, self.source))
        if out is not self:
            check_scenario(out)  # more agents may not fit where the scenario starts them, and so on
        return out


def _rescale_groups(groups: tuple[GroupSpec, ...], total: int, source: str) -> tuple[GroupSpec, ...]:
    if not groups:
        raise ScenarioError(source, "groups", "--agents needs at least one group to scale")
    old = sum(g.count for g in groups)
    counts = [max(1, int(round(g.count * total / old))) for g in groups]
    counts[-1] = max(1, total - sum(counts[:-1]))
    out = []
    for g, n in zip(groups, counts):
        start = g.start
        if start.kind == "explicit" and n > len(start.positions):
            raise ScenarioError(source, "groups", f"--agents {total}: group {g.name or '?'} lists only "
                                f"{len(start.positions)} explicit start positions")
        out.append(replace(g, count=n))
    return tuple(out)


class _Fields:
    """Reads one TOML table, remembering which keys were used so leftovers are errors."""

    def __init__(self, data: Any, source: str, path: str) -> None:
        if not isinstance(data, dict):
            raise ScenarioError(source, path or "<top>", f"expected a table, got {type(data).__name__}")
        self.data = data
        self.source = source
        self.path = path
        self.used: set[str] = set()

    def name(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def error(self, key: str, problem: str) -> ScenarioError:
        return ScenarioError(self.source, self.name(key), problem)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None) -> Any:
        self.used.add(key)
        return self.data.get(key, default)

    def number(self, key: str, default: float | None = None, *, lo: float | None = None,
               hi: float | None = None, strict_lo: bool = False, required: bool = False) -> float:
        if key not in self.data:
            if required or default is None:
                raise self.error(key, "is required (a number)")
            return default
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise self.error(key, f"expected a finite number, got {value!r}")
        value = float(value)
        if lo is not None and (value <= lo if strict_lo else value < lo):
            raise self.error(key, f"must be {'>' if strict_lo else '>='} {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value}")
        return value

    def integer(self, key: str, default: int | None = None, *, lo: int | None = None, hi: int | None = None) -> int:
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required (an integer)")
            return default
        value = self.raw(key)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"expected an integer, got {value!r}")
        if lo is not None and value < lo:
            raise self.error(key, f"must be >= {lo}, got {value}")
        if hi is not None and value > hi:
            raise self.error(key, f"must be <= {hi}, got {value}")
        return value

    def text(self, key: str, default: str | None = None, *, choices: tuple[str, ...] | None = None) -> str:
        if key not in self.data:
            if default is None:
                raise self.error(key, "is required (a string)")
            return default
        value = self.raw(key)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def flag(self, key: str, default: bool) -> bool:
        if key not in self.data:
            return default
        value = self.raw(key)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def point(self, key: str, default: tuple[float, float] | None = None, *, optional: bool = False):
        if key not in self.data:
            if default is None and not optional:
                raise self.error(key, "is required (a point [x, y] in metres)")
            return default
        return _point(self.raw(key), self.source, self.name(key))

    def table(self, key: str) -> "_Fields":
        return _Fields(self.raw(key, {}), self.source, self.name(key))

    def tables(self, key: str) -> list["_Fields"]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise self.error(key, "expected an array of tables ([[...]])")
        return [_Fields(v, self.source, f"{self.name(key)}[{i}]") for i, v in enumerate(value)]

    def done(self) -> None:
        extra = sorted(set(self.data) - self.used)
        if extra:
            raise self.error(extra[0], "unknown field (check the spelling; see docs/scenarios.md)")


def _point(value: Any, source: str, name: str) -> tuple[float, float]:
    if (
        not isinstance(value, (list, tuple))
        or len(value) != 2
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        raise ScenarioError(source, name, f"expected a point [x, y] of two finite numbers, got {value!r}")
    return (float(value[0]), float(value[1]))


def _points(value: Any, source: str, name: str) -> tuple[tuple[float, float], ...]:
    if not isinstance(value, list):
        raise ScenarioError(source, name, "expected a list of points [[x, y], ...]")
    return tuple(_point(v, source, f"{name}[{i}]") for i, v in enumerate(value))


def _bounds(value: Any, source: str, name: str) -> tuple[float, float, float, float]:
    if (
        not isinstance(value, list)
        or len(value) != 4
        or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)
    ):
        raise ScenarioError(source, name, f"expected [xmin, ymin, xmax, ymax], four finite numbers in metres, "
                                          f"got {value!r}")
    xmin, ymin, xmax, ymax = (float(v) for v in value)
    if not (xmin < xmax and ymin < ymax):
        raise ScenarioError(source, name, f"needs xmin < xmax and ymin < ymax, got {value!r}")
    return (xmin, ymin, xmax, ymax)


def _obstacle(f: _Fields) -> Obstacle:
    from shapely.geometry import Polygon

    poly = _points(f.raw("polygon"), f.source, f.name("polygon")) if f.has("polygon") else None
    if poly is None:
        raise f.error("polygon", "is required (vertices [[x, y], ...])")
    if len(poly) < 3:
        raise f.error("polygon", f"needs at least 3 vertices, got {len(poly)}")
    shape = Polygon(poly)
    if not shape.is_valid or shape.area <= 0:
        raise f.error("polygon", "is not a simple polygon with positive area (edges cross or vertices repeat)")
    name = f.text("name", "")
    f.done()
    return Obstacle(polygon=poly, name=name)


def _world(f: _Fields) -> WorldSpec:
    bounds = _bounds(f.raw("bounds"), f.source, f.name("bounds")) if f.has("bounds") else WorldSpec.bounds
    obstacles = tuple(_obstacle(o) for o in f.tables("obstacles"))
    substeps = f.integer("substeps", 10, lo=1, hi=1000)
    walls = f.flag("walls", True)
    noise = f.table("ground_noise")
    ground = GroundNoiseSpec(position_std=noise.number("position_std", 0.0, lo=0.0, hi=10.0),
                             heading_std=noise.number("heading_std", 0.0, lo=0.0, hi=math.pi))
    noise.done()
    f.done()
    return WorldSpec(bounds=bounds, obstacles=obstacles, substeps=substeps, walls=walls, ground_noise=ground)


def _start(f: _Fields) -> StartSpec:
    kind = f.text("kind", "grid", choices=START_KINDS)
    spec = StartSpec(
        kind=kind,
        origin=f.point("origin", (0.0, 0.0)),
        spacing_m=f.number("spacing_m", 1.0, lo=0.0, strict_lo=True),
        columns=f.integer("columns", 5, lo=1),
        direction_rad=f.number("direction_rad", 0.0),
        positions=_points(f.raw("positions", []), f.source, f.name("positions")),
        box=_bounds(f.raw("box"), f.source, f.name("box")) if f.has("box") else StartSpec.box,
        min_separation_m=f.number("min_separation_m", 0.5, lo=0.0),
        heading_rad=f.number("heading_rad", 0.0),
        jitter_m=f.number("jitter_m", 0.0, lo=0.0),
    )
    f.done()
    if kind == "explicit" and not spec.positions:
        raise f.error("positions", "kind = 'explicit' needs a list of positions")
    return spec


def _group(f: _Fields) -> GroupSpec:
    count = f.integer("count", lo=1, hi=MAX_AGENTS)
    params = f.raw("params", {})
    if not isinstance(params, dict):
        raise f.error("params", "expected a table of behavior parameters")
    behavior = f.text("behavior", "hold")
    vehicle = VehicleKind(f.text("vehicle", VehicleKind.DISC.value, choices=VEHICLES))
    # the params must suit the behavior and the vehicle: checked here, before anything starts
    parse_group_settings(behavior, vehicle, params, source=f.source, path=f.name("params"),
                         behavior_type=behavior_settings_type(behavior, source=f.source, field=f.name("behavior")))
    group = GroupSpec(
        count=count,
        behavior=behavior,
        vehicle=vehicle,
        radius_m=f.number("radius_m", 0.1, lo=0.0, strict_lo=True),
        v_max=f.number("v_max", 1.0, lo=0.0, strict_lo=True),
        r_max_m=f.number("r_max_m", 3.0, lo=0.0, strict_lo=True),
        start=_start(f.table("start")),
        goal=f.point("goal", optional=True),
        params=dict(params),
        name=f.text("name", ""),
    )
    f.done()
    if group.start.kind == "explicit" and len(group.start.positions) < count:
        raise ScenarioError(f.source, f.name("start.positions"),
                            f"lists {len(group.start.positions)} positions for {count} agents")
    return group


def _radio(f: _Fields) -> RadioSpec:
    stations = []
    for b in f.tables("base_stations"):
        stations.append(BaseStation(position=b.point("position"), tx_power_dbm=b.number("tx_power_dbm", 0.0, hi=0.0)))
        b.done()
    params = f.raw("params", {})
    if not isinstance(params, dict):
        raise f.error("params", "expected a table")
    parse_record(RadioSettings, params, source=f.source, path=f.name("params"), what="radio.params takes")
    spec = RadioSpec(
        enabled=f.flag("enabled", True),
        environment=f.text("environment", "lab", choices=("lab", "corridor", "free-space", "shadowed",
                                                                  "shadowed-multipath")),
        base_stations=tuple(stations),
        path_loss_exponent=f.number("path_loss_exponent", 2.5, lo=1.0, hi=6.0),
        pl0_db=f.number("pl0_db", 40.0, lo=0.0),
        noise_floor_dbm=f.number("noise_floor_dbm", -95.0),
        params=dict(params),
        robot_to_robot=f.text("robot_to_robot", "ideal", choices=ROBOT_TO_ROBOT),
    )
    f.done()
    if spec.robot_to_robot == "radio" and not spec.enabled:
        raise f.error("robot_to_robot", "'radio' needs the radio process: remove enabled = false")
    if spec.enabled and not spec.base_stations and spec.robot_to_robot != "radio":
        raise f.error("base_stations", "an enabled radio needs at least one base station "
                                       "(or robot_to_robot = 'radio' for robot-to-robot links alone)")
    return spec


def _fault(f: _Fields) -> FaultSpec:
    action = f.text("action", choices=FAULT_ACTIONS)
    target = f.text("target")
    if not (target in SINGLE_ROLES or target.startswith("agent/") or target == "agents"):
        raise f.error("target", f"must be agent/<id>, agents (with fraction), radio, world or recorder; got {target!r}")
    at_s = f.number("at_s", -1.0, lo=0.0) if f.has("at_s") else None
    at_tick = f.integer("at_tick", -1, lo=0) if f.has("at_tick") else None
    if (at_s is None) == (at_tick is None):
        raise f.error("at_s", "give exactly one of at_s or at_tick")
    fraction = f.number("fraction", -1.0, lo=0.0, hi=1.0) if f.has("fraction") else None
    seed = f.integer("seed", -1) if f.has("seed") else None
    f.done()
    if target == "agents" and fraction is None:
        raise f.error("fraction", "target 'agents' needs a fraction of agents to hit")
    return FaultSpec(action=action, target=target, at_s=at_s, at_tick=at_tick, fraction=fraction, seed=seed)


def _supervision(f: _Fields) -> SupervisionSpec:
    spec = SupervisionSpec(
        agent=f.text("agent", "never", choices=RESTART_POLICIES),
        world=f.text("world", "on-failure", choices=RESTART_POLICIES),
        radio=f.text("radio", "on-failure", choices=RESTART_POLICIES),
        recorder=f.text("recorder", "never", choices=RESTART_POLICIES),
        backoff_s=f.number("backoff_s", 0.5, lo=0.0),
        max_restarts=f.integer("max_restarts", 3, lo=0, hi=1000),
        restart_window_s=f.number("restart_window_s", 30.0, lo=0.0, strict_lo=True, hi=86400.0),
        launch_stall_s=f.number("launch_stall_s", 30.0, lo=0.0, strict_lo=True, hi=86400.0),
        freeze_after_s=f.number("freeze_after_s", 1.0, lo=0.0, hi=86400.0),
        freeze_after_misses=f.integer("freeze_after_misses", 1, lo=1, hi=1_000_000),
    )
    f.done()
    return spec


def parse_scenario(data: dict[str, Any], source: str = "<scenario>") -> Scenario:
    """Validate a scenario table (as read from TOML) into a :class:`Scenario`.

    Raises
    ------
    ScenarioError
        Naming ``source``, the dotted field and the problem.
    """
    f = _Fields(data, source, "")
    name = f.text("name")
    goal_f = f.table("goal")
    goal = GoalSpec(position=goal_f.point("position", optional=True), radius_m=goal_f.number("radius_m", 1.0, lo=0.0))
    goal_f.done()
    scenario = Scenario(
        name=name,
        description=f.text("description", ""),
        seed=f.integer("seed", 0, lo=0),
        duration_s=f.number("duration_s", 10.0, lo=0.0, strict_lo=True),
        dt_s=f.number("dt_s", 0.1, lo=0.0, strict_lo=True, hi=10.0),
        mode=f.text("mode", "lockstep", choices=MODES),
        deadline_s=f.number("deadline_s", 2.0, lo=0.0, strict_lo=True),
        world=_world(f.table("world")),
        goal=goal,
        groups=tuple(_group(g) for g in f.tables("groups")),
        radio=_radio(f.table("radio")) if f.has("radio") else RadioSpec(),
        faults=tuple(_fault(x) for x in f.tables("faults")),
        supervision=_supervision(f.table("supervision")),
        source=source,
    )
    f.done()
    check_scenario(scenario)
    return scenario


def load_scenario_file(path: Path) -> Scenario:
    """Read and validate a TOML scenario file."""
    return parse_scenario(read_scenario_table(path), str(path))


def read_scenario_table(path: Path) -> dict[str, Any]:
    """The TOML table of a scenario file, not yet validated (see :func:`parse_scenario`).

    Raises
    ------
    ScenarioError
        If the file cannot be read or is not TOML.
    """
    path = Path(path)
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ScenarioError(source, "<file>", f"cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:  # TOML is UTF-8 by definition
        raise ScenarioError(source, "<file>", f"not UTF-8 text (byte {exc.start} is {exc.object[exc.start]:#04x})") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "<toml>", f"not valid TOML: {exc}") from None


def scenario_from_dict(data: dict[str, Any]) -> Scenario:
    """Inverse of :meth:`Scenario.to_dict` (no validation: it came from a valid Scenario)."""
    world = data["world"]
    radio = data["radio"]
    return Scenario(
        name=data["name"],
        description=data["description"],
        seed=data["seed"],
        duration_s=data["duration_s"],
        dt_s=data["dt_s"],
        mode=data["mode"],
        deadline_s=data["deadline_s"],
        world=WorldSpec(
            bounds=tuple(world["bounds"]),
            obstacles=tuple(Obstacle(tuple(map(tuple, o["polygon"])), o["name"]) for o in world["obstacles"]),
            substeps=world["substeps"],
            walls=world["walls"],
            # logs written before ground noise existed have flat ground
            ground_noise=GroundNoiseSpec(**world.get("ground_noise", {})),
        ),
        goal=GoalSpec(
            position=tuple(data["goal"]["position"]) if data["goal"]["position"] is not None else None,
            radius_m=data["goal"]["radius_m"],
        ),
        groups=tuple(
            GroupSpec(
                count=g["count"],
                behavior=g["behavior"],
                vehicle=VehicleKind(g["vehicle"]),
                radius_m=g["radius_m"],
                v_max=g["v_max"],
                r_max_m=g["r_max_m"],
                start=StartSpec(**{**g["start"], "origin": tuple(g["start"]["origin"]),
                                   "positions": tuple(map(tuple, g["start"]["positions"])),
                                   "box": tuple(g["start"]["box"])}),
                goal=tuple(g["goal"]) if g["goal"] is not None else None,
                params=dict(g["params"]),
                name=g["name"],
            )
            for g in data["groups"]
        ),
        radio=RadioSpec(
            enabled=radio["enabled"],
            environment=radio["environment"],
            base_stations=tuple(BaseStation(tuple(b["position"]), b["tx_power_dbm"]) for b in radio["base_stations"]),
            path_loss_exponent=radio["path_loss_exponent"],
            pl0_db=radio["pl0_db"],
            noise_floor_dbm=radio["noise_floor_dbm"],
            params=dict(radio["params"]),
            robot_to_robot=radio.get("robot_to_robot", "ideal"),  # logs recorded before it: ideal
        ),
        faults=tuple(FaultSpec(**f) for f in data["faults"]),
        supervision=SupervisionSpec(**data["supervision"]),
        source=data["source"],
    )
