"""The world's lock-step fault barrier: dead agents leave at the barrier's tick, restarted ones are waited for."""

import queue
import threading
import time

import zenoh

from commflock.bus import keys
from commflock.bus.messages import Resume, encode
from commflock.orchestrator.scenarios import resolve_scenario
from commflock.world.process import WorldLoop


class _Payload:
    def __init__(self, data: bytes) -> None:
        self.data = data

    def to_bytes(self) -> bytes:
        return self.data


class _Sample:
    def __init__(self, key: str, payload: bytes = b"", kind=zenoh.SampleKind.PUT) -> None:
        self.key_expr, self.payload, self.kind = key, _Payload(payload), kind


class _Inbox:
    """The world's status source in-process: statuses put by the test, wake-ups as None."""

    def __init__(self, n: int) -> None:
        self.items: queue.SimpleQueue = queue.SimpleQueue()
        self.at = None

    def put(self, key: str, payload: bytes) -> None:
        self.items.put((key, payload))

    def recv(self):
        while True:  # the deadline as the real inbox's watcher gives it
            try:
                return self.items.get(timeout=0.01)
            except queue.Empty:
                if self.at is not None and time.monotonic() >= self.at:
                    return None

    def try_recv(self):
        try:
            return self.items.get_nowait()
        except queue.Empty:
            return False

    def wake(self) -> None:
        self.items.put(None)

    def wake_at(self, at) -> None:
        self.at = at


class _Publishers:
    def __init__(self) -> None:
        self.sent: list[tuple[str, type, dict]] = []

    def put(self, key, message_type, **fields) -> int:
        self.sent.append((key, message_type, fields))
        return len(self.sent) - 1

    def put_payload(self, key, message):
        self.sent.append((key, type(message), {}))
        return message, b""


def _loop() -> WorldLoop:
    loop = WorldLoop("barrier", resolve_scenario("hold"), _Publishers(), _Inbox, barriers=frozenset({5}))
    for i in range(loop.n):
        loop.on_alive(_Sample(keys.alive("barrier", "agent", i)))
    return loop


def test_a_restarted_agent_is_alive_at_the_barrier_even_when_its_token_comes_after_the_resume():
    loop = _loop()
    loop.on_alive(_Sample(keys.alive("barrier", "agent", 1), kind=zenoh.SampleKind.DELETE))  # the old instance
    waiting = threading.Thread(target=loop.wait_at_barrier, args=(5, 30.0))
    waiting.start()
    loop.on_resume(_Sample(keys.control_resume("barrier"), encode(Resume(seq=0, k=5, back=(1,)))))
    waiting.join(0.3)
    assert waiting.is_alive(), "the barrier let the world go on before it saw the restarted agent's token"
    loop.on_alive(_Sample(keys.alive("barrier", "agent", 1)))  # the new instance's token, late
    waiting.join(10.0)
    assert not waiting.is_alive() and 1 in loop.alive


def test_the_agents_killed_at_the_barrier_leave_at_its_tick():
    loop = _loop()
    loop.on_resume(_Sample(keys.control_resume("barrier"), encode(Resume(seq=0, k=5, dead=(2,)))))
    loop.wait_at_barrier(5, 30.0)
    assert 2 not in loop.alive and {0, 1, 3} <= loop.alive
    assert loop.publishers.sent[-1][0] == keys.clock("barrier")  # the barrier's clock went out first
