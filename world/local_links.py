"""The world's end of the local links (``commflock.bus.local_links``): it listens, checks
each agent's hello, writes senses to the linked agents and takes every status, linked or
from zenoh, on its main thread.

A status's sender is the link it came on, as on zenoh it is the key: the world files it
under ``keys.status(run, id)`` and checks it as any other (:meth:`WorldLoop.take_status`).
Statuses that come on zenoh (agents on other hosts, an agent not linked yet) are handed
over by a thread of their own through a socket pair in the same poll, with the inbox's
wake-ups, so the main thread waits in one place.
"""

from __future__ import annotations

import mmap
import os
import selectors
import socket
import struct
import threading
import time

import zenoh

from commflock.bus import keys
from commflock.bus.errors import CommflockError, MessageError
from commflock.bus.local_links import ACCEPTED, MAX_PACKET, LocalLinkSpec, read_hello
from commflock.bus.proc import raise_open_files
from commflock.world.inbox import StatusInbox

__all__ = ["LocalLinks", "LinkedInbox"]

#: how long a connecting agent has to say its hello [s]
HELLO_TIMEOUT_S = 2.0
_KEY_LEN = struct.Struct("!H")


class LocalLinks:
    """The world's listening socket and its linked agents.

    Parameters
    ----------
    spec : LocalLinkSpec
        The socket's path (a stale one from a world before is replaced) and the run's secret.
    n : int
        Number of agents.
    reject : callable
        Counts a refused hello (``RejectCounter.reject``).
    """

    def __init__(self, spec: LocalLinkSpec, n: int, reject) -> None:
        self.spec, self.n, self.reject = spec, n, reject
        try:  # a link is a file: room for every agent's, besides zenoh's own sockets
            raise_open_files(2 * n + 256)
        except CommflockError:
            pass  # the hard limit is lower: the agents beyond it stay on zenoh
        self.selector = selectors.DefaultSelector()
        self.by_id: dict[int, socket.socket] = {}
        self.lock = threading.Lock()
        self.changed = threading.Condition(self.lock)
        try:
            os.unlink(spec.path)
        except FileNotFoundError:
            pass
        self.listener = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self.listener.bind(spec.path)
        os.chmod(spec.path, 0o600)
        self.listener.listen(max(128, n))
        self.closed = False
        self.acceptor = threading.Thread(target=self._accept, name="world-links", daemon=True)
        self.acceptor.start()

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.listener.accept()
            except OSError:
                if self.closed:
                    return
                time.sleep(0.01)  # out of files, say: the agent stays on zenoh meanwhile
                continue
            try:
                conn.settimeout(HELLO_TIMEOUT_S)
                agent_id = read_hello(conn.recv(MAX_PACKET), self.spec.secret, self.n)
                conn.send(ACCEPTED)
            except (OSError, ValueError) as exc:
                conn.close()
                self.reject(MessageError(f"local link: {exc}"))
                continue
            conn.setblocking(False)
            with self.lock:
                if self.closed:
                    conn.close()
                    return
                old = self.by_id.pop(agent_id, None)
                if old is not None:  # a restarted agent: its new link replaces the old
                    self._drop(old)
                self.by_id[agent_id] = conn
                self.selector.register(conn, selectors.EVENT_READ, agent_id)
                self.changed.notify_all()

    def _drop(self, conn: socket.socket) -> None:
        try:
            self.selector.unregister(conn)
        except (KeyError, ValueError):
            pass
        conn.close()

    def drop(self, agent_id: int, conn: socket.socket) -> None:
        """Forget ``agent_id``'s link if it is still ``conn`` (it broke)."""
        with self.lock:
            if self.by_id.get(agent_id) is conn:
                del self.by_id[agent_id]
                self._drop(conn)

    def wait_linked(self, ids: set[int] | frozenset[int], timeout_s: float) -> bool:
        """Wait until each agent of ``ids`` is linked, up to ``timeout_s`` [s]."""
        deadline = time.monotonic() + timeout_s
        with self.lock:
            return self.changed.wait_for(lambda: ids <= self.by_id.keys(), max(0.0, deadline - time.monotonic()))

    def send(self, agent_id: int, payload: bytes) -> bool:

        """Write ``payload`` to the agent's link; False if it has none or it broke (then the
        caller puts it on zenoh). A link whose buffer is full (a frozen agent) drops it:
        the agent acts on the newest sense when it reads again."""
        conn = self.by_id.get(agent_id)
        if conn is None:
            return False
        try:
            conn.send(payload)
        except BlockingIOError:
            return True
        except OSError:
            self.drop(agent_id, conn)
            return False
        return True

    def close(self) -> None:
        with self.lock:
            self.closed = True
            for conn in self.by_id.values():
                self._drop(conn)
            self.by_id.clear()
        self.listener.close()
        try:
            os.unlink(self.spec.path)
        except FileNotFoundError:
            pass


