"""What a behavior is, what it sees and what it returns, and the registry of behaviors.

A behavior is the robot's brain as a pure, deterministic step function::

    state, action = behavior.step(state, observation)

built once per agent from an :class:`AgentContext`. The agent process only feeds it;
the replay checker calls the same ``step`` on the recorded inputs and must get the same
actions bit for bit, so a behavior keeps everything it remembers in ``state`` (random
generators included) and reads nothing else that changes.

A user's own controller plugs in by name: ``behavior = "mypackage.module:MyBehavior"``.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable, ClassVar, Protocol

import msgspec
import numpy as np

from commflock.bus.errors import ScenarioError
from commflock.bus.messages import Link, Sense
from commflock.bus.scenario import GroupSpec, Scenario, start_positions

if TYPE_CHECKING:
    from commflock.agents.geometry.navigation import NavigationFunction

__all__ = [
    "AgentContext",
    "Observation",
    "SensedObservation",
    "Action",
    "Behavior",
    "register_behavior",
    "behavior_class",
    "behavior_names",
    "prepare_run",
    "require_reachable_goal",
]


@dataclass(frozen=True)
class AgentContext:
    """What an agent knows before it starts: its id, the scenario (map, goal) and its group."""

    agent_id: int
    scenario: Scenario
    group: GroupSpec
    cache_dir: str | None = None

    @property
    def goal(self) -> tuple[float, float] | None:
        return self.scenario.agent_goal(self.agent_id)

    @property
    def dt(self) -> float:
        return self.scenario.dt_s

    @property
    def group_index(self) -> int:
        """The index of this agent's group in ``scenario.groups`` (for ``groups[i]`` in errors)."""
        return next(i for i, g in enumerate(self.scenario.groups) if g is self.group)

    @property
    def settings(self) -> Any:
        """The behavior's parameter record read from the group's ``params`` (a built-in's
        :mod:`commflock.bus.settings` record, a plug-in's ``Settings``; None for a plug-in
        that declares none, which reads ``group.params`` itself)."""
        return self.group.settings.behavior

    @property
    def plan_period(self) -> float:
        """How often the high level replans [s] (``params.plan_period_s``; default every tick)."""
        period = self.group.two_level.plan_period_s
        return period if period is not None else self.scenario.dt_s

    def rng(self, stream: int = 0) -> np.random.Generator:
        """A generator seeded by (scenario seed, agent id, stream): reproducible per agent."""
        return np.random.default_rng([self.scenario.seed, self.agent_id, stream])


def _no_ids() -> np.ndarray:
    return np.zeros(0, dtype=bool)


