"""Tick 0 is the agents' start-up: the world waits for it while first statuses keep coming (giving up after
launch_stall_s with none), later ticks up to deadline_s."""

import threading
import time
from dataclasses import replace

from commflock.bus import keys
from commflock.bus.messages import Status, encode
from commflock.orchestrator.scenarios import resolve_scenario
from commflock.world.process import WorldLoop
from test_world_barrier import _Inbox, _Publishers, _Sample


class _AllPublishers(_Publishers):
    def put_message(self, key, message) -> int:
        self.sent.append((key, type(message), {}))
        return len(self.sent) - 1


def _status(k: int, agent: int) -> bytes:
    return encode(Status(seq=k, k=k, t=0.1 * k, id=agent, cmd_kind="velocity", u=(0.0, 0.0), yield_until=-1,
                         offered_bytes=0, behavior="hold", mode="hold", waypoint=None, safe_region=(),
                         buffer_bytes=0, lag_m=0.0, extra={}))


def _waiting_for_tick_0(scenario) -> tuple[WorldLoop, threading.Thread]:
    """A world with every agent's token present, its tick 0 out, and a thread waiting for its statuses."""
    loop = WorldLoop("first", scenario, _AllPublishers(), _Inbox, barriers=frozenset())
    for i in range(loop.n):
        loop.on_alive(_Sample(keys.alive("first", "agent", i)))
    loop.publish_tick()
    waiting = threading.Thread(target=loop.wait_for_commands, args=(0,))
    waiting.start()
    return loop, waiting


def test_tick_0_waits_past_the_deadline_for_the_first_statuses_and_tick_1_does_not():
    hold = resolve_scenario("hold")
    scenario = replace(hold, deadline_s=0.05, supervision=replace(hold.supervision, launch_stall_s=60.0))
    loop, waiting = _waiting_for_tick_0(scenario)
    waiting.join(0.5)  # ten deadlines
    assert waiting.is_alive(), "tick 0 gave up on the agents' first statuses at deadline_s"
    for i in range(loop.n):
        loop.inbox.put(keys.status("first", i), _status(0, i))
    waiting.join(10.0)
    assert not waiting.is_alive() and all(loop.latest[i].k == 0 for i in range(loop.n))
    # a later tick waits deadline_s only: with no status it returns, none heard
    later = threading.Thread(target=loop.wait_for_commands, args=(1,))
    later.start()
    later.join(10.0)
    assert not later.is_alive() and all(loop.latest[i].k == 0 for i in range(loop.n))


def test_tick_0_waits_while_first_statuses_keep_coming_and_gives_up_after_a_stall_window_without_one():
    crossing = resolve_scenario("crossing")
    stall_s, gap_s = 0.6, 0.15
    scenario = replace(crossing, deadline_s=0.05, supervision=replace(crossing.supervision, launch_stall_s=stall_s))
    loop, waiting = _waiting_for_tick_0(scenario)
    hung = loop.n - 1  # never answers
    for i in range(hung):  # the statuses trickle in over more than one stall window
        time.sleep(gap_s)
        loop.inbox.put(keys.status("first", i), _status(0, i))
    assert gap_s * hung > stall_s
    assert waiting.is_alive(), "tick 0 gave up while first statuses were still coming"
    waiting.join(10.0)  # then one window without a status: it gives up on the hung agent
    assert not waiting.is_alive()
    assert hung not in loop.latest and all(loop.latest[i].k == 0 for i in range(hung))
