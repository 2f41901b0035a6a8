"""An agent's end of its local link to the world (``commflock.bus.local_links``).

The agent links once the world's token is up (a liveliness subscription says so), and again
after the world comes back from a restart. While linked, its senses come on the link and
its statuses go on it; while not, both go on zenoh as before. A sense the world put on
zenoh just before the link came up is still read: the ring channel is looked at when the
link is made, and while a new link has brought nothing for :data:`QUIET_S`.
"""

from __future__ import annotations

import mmap
import select
import socket
import threading

from commflock.bus.local_links import MAX_PACKET, LocalLinkSpec, connect

__all__ = ["WorldLink", "QUIET_S"]

#: After this long without a packet on the link [s], the agent looks at zenoh's ring too.
QUIET_S = 0.5
#: How long an agent waits for the world to accept its hello [s].
ACCEPT_TIMEOUT_S = 1.0


class WorldLink:
    """The link of agent ``agent_id`` (None while there is none)."""

    def __init__(self, spec: LocalLinkSpec, agent_id: int) -> None:
        self.spec = spec
        self.id = agent_id
        self.sock: socket.socket | None = None
        self.poll: select.poll | None = None
        # until the first packet on a new link, a sense may still come on zenoh (one the
        # world put before it took the link): the first wait looks there when quiet
        self.heard = False
        self.world_up = False  # the world's token is present: worth linking
        self.lock = threading.Lock()
        # one buffer for every read (a fresh 1 MiB bytes object a read would be mapped and
        # unmapped each time), anonymous memory: only the pages a packet fills are touched
        self.buffer = mmap.mmap(-1, MAX_PACKET)
        self.view = memoryview(self.buffer)

    def ensure(self) -> socket.socket | None:
        """The link, made now if the world is up and there is none (None: not linked)."""
        if self.sock is None and self.world_up:
            sock = connect(self.spec, self.id, ACCEPT_TIMEOUT_S)
            if sock is not None:
                poll = select.poll()
                poll.register(sock, select.POLLIN)
                with self.lock:
                    self.sock, self.poll, self.heard = sock, poll, False
        return self.sock

    def receive(self) -> bytes | None:
        """The next packet on the link; b"" if it broke or was shut (then it is dropped);
        None if a new link was quiet for :data:`QUIET_S` (look at zenoh)."""
        sock, poll = self.sock, self.poll
        if sock is None or poll is None:
            return b""
        if not self.heard and not poll.poll(1e3 * QUIET_S):
            return None
        return self._read(sock, 0)

    def newer(self) -> bytes | None:
        """A packet already waiting on the link, without waiting (None: none)."""
        sock = self.sock
        if sock is None:
            return None
        packet = self._read(sock, socket.MSG_DONTWAIT)
        return packet if packet else None

    def _read(self, sock: socket.socket, flags: int) -> bytes | None:
        try:
            size = sock.recv_into(self.buffer, 0, flags)
        except BlockingIOError:
            return None
        except OSError:
            size = 0
        if not size:
            self.broken(sock)
            return b""
        self.heard = True
        return bytes(self.view[:size])

    def send(self, payload: bytes) -> bool:
        """Write a status; False if not linked or the link broke (then it goes on zenoh)."""
        sock = self.sock
        if sock is None:
            return False
        try:
            sock.send(payload)
        except OSError:
            self.broken(sock)
            return False
        return True

    def broken(self, sock: socket.socket) -> None:
        with self.lock:
            if self.sock is sock:
                self.sock, self.poll = None, None
        sock.close()

    def wake(self) -> None:
        """End a :meth:`receive` now (from another thread: a stop)."""
        with self.lock:
            sock = self.sock
        if sock is not None:
            try:
                sock.shutdown(socket.SHUT_RD)
            except OSError:
                pass

    def close(self) -> None:
        with self.lock:
            sock, self.sock, self.poll = self.sock, None, None
        if sock is not None:
            sock.close()
