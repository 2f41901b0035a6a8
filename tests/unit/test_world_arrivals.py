"""The world declares the keys its statuses arrive on for the session's life (zenoh then routes
each from a cached route, not by matching it against the N sense publishers)."""

import contextlib

from commflock.bus import keys
from commflock.world.process import declare_arrivals


class _Session:
    """What declare_arrivals uses of a zenoh session: declare_keyexpr and undeclare."""

    def __init__(self) -> None:
        self.declared: list[str] = []
        self.undeclared: list[str] = []

    def declare_keyexpr(self, key: str) -> str:
        self.declared.append(key)
        return key

    def undeclare(self, obj: str) -> None:
        self.undeclared.append(obj)


def test_each_status_key_is_declared_until_the_stack_unwinds():
    session = _Session()
    arriving = [keys.status("r", i) for i in range(5)]
    with contextlib.ExitStack() as stack:
        declare_arrivals(session, stack, arriving)
        assert session.declared == arriving and session.undeclared == []
    assert sorted(session.undeclared) == sorted(arriving)
