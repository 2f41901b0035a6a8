"""Behaviors loaded by path in the tests (``behavior = "plugin_behaviors:Name"``)."""

from typing import ClassVar

from commflock.agents.behavior import Action


class Boom:
    """Drives east, and raises from tick 5 on: the agent must brake, not die."""

    name: ClassVar[str] = "boom"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx):
        self.ctx = ctx

    def initial_state(self):
        return None

    def step(self, state, obs):
        if obs.k >= 5:
            raise RuntimeError("the controller has a bug")
        return state, Action("velocity", (0.5, 0.0), mode="east")