class Observation(msgspec.Struct, frozen=True, kw_only=True):
    """Everything an agent knows at tick k, built from the messages it received.

    A frozen ``msgspec.Struct``, not a dataclass: one is built per agent and tick, and a
    frozen dataclass's ``__init__`` (a Python-level ``object.__setattr__`` per field) was
    the largest part of building it.

    Attributes
    ----------
    k, t : int, float
        Tick and simulated time [s] (the GPS clock).
    pose : (3,) ndarray
        Own x [m], y [m], theta [rad].
    velocity : (3,) ndarray
        Own vx, vy [m/s], omega [rad/s].
    neighbor_ids : (M,) int ndarray
        Ids of the bodies within r_max (anonymous behaviors ignore them).
    neighbor_positions : (M, 2) ndarray
        Their positions [m].
    neighbor_radii : (M,) ndarray
        Their body radii [m].
    link : Link or None
        The radio's link message for tick k (None without a radio).
    yielding : dict
        Neighbour id -> last tick it yields (thesis §4.3.3), from the sense's
        ``neighbor_yielding`` (the world relays the ``yield_until`` of earlier statuses).
    heading : float or None
        The operator's formation heading alpha [rad], if one was sent.
    told_heading : (float, int) or None
        With ``robot_to_robot = "radio"``: the newest formation heading another robot told
        this one by radio (alpha [rad], the tick its leader set it); None if none arrived.
    relayed : dict
        With ``robot_to_robot = "radio"``: sender id -> bytes relayed to this robot that
        arrived for tick k.
    reports : dict
        With ``robot_to_robot = "radio"``: sender id -> (SNR to the base station [dB], tick
        measured) of the newest SNR report that robot told this one by radio.
    beacons : tuple of (int, int, float, float)
        With ``robot_to_robot = "radio"``: the beacon frames that arrived for tick k
        (sender, destination, the sender's route metric to it or -1, RSSI [dBm]).
    data_in : tuple of (int, int, int)
        With ``robot_to_robot = "radio"``: the routed data that arrived for tick k (sender,
        destination, bytes).
    neighbor_headings : (M,) ndarray or None
        Their headings [rad], when the world sends them.
    neighbor_silent : (M,) bool ndarray
        Which of them are silent: their robot stopped announcing itself (dead, or frozen
        past the lease), so their bodies stand still.
    wheel_speed : float or None
        A dynamic car's own speed along its heading from its wheels [m/s] (odometry:
        uneven ground's drift is in ``velocity``, not in this); None when not sent.
    """

    k: int
    t: float
    pose: np.ndarray
    velocity: np.ndarray
    neighbor_ids: np.ndarray
    neighbor_positions: np.ndarray
    neighbor_radii: np.ndarray
    link: Link | None = None
    yielding: dict[int, int] = {}
    heading: float | None = None
    told_heading: tuple[float, int] | None = None
    relayed: dict[int, int] = {}
    reports: dict[int, tuple[float, int]] = {}
    beacons: tuple[tuple[int, int, float, float], ...] = ()
    data_in: tuple[tuple[int, int, int], ...] = ()
    neighbor_headings: np.ndarray | None = None
    neighbor_silent: np.ndarray = msgspec.field(default_factory=_no_ids)
    wheel_speed: float | None = None

    @property
    def any_silent(self) -> bool:
        """Whether any neighbour is silent (``neighbor_silent`` has a True)."""
        return True in self.neighbor_silent.tolist()  # a Python scan: numpy's any() is ~8x slower here


#: The value a :class:`SensedObservation` holds in an array field it has not built yet.
UNBUILT: Any = object()


def _built_on_read(name: str, build: Callable[[Sense], Any]) -> property:
    """A read-only field of :class:`SensedObservation` built from its sense on first read.

    The value goes into the field's own slot of :class:`Observation` (written through the
    slot's descriptor, as the frozen struct refuses ``setattr``), so later reads find it.
    """
    slot = Observation.__dict__[name]

    def read(self: "SensedObservation") -> Any:
        value = slot.__get__(self, None)
        if value is UNBUILT:
            value = build(self.sense)
            slot.__set__(self, value)
        return value

    read.__doc__ = f"``{name}``, built from the sense on first read."
    return property(read)


class SensedObservation(Observation, frozen=True, kw_only=True):
    """An :class:`Observation` built from a sense that makes its arrays only when read.

    Each field that would be a ``numpy.array`` of the sense's tuples (pose, velocity and
    the neighbour arrays) is made on its first read and kept: a step reads a few of them
    (``hold`` its pose, open-field flocking its pose and neighbours' ids, positions and
    silence), and from cold caches each array costs several microseconds a tick. The values
    are those :func:`commflock.agents.process.observation_from` gives; a field not read yet
    shows as :data:`UNBUILT` in the struct's ``repr``, ``asdict`` and encoding.
    """

    sense: Sense

    pose = _built_on_read("pose", lambda s: np.array(s.pose, dtype=float))
    velocity = _built_on_read("velocity", lambda s: np.array(s.velocity, dtype=float))
    neighbor_ids = _built_on_read("neighbor_ids", lambda s: np.array(s.neighbor_ids, dtype=int))
    neighbor_positions = _built_on_read(
        "neighbor_positions", lambda s: np.array(s.neighbor_positions, dtype=float).reshape(-1, 2))
    neighbor_radii = _built_on_read("neighbor_radii", lambda s: np.array(s.neighbor_radii, dtype=float))
    neighbor_headings = _built_on_read(
        "neighbor_headings", lambda s: np.array(s.neighbor_headings, dtype=float) if s.neighbor_headings else None)
    neighbor_silent = _built_on_read(
        "neighbor_silent", lambda s: np.array(s.neighbor_silent or (False,) * len(s.neighbor_ids), dtype=bool))

    @property
    def any_silent(self) -> bool:
        """Whether any neighbour is silent, read from the sense (no array made)."""
        return True in self.sense.neighbor_silent


