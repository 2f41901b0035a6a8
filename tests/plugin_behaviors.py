"""Behaviors loaded by path in the tests (``behavior = "plugin_behaviors:Name"``)."""

from dataclasses import dataclass
from typing import ClassVar

from commflock.agents.behavior import Action
from commflock.bus.params import param


class _Plain:
    """What a behavior without settings or state needs: its context, no initial state."""

    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx):
        self.ctx = ctx

    def initial_state(self):
        return None


class Boom(_Plain):
    """Drives east, and raises from tick 5 on: the agent must brake, not die."""

    name: ClassVar[str] = "boom"

    def step(self, state, obs):
        if obs.k >= 5:
            raise RuntimeError("the controller has a bug")
        return state, Action("velocity", (0.5, 0.0), mode="east")


@dataclass(frozen=True)
class PacedSettings:
    """``Paced``: drives east at its speed."""

    speed: float = param(0.3, unit="m/s", lo=0.0, lo_open=True, doc="driving speed")


class Paced:
    """Drives east at ``params.speed``: a plug-in that declares its parameters."""

    name: ClassVar[str] = "paced"
    needs_radio: ClassVar[bool] = False
    Settings: ClassVar[type] = PacedSettings

    def __init__(self, ctx):
        self.ctx = ctx
        self.speed = ctx.settings.speed

    def initial_state(self):
        return None

    def step(self, state, obs):
        return state, Action("velocity", (self.speed, 0.0), mode="east")


class BrokenAtStart:
    """Raises as it is built: its agent process exits with status 1 before its token is up."""

    name: ClassVar[str] = "broken-at-start"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx):
        raise RuntimeError("this behavior cannot start")

    def initial_state(self):
        return None

    def step(self, state, obs):
        return state, Action("velocity", (0.0, 0.0))


class HangsAtStart:
    """Agent 1 never finishes starting (its token never comes up); the others start as ``hold``."""

    name: ClassVar[str] = "hangs-at-start"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx):
        if ctx.agent_id == 1:
            import threading

            threading.Event().wait()  # no timeout: a start-up that hangs

    def initial_state(self):
        return None

    def step(self, state, obs):
        return state, Action("velocity", (0.0, 0.0))


class Announcer(_Plain):
    """Stands still; agent 0 announces every tick that it yields through the next one, and
    every agent reports in ``extra["heard"]`` the neighbours it observes yielding (what
    reached it: the sense's flags, or by radio its inbox)."""

    name: ClassVar[str] = "announcer"

    def step(self, state, obs):
        heard = ",".join(str(i) for i in sorted(obs.yielding))
        return state, Action("velocity", (0.0, 0.0), mode="announcing" if self.ctx.agent_id == 0 else "listening",
                             extra={"heard": heard},
                             yield_until=obs.k + 1 if self.ctx.agent_id == 0 else None)
