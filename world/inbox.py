"""The world's statuses, taken by its main thread from a zenoh FIFO channel.

Zenoh's receiving thread hands each status over in Rust; no Python callback thread takes
the GIL and queues it (bench/README.md, "The world's statuses on its main thread"). What
else must end a wait (a stop, a dead agent, the deadline) wakes the main thread's ``recv``
with an empty payload put session-local on :func:`wake_key`, a key no agent may publish
on, so that payload never leaves the world's session.
"""

from __future__ import annotations

import threading
import time
from typing import Protocol

import zenoh

from commflock.bus import keys

__all__ = ["StatusSource", "StatusInbox", "wake_key", "fifo_capacity"]


def wake_key(run: str) -> str:
    """The key of the world's own wake-ups (inside its status subscription, no agent's)."""
    return keys.status(run, "world")


def fifo_capacity(n: int) -> int:
    """Statuses the channel holds: a full FIFO stalls zenoh's receiving thread, so room for
    many ticks of every agent (a world busy integrating drains it each tick)."""
    return max(4096, 64 * n)


class StatusSource(Protocol):
    """Where :class:`commflock.world.process.WorldLoop` takes its statuses from."""

    def recv(self) -> tuple[str, bytes] | None:
        """The next ``(key, payload)``, waiting for one; None for a wake-up."""

    def try_recv(self) -> tuple[str, bytes] | None | bool:
        """As :meth:`recv` without waiting; False when nothing is there."""

    def wake(self) -> None:
        """End a :meth:`recv` now (from any thread)."""

    def wake_at(self, at: float | None) -> None:
        """End a :meth:`recv` at ``at`` [s, monotonic] (None: no deadline)."""


class StatusInbox:
    """The world's status subscription with its wake-ups.

    Parameters
    ----------
    session : zenoh.Session
        The world's session.
    run : str
        The run's name.
    n : int
        Number of agents (sizes the channel).
    idle_s : float
        Longest sleep of the deadline watcher [s]; at most the shortest wait it serves,
        so a deadline armed while it sleeps is never passed unseen.
    """

    def __init__(self, session: zenoh.Session, run: str, n: int, *, idle_s: float) -> None:
        self.session = session
        self.wake_key = wake_key(run)
        self.sub = self._subscribe(f"{keys.run_prefix(run)}/agent/*/status", n)
        self.lock = threading.Lock()
        self.closed = False
        self.at: float | None = None
        self.idle_s = max(1e-3, idle_s)
        self.watcher = threading.Thread(target=self._watch, name="world-deadline", daemon=True)
        self.watcher.start()

    def _subscribe(self, key_expr: str, n: int) -> zenoh.Subscriber:
        """The status subscription (a FIFO channel the main thread reads)."""
        return self.session.declare_subscriber(key_expr, zenoh.handlers.FifoChannel(fifo_capacity(n)))

    def _sample(self, sample: zenoh.Sample) -> tuple[str, bytes] | None:
        key = str(sample.key_expr)
        payload = sample.payload.to_bytes()
        if key == self.wake_key and not payload:
            return None
        return key, payload

    def recv(self) -> tuple[str, bytes] | None:
        return self._sample(self.sub.recv())

    def try_recv(self) -> tuple[str, bytes] | None | bool:
        sample = self.sub.try_recv()
        return False if sample is None else self._sample(sample)

    def wake(self) -> None:
        # under the lock, which close() takes: the session must not close while this put is
        # in flight (zenoh-python refuses to, "Already borrowed")
        with self.lock:
            if not self.closed:
                self.session.put(self.wake_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def wake_at(self, at: float | None) -> None:
        with self.lock:
            self.at = at

    def _watch(self) -> None:
        """Wake the main thread when the armed deadline passes (at most every ``idle_s``)."""
        while True:
            with self.lock:
                if self.closed:
                    return
                at = self.at
            now = time.monotonic()
            if at is None or now < at:
                time.sleep(self.idle_s if at is None else min(at - now, self.idle_s))
                continue
            with self.lock:
                fire = self.at == at
                if fire:
                    self.at = None
            if fire:
                self.wake()

    def close(self) -> None:
        with self.lock:
            self.closed = True
        self.sub.undeclare()
