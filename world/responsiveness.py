"""Which agents still answer: the lock-step's own evidence of a frozen robot.

The world waits each tick for every alive agent's command, up to the scenario's
``deadline_s``. An agent that missed its deadline ``freeze_after_misses`` ticks in a row
and sent nothing at all for ``freeze_after_s`` of wall time since it was first asked (the
first tick it was expected in after its last status) is taken for frozen (a
SIGSTOPped process, a hung interpreter): the world then treats it as it treats an agent
whose liveliness token went, silent in every sense and braked, and stops waiting for it.
An agent that is merely slow still answers, late, and every status heard restarts its
count, so it is never taken for frozen; a frozen one that answers again (thawed) is
alive again at once, as is one whose token comes back (restarted, or reconnected).

This needs no lease: the session's lease can then be as long as an overloaded machine
needs (a starved session must not be dropped) while a frozen agent is still found
within about a second. :class:`Responsiveness` is plain state advanced by explicit wall
times [s], so the world loop feeds it and the tests drive it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable

__all__ = ["FreezeRule", "Responsiveness"]


@dataclass(frozen=True)
class FreezeRule:
    """When an agent that does not answer is taken for frozen.

    Attributes
    ----------
    after_s : float
        Nothing heard from it for at least this long [s, wall time] ...
    after_misses : int
        ... and its deadline missed at least this many ticks in a row.
    """

    after_s: float = 1.0
    after_misses: int = 1


class Responsiveness:
    """Per agent: when it was last heard, its missed deadlines in a row, whether it is frozen.

    Parameters
    ----------
    n : int
        Number of agents.
    rule : FreezeRule
        When a silent agent is taken for frozen.

    Examples
    --------
    >>> r = Responsiveness(2, FreezeRule(after_s=1.0, after_misses=1))
    >>> r.asked({0, 1}, now=0.0)  # tick 0 goes out
    >>> r.heard(0, now=0.1)
    False
    >>> r.judge(missed={1}, expected={0, 1}, now=0.5)  # silent for 0.5 s only
    []
    >>> r.asked({0, 1}, now=0.5)  # tick 1
    >>> r.judge(missed={1}, expected={0, 1}, now=1.2)
    [(1, 1.2)]
    >>> r.frozen
    {1}
    >>> r.heard(1, now=1.5)  # it answered: back
    True
    """

    def __init__(self, n: int, rule: FreezeRule) -> None:
        self.rule = rule
        self.owing_since: list[float | None] = [None] * n  # asked, and silent since [s]
        self.misses = [0] * n
        self.frozen: set[int] = set()

    def asked(self, expected: Iterable[int], now: float) -> None:
        """A tick went out at ``now`` [s] awaiting the commands of ``expected``."""
        for i in expected:
            if self.owing_since[i] is None:
                self.owing_since[i] = now

    def heard(self, agent_id: int, now: float) -> bool:
        """A status came from ``agent_id`` at ``now`` [s]; True if it was frozen (it is back)."""
        self.owing_since[agent_id] = None
        self.misses[agent_id] = 0
        return self._thaw(agent_id)

    def came_up(self, agent_id: int, now: float) -> bool:
        """The agent's liveliness token appeared at ``now`` [s]; True if it was frozen.

        A token that comes is a new instance or a session that reconnected: either lives,
        and it owes nothing until the next tick asks it.
        """
        return self.heard(agent_id, now)

    def judge(self, missed: Iterable[int], expected: Iterable[int], now: float) -> list[tuple[int, float]]:
        """Count one tick's deadlines and return the agents newly taken for frozen.

        Parameters
        ----------
        missed : iterable of int
            The agents whose command of the tick did not come (alive ones only).
        expected : iterable of int
            The agents whose command was awaited (alive when the tick went out).
        now : float
            Wall time [s] at the end of the tick's wait.

        Returns
        -------
        list of (int, float)
            Each newly frozen agent and how long it had been silent [s], by id.
        """
        missed = set(missed)
        if not missed and self.rule.after_misses >= 1:  # nobody missed: no count grows, nobody freezes
            self.misses = [0] * len(self.misses)
            return []
        expected = set(expected)
        out = []
        for i in range(len(self.misses)):
            self.misses[i] = self.misses[i] + 1 if i in missed and i in expected else 0
            since = self.owing_since[i]
            silent_s = 0.0 if since is None else now - since
            if (self.misses[i] >= self.rule.after_misses and silent_s >= self.rule.after_s
                    and i not in self.frozen):
                self.frozen.add(i)
                out.append((i, silent_s))
        return out

    def _thaw(self, agent_id: int) -> bool:
        if agent_id in self.frozen:
            self.frozen.discard(agent_id)
            return True
        return False
