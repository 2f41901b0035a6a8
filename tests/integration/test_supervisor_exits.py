"""Exit codes reach the supervisor: a process whose token goes while it is still exiting
is an exit, not a death; one that stays is a death after the grace; a crash at once."""

import os
import time

import pytest

from commflock.orchestrator.runtime.launcher import Child, Launcher
from commflock.orchestrator.runtime.supervisor import EXIT_GRACE_S, Supervisor
from commflock.orchestrator.scenarios import resolve_scenario

pytestmark = pytest.mark.integration


class Events:
    def __init__(self):
        self.put_events = []

    def put(self, kind, target, **detail):
        self.put_events.append((kind, target, detail))


def _supervised(target, args=()):
    """A supervisor of one real child, forked by the fork server, named world/0."""
    events = Events()
    holder = {}
    launcher = Launcher("exits", on_exit=lambda child: holder["supervisor"].on_exit(child))
    supervisor = Supervisor(resolve_scenario("hold"), launcher, events, time.monotonic())
    holder["supervisor"] = supervisor
    child = launcher.add(Child("world", 0, target, args))
    launcher.start(child)
    assert child.pid is not None
    return supervisor, launcher, child, events


def _step_until_an_event(supervisor, events, seconds):
    end = time.monotonic() + seconds
    while not events.put_events and time.monotonic() < end:
        supervisor.step(timeout_s=end - time.monotonic())


def test_a_world_that_exits_after_its_token_went_is_an_exit(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    supervisor, launcher, child, events = _supervised("test_launcher:read_to_eof", (str(fifo),))
    try:
        with open(fifo, "wb"):  # the child is running
            supervisor.token_changed("world/0", False)
            supervisor.step(timeout_s=0.0)
            assert events.put_events == []  # still there, inside its grace: no verdict yet
        # the pipe closed: the child finishes exiting, with status 0
        _step_until_an_event(supervisor, events, EXIT_GRACE_S + 5.0)
        assert [(k, t) for k, t, _ in events.put_events] == [("exit", "world/0")]
        assert events.put_events[0][2]["exitcode"] == 0
        assert supervisor.restarts_due == {}
    finally:
        launcher.stop_all(timeout_s=2.0)


def test_a_process_still_there_after_the_grace_is_a_death_and_restarted_by_its_policy():
    supervisor, launcher, child, events = _supervised("test_launcher:wait_for_signal")
    try:
        supervisor.token_changed("world/0", False)
        _step_until_an_event(supervisor, events, EXIT_GRACE_S + 5.0)
        assert [(k, t) for k, t, _ in events.put_events] == [("death", "world/0")]
        assert "exitcode" not in events.put_events[0][2] and child.alive()
        assert "world/0" in supervisor.restarts_due  # the world's default policy restarts it
    finally:
        launcher.stop_all(timeout_s=2.0)


def test_a_crash_is_a_death_with_its_exit_code():
    supervisor, launcher, child, events = _supervised("test_launcher:exit_with", (3,))
    try:
        assert child.process.join(30.0)
        supervisor.token_changed("world/0", False)
        supervisor.step(timeout_s=0.0)
        assert events.put_events == [("death", "world/0", {"at_s": events.put_events[0][2]["at_s"],
                                                             "detected_by": "lease", "exitcode": 3})]
    finally:
        launcher.stop_all(timeout_s=2.0)
