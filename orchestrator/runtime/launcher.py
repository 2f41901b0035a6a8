"""The run's children by name: start them from the fork server, signal them, stop them.

Children are started by name (``"module:function"``), so the orchestrator need not
import what only they run (the world's physics, the agents' compiled kernels): about a
second of CPU that would compete with the fork server's own imports on two cores. Each
child is titled ``commflock <role> <id> run=<run>`` (what ``commflock ps`` lists) from
the moment it is forked.
"""

from __future__ import annotations

import os
import signal
import time
from dataclasses import dataclass, field
from typing import Callable

from commflock.bus.proc import process_title
from commflock.orchestrator.runtime.forkserver import ChildProcess, Spawn, shared_server

__all__ = ["Launcher", "Child", "warm_up"]


def warm_up() -> None:
    """Start this process's fork server now: it imports its preload while we go on."""
    shared_server()


@dataclass
class Child:
    """One supervised process: its role, id, what it runs, and its running instance.

    ``target`` is the function the child runs, as ``"module:function"``.
    """

    role: str
    ident: int | str
    target: str
    args: tuple
    kwargs: dict = field(default_factory=dict)
    process: ChildProcess | None = None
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
    """Starts, signals and reaps the children of one run.

    ``on_exit`` is called (on the fork server's reader thread) with each child that
    exits, as soon as its exit code is known.
    """

    def __init__(self, run: str, on_exit: Callable[[Child], None] | None = None) -> None:
        self.run = run
        self.on_exit = on_exit
        self.server = shared_server()
        self.children: dict[str, Child] = {}

    def add(self, child: Child) -> Child:
        self.children[child.name] = child
        return child

    def start(self, child: Child) -> None:
        """Ask for ``child`` to be forked; returns at once (``child.pid`` waits for it)."""
        notify = self.on_exit
        spawn = Spawn(child.target, child.args, child.kwargs, process_title(child.role, child.ident, self.run))
        child.process = self.server.spawn(spawn, None if notify is None else (lambda _: notify(child)))
        child.starts += 1

    def signal(self, child: Child, signum: int) -> bool:
        """Send ``signum`` to the child; False if it is not running."""
        if not child.alive():
            return False
        try:
            os.kill(child.process.pid, signum)  # type: ignore[union-attr, arg-type]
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
    def join(children: list[Child], timeout_s: float) -> bool:
        """Wait until every child has exited, ``timeout_s`` [s] in all; True if they have."""
        deadline = time.monotonic() + timeout_s
        done = True
        for child in children:
            if child.process is not None:
                done = child.process.join(max(0.0, deadline - time.monotonic())) and done
        return done
