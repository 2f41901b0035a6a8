"""Publishing on the bus with per-publisher sequence numbers, one BLOCK publisher per key."""

from __future__ import annotations

from typing import Any

import zenoh
from msgspec.structs import replace

from commflock.bus.messages import Message, encode, encode_fields
from commflock.bus.session import BLOCK

__all__ = ["SequencedPublishers"]


class SequencedPublishers:
    """Declares a publisher per key on first use and numbers each key's messages from 0.

    The numbers let the recorder tell messages lost in transport from messages it
    failed to keep (a gap in a key's ``seq``). Use as ``with SequencedPublishers(session)
    as pubs:`` so that every publisher is undeclared when the block ends.
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}

    def __enter__(self) -> "SequencedPublishers":
        return self

    def __exit__(self, *exc: object) -> None:
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()

    def _next(self, key: str) -> tuple[Any, int]:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key, congestion_control=BLOCK)
        seq = self._seq.get(key, 0)
        self._seq[key] = seq + 1
        return pub, seq

    def put(self, key: str, message_type: type, **fields: Any) -> None:
        """Publish ``message_type(seq=<next for key>, **fields)`` on ``key``."""
        pub, seq = self._next(key)
        pub.put(encode_fields(message_type, seq=seq, **fields))

    def put_message(self, key: str, message: Message) -> None:
        """Publish ``message`` on ``key`` with the key's next ``seq`` in place of its own."""
        pub, seq = self._next(key)
        pub.put(encode(replace(message, seq=seq)))
