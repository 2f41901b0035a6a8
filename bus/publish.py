"""Publishing on the bus with per-publisher sequence numbers, one BLOCK publisher per key."""

from __future__ import annotations

from typing import Any

import zenoh

from commflock.bus.messages import encode_fields
from commflock.bus.session import BLOCK

__all__ = ["SequencedPublishers"]


class SequencedPublishers:
    """Declares a publisher per key on first use and numbers each key's messages from 0.

    The numbers let the recorder tell messages lost in transport from messages it
    failed to keep (a gap in a key's ``seq``).
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}

    def put(self, key: str, message_type: type, **fields: Any) -> None:
        """Publish ``message_type(seq=<next for key>, **fields)`` on ``key`` (its bytes: the
        message object itself is never built, :func:`commflock.bus.messages.encode_fields`)."""
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key, congestion_control=BLOCK)
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        pub.put(encode_fields(message_type, seq=seq, **fields))
