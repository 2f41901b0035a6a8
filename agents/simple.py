"""The two baseline behaviors: ``hold`` (stand still) and ``goto`` (straight to the goal).

``goto`` ignores every other body: it is the baseline that collides, which is what makes
the world's contact count a real measurement (scenario ``crossing``).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from commflock.agents.behavior import Action, AgentContext, Observation

__all__ = ["Hold", "GoTo"]


class Hold:
    """Stand still: zero velocity every tick."""

    name: ClassVar[str] = "hold"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        self.ctx = ctx

    def initial_state(self) -> None:
        return None

    def step(self, state: Any, obs: Observation) -> tuple[Any, Action]:
        x, y = float(obs.pose[0]), float(obs.pose[1])
        return state, Action("velocity", (0.0, 0.0), mode="hold", waypoint=(x, y))


class GoTo:
    """Drive straight to the goal at the group's ``v_max`` [m/s], stopping on arrival.

    The velocity is capped so that the agent does not overshoot the goal within one tick.
    """

    name: ClassVar[str] = "goto"
    needs_radio: ClassVar[bool] = False

    def __init__(self, ctx: AgentContext) -> None:
        if ctx.goal is None:
            raise ValueError(f"agent {ctx.agent_id}: behavior 'goto' needs a goal (goal.position or the group's goal)")
        self.ctx = ctx
        self.goal = ctx.goal
        self.v_max = ctx.group.v_max

    def initial_state(self) -> None:
        return None

    def step(self, state: Any, obs: Observation) -> tuple[Any, Action]:
        dx = self.goal[0] - float(obs.pose[0])
        dy = self.goal[1] - float(obs.pose[1])
        dist = math.hypot(dx, dy)
        speed = min(self.v_max, dist / self.ctx.dt)
        if dist < 1e-9:
            u = (0.0, 0.0)
        else:
            u = (speed * dx / dist, speed * dy / dist)
        mode = "arrived" if dist <= self.ctx.scenario.goal.radius_m else "driving"
        return state, Action("velocity", u, mode=mode, waypoint=self.goal, extra={"goal_dist_m": dist})
