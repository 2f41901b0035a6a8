"""The moment each child exits, from a pidfd.

The run's children are forked by the fork server, so their exit status reaches the
orchestrator relayed (the server's ``waitpid``, then its socket). A pidfd
(``os.pidfd_open``, Linux >= 5.3) works on any pid and becomes readable the moment the
process exits, before anyone reaps it, so one thread polling the pidfds of every child
stamps each exit as it happens: a process killed from outside (``kill -9``) has its
death's detection delay measured from its exit, as a planned kill's is from its signal.
"""

from __future__ import annotations

import os
import selectors
import threading
import time
from typing import Callable

__all__ = ["ExitWatch", "shared_watch"]


class ExitWatch:
    """One daemon thread stamping the exit of every watched pid [s, ``time.monotonic()``]."""

    def __init__(self) -> None:
        self._selector = selectors.DefaultSelector()
        self._wake_r, self._wake_w = os.pipe()
        os.set_blocking(self._wake_r, False)
        self._selector.register(self._wake_r, selectors.EVENT_READ)
        self._lock = threading.Lock()
        self._pending: list[tuple[int, Callable[[float], None]]] = []  # (pidfd, callback) to register
        threading.Thread(target=self._run, name="commflock-exit-watch", daemon=True).start()

    def watch(self, pid: int, on_exit: Callable[[float], None]) -> bool:
        """Call ``on_exit(when)`` on this object's thread when ``pid`` exits.

        Returns False if the pid cannot be watched (already reaped, or no pidfd on this
        kernel); its exit is then known only when it is relayed.
        """
        try:
            fd = os.pidfd_open(pid)
        except (OSError, AttributeError):
            return False
        with self._lock:
            self._pending.append((fd, on_exit))
        os.write(self._wake_w, b"w")
        return True

    def _run(self) -> None:
        while True:
            for key, _ in self._selector.select():
                when = time.monotonic()
                if key.fd == self._wake_r:
                    self._register()
                    continue
                self._selector.unregister(key.fd)
                os.close(key.fd)
                try:
                    key.data(when)
                except Exception:  # a callback's failure must not stop the watch of the others
                    pass

    def _register(self) -> None:
        try:
            while os.read(self._wake_r, 512):
                pass
        except BlockingIOError:
            pass
        with self._lock:
            pending, self._pending = self._pending, []
        for fd, on_exit in pending:
            self._selector.register(fd, selectors.EVENT_READ, on_exit)


_SHARED: ExitWatch | None = None
_SHARED_LOCK = threading.Lock()


def shared_watch() -> ExitWatch:
    """This process's exit watch, started on first use."""
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is None:
            _SHARED = ExitWatch()
        return _SHARED
