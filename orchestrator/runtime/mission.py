"""Supervising a running mission: faults, deaths, restarts, memory.

The orchestrator's loop calls :meth:`Mission.poll` every few tens of milliseconds. It
applies the fault plan when the clock reaches each fault's tick (and live fault commands
sent with ``commflock kill|freeze|thaw|restart RUN TARGET``), turns every vanished
liveliness token into a ``death`` event with its detection delay, restarts processes by
their role's policy after the back-off, and samples the memory of the run's processes.

If the world dies it is restarted from the last ``world/state`` it published and the run
goes on from that tick: the state carries every pose, velocity and the world's counts,
and the agents keep nothing of the world's but what they sense, so nothing else needs
to be restored (see docs/architecture.md).
"""

from __future__ import annotations

import signal
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import psutil

from commflock.bus.scenario import Scenario
from commflock.orchestrator.runtime.faults import SIGNALS, PlannedFault
from commflock.orchestrator.runtime.launcher import Child, Launcher

__all__ = ["Mission", "FaultRecord", "EXIT_GRACE_S"]

#: How long a process whose token has vanished may take to exit before it counts as dead
#: [s]. A world that has run its last tick undeclares its token and then closes its
#: session; on a loaded machine that can take well over 50 ms, and a shorter grace would
#: report a clean end as an unplanned death. A SIGKILLed process has exited by the
#: time its token goes; a frozen one is still there after the grace.
EXIT_GRACE_S = 2.0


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
    back_after_s: float | None = None

    def as_detail(self) -> dict[str, Any]:
        return {
            "at_s": self.at_s, "tick": self.tick, "action": self.action, "pid": self.pid,
            "detected_after_s": self.detected_after_s, "back_after_s": self.back_after_s,
        }


@dataclass
class Mission:
    """The supervision state of one run (see module docstring)."""

    scenario: Scenario
    launcher: Launcher
    supervisor: Any
    events: Any
    t_start: float
    plan: list[PlannedFault]
    world_restore: Callable[[], dict | None]
    resume: Callable[[int, set[int]], None] = lambda k, dead: None
    faults: list[FaultRecord] = field(default_factory=list)
    live_requests: list[tuple[str, str]] = field(default_factory=list)
    restarts_due: dict[str, float] = field(default_factory=dict)
    stopping: bool = False
    peak_memory_mb: float = 0.0
    measure_pss: bool = False
    pss_mb: float | None = None
    _last_memory: float = 0.0
    _open_faults: dict[str, FaultRecord] = field(default_factory=dict)
    # name: (when its token went, end of its grace, its process, first look)
    _vanished: dict[str, tuple[float, float, Any, bool]] = field(default_factory=dict)

    def poll(self, k: int) -> None:
        now = time.monotonic()
        if self.plan and self.plan[0].tick <= k:
            self._barrier(k)
        while self.live_requests:
            action, target = self.live_requests.pop(0)
            self.apply(action, target, k)
        self._deaths(now)
        self._appearances()
        for name, due in list(self.restarts_due.items()):
            if now >= due and not self.stopping:
                del self.restarts_due[name]
                self._restart(name)
        if now - self._last_memory > 1.0:
            self._last_memory = now
            self.peak_memory_mb = max(self.peak_memory_mb, self.memory_mb())
        if self.measure_pss and self.pss_mb is None and k >= self.scenario.ticks // 2:
            self.pss_mb = self.memory_mb(pss=True, roles=("agent",))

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
        deadline = time.monotonic() + 15.0
        for fault in due:
            if fault.action in ("kill", "term"):
                self._wait_token(fault.target, False, deadline)
            elif fault.action == "restart":
                self._deaths(time.monotonic())
                self._wait_token(fault.target, False, deadline)
                self._restart(fault.target)
                self.restarts_due.pop(fault.target, None)
                self._wait_token(fault.target, True, deadline)
        self._deaths(time.monotonic())
        dead = {int(f.target.split("/")[1]) for f in due
                if f.target.startswith("agent/") and not self.supervisor.present(f.target)}
        self.resume(k, dead)

    def _wait_token(self, name: str, present: bool, deadline: float) -> None:
        while self.supervisor.present(name) != present and time.monotonic() < deadline:
            time.sleep(0.002)

    def apply(self, action: str, target: str, k: int) -> None:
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
    def _deaths(self, now: float) -> None:
        """Turn vanished tokens into ``exit`` (status 0) or ``death`` events.

        A process still running when its token went is given :data:`EXIT_GRACE_S` to
        exit (polled, the loop is not held up), and all of it once the run is stopping.
        """
        for name, when in self.supervisor.take_deaths():
            child = self.launcher.children.get(name)
            self._vanished[name] = (when, now + EXIT_GRACE_S, child.process if child is not None else None, True)
        for name, (when, grace_ends, process, first) in list(self._vanished.items()):
            exitcode = None
            record = self._open_faults.get(name)
            # a process we killed, or one the run is stopping, is waited for (it exits
            # now); a frozen one is known not to be exiting
            certain = self.stopping or (record is not None and record.action in ("kill", "term", "restart"))
            frozen = record is not None and record.action == "freeze"
            if process is not None:
                process.join(max(0.0, grace_ends - time.monotonic()) if certain else 0.05 if first else 0.0)
                exitcode = process.exitcode
                if exitcode is None and now < grace_ends and not (certain or frozen):
                    self._vanished[name] = (when, grace_ends, process, False)
                    continue  # still exiting, perhaps: look again at the next poll
            del self._vanished[name]
            child = self.launcher.children.get(name)
            detail: dict[str, Any] = {"at_s": when - self.t_start}
            if exitcode is not None:
                detail["exitcode"] = exitcode
            if record is not None and record.detected_after_s is None:
                record.detected_after_s = when - record.wall
                detail["detected_after_s"] = record.detected_after_s
                detail["fault"] = record.action
            normal = exitcode == 0
            self.events.put("exit" if normal else "death", name, **detail)
            if child is None or normal or self.stopping or child.process is not process:
                continue  # (a process restarted meanwhile, by a fault's barrier, is not restarted again)
            role = child.role
            if self.scenario.supervision.policy(role) == "on-failure" and not frozen and name not in self.restarts_due:
                self.restarts_due[name] = now + self.scenario.supervision.backoff_s

    def _appearances(self) -> None:
        for name, when in self.supervisor.take_appearances():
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

    def memory_mb(self, *, pss: bool = False, roles: tuple[str, ...] | None = None) -> float:
        """Total resident (or proportional, ``pss``) memory [MB] of the run's live processes."""
        total = 0
        for child in self.launcher.children.values():
            if child.alive() and child.pid and (roles is None or child.role in roles):
                try:
                    proc = psutil.Process(child.pid)
                    total += proc.memory_full_info().pss if pss else proc.memory_info().rss
                except psutil.Error:
                    continue
        return total / 2**20

    def summary(self) -> list[dict[str, Any]]:
        return [{"target": f.target, **f.as_detail()} for f in self.faults]
