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
from typing import Any, Callable, ClassVar, Protocol

import msgspec
import numpy as np

from commflock.bus.messages import Link
from commflock.bus.scenario import GroupSpec, Scenario

__all__ = [
    "AgentContext",
    "Observation",
    "Action",
    "Behavior",
    "register_behavior",
    "behavior_class",
    "behavior_names",
    "prepare_run",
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
        Neighbour id -> last tick it yields (thesis §4.3.3), from yield notices received
        before tick k.
    heading : float or None
        The operator's formation heading alpha [rad], if one was sent.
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
    neighbor_headings: np.ndarray | None = None
    neighbor_silent: np.ndarray = msgspec.field(default_factory=_no_ids)
    wheel_speed: float | None = None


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


class Behavior(Protocol):
    """The interface every behavior implements (see module docstring).

    ``needs_radio``: the step reads ``obs.link`` (the radio's figures of its tick; the agent
    then waits for them). ``steerable`` (optional, False if absent): the step reads
    ``obs.heading``, the operator's formation heading (``commflock steer``). An agent
    subscribes to links and headings only for behaviors that read them, so a behavior
    that does not declare them always sees None there, in the run and in its replay.
    """

    name: ClassVar[str]
    needs_radio: ClassVar[bool]
    steerable: ClassVar[bool]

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
        With the list of known names, if there is no such behavior.
    """
    _ensure_builtins()
    if ":" in name:
        module_name, _, attr = name.partition(":")
        try:
            module = importlib.import_module(module_name)
            return getattr(module, attr)
        except (ImportError, AttributeError) as exc:
            raise KeyError(f"cannot load plug-in behavior {name!r}: {exc}") from None
    loader = _BEHAVIORS.get(name)
    if loader is None:
        raise KeyError(f"unknown behavior {name!r}; known: {', '.join(sorted(_BEHAVIORS))}, or 'module:Class'")
    return loader()


def prepare_run(scenario: Scenario, cache_dir: str | None = None) -> None:
    """Let each group's behavior do its one-off work before launch (e.g. build its map).

    A behavior class may define ``prepare(ctx)``; it is called once per distinct group
    and goal with the context of that group's first agent. Unknown behaviors raise here,
    before any process starts.
    """
    first = 0
    seen: set[tuple[int, Any]] = set()
    for index, group in enumerate(scenario.groups):
        cls = behavior_class(group.behavior)
        ctx = AgentContext(agent_id=first, scenario=scenario, group=group, cache_dir=cache_dir)
        if hasattr(cls, "prepare") and (index, ctx.goal) not in seen:
            seen.add((index, ctx.goal))
            cls.prepare(ctx)
        first += group.count


def _ensure_builtins() -> None:
    if _BEHAVIORS:
        return
    from commflock.agents import builtin_behaviors

    builtin_behaviors.register_all()
