"""Supervising a running mission: liveliness, deaths, restarts, faults, memory.

Everything the orchestrator watches arrives on other threads (zenoh's callbacks for
liveliness tokens, the clock and live fault commands; the fork server's reader for exit
codes; a signal handler for a stop) and lands in one :class:`Supervisor` behind one
condition variable. The orchestrator's thread waits on it (:meth:`Supervisor.step`) and
acts when something came in or a deadline fell due:

- the fault plan when the clock reaches each fault's tick, and live fault commands sent
  with ``commflock kill|freeze|thaw|restart RUN TARGET``;
- every vanished token, and every agent the world takes for frozen (it kept missing its
  deadlines: ``world/unresponsive``), becomes an ``exit`` (status 0) or ``death`` event
  with its detection delay and what found it (``detected_by``: ``lease`` for the token,
  ``deadline`` for the world's verdict), once the process's exit code is known or its
  grace is over; a planned fault is timed from its signal, a process killed from outside
  from its exit (as the fork server reaped it);
- processes are restarted by their role's policy after the back-off;
- the memory of the run's processes is sampled: the sum of their resident sets once a
  second; their total proportional set (PSS) by :attr:`Supervisor.pss`, a
  :class:`~commflock.orchestrator.runtime.memory.PssSampler` on its own thread, asked for
  the agents' PSS once half-way (see :mod:`commflock.orchestrator.runtime.memory`).

Some things end the run instead (:attr:`Supervisor.failure`): any child that exits while
the run is launching; a process that dies again after ``max_restarts`` restarts within
``restart_window_s`` (``[supervision]``; only restarts after an unplanned death count, not
the faults a scenario or ``commflock kill`` asked for); a recorder that found its disk full.

If the world dies it is restarted from the last ``world/state`` it published and the run
goes on from that tick: the state carries every pose, velocity and the world's counts,
and the agents keep nothing of the world's but what they sense, so nothing else needs
to be restored (see docs/architecture.md).
"""

from __future__ import annotations

import signal
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import psutil
import zenoh

from commflock.bus import keys
from commflock.bus.proc import EXIT_DISK_FULL
from commflock.bus.scenario import Scenario
from commflock.orchestrator.runtime.faults import SIGNALS, PlannedFault
from commflock.orchestrator.runtime.launcher import Child, Launcher
from commflock.orchestrator.runtime.memory import PssSampler, rss_sum_mb

__all__ = ["Supervisor", "FaultRecord", "Failure", "describe_exit", "EXIT_GRACE_S", "MEMORY_PERIOD_S"]

#: How long a process whose token has vanished may take to exit before it counts as dead
#: [s]. A world that has run its last tick undeclares its token and then closes its
#: session; on a loaded machine that can take longer than 50 ms, and a clean end must not
#: be reported as an unplanned death. A SIGKILLed process has exited by the time its
#: token goes; a frozen one is still there after the grace.
EXIT_GRACE_S = 2.0

#: How often the sum of the run's resident sets is sampled [s] (a read of /proc/PID/statm
#: each: 2.5 ms of CPU for 101 processes).
MEMORY_PERIOD_S = 1.0

#: How long a fault's barrier waits for its effect (a token gone, or back) [s].
BARRIER_TIMEOUT_S = 15.0


@dataclass
class FaultRecord:
    """One applied fault, as ``summary.json`` lists it."""

    at_s: float
    tick: int
    action: str
    target: str
    wall: float
    pid: int | None = None
    detected_after_s: float | None = None
    detected_by: str | None = None
    back_after_s: float | None = None

    def as_detail(self) -> dict[str, Any]:
        return {
            "at_s": self.at_s, "tick": self.tick, "action": self.action, "pid": self.pid,
            "detected_after_s": self.detected_after_s, "detected_by": self.detected_by,
            "back_after_s": self.back_after_s,
        }


@dataclass(frozen=True)
class Failure:
    """Why the run must end now: a reason (``summary.json``'s ``ended.reason``) and one
    line naming the process."""

    reason: str
    detail: str


def describe_exit(exitcode: int | None) -> str:
    """``exited with status 1``, ``was killed by SIGKILL``, or ``could not be started``."""
    if exitcode is None:
        return "could not be started"
    if exitcode < 0:
        try:
            return f"was killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"was killed by signal {-exitcode}"
    return f"exited with status {exitcode}"


@dataclass
class _Vanished:
    """A process whose token went (or that the world took for frozen): when, until when it
    may still exit, which instance, and what found it (``lease`` or ``deadline``)."""

    when: float
    grace_ends: float
    process: Any
    by: str = "lease"


