"""A process whose token goes while it is still exiting is an exit, not a death."""

import time

from commflock.orchestrator.runtime.launcher import Child
from commflock.orchestrator.runtime.mission import EXIT_GRACE_S, Mission
from commflock.orchestrator.scenarios import resolve_scenario


class SlowExit:
    """A multiprocessing.Process stand-in that exits with ``code`` ``after_s`` from now
    (None: never, as a frozen process)."""

    def __init__(self, after_s, code=0):
        self.at = None if after_s is None else time.monotonic() + after_s
        self.code = code
        self.pid = 4242

    @property
    def exitcode(self):
        return self.code if self.at is not None and time.monotonic() >= self.at else None

    def join(self, timeout=None):
        if self.at is not None:
            time.sleep(max(0.0, min(timeout or 0.0, self.at - time.monotonic())))

    def is_alive(self):
        return self.exitcode is None


class Tokens:
    def __init__(self):
        self.gone = []

    def take_deaths(self):
        out, self.gone = self.gone, []
        return out

    def take_appearances(self):
        return []


class Events:
    def __init__(self):
        self.put_events = []

    def put(self, kind, target, **detail):
        self.put_events.append((kind, target))


class Children:
    def __init__(self, child):
        self.children = {child.name: child}


def _mission(process):
    child = Child("world", 0, "commflock.world.process:main", ())
    child.process = process
    tokens, events = Tokens(), Events()
    mission = Mission(resolve_scenario("hold"), Children(child), tokens, events, time.monotonic(), [],
                      world_restore=lambda: None)
    return mission, tokens, events


def _poll_until(mission, events, seconds):
    end = time.monotonic() + seconds
    while time.monotonic() < end and not events.put_events:
        mission.poll(0)
        time.sleep(0.02)


def test_a_world_that_exits_half_a_second_after_its_token_is_an_exit():
    mission, tokens, events = _mission(SlowExit(0.5))
    tokens.gone.append(("world/0", time.monotonic()))
    _poll_until(mission, events, EXIT_GRACE_S + 1.0)
    assert events.put_events == [("exit", "world/0")]
    assert mission.restarts_due == {}


def test_a_process_still_there_after_the_grace_is_a_death_and_restarted_by_its_policy():
    mission, tokens, events = _mission(SlowExit(None))
    tokens.gone.append(("world/0", time.monotonic()))
    started = time.monotonic()
    _poll_until(mission, events, EXIT_GRACE_S + 1.0)
    assert events.put_events == [("death", "world/0")]
    assert time.monotonic() - started >= EXIT_GRACE_S - 0.1
    assert "world/0" in mission.restarts_due  # the world's default policy restarts it


def test_a_crash_is_a_death_at_once():
    mission, tokens, events = _mission(SlowExit(0.0, code=1))
    tokens.gone.append(("world/0", time.monotonic()))
    mission.poll(0)
    assert events.put_events == [("death", "world/0")]
