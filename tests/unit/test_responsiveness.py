"""A frozen agent is found by its missed deadlines; a slow one that still answers is not."""

import time

from commflock.orchestrator.runtime.supervisor import Supervisor
from commflock.orchestrator.scenarios import resolve_scenario
from commflock.world.responsiveness import FreezeRule, Responsiveness


def _asked_at(n, now, rule=FreezeRule(after_s=1.0, after_misses=1)):
    r = Responsiveness(n, rule)
    r.asked(range(n), now=now)
    return r


def test_one_missed_deadline_in_silence_is_a_freeze():
    r = _asked_at(3, 0.0)
    assert r.judge(missed={2}, expected={0, 1, 2}, now=1.0) == [(2, 1.0)]
    assert r.frozen == {2}
    r.asked({0, 1}, now=1.0)
    assert r.judge(missed=(), expected={0, 1}, now=2.0) == []  # told once
    assert r.heard(2, now=2.5) and r.frozen == set()


def test_silence_counts_from_the_first_tick_that_asked():
    r = Responsiveness(1, FreezeRule(after_s=1.0, after_misses=1))
    assert r.judge(missed={0}, expected={0}, now=50.0) == []  # never asked: owes nothing
    r.asked({0}, now=60.0)  # a slow launch: asked only now
    assert r.judge(missed={0}, expected={0}, now=60.5) == []
    r.asked({0}, now=60.5)  # still owing since 60.0
    assert r.judge(missed={0}, expected={0}, now=61.0) == [(0, 1.0)]


def test_a_slow_agent_that_answers_late_is_never_frozen():
    r = Responsiveness(2, FreezeRule(after_s=1.0, after_misses=1))
    for tick in range(20):
        t = 2.0 * tick
        r.asked({0, 1}, now=t)
        r.heard(0, now=t + 0.01)
        # misses every deadline, but its late status of the previous tick comes during the wait
        r.heard(1, now=t + 1.5)
        assert r.judge(missed={1}, expected={0, 1}, now=t + 2.0) == []
    assert r.frozen == set()


def test_both_the_silence_and_the_misses_in_a_row_are_needed():
    r = _asked_at(1, 0.0, FreezeRule(after_s=1.0, after_misses=3))
    assert r.judge(missed={0}, expected={0}, now=2.0) == []  # silent long enough, one miss
    assert r.judge(missed={0}, expected={0}, now=2.1) == []
    assert r.judge(missed={0}, expected={0}, now=2.2) == [(0, 2.2)]
    r = _asked_at(1, 0.0, FreezeRule(after_s=1.0, after_misses=3))
    for t in (0.2, 0.4, 0.6, 0.8):
        assert r.judge(missed={0}, expected={0}, now=t) == []  # many misses, not yet a second
    assert r.judge(missed={0}, expected={0}, now=1.0) == [(0, 1.0)]


def test_an_answered_tick_or_an_unexpected_agent_restarts_the_count():
    r = _asked_at(1, 0.0, FreezeRule(after_s=0.0, after_misses=2))
    assert r.judge(missed={0}, expected={0}, now=1.0) == []
    assert r.judge(missed=(), expected={0}, now=2.0) == []
    assert r.judge(missed={0}, expected={0}, now=3.0) == []
    assert r.judge(missed={0}, expected=(), now=4.0) == []  # not awaited: not a miss
    assert r.judge(missed={0}, expected={0}, now=5.0) == []


def test_a_token_that_comes_back_is_alive_and_owes_nothing_until_asked():
    r = _asked_at(1, 0.0)
    assert r.judge(missed={0}, expected={0}, now=1.5) == [(0, 1.5)]
    assert r.came_up(0, now=2.0) and r.frozen == set()
    assert r.judge(missed={0}, expected={0}, now=3.5) == []
    assert not r.came_up(0, now=4.0)


class _Events:
    def __init__(self):
        self.put_events = []

    def put(self, kind, target, **detail):
        self.put_events.append((kind, target, detail))


class _NoChildren:
    children: dict = {}


def test_a_death_found_by_the_deadline_and_then_by_the_lease_counts_once():
    events = _Events()
    sup = Supervisor(resolve_scenario("hold"), _NoChildren(), events, time.monotonic())
    sup.launching = False
    sup.token_changed("agent/2", True)
    sup.step(timeout_s=0.0)
    sup.world_verdict(["agent/2"], [])
    sup.step(timeout_s=0.0)
    assert [(k, t, d["detected_by"]) for k, t, d in events.put_events] == [("death", "agent/2", "deadline")]
    assert not sup.present("agent/2") and sup.count_present("agent") == 0
    sup.token_changed("agent/2", False)  # the lease runs out later: the same death
    sup.step(timeout_s=0.0)
    assert len(events.put_events) == 1
    sup.token_changed("agent/2", True)  # thawed, its session back
    sup.world_verdict([], ["agent/2"])
    sup.step(timeout_s=0.0)
    assert sup.present("agent/2") and len(events.put_events) == 1


def test_an_agent_answering_again_is_present_again():
    sup = Supervisor(resolve_scenario("hold"), _NoChildren(), _Events(), time.monotonic())
    sup.token_changed("agent/0", True)
    sup.world_verdict(["agent/0"], [])
    assert not sup.present("agent/0")
    sup.world_verdict([], ["agent/0"])
    assert sup.present("agent/0")
