"""When the recorder ends its log: once the stats the stop names are in, never before."""

import queue
import threading
import time
from types import SimpleNamespace

import pytest

from commflock.bus import keys
from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import ProcessStats, StopRecorder, encode
from commflock.orchestrator.runtime import recorder
from commflock.orchestrator.runtime.recorder import SequenceTracker, _drain
from commflock.orchestrator.runtime.run import Run

RUN = "t-end"


def _stats(name: str, pid: int) -> tuple[str, bytes, int]:
    role, ident = name.split("/")
    payload = encode(ProcessStats(seq=0, role=role, ident=ident, rejected=0, pid=pid))
    return keys.stats(RUN, role, ident), payload, time.time_ns()


def _stop(due) -> tuple[str, bytes, int]:
    return keys.control_stop_recorder(RUN), encode(StopRecorder(seq=0, stats_due=due)), time.time_ns()


class _Drain:
    """``_drain`` on a thread of its own, over a real log file, fed through its queue."""

    def __init__(self, tmp_path) -> None:
        self.pending: queue.SimpleQueue = queue.SimpleQueue()
        self.path = tmp_path / "log.mcap"
        self.log = LogWriter(self.path).__enter__()
        self.thread = threading.Thread(target=_drain, args=(RUN, self.log, self.pending, SequenceTracker(), 0.1),
                                       daemon=True)
        self.thread.start()

    def feed(self, *entries) -> None:
        for entry in entries:
            self.pending.put(entry)

    def ended(self, within_s: float) -> bool:
        self.thread.join(within_s)
        return not self.thread.is_alive()

    def keys_logged(self) -> list[str]:
        self.log.__exit__(None, None, None)
        return [rec.key for rec in read_log(self.path).iter_messages()]


@pytest.fixture
def never_idle(monkeypatch):
    """No idle end: whatever ends the log here is the stop's list (or the drain's bound)."""
    monkeypatch.setattr(recorder, "IDLE_FLUSH_S", 3600.0)


def test_the_log_ends_once_every_named_process_has_its_stats_in(tmp_path, never_idle):
    drain = _Drain(tmp_path)
    drain.feed(_stats("agent/0", 11), _stop((("agent/0", 11), ("world/0", 12))))
    assert not drain.ended(0.5), "ended without the world's stats"
    drain.feed(_stats("world/0", 12))
    assert drain.ended(30.0)
    assert keys.stats(RUN, "world", 0) in drain.keys_logged()


def test_stats_that_came_before_the_stop_count(tmp_path, never_idle):
    drain = _Drain(tmp_path)
    drain.feed(_stats("world/0", 12), _stats("agent/0", 11), _stop((("agent/0", 11), ("world/0", 12))))
    assert drain.ended(30.0)


def test_an_earlier_instances_stats_do_not_end_the_log(tmp_path, never_idle):
    # agent/0 was stopped (term) and started again: its first instance's stats came mid-run
    drain = _Drain(tmp_path)
    drain.feed(_stats("agent/0", 11), _stop((("agent/0", 21),)))
    assert not drain.ended(0.5), "ended on the stats of the instance before the restart"
    drain.feed(_stats("agent/0", 21))
    assert drain.ended(30.0)
    assert drain.keys_logged().count(keys.stats(RUN, "agent", 0)) == 2


def test_a_stop_that_names_nobody_ends_when_nothing_more_comes(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder, "IDLE_FLUSH_S", 0.05)
    drain = _Drain(tmp_path)
    drain.feed(_stop(None))
    assert drain.ended(30.0)


def test_a_stop_that_names_nobody_waits_out_the_idle_time(tmp_path, never_idle):
    drain = _Drain(tmp_path)
    drain.feed(_stats("agent/0", 11), _stop(None))
    assert not drain.ended(0.5), "a stop naming nobody ended the log before any idle time"


def test_the_drain_is_bounded_when_a_named_stats_never_comes(tmp_path, never_idle, monkeypatch):
    monkeypatch.setattr(recorder, "STOP_DRAIN_S", 0.3)
    drain = _Drain(tmp_path)
    drain.feed(_stop((("agent/0", 11),)))
    for _ in range(200):  # messages keep coming (the idle rule never applies), the stats never
        drain.feed((keys.clock(RUN), b"\x80", time.time_ns()))
        time.sleep(0.01)
        if not drain.thread.is_alive():
            break
    assert drain.ended(30.0)


def _child(role, ident, pid, exitcode, exited_at=None):
    process = SimpleNamespace(pid=pid, exitcode=exitcode, exited_at=exited_at)
    return SimpleNamespace(role=role, name=f"{role}/{ident}", process=process)


def _run_with(children, remote=()):
    run = Run.__new__(Run)  # only what _stats_due reads
    run.options = SimpleNamespace(remote_agents=remote)
    run.launcher = SimpleNamespace(children={c.name: c for c in children})
    return run


def test_the_stop_names_each_clean_exit_with_its_pid():
    run = _run_with([_child("recorder", 0, 5, None), _child("viewer", 0, 6, 0), _child("world", 0, 7, 0),
                     _child("agent", 0, 8, 0), _child("agent", 1, 9, -9, exited_at=time.monotonic() - 60),
                     _child("radio", 0, 10, 0)])
    assert sorted(run._stats_due()) == [("agent/0", 8), ("radio/0", 10), ("world/0", 7)]


def test_the_stop_names_nobody_with_agents_on_other_hosts():
    assert _run_with([_child("world", 0, 7, 0)], remote=(3,))._stats_due() is None


def test_a_process_that_just_died_gets_the_idle_time_before_the_stop(monkeypatch):
    slept = []
    monkeypatch.setattr(time, "sleep", slept.append)
    died = time.monotonic()
    _run_with([_child("agent", 0, 8, -9, exited_at=died), _child("world", 0, 7, 0)])._stats_due()
    assert len(slept) == 1 and 0.0 < slept[0] <= recorder.STOP_IDLE_S
