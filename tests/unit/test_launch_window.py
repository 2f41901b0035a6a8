"""The launch forks agents in a window: the next one waits until fewer than the window's size of
those started lack their token, and a window that never frees ends in a timeout, not a hang."""

import threading
import time

from commflock.orchestrator.runtime.supervisor import Supervisor
from commflock.orchestrator.scenarios import resolve_scenario
from test_responsiveness import _Events, _NoChildren


def _supervisor() -> Supervisor:
    return Supervisor(resolve_scenario("hold"), _NoChildren(), _Events(), time.monotonic())


def test_the_next_start_waits_until_a_started_agent_comes_up():
    sup = _supervisor()
    sup.token_changed("agent/0", True)  # 3 started, 1 up: 2 starting, the window of 2 is full
    answered = []
    waiting = threading.Thread(target=lambda: answered.append(sup.wait_starting_below("agent", 3, 2, 30.0)))
    waiting.start()
    waiting.join(0.2)
    assert waiting.is_alive()
    sup.token_changed("agent/1", True)
    waiting.join(30.0)
    assert answered == [True]


def test_a_window_that_never_frees_times_out_and_a_failing_run_does_not_wait():
    sup = _supervisor()
    assert not sup.wait_starting_below("agent", 2, 2, 0.05)
    sup.fail("launch timeout", "agent/0 did not come up")
    assert sup.wait_starting_below("agent", 2, 2, 30.0)