@dataclass(eq=False)
class Supervisor:
    """The supervision state of one run (see module docstring).

    Inputs, callable from any thread: :meth:`on_token` / :meth:`token_changed`,
    :meth:`world_verdict`, :meth:`on_clock`, :meth:`on_exit`, :meth:`request_fault`, :meth:`request_stop`,
    :meth:`fail`. The orchestrator's thread calls :meth:`wait_present` while launching
    (``launching`` true: any exit is a failure), then :meth:`step` until :meth:`finished`,
    then :meth:`settle` as it stops.
    """

    scenario: Scenario
    launcher: Launcher | Any
    events: Any
    t_start: float
    plan: list[PlannedFault] = field(default_factory=list)
    world_restore: Callable[[], dict | None] = lambda: None
    resume: Callable[[int, set[int], set[int]], None] = lambda k, dead, back: None
    k: int = 0
    faults: list[FaultRecord] = field(default_factory=list)
    restarts_due: dict[str, float] = field(default_factory=dict)
    stopping: bool = False
    stop_requested: bool = False
    launching: bool = True
    failure: Failure | None = None
    #: the largest sum of the processes' resident sets [MB]: a page shared by n processes counts n times
    peak_rss_sum_mb: float = 0.0
    pss: PssSampler = field(init=False)
    cond: threading.Condition = field(default_factory=threading.Condition)
    _present: dict[str, bool] = field(default_factory=dict)  # token present and not taken for frozen
    _token: dict[str, bool] = field(default_factory=dict)
    # present names by role ("agent"): the launch asks after every token, a thousand times
    _count: dict[str, int] = field(default_factory=dict)
    _silenced: set[str] = field(default_factory=set)  # agents the world takes for frozen
    _changes: list[tuple[str, bool, float, str]] = field(default_factory=list)  # (name, present, when, by)
    _live: list[tuple[str, str]] = field(default_factory=list)
    _exited: bool = False  # a child exited since the last step
    _next_memory: float = 0.0
    _agents_pss_asked: bool = False
    _open_faults: dict[str, FaultRecord] = field(default_factory=dict)
    _vanished: dict[str, _Vanished] = field(default_factory=dict)
    _restarted_at: dict[str, list[float]] = field(default_factory=dict)  # unplanned restarts, per process

    def __post_init__(self) -> None:
        self.pss = PssSampler(self.pids)

    # -- inputs (any thread) ------------------------------------------------------------
    def on_token(self, sample: zenoh.Sample) -> None:
        """zenoh liveliness callback: a token of the run came or went."""
        try:
            role, ident = keys.parse_alive(str(sample.key_expr))
        except ValueError:
            return
        self.token_changed(f"{role}/{ident}", sample.kind == zenoh.SampleKind.PUT)

    def token_changed(self, name: str, present: bool) -> None:
        """The token of ``name`` (``agent/3``) appeared (``present``) or vanished, now."""
        with self.cond:
            self._token[name] = present
            if present:
                self._silenced.discard(name)  # a token that comes is a live instance
            self._update(name, "lease")

    def world_verdict(self, frozen: list[str], back: list[str]) -> None:
        """The world took the agents ``frozen`` (``agent/3``) for frozen, and those ``back``
        answered again, now (``world/unresponsive``)."""
        with self.cond:
            for name in frozen:
                self._silenced.add(name)
                self._update(name, "deadline")
            for name in back:
                self._silenced.discard(name)
                self._update(name, "deadline")

    def _update(self, name: str, by: str) -> None:
        """Note a change of ``name``'s presence, if any (under the lock): a death found by
        its lease and by the world's deadline counts once."""
        present = self._token.get(name, False) and name not in self._silenced
        was = self._present.get(name)
        if was is not None and was == present:
            return
        self._present[name] = present
        if present or was:
            role = name.partition("/")[0]
            self._count[role] = self._count.get(role, 0) + (1 if present else -1)
        self._changes.append((name, present, time.monotonic(), by))
        self.cond.notify_all()

    def on_clock(self, k: int) -> None:
        """The world's clock reached tick ``k``; wakes the supervisor only if a fault is due."""
        with self.cond:
            self.k = k
            if self.plan and self.plan[0].tick <= k:
                self.cond.notify_all()

    def on_exit(self, child: Child) -> None:
        """A child's exit code is known (the fork server's reader thread).

        While launching, any exit ends the run; so does a full disk at any time.
        """
        exitcode = child.process.exitcode if child.process is not None else None
        if self.launching:
            self.fail("child failed at launch", f"{child.name} {describe_exit(exitcode)} during launch")
        elif exitcode == EXIT_DISK_FULL:
            self.fail("disk full", f"{child.name} {describe_exit(exitcode)}: no space left on the disk it writes to")
        with self.cond:
            self._exited = True
            self.cond.notify_all()

    def fail(self, reason: str, detail: str) -> None:
        """End the run at the next step, for ``reason`` (the first failure is kept; none
        after a stop was asked for or while stopping)."""
        with self.cond:
            if self.failure is None and not self.stop_requested and not self.stopping:
                self.failure = Failure(reason, detail)
            self.cond.notify_all()

    def request_fault(self, action: str, target: str) -> None:
        """Apply ``action`` to ``target`` at the next step (a live ``commflock kill ...``)."""
        with self.cond:
            self._live.append((action, target))
            self.cond.notify_all()

    def request_stop(self) -> None:
        """Stop supervising at the next step (Ctrl-C, SIGTERM)."""
        with self.cond:
            self.stop_requested = True
            self.cond.notify_all()

    # -- queries --------------------------------------------------------------------------
    def present(self, name: str) -> bool:
        with self.cond:
            return self._present.get(name, False)

    def count_present(self, role: str) -> int:
        with self.cond:
            return self._count.get(role, 0)

    def wait_present(self, names: list[str], timeout_s: float) -> bool:
        """Wait until every token in ``names`` is present [s]; False on timeout, a stop or a failure."""
        with self.cond:
            return self.cond.wait_for(
                lambda: self.ending() or all(self._present.get(n, False) for n in names),
                timeout_s) and not self.ending()

    def wait_starting_below(self, role: str, started: int, limit: int, timeout_s: float) -> bool:
        """Wait until fewer than ``limit`` of the ``started`` processes of ``role`` lack their
        token [s]; True then, or once the run is ending; False if ``timeout_s`` passed first."""
        with self.cond:
            return self.cond.wait_for(lambda: self.ending() or started - self.count_present(role) < limit, timeout_s)

    def wait_launched(self, names: list[str], timeout_s: float, stall_s: float) -> list[str]:
        """Wait until every token in ``names`` is present: at most ``timeout_s`` [s], and at most
        ``stall_s`` [s] after the last of them came up (or the wait began).

        Returns the names still missing ([] when all came, or the run is ending). A launch
        that makes no progress for ``stall_s`` has a process hanging in its start-up: waiting
        out the whole timeout would only delay the error.
        """
        start = time.monotonic()
        with self.cond:
            def missing() -> list[str]:
                return [n for n in names if not self._present.get(n, False)]

            last_up, count = start, -1
            while True:
                left = missing()
                if not left or self.ending():
                    return [] if self.ending() else left
                now = time.monotonic()
                if len(left) != count:  # someone came up: the stall window restarts
                    last_up, count = now, len(left)
                wait_s = min(start + timeout_s, last_up + stall_s) - now
                if wait_s <= 0:
                    return left
                self.cond.wait(wait_s)

    def ending(self) -> bool:
        """A stop was asked for or a failure ends the run."""
        with self.cond:
            return self.stop_requested or self.failure is not None

    def finished(self) -> bool:
        """A stop was asked for, a failure ends the run, or the world is done: finished,
        or dead for good."""
        if self.ending():
            return True
        world = self.launcher.children.get("world/0")
        if world is None or world.process is None or not world.process.join(0):
            return False
        return world.process.exitcode == 0 or ("world/0" not in self.restarts_due
                                               and self.scenario.supervision.world == "never")

    # -- the orchestrator's thread --------------------------------------------------------
    def step(self, timeout_s: float | None = None) -> None:
        """Wait until something came in or a deadline is due (``timeout_s`` [s] at most), act."""
        with self.cond:
            wait_s = self._until_next_deadline(time.monotonic())
            if timeout_s is not None:
                wait_s = min(wait_s, timeout_s)
            self.cond.wait_for(self._has_work, wait_s)
            self._exited = False
            live, self._live = self._live, []
            k = self.k
        now = time.monotonic()
        if self.plan and self.plan[0].tick <= k:
            self._barrier(k)
        for action, target in live:
            self.apply(action, target, k)
        self._take_changes()
        if not self.stopping:
            for name, due in list(self.restarts_due.items()):
                if now >= due:
                    del self.restarts_due[name]
                    self._restart(name)
        if now >= self._next_memory:
            self._next_memory = now + MEMORY_PERIOD_S
            self.peak_rss_sum_mb = max(self.peak_rss_sum_mb, self.rss_sum_mb())
        if not self._agents_pss_asked and k >= self.scenario.ticks // 2:
            self._agents_pss_asked = True
            self.pss.request()

    def settle(self) -> None:
        """As the run stops: report every token gone so far, waiting out their graces."""
        self.stopping = True
        self._take_changes()

    def _has_work(self) -> bool:
        return (self.stop_requested or self.failure is not None or self._exited or bool(self._changes) or bool(self._live)
                or bool(self.plan and self.plan[0].tick <= self.k))

    def _until_next_deadline(self, now: float) -> float:
        """Seconds until the next restart, grace end or memory sample is due."""
        dues = [self._next_memory, *(v.grace_ends for v in self._vanished.values())]
        if not self.stopping:
            dues.extend(self.restarts_due.values())
        return max(0.0, min(dues) - now)

    # -- faults ---------------------------------------------------------------------------
    def _barrier(self, k: int) -> None:
        """Apply every fault due by tick k, wait for its effect, then let the world go on.

        A kill or term waits for the token to vanish, a restart for it to come back (the
        process rejoins at this very tick); freeze and thaw take effect at once.
        """
        due = []
        while self.plan and self.plan[0].tick <= k:
            fault = self.plan.pop(0)
            self.apply(fault.action, fault.target, k)
            due.append(fault)
        deadline = time.monotonic() + BARRIER_TIMEOUT_S
        for fault in due:
            if fault.action in ("kill", "term"):
                self._wait_token(fault.target, False, deadline)
            elif fault.action == "restart":
                # the old instance's death is told before the new one starts: told after,
                # it would be taken for the new instance's and waited for
                self._wait_token(fault.target, False, deadline)
                self._take_changes()
                self._restart(fault.target)
                self.restarts_due.pop(fault.target, None)
                self._wait_token(fault.target, True, deadline)
        self._take_changes()
        # the agents these faults killed; a thawed agent the world took for frozen is back
        # when the world hears from it, which the world sees before we do
        dead = {int(f.target.split("/")[1]) for f in due
                if f.target.startswith("agent/") and f.action in ("kill", "term", "restart")
                and not self.present(f.target)}
        back = {int(f.target.split("/")[1]) for f in due
                if f.action == "restart" and f.target.startswith("agent/") and self.present(f.target)}
        self.resume(k, dead, back)

    def _wait_token(self, name: str, present: bool, deadline: float) -> None:
        with self.cond:
            self.cond.wait_for(lambda: self._present.get(name, False) == present,
                               max(0.0, deadline - time.monotonic()))

    def apply(self, action: str, target: str, k: int) -> None:
        """Apply fault ``action`` (kill, term, freeze, thaw, restart) to ``target`` at tick k."""
        child = self.launcher.children.get(target)
        record = FaultRecord(at_s=k * self.scenario.dt_s, tick=k, action=action, target=target,
                             wall=time.monotonic(), pid=child.pid if child else None)
        self.faults.append(record)
        if child is None:
            self.events.put("fault", target, action=action, at_s=record.at_s, problem="no such process")
            return
        if action == "restart":
            self._open_faults[target] = record
            if child.alive():
                self.launcher.signal(child, signal.SIGCONT)
                self.launcher.signal(child, signal.SIGKILL)
            else:
                record.detected_after_s = 0.0  # already down: the restart is what we wait for
            self.restarts_due[target] = time.monotonic()
        else:
            if action in ("kill", "term", "freeze"):
                self._open_faults[target] = record
            self.launcher.signal(child, SIGNALS[action])
        me = psutil.Process()  # the orchestrator holds the run's router: watch it for leaks
        self.events.put("fault", target, action=action, at_s=record.at_s, tick=k, pid=record.pid,
                        router_fds=me.num_fds(), router_rss_mb=me.memory_info().rss / 2**20)

    # -- deaths and restarts ------------------------------------------------------------
    def _take_changes(self) -> None:
        """Tokens that went become exits or deaths (see below), then tokens that came close
        their faults: a restarted process's death is told before its return."""
        with self.cond:
            changes, self._changes = self._changes, []
        for name, present, when, by in changes:
            if not present:
                child = self.launcher.children.get(name)
                self._vanished[name] = _Vanished(when, time.monotonic() + EXIT_GRACE_S,
                                                 child.process if child is not None else None, by)
        self._settle_vanished(time.monotonic())
        for name, present, when, _ in changes:
            if present:
                self._appeared(name, when)

    def _settle_vanished(self, now: float) -> None:
        """Turn vanished tokens into ``exit`` (status 0) or ``death`` events.

        A token's process is given :data:`EXIT_GRACE_S` to exit: waited for if it was
        killed or the run is stopping (it exits now), else looked at again when its exit
        or its grace's end wakes the supervisor. A frozen one is known not to be exiting,
        and one the orchestrator does not run has no exit to wait for.
        """
        for name, gone in list(self._vanished.items()):
            record = self._open_faults.get(name)
            frozen = record is not None and record.action == "freeze"
            certain = self.stopping or (record is not None and record.action in ("kill", "term", "restart"))
            process = gone.process
            if process is not None and certain:
                process.join(max(0.0, gone.grace_ends - time.monotonic()))
            exitcode = process.exitcode if process is not None else None
            if exitcode is None and process is not None and now < gone.grace_ends and not (frozen or certain):
                continue  # still exiting, perhaps
            del self._vanished[name]
            detail: dict[str, Any] = {"at_s": gone.when - self.t_start, "detected_by": gone.by}
            if exitcode is not None:
                detail["exitcode"] = exitcode
            if record is not None and record.detected_after_s is None:
                record.detected_after_s = gone.when - record.wall
                record.detected_by = gone.by
                detail["detected_after_s"] = record.detected_after_s
                detail["fault"] = record.action
            elif record is None and exitcode is not None and exitcode < 0 and process.exited_at is not None:
                # Killed by a signal from outside: timed from its exit, as a planned kill is from
                # its signal (a process exiting by itself undeclares its token first). The kernel
                # closes a dying process's sockets a moment before it reports the exit, so the
                # token can go first: then it was found at its exit (0).
                detail["detected_after_s"] = max(0.0, gone.when - process.exited_at)
            normal = exitcode == 0
            self.events.put("exit" if normal else "death", name, **detail)
            child = self.launcher.children.get(name)
            if child is None or normal or self.stopping or child.process is not process:
                continue  # (a process restarted meanwhile, by a fault's barrier, is not restarted again)
            if (self.scenario.supervision.policy(child.role) == "on-failure" and not frozen
                    and name not in self.restarts_due):
                if record is None and not self._may_restart(name, now, exitcode):
                    continue
                self.restarts_due[name] = now + self.scenario.supervision.backoff_s

    def _may_restart(self, name: str, now: float, exitcode: int | None) -> bool:
        """Count an unplanned restart of ``name``; past the limit, fail the run instead."""
        sup = self.scenario.supervision
        recent = [t for t in self._restarted_at.get(name, []) if now - t < sup.restart_window_s]
        if len(recent) >= sup.max_restarts:
            how = describe_exit(exitcode) if exitcode is not None else "died"
            self.fail("restart limit", f"{name} {how} after {len(recent)} restart(s) within "
                                       f"{sup.restart_window_s:g} s, the limit of [supervision] max_restarts = "
                                       f"{sup.max_restarts} in restart_window_s = {sup.restart_window_s:g}")
            return False
        self._restarted_at[name] = [*recent, now]
        return True

    def _appeared(self, name: str, when: float) -> None:
        record = self._open_faults.get(name)
        if record is not None and record.back_after_s is None and record.detected_after_s is not None:
            record.back_after_s = when - record.wall
            self.events.put("back", name, at_s=when - self.t_start, back_after_s=record.back_after_s,
                            fault=record.action)
            del self._open_faults[name]

    def _restart(self, name: str) -> None:
        child = self.launcher.children[name]
        if child.alive():
            self.launcher.signal(child, signal.SIGKILL)
            child.process.join(2.0)
        if child.role == "world":
            state = self.world_restore()
            remaining = tuple(sorted({f.tick for f in self.plan})) if self.scenario.mode == "lockstep" else ()
            child.kwargs = {**child.kwargs, "restore": state, "barriers": remaining}
        self.launcher.start(child)
        self.events.put("restart", name, pid=child.pid, starts=child.starts)

    def pids(self, roles: tuple[str, ...] | None = None) -> list[int]:
        """The pids of the run's live processes of ``roles`` (None: all of them)."""
        return [child.pid for child in list(self.launcher.children.values())  # a snapshot: any thread calls this
                if child.alive() and child.pid and (roles is None or child.role in roles)]

    def rss_sum_mb(self) -> float:
        """Sum of the resident sets [MB] of the run's live processes (shared pages once in each)."""
        return rss_sum_mb(self.pids())

    def summary(self) -> list[dict[str, Any]]:
        return [{"target": f.target, **f.as_detail()} for f in self.faults]
