"""The memory of a run's processes: the sum of their resident sets, and their total PSS.

A resident set counts every page a process maps, so pages shared by many processes (the
interpreter, numpy, numba's code, the memory-mapped navigation function) count once per
process in a sum of RSS: :func:`rss_sum_mb` overstates what a swarm holds many times over.
The proportional set size (PSS) splits each shared page among the processes that map it,
so :func:`pss_total_mb` is what the run holds.

PSS costs much more to read: the kernel walks every mapping of a process to answer
/proc/PID/smaps_rollup. Measured with ``bench/pss_cost.py`` at N = 100 (about 100
processes, a loaded machine, bench/README.md): one RSS sum 2.5 ms of CPU (psutil's; a
quarter of that from statm alone: ``bench/rss_sum.py``), one PSS total
0.45 to 0.61 s of CPU and 3 to 4 s of wall time. So :class:`PssSampler` reads PSS on a
thread of its own at the lowest CPU priority, every :data:`PSS_PERIOD_S` and when asked
(half-way through the run), never on the supervisor's thread, which the fault barriers
wait on.
"""

from __future__ import annotations

import os
import threading
from typing import Callable, Iterable

import psutil

__all__ = ["rss_sum_mb", "pss_total_mb", "PssSampler", "PSS_PERIOD_S"]

#: How often the sampler reads the run's total PSS [s]: under 2 % of one core at N = 100.
PSS_PERIOD_S = 30.0

#: bytes of a memory page (/proc/PID/statm counts pages)
PAGE_BYTES = os.sysconf("SC_PAGE_SIZE")


def rss_sum_mb(pids: Iterable[int]) -> float:
    """Sum of the resident sets [MB] of the processes ``pids`` (those gone are skipped).

    A page mapped by several processes counts once in each. Read from /proc/PID/statm, one
    read a process: the supervisor sums a thousand of them once a second, and psutil's
    ``Process(pid).memory_info()`` reads two files and builds an object for each (4-6x the
    CPU: ``bench/rss_sum.py``).
    """
    pages = 0
    for pid in pids:
        try:
            with open(f"/proc/{pid}/statm", "rb") as f:
                pages += int(f.read().split()[1])
        except (OSError, IndexError, ValueError):
            continue
    return pages * PAGE_BYTES / 2**20


def pss_total_mb(pids: Iterable[int]) -> float | None:
    """Total proportional set size [MB] of the processes ``pids`` (those gone are skipped).

    None when /proc shows the PSS of none of them (no smaps_rollup, or not allowed).
    """
    total, seen = 0, 0
    for pid in pids:
        try:
            total += psutil.Process(pid).memory_full_info().pss
            seen += 1
        except (psutil.Error, AttributeError):  # AttributeError: a platform whose psutil has no pss
            continue
    return total / 2**20 if seen else None


class PssSampler:
    """Samples a run's total PSS on a background thread; use as ``with PssSampler(pids):``.

    Parameters
    ----------
    pids : callable
        ``pids(roles)``: the pids of the run's live processes of ``roles`` (None: all).
    period_s : float
        Time between two samples of the total [s].

    Attributes
    ----------
    peak_mb : float or None
        The largest total PSS sampled [MB] (None: none could be read).
    agents_mb : float or None
        The agents' total PSS at the sample :meth:`request` asked for [MB].
    """

    def __init__(self, pids: Callable[[tuple[str, ...] | None], list[int]], *, period_s: float = PSS_PERIOD_S) -> None:
        self._pids = pids
        self.period_s = period_s
        self.peak_mb: float | None = None
        self.agents_mb: float | None = None
        self.samples = 0
        self._cond = threading.Condition()
        self._requested = False
        self._closing = False
        self._thread = threading.Thread(target=self._loop, name="pss-sampler", daemon=True)

    def __enter__(self) -> "PssSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        with self._cond:
            self._closing = True
            self._cond.notify()
        self._thread.join()

    def request(self) -> None:
        """Take a sample now, the agents' PSS with it (a call while one is pending does nothing)."""
        with self._cond:
            self._requested = True
            self._cond.notify()

    def sample(self, *, agents: bool = False) -> None:
        """One sample of the total (and with ``agents``, of the agents alone), on the caller's thread."""
        agent_pids = set(self._pids(("agent",))) if agents else set()
        per_pid = {pid: pss_total_mb([pid]) for pid in self._pids(None)}
        read = {pid: mb for pid, mb in per_pid.items() if mb is not None}
        with self._cond:
            if read:
                total = sum(read.values())
                self.peak_mb = total if self.peak_mb is None else max(self.peak_mb, total)
            if agents:
                of_agents = [mb for pid, mb in read.items() if pid in agent_pids]
                self.agents_mb = sum(of_agents) if of_agents else None
            self.samples += 1
            self._cond.notify_all()

    def wait_samples(self, n: int, timeout_s: float) -> bool:
        """Wait until ``n`` samples have been taken in all; False if ``timeout_s`` [s] passed first."""
        with self._cond:
            return self._cond.wait_for(lambda: self.samples >= n, timeout_s)

    def _loop(self) -> None:
        try:  # the lowest priority for this thread alone (Linux: a thread id is a task id)
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
        except (OSError, AttributeError):
            pass
        while True:
            with self._cond:
                self._cond.wait_for(lambda: self._requested or self._closing, self.period_s)
                if self._closing:
                    return
                agents, self._requested = self._requested, False
            self.sample(agents=agents)