class Action(msgspec.Struct, frozen=True):
    """What a behavior decided at tick k: actuation, and what it reports in its status.

    A frozen ``msgspec.Struct`` (one per agent and tick, like :class:`Observation`).
    """

    cmd_kind: str
    u: tuple[float, float]
    mode: str = ""
    waypoint: tuple[float, float] | None = None
    safe_region: tuple[tuple[float, float], ...] = ()
    buffer_bytes: int = 0
    lag_m: float = 0.0
    extra: dict[str, Any] = {}
    uplink_bytes: int | None = None
    yield_until: int | None = None
    extra_region: tuple[tuple[float, float], ...] = ()
    #: robot-to-robot, ``robot_to_robot = "radio"`` only: the heading (alpha [rad], tick set)
    #: it tells its neighbours, data it relays (receiver id, bytes) and the SNR to the base
    #: station it reports to its neighbours (SNR [dB], tick measured); a routing node's beacon
    #: (destination, route metric or -1) and the data it forwards (next hop, destination, bytes)
    tell_heading: tuple[float, int] | None = None
    relay: tuple[int, int] | None = None
    tell_snr: tuple[float, int] | None = None
    beacon: tuple[tuple[int, float], ...] | None = None
    data_out: tuple[tuple[int, int, int], ...] | None = None


class Behavior(Protocol):
    """The interface every behavior implements (see module docstring).

    ``needs_radio``: the step reads ``obs.link`` (the radio's figures of its tick; the agent
    then waits for them). ``steerable`` (optional, False if absent): the step reads
    ``obs.heading``, the operator's formation heading (``commflock steer``). An agent
    subscribes to links and headings only for behaviors that read them, so a behavior
    that does not declare them always sees None there, in the run and in its replay.
    ``needs_goal`` (optional, False if absent): every agent of the group must have a goal
    (:func:`prepare_run` refuses a scenario without one). ``prepare(ctx)`` (optional, a
    static method): the one-off work and checks before launch, raising
    :class:`~commflock.bus.errors.ScenarioError` for a scenario the behavior cannot run.
    """

    name: ClassVar[str]
    needs_radio: ClassVar[bool]
    steerable: ClassVar[bool]
    needs_goal: ClassVar[bool]

    def __init__(self, ctx: AgentContext) -> None: ...

    def initial_state(self) -> Any: ...

    def step(self, state: Any, obs: Observation) -> tuple[Any, Action]: ...


_BEHAVIORS: dict[str, Callable[[], type]] = {}


def register_behavior(name: str, loader: Callable[[], type]) -> None:
    """Register a built-in behavior lazily (its module is imported on first use)."""
    _BEHAVIORS[name] = loader


def behavior_names() -> list[str]:
    _ensure_builtins()
    return sorted(_BEHAVIORS)


def behavior_class(name: str) -> type:
    """The behavior class for a built-in name or a ``module:Class`` plug-in path.

    Raises
    ------
    KeyError
        With the list of known names, if there is no such behavior, and for a plug-in
        path that names something other than a behavior class.
    """
    _ensure_builtins()
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
            cls = getattr(module, attr)
        except (ImportError, AttributeError) as exc:
            raise KeyError(f"cannot load plug-in behavior {name!r}: {exc}") from None
        problem = _not_a_behavior(cls)
        if problem:
            raise KeyError(f"{name!r} is not a behavior: {problem}")
        return cls
    loader = _BEHAVIORS.get(name)
    if loader is None:
        raise KeyError(f"unknown behavior {name!r}; known: {', '.join(sorted(_BEHAVIORS))}, or 'module:Class'")
    return loader()