class LinkedInbox(StatusInbox):
    """:class:`StatusInbox` whose statuses come from the local links and, through a socket
    pair that zenoh's receiving thread writes, from zenoh; its wake-ups go the same way."""

    def __init__(self, session, run: str, n: int, *, idle_s: float, links: LocalLinks) -> None:
        self.links = links
        self.run = run
        self._from_zenoh, self._to_main = socket.socketpair(socket.AF_UNIX, socket.SOCK_SEQPACKET)
        self._from_zenoh.setblocking(False)
        links.selector.register(self._from_zenoh, selectors.EVENT_READ, None)
        self._ready: list[selectors.SelectorKey] = []
        # one buffer for every read (a fresh 1 MiB bytes object a read would be mapped and
        # unmapped each time), anonymous memory: only the pages a packet fills are touched
        self._buffer = mmap.mmap(-1, MAX_PACKET)
        self._view = memoryview(self._buffer)
        super().__init__(session, run, n, idle_s=idle_s)

    def _subscribe(self, key_expr: str, n: int):
        # on zenoh's own thread: the status only crosses into the poll
        return self.session.declare_subscriber(key_expr, zenoh.handlers.Callback(self._forward, indirect=False))

    def _forward(self, sample: zenoh.Sample) -> None:
        """A status from zenoh into the poll: the key's length (2 bytes), the key, the payload."""
        key = str(sample.key_expr).encode()
        try:
            self._to_main.send(_KEY_LEN.pack(len(key)) + key + sample.payload.to_bytes())
        except OSError:  # closing
            pass

    def wake(self) -> None:
        try:
            self._to_main.send(b"")  # an empty packet: a wake-up
        except OSError:
            pass

    def _take(self, timeout: float | None) -> tuple[str, bytes] | None | bool:
        while True:
            if not self._ready:
                self._ready = [key for key, _ in self.links.selector.select(timeout)]
                if not self._ready:
                    return False
            key = self._ready.pop()
            try:
                size = key.fileobj.recv_into(self._buffer)  # type: ignore[union-attr]
            except BlockingIOError:
                continue
            except OSError:
                size = 0
            packet = bytes(self._view[:size])  # kept: the log holds every payload
            if key.data is None:  # from zenoh, or a wake-up
                if not packet:
                    return None
                (size,) = _KEY_LEN.unpack_from(packet)
                return packet[2:2 + size].decode(), packet[2 + size:]
            if not packet:  # the agent's end closed: it died, or stopped
                self.links.drop(key.data, key.fileobj)  # type: ignore[arg-type]
                continue
            return keys.status(self.run, key.data), packet

    def recv(self) -> tuple[str, bytes] | None:
        while True:
            got = self._take(None)
            if got is not False:
                return got  # type: ignore[return-value]

    def try_recv(self) -> tuple[str, bytes] | None | bool:
        return self._take(0)

    def close(self) -> None:
        super().close()
        self._to_main.close()
        self._from_zenoh.close()
        self.links.close()
