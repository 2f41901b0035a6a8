"""Starting robot processes fast: fork them from one pre-loaded launcher.

Importing zenoh, numpy, scipy, shapely and pymunk costs about half a second per process;
paid a hundred times on two cores that is most of a launch. A multiprocessing
*forkserver* imports them once, in a fresh interpreter that has opened no zenoh session
(forking after ``zenoh.open`` is unsafe), and forks every child from there. Each child
names itself (``commflock agent 7 run=...``) and asks the kernel to kill it when the
launcher dies; the launcher exits when the orchestrator does, so no child outlives a run.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.machinery
import multiprocessing as mp
import os
import signal
import sys
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

__all__ = ["Launcher", "Child", "PRELOAD", "run_named", "main_not_rerun"]

PRELOAD = [
    "commflock.orchestrator.runtime.forkserver_guard",
    "numpy",
    "scipy.spatial",
    "shapely",
    "pymunk",
    "msgpack",
    "zenoh",
    "commflock.bus.messages",
    "commflock.bus.scenario",
    "commflock.agents.process",
    "commflock.agents.simple",
    "commflock.agents.flocking.behavior",
    "commflock.agents.station.behavior",
    "commflock.agents.formation.behavior",
    "commflock.agents.vehicles.twolevel",
    "commflock.world.process",
    "commflock.radio.process",
    "commflock.orchestrator.runtime.recorder",
    # What a child started with a callable re-imports as its parent's __main__
    # (multiprocessing runs the main script again in it; a child started by name skips
    # that, see main_not_rerun): the CLI, and the run module scripts import.
    "commflock.orchestrator.cli",
    "commflock.orchestrator.runtime.run",
]

#: Single-threaded BLAS in the forkserver and so in every child, unless the user chose:
#: a robot's linear algebra is a few small matrices a tick, and an OpenBLAS pool that a
#: call during the preload starts spins on a core while the swarm launches (measured: the
#: forkserver's preload CPU 1.22-1.37 s with it, 1.01-1.22 s without).
SINGLE_THREADED_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

_CONTEXT: Any = None


def _context() -> Any:
    global _CONTEXT
    if _CONTEXT is None:
        for name, value in SINGLE_THREADED_BLAS.items():
            os.environ.setdefault(name, value)  # read by the forkserver as it starts
        os.environ["COMMFLOCK_FORKSERVER_PARENT"] = str(os.getpid())
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        _CONTEXT = ctx
    return _CONTEXT


@contextlib.contextmanager
def main_not_rerun() -> Iterator[None]:
    """While a child is started: tell multiprocessing not to run our ``__main__`` in it.

    Multiprocessing runs the parent's main script (or module) again in every child, as
    ``__mp_main__``, so that functions defined there can be unpickled. A child started
    by name needs none of it: its target and arguments live in importable modules. The
    re-run cost 7 ms of CPU per child even for the three lines of the ``commflock``
    script (``runpy`` compiling into a freshly forked heap, every page a copy-on-write
    fault), 0.7 s per hundred agents on two cores. A main module whose spec is named
    ``__main__`` is one multiprocessing leaves alone, so it is named so for the start.
    """
    main = sys.modules["__main__"]
    saved = getattr(main, "__spec__", None)
    main.__spec__ = importlib.machinery.ModuleSpec("__main__", None)
    try:
        yield
    finally:
        main.__spec__ = saved


def run_named(target: str, *args: Any, **kwargs: Any) -> None:
    """Run ``target`` (``"module:function"``) in this child: the forkserver imported it.

    Children are started by name so the orchestrator need not import what only they run
    (the world's physics, the agents' compiled kernels): about a second of CPU that
    competed with the forkserver's own imports on two cores.
    """
    module, _, name = target.partition(":")
    getattr(importlib.import_module(module), name)(*args, **kwargs)


@dataclass
class Child:
    """One supervised process: its role, id, how to start it, and the running Process.

    ``target`` is the function the child runs, or its name as ``"module:function"``.
    """

    role: str
    ident: int | str
    target: Callable[..., None] | str
    args: tuple
    kwargs: dict = field(default_factory=dict)
    process: Any = None
    starts: int = 0

    @property
    def name(self) -> str:
        return f"{self.role}/{self.ident}"

    @property
    def pid(self) -> int | None:
        return self.process.pid if self.process is not None else None

    def alive(self) -> bool:
        return self.process is not None and self.process.is_alive()


class Launcher:
    """Starts, signals and reaps the run's children."""

    def __init__(self) -> None:
        self.ctx = _context()
        self.children: dict[str, Child] = {}

    @staticmethod
    def warm_up() -> None:
        """Start the forkserver now (it imports the preload list), without waiting for it."""
        import threading

        _context()
        from multiprocessing import forkserver

        threading.Thread(target=forkserver.ensure_running, daemon=True).start()

    def add(self, child: Child) -> Child:
        self.children[child.name] = child
        return child

    def start(self, child: Child) -> None:
        target, args = child.target, child.args
        named = isinstance(target, str)
        if named:
            target, args = run_named, (target, *args)
        proc = self.ctx.Process(target=target, args=args, kwargs=child.kwargs,
                                name=f"commflock-{child.role}-{child.ident}", daemon=False)
        with main_not_rerun() if named else contextlib.nullcontext():
            proc.start()
        child.process = proc
        child.starts += 1

    def signal(self, child: Child, signum: int) -> bool:
        """Send ``signum`` to the child; False if it is not running."""
        if child.process is None or child.process.pid is None or not child.alive():
            return False
        try:
            os.kill(child.process.pid, signum)
            return True
        except ProcessLookupError:
            return False

    def stop_all(self, timeout_s: float = 5.0, roles: tuple[str, ...] | None = None) -> None:
        """SIGCONT (a frozen child cannot exit), SIGTERM, wait, then SIGKILL what is left."""
        chosen = [c for c in self.children.values() if roles is None or c.role in roles]
        for child in chosen:
            self.signal(child, signal.SIGCONT)
            self.signal(child, signal.SIGTERM)
        self.join(chosen, timeout_s)
        for child in chosen:
            if child.alive():
                self.signal(child, signal.SIGKILL)
        self.join(chosen, 2.0)

    @staticmethod
    def join(children: list[Child], timeout_s: float) -> None:
        import time

        deadline = time.monotonic() + timeout_s
        for child in children:
            if child.process is not None:
                child.process.join(max(0.0, deadline - time.monotonic()))
