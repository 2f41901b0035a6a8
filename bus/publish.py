"""Publishing on the bus with per-key sequence numbers, one BLOCK publisher per key.

Every process publishes through :class:`SequencedPublishers`: the agents, the world, the
radio, the orchestrator (events, control actions) and the operator's live commands
(fault requests, steering). So every key's messages are numbered 0, 1, 2, ... by their
publisher, and the recorder's loss count (a gap in a key's ``seq``) covers every key.
"""

from __future__ import annotations

import threading
from typing import Any

import zenoh
from msgspec.structs import replace

from commflock.bus.messages import Message, encode, encode_fields
from commflock.bus.session import BLOCK

__all__ = ["SequencedPublishers"]


class SequencedPublishers:
    """Declares a publisher per key (on first use, or ahead with :meth:`declare`) and
    numbers each key's messages from 0.

    The numbers let the recorder tell messages lost in transport from messages it
    failed to keep (a gap in a key's ``seq``). Use as ``with SequencedPublishers(session)
    as pubs:`` so that every publisher is undeclared when the block ends. Safe to share
    between threads: a key's number and its put are taken together, so the numbers go
    out in order.
    """

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._pubs: dict[str, Any] = {}
        self._seq: dict[str, int] = {}
        self._lock = threading.Lock()

    def __enter__(self) -> "SequencedPublishers":
        return self

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            for pub in self._pubs.values():
                pub.undeclare()
            self._pubs.clear()

    def declare(self, *keys: str) -> None:
        """Declare the publishers of ``keys`` now (a process that announces itself once its
        publishers exist declares them before its liveliness token)."""
        with self._lock:
            for key in keys:
                self._publisher(key)

    def _publisher(self, key: str) -> Any:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(key, congestion_control=BLOCK)
        return pub

    def put(self, key: str, message_type: type[Message], **fields: Any) -> int:
        """Publish ``message_type(seq=<next for key>, **fields)`` on ``key``; return its seq.

        The bytes are encoded straight from the fields (no message object is built: the
        agents' and the world's per-tick path).
        """
        with self._lock:
            seq = self._seq.get(key, 0)
            self._publisher(key).put(encode_fields(message_type, seq=seq, **fields))
            self._seq[key] = seq + 1
        return seq

    def next_seq(self, key: str) -> int:
        """The ``seq`` the next message on ``key`` gets (a message built with it is sent as
        it is by :meth:`put_message`, not copied)."""
        return self._seq.get(key, 0)

    def put_message(self, key: str, message: Message) -> Message:
        """Publish ``message`` on ``key`` with the key's next ``seq`` in place of its own;
        return the message as sent."""
        with self._lock:
            seq = self._seq.get(key, 0)
            if message.seq != seq:
                message = replace(message, seq=seq)
            self._publisher(key).put(encode(message))
            self._seq[key] = seq + 1
        return message

    def numbered(self, key: str, message: Message) -> bytes:
        """The bytes of ``message`` with the key's next ``seq``, counted as sent: for a path
        other than this key's publisher (a local link), or :meth:`put_bytes` when it fails."""
        with self._lock:
            seq = self._seq.get(key, 0)
            payload = encode(message if message.seq == seq else replace(message, seq=seq))
            self._seq[key] = seq + 1
        return payload

    def put_bytes(self, key: str, payload: bytes) -> None:
        """Put bytes :meth:`numbered` made on the key's publisher."""
        with self._lock:
            self._publisher(key).put(payload)

    def put_payload(self, key: str, message: Message) -> tuple[Message, bytes]:
        """:meth:`put_message`, returning the bytes sent too (the world keeps them for the log)."""
        with self._lock:
            seq = self._seq.get(key, 0)
            sent = message if message.seq == seq else replace(message, seq=seq)
            payload = encode(sent)
            self._publisher(key).put(payload)
            self._seq[key] = sent.seq + 1
        return sent, payload
