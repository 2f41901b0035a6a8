"""Local links: the per-tick senses and statuses between the world and the agents of its host.

Every other message (clock, world state, the recorder's ``world/log``, tokens, control,
radio) goes on zenoh; a sense and a status, one each way per agent and tick, are most of a
tick's messages, and through zenoh each costs two sessions and the router's hop. Over a
Unix ``SOCK_SEQPACKET`` socket (one message per packet, in order) the same round costs
about a sixth of the CPU (bench/README.md, "floor.py").

The world listens on a socket in a folder of the run that only its user may enter. An
agent connects and says who it is with :func:`hello`: its id and its link key,
``HMAC-SHA256(run secret, "agent/<id>")``. The world holds the run's secret and checks
the key; the agent holds only its own key, so a process of the run cannot link as another
agent, as the closed bus's access control lets it put only on its own keys. The world's
answer :data:`ACCEPTED` tells the agent its senses now come this way. A world that dies
breaks every link; its agents link again to the new one. Until a link is up (or when one
breaks) both sides use zenoh, with the same bytes and the same sequence numbers.
"""

from __future__ import annotations

import hashlib
import hmac
import socket
import struct
from typing import NamedTuple

__all__ = ["link_key", "hello", "read_hello", "ACCEPTED", "MAX_PACKET", "connect", "LocalLinkSpec"]

#: the hello: agent id (unsigned 32-bit, network order) and its 32-byte key
_HELLO = struct.Struct("!I32s")
#: the world's answer to a hello it accepts (a refused one is closed without a word)
ACCEPTED = b"linked"
#: the largest packet either side reads: a sense of 1000 neighbours is about 45 KB
MAX_PACKET = 1 << 20


class LocalLinkSpec(NamedTuple):
    """What a process needs to link: the world's socket path, and a secret (the world: the
    run's secret; an agent: its own link key)."""

    path: str
    secret: bytes


def link_key(run_secret: bytes, agent_id: int) -> bytes:
    """Agent ``agent_id``'s 32-byte link key under the run's secret."""
    return hmac.new(run_secret, f"agent/{agent_id}".encode(), hashlib.sha256).digest()


def hello(agent_id: int, key: bytes) -> bytes:
    """The packet an agent links with."""
    return _HELLO.pack(agent_id, key)


def read_hello(packet: bytes, run_secret: bytes, n_agents: int) -> int:
    """The agent a hello proves, or raise ValueError naming what is wrong with it."""
    if len(packet) != _HELLO.size:
        raise ValueError(f"hello of {len(packet)} bytes (expected {_HELLO.size})")
    agent_id, key = _HELLO.unpack(packet)
    if not agent_id < n_agents:
        raise ValueError(f"hello for agent {agent_id}: the run has {n_agents}")
    if not hmac.compare_digest(key, link_key(run_secret, agent_id)):
        raise ValueError(f"hello for agent {agent_id}: wrong key")
    return agent_id


def connect(spec: LocalLinkSpec, agent_id: int, timeout_s: float) -> socket.socket | None:
    """A link to the world at ``spec.path``, accepted within ``timeout_s`` [s]; None if there
    is no world listening (yet) or it did not accept."""
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
    try:
        sock.settimeout(timeout_s)
        sock.connect(spec.path)
        sock.send(hello(agent_id, spec.secret))
        if sock.recv(len(ACCEPTED)) != ACCEPTED:
            raise OSError("not accepted")
    except OSError:
        sock.close()
        return None
    sock.settimeout(None)  # blocking: a read waits for the world's next sense
    return sock