def _not_a_behavior(cls: Any) -> str:
    """What keeps ``cls`` from being a behavior class ('' if nothing)."""
    if not isinstance(cls, type):
        return f"it is a {type(cls).__name__}, not a class"
    missing = [m for m in ("initial_state", "step") if not callable(getattr(cls, m, None))]
    if missing:
        return f"the class has no {' or '.join(missing)}() method"
    if not isinstance(getattr(cls, "needs_radio", None), bool):
        return "the class does not say whether it reads the radio (needs_radio = True or False)"
    return ""


def prepare_run(scenario: Scenario, cache_dir: str | None = None) -> None:
    """Check each group's behavior against the scenario and let it do its one-off work
    before launch (e.g. build its map).

    Each group's behavior is looked up as its agents will look it up; one that declares
    ``needs_goal`` must have a goal; a behavior class may define ``prepare(ctx)``, called
    once per group with the context of the group's first agent (which checks what only
    the behavior knows, e.g. that its goal is reachable on its navigation grid).

    Raises
    ------
    ScenarioError
        Naming the group's field, for an unknown behavior or not a behavior, a missing
        goal, or what the behavior's ``prepare`` refuses.
    """
    first = 0
    for index, group in enumerate(scenario.groups):
        try:
            cls = behavior_class(group.behavior)
        except KeyError as exc:
            raise ScenarioError(scenario.source, f"groups[{index}].behavior", str(exc.args[0])) from None
        ctx = AgentContext(agent_id=first, scenario=scenario, group=group, cache_dir=cache_dir)
        if getattr(cls, "needs_goal", False) and ctx.goal is None:
            raise ScenarioError(scenario.source, "goal.position",
                                f"behavior {group.behavior!r} of groups[{index}] needs a goal: give [goal] "
                                f"position = [x, y] or groups[{index}].goal")
        if hasattr(cls, "prepare"):
            try:
                cls.prepare(ctx)
            except ValueError as exc:  # the behavior's own numbers refuse this map (a grid too coarse, say)
                raise ScenarioError(scenario.source, f"groups[{index}]", str(exc)) from None
        first += group.count


def _ensure_builtins() -> None:
    if _BEHAVIORS:
        return
    from commflock.agents import builtin_behaviors

    builtin_behaviors.register_all()


def require_reachable_goal(ctx: AgentContext, nav: "NavigationFunction") -> None:
    """Refuse a goal the group's agents cannot reach on their navigation grid.

    For a behavior's ``prepare``: ``nav`` is the navigation function it built towards
    ``ctx.goal``, so the check reads the grid the run uses and builds nothing.

    Raises
    ------
    ScenarioError
        Naming the goal's field, when the goal has no free grid cell within its arrival
        radius plus one ξ, or an agent of the group starts walled off from it.
    """
    from commflock.agents.geometry.reachability import goal_snap_m, joined_to_goal

    scenario, index = ctx.scenario, ctx.group_index
    field = f"groups[{index}].goal" if ctx.group.goal is not None else "goal.position"
    goal = tuple(float(v) for v in nav.requested_goal)
    snap = goal_snap_m(nav)
    if snap > scenario.goal.radius_m + nav.xi:
        raise ScenarioError(scenario.source, field,
                            f"{goal} has no free cell of groups[{index}]'s navigation grid (xi = {nav.xi} m) within "
                            f"goal.radius_m + xi; the nearest is {snap:.3g} m away: obstacles enclose it")
    first = ctx.agent_id
    starts = start_positions(scenario)[first:first + ctx.group.count]
    cut_off = np.flatnonzero(~joined_to_goal(nav, starts))
    if cut_off.size:
        x, y = starts[int(cut_off[0])]
        raise ScenarioError(scenario.source, field,
                            f"{goal} cannot be reached from agent {first + int(cut_off[0])}'s start ({x:.3g}, {y:.3g}) "
                            f"on groups[{index}]'s navigation grid (xi = {nav.xi} m): obstacles wall it off"
                            + (f" ({cut_off.size} of {ctx.group.count} agents)" if cut_off.size > 1 else ""))
