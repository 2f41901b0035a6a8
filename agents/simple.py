"""The two baseline behaviors: ``hold`` (stand still) and ``goto`` (straight to the goal).

``goto`` ignores every other body: it is the baseline that collides, which is what makes
the world's contact count a real measurement (scenario ``crossing``).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from commflock.agents.behavior import Action, AgentContext, Observation, require_reachable_goal

__all__ = ["Hold", "GoTo"]

#: the most cells a side of the grid on which ``goto`` checks its goal is reachable
GRID_CELLS = 500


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
    needs_goal: ClassVar[bool] = True

    def __init__(self, ctx: AgentContext) -> None:
        if ctx.goal is None:
            raise ValueError(f"agent {ctx.agent_id}: behavior 'goto' needs a goal (goal.position or the group's goal)")
        self.ctx = ctx
        self.goal = ctx.goal
        self.v_max = ctx.group.v_max

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: refuse a goal that obstacles wall off from the group's starts.

        Checked on a navigation grid of spacing ξ = the bodies' radius (a gap narrower
        than about 2ξ closes: one a body does not fit through), coarser on a large map
        so that the grid keeps at most 500 cells a side; a map without obstacles walls
        nothing off and builds none.

        Raises
        ------
        ScenarioError
            Naming the goal (:func:`~commflock.agents.behavior.require_reachable_goal`).
        """
        world = ctx.scenario.world
        if not world.obstacles or ctx.goal is None:
            return
        from commflock.agents.geometry.navigation_cache import scenario_navigation

        xmin, ymin, xmax, ymax = world.bounds
        xi = max(ctx.group.radius_m, max(xmax - xmin, ymax - ymin) / GRID_CELLS)
        require_reachable_goal(ctx, scenario_navigation(ctx.scenario, ctx.goal, xi, ctx.cache_dir))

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
