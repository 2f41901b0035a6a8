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


def test_the_count_of_present_agents_follows_tokens_and_the_worlds_verdicts():
    """count_present keeps a count per role; it must equal a scan of every name's presence
    through tokens that come and go and agents the world takes for frozen and back."""
    import numpy as np

    sup = _supervisor()
    rng = np.random.default_rng(7)
    names = [f"agent/{i}" for i in range(12)] + ["world/0", "recorder/0"]
    for _ in range(400):
        name = names[rng.integers(len(names))]
        move = rng.integers(4)
        if move == 0:
            sup.token_changed(name, True)
        elif move == 1:
            sup.token_changed(name, False)
        elif move == 2:
            sup.world_verdict([name], [])
        else:
            sup.world_verdict([], [name])
        for role in ("agent", "world", "recorder", "radio"):
            scan = sum(1 for n in names if n.startswith(role + "/") and sup.present(n))
            assert sup.count_present(role) == scan
