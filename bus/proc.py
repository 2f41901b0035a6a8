"""What every commflock child process does first: name itself and die with its parent."""

from __future__ import annotations

import ctypes
import os
import signal
import sys

__all__ = ["EXIT_DISK_FULL", "become_process", "die_with_parent", "pin_to_cpu", "process_title", "publish_stats",
           "raise_open_files", "run_cpus", "set_title"]

PR_SET_PDEATHSIG = 1

#: A child's exit status when the disk it writes to is full (EX_IOERR of sysexits.h): the
#: orchestrator ends the run on it instead of running on unrecorded.
EXIT_DISK_FULL = 74


def _load_libc() -> ctypes.CDLL | None:
    try:
        return ctypes.CDLL("libc.so.6", use_errno=True) if sys.platform.startswith("linux") else None
    except OSError:
        return None


# Loaded once where this module is imported (the fork server), not in each of a hundred
# children; setproctitle likewise (its import and first call cost a child ~2 ms).
_LIBC = _load_libc()
try:
    import setproctitle as _setproctitle
except ImportError:  # the title is a convenience: ps still lists the process
    _setproctitle = None


def process_title(role: str, ident: int | str, run: str) -> str:
    """``commflock agent 7 run=<run>``: what ``ps`` and ``top`` show for the process."""
    return f"commflock {role} {ident} run={run}"


def raise_open_files(needed: int | None = None) -> int:
    """Raise this process's soft limit of open files (RLIMIT_NOFILE) to ``needed``, or to the
    hard limit (``None``); the soft limit it leaves.

    A router holds a socket per session, and many shells' soft limit is 1024: a run of a
    thousand agents would be refused its last connections. The limit is never lowered,
    and a process forked later inherits it.

    Raises
    ------
    CommflockError
        If the hard limit is below ``needed`` (only root may raise it: ``ulimit -Hn``).
    """
    import resource

    from commflock.bus.errors import CommflockError

    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    target = hard if needed is None else int(needed)
    if hard != resource.RLIM_INFINITY and target > hard:
        raise CommflockError(f"open files: this run needs {target} (a socket per process on its router) but the hard "
                             f"limit is {hard}; raise it (ulimit -Hn, or nofile in /etc/security/limits.conf)")
    if soft != resource.RLIM_INFINITY and target > soft:
        resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        return target
    return soft


def run_cpus() -> list[int]:
    """The CPUs this process may run on (all of them where the OS cannot say)."""
    try:
        return sorted(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return list(range(os.cpu_count() or 1))


def pin_to_cpu(cpu: int | None) -> None:
    """Keep this process on one CPU (``None``: leave it where the scheduler puts it).

    Why robots are pinned: with a hundred processes taking turns on two cores in
    lock-step, the scheduler moves them between cores (each move lands the process on a
    core whose caches hold nothing of it) and the last agent of a tick, which the world
    waits for, is often the one that got moved. Pinned round-robin, each core runs its
    half of the swarm; see docs/architecture.md, Speed, for what it measured.
    """
    if cpu is None:
        return
    try:
        os.sched_setaffinity(0, {int(cpu)})
    except (AttributeError, OSError):  # not Linux, or the CPU is not ours: run unpinned
        pass


def set_title(title: str) -> None:
    """Show ``title`` for this process in ``ps`` and ``top`` (no-op without setproctitle)."""
    if _setproctitle is not None:
        _setproctitle.setproctitle(title)


def die_with_parent(parent_pid: int | None = None) -> None:
    """Ask the kernel to SIGKILL this process when its parent dies (Linux; no-op elsewhere).

    ``parent_pid``: the parent expected; if it has already gone (the request came too
    late to take hold), exit at once. The kernel ties the request to the parent *thread*
    that forked us, so the parent should fork from a thread that lives as long as it.
    """
    if _LIBC is None:
        return
    _LIBC.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if parent_pid is not None and os.getppid() != parent_pid:
        os._exit(1)


def become_process(role: str, ident: int | str, run: str) -> None:
    """Set the process title and ask the kernel to SIGKILL us when our parent dies.

    Children are forked from the run's fork server
    (:mod:`commflock.orchestrator.runtime.forkserver`), which itself exits with the
    orchestrator, so no robot process can outlive its run, even after a SIGKILL of the
    orchestrator. SIGINT is ignored: a Ctrl-C at the terminal reaches the whole process
    group, and the orchestrator stops the children in order instead.
    """
    set_title(process_title(role, ident, run))
    die_with_parent()
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, _exit_on_term)


def _exit_on_term(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def publish_stats(publishers: object, run: str, role: str, ident: int | str, counter: object) -> None:
    """Publish a process's reject counts on ``stats/<role>/<id>`` as it stops (best effort).

    ``publishers`` is the process's :class:`commflock.bus.publish.SequencedPublishers`
    (BLOCK, as the control path: the world puts its stats right after its last tick's
    senses, and a dropping put once lost the world's CPU figure of a bench/scale.py run at N = 200).
    """
    from commflock.bus import keys

    try:
        publishers.put_message(keys.stats(run, role, ident), counter.report(role, ident))  # type: ignore[attr-defined]
    except Exception:  # the router may already be gone at the end of a run
        pass
