"""Which agents still answer: the lock-step's own evidence of a frozen robot.

The world waits each tick for every alive agent's command, up to the scenario's
``deadline_s``. An agent that missed its deadline ``freeze_after_misses`` ticks in a row
and sent nothing at all for ``freeze_after_s`` of wall time is taken for frozen (a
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
    now : float
        The wall time [s] silence counts from, until an agent is heard or its token comes.

    Examples
    --------
    >>> r = Responsiveness(2, FreezeRule(after_s=1.0, after_misses=1), now=0.0)
    >>> r.judge(missed={1}, expected={0, 1}, now=0.5)  # silent for 0.5 s only
    []
    >>> r.judge(missed={1}, expected={0, 1}, now=1.2)
    [(1, 1.2)]
    >>> r.frozen
    {1}
    >>> r.heard(1, now=1.5)  # it answered: back
    True
    """

    def __init__(self, n: int, rule: FreezeRule, now: float) -> None:
        self.rule = rule
        self.last_heard = [now] * n
        self.misses = [0] * n
        self.frozen: set[int] = set()

    def heard(self, agent_id: int, now: float) -> bool:
        """A status came from ``agent_id`` at ``now`` [s]; True if it was frozen (it is back)."""
        self.last_heard[agent_id] = now
        self.misses[agent_id] = 0
        return self._thaw(agent_id)

    def came_up(self, agent_id: int, now: float) -> bool:
        """The agent's liveliness token appeared at ``now`` [s]; True if it was frozen.

        A token that comes is a new instance or a session that reconnected: either lives,
        and its silence counts from now.
        """
        self.last_heard[agent_id] = now
        self.misses[agent_id] = 0
        return self._thaw(agent_id)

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
        expected = set(expected)
        out = []
        for i in range(len(self.misses)):
            self.misses[i] = self.misses[i] + 1 if i in missed and i in expected else 0
            silent_s = now - self.last_heard[i]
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
