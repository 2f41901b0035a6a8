"""The recorder process: every message on ``commflock/<run>/**`` into ``log.mcap``.

The senses and statuses come in the world's one :class:`commflock.bus.messages.WorldLog`
a tick rather than from the router (2N messages a tick fewer through it and here); each
payload it carries is logged on its own key with the world's wall time
(docs/architecture.md, "The log"), and the ``world/log`` message itself is not.

Zenoh's callback only stamps the wall time and queues the payload; the main thread
writes, in batches: it wakes every ``DRAIN_EVERY_S`` and writes what has come, instead
of waking for each of the hundred messages of a tick (a log needs no low latency, and
every wake-up is a context switch on a machine whose cores the swarm shares). Loss is
counted, never silent (as rosbag2 does): a gap in a publisher's ``seq`` is a message
lost in transport; a payload the recorder could not queue or write is lost
in the recorder. Both counts go into the log's last ``events`` message and are read back
by the summary.

A full disk ends the recorder at once: the log is cut back to its last complete chunk
and the process exits with :data:`commflock.bus.proc.EXIT_DISK_FULL`, on which the
orchestrator ends the run (a run that went on unrecorded would report nothing true).
"""

from __future__ import annotations

import queue
import sys
import time
from pathlib import Path
from typing import Annotated, Any, Iterable

import msgspec
import zenoh

from commflock.bus import keys
from commflock.bus.log import LogWriter
from commflock.bus.messages import STOP_IDLE_S, Event, Logged, MessageError, StopRecorder, WorldLog, decode_as, encode
from commflock.bus.proc import EXIT_DISK_FULL, become_process
from commflock.bus.session import BusConfig, one_runtime, zenoh_config
from commflock.orchestrator.runtime.out_folder import is_disk_full

__all__ = ["main", "SequenceTracker", "payload_times", "checked_times", "timed_rows"]

QUEUE_LIMIT = 200_000
DRAIN_EVERY_S = 0.01
#: While idle, the log is flushed this often [s] (after a stop that names no processes, it
#: then ends: :data:`commflock.bus.messages.STOP_IDLE_S`).
IDLE_FLUSH_S = STOP_IDLE_S
#: The longest the recorder writes on after the stop while messages keep coming [s].
STOP_DRAIN_S = 5.0


class SequenceTracker:
    """Counts gaps in per-publisher sequence numbers, per key."""

    def __init__(self) -> None:
        self.last: dict[str, int] = {}
        self.lost = 0

    def see(self, key: str, seq: int) -> None:
        prev = self.last.get(key)
        if prev is not None and seq > prev + 1:
            self.lost += seq - prev - 1
        # A restarted publisher starts again from 0: that is not a loss.
        self.last[key] = seq


_MAX_T_S = (2**64 - 1) / 1e9 / 2  # simulated seconds that still fit a log time [s], with room


class _Header(msgspec.Struct):
    """The three entries of any message the recorder reads (msgspec skips the rest in C)."""

    seq: Any = -1
    k: Any = -1
    t: Any = None


_header = msgspec.msgpack.Decoder(_Header)


def payload_times(payload: bytes) -> tuple[int, int, int]:
    """(seq, k, sim time in integer nanoseconds) from a payload, without full validation;
    ``(-1, -1, 0)`` if unreadable.

    Only ``seq``, ``k`` and ``t`` are read: the other values are parsed over, not built
    (a world state of 200 bodies took 0.1 ms to decode whole in Python, for three numbers).
    """
    try:
        found = _header.decode(payload)
    except msgspec.DecodeError:  # not a map, truncated, garbage
        return -1, -1, 0
    return checked_times(found.seq, found.k, found.t)


def checked_times(seq: object, k: object, t: object) -> tuple[int, int, int]:
    """A message's ``seq``, ``k`` and ``t`` (seconds) as the log takes them.

    Returns
    -------
    seq, k : int
        As given when they are integers, else -1.
    t_ns : int
        ``t`` in integer nanoseconds when it is a number within MCAP's unsigned 64-bit
        range, else 0.
    """
    seq = seq if isinstance(seq, int) and not isinstance(seq, bool) else -1
    k = k if isinstance(k, int) and not isinstance(k, bool) else -1
    # MCAP times are unsigned 64-bit nanoseconds: a garbage t beyond them (or inf) is 0
    if isinstance(t, (int, float)) and not isinstance(t, bool) and 0 <= t < _MAX_T_S:
        t_ns = int(round(t * 1e9))
    else:
        t_ns = 0
    return seq, k, t_ns


def main(run: str, out_path: str, bus: BusConfig, *, dt_s: float, metadata: dict | None = None) -> None:
    """Record until a :class:`StopRecorder` arrives (then drain and finish the file).

    The orchestrator sends it only after every other process has stopped, so their last
    words (e.g. their reject counts) are in the log.
    """
    become_process("recorder", 0, run)
    # SimpleQueue: C-implemented, no Python-level lock or wake-up per message
    pending: "queue.SimpleQueue[tuple[str, bytes, int]]" = queue.SimpleQueue()
    dropped = [0]
    seqs = SequenceTracker()
    one_runtime()  # one session, a few messages a tick: one zenoh worker thread is enough
    with zenoh.open(zenoh_config(bus)) as session:
        try:
            with LogWriter(Path(out_path), metadata=metadata) as log:
                _record(run, session, log, pending, seqs, dropped, dt_s)
        except OSError as exc:
            if not is_disk_full(exc):
                raise
            print(f"commflock recorder: {out_path}: {exc.strerror}; the log ends at its last complete chunk",
                  file=sys.stderr, flush=True)
            raise SystemExit(EXIT_DISK_FULL) from None


def _record(run: str, session: zenoh.Session, log: LogWriter, pending: "queue.SimpleQueue[tuple[str, bytes, int]]",
            seqs: SequenceTracker, dropped: list[int], dt_s: float) -> None:
    """Record until a :class:`StopRecorder`, then write the final counts.

    An ``OSError`` of the log (its disk is full) propagates at once and nothing more is
    written; any other end (SIGTERM's ``SystemExit`` included) still writes the counts.
    """
    # Called on zenoh's own rx thread (indirect=False): its subscribers then queue in the
    # order their link delivered, so a publisher's messages on different keys (the radio's
    # links, then its radio/base) keep their order in the log. zenoh-python's default gives
    # each subscriber a callback thread of its own, which interleave as they are scheduled.
    queue_it = zenoh.handlers.Callback(lambda sample: _queue(sample, pending, dropped), indirect=False)
    subs = [session.declare_subscriber(key, queue_it) for key in keys.recorded(run)]
    token = session.liveliness().declare_token(keys.alive(run, "recorder", 0))
    try:
        try:
            _drain(run, log, pending, seqs, dt_s)
        except OSError:
            raise
        except BaseException:
            _final_counts(run, log, pending, seqs, dropped)
            raise
        _final_counts(run, log, pending, seqs, dropped)
    finally:
        for sub in subs:
            sub.undeclare()
        token.undeclare()


def _drain(run: str, log: LogWriter, pending: "queue.SimpleQueue[tuple[str, bytes, int]]",
           seqs: SequenceTracker, dt_s: float) -> None:
    """Write what comes until the stop, then until the log is whole.

    Whole: every process the stop names has its stats in (:class:`StopRecorder`), or,
    when it names none, nothing has come for :data:`~commflock.bus.messages.STOP_IDLE_S`; at most
    :data:`STOP_DRAIN_S` after the stop while messages keep coming.
    """
    stop_key, log_key, stats_prefix = keys.control_stop_recorder(run), keys.world_log(run), keys.stats_prefix(run)
    stopping = False
    stop_seen_at = None
    due: set[tuple[str, int]] | None = None
    stats_seen: set[tuple[str, int]] = set()
    idle_since = time.monotonic()
    while True:
        if pending.empty():
            if time.monotonic() - idle_since >= IDLE_FLUSH_S:
                log.flush()
                if stopping:
                    return
                idle_since = time.monotonic()
            time.sleep(DRAIN_EVERY_S)
            continue
        idle_since = time.monotonic()
        while not pending.empty():
            key, payload, wall_ns = pending.get_nowait()
            if key == log_key and _write_world_log(key, payload, log, seqs, dt_s):
                continue
            _write(key, payload, wall_ns, log, seqs, dt_s)
            if key.startswith(stats_prefix):
                stats_seen.add((key[len(stats_prefix):], _pid_of(payload)))
            elif key == stop_key and not stopping:
                stop = _stop_of(payload)
                if stop is not None:
                    stopping = True
                    stop_seen_at = time.monotonic()
                    due = None if stop.stats_due is None else {(name, pid) for name, pid in stop.stats_due}
        if stopping and due is not None and due <= stats_seen:
            log.flush()
            return
        if stopping and stop_seen_at is not None and time.monotonic() - stop_seen_at > STOP_DRAIN_S:
            return


def _write(key: str, payload: bytes, wall_ns: int, log: LogWriter, seqs: SequenceTracker, dt_s: float) -> None:
    """One payload into the log, its times from its header (a tick's time from ``k`` if it has no ``t``)."""
    log.write_many(timed_rows((Logged(key, wall_ns, payload),), seqs, dt_s))


class _Times(msgspec.Struct):
    """The header of a payload whose ``seq``, ``k`` and ``t`` are as :func:`checked_times` keeps them."""

    seq: int = -1
    k: int = -1
    t: Annotated[float, msgspec.Meta(ge=0, lt=_MAX_T_S)] | None = None


_times = msgspec.msgpack.Decoder(_Times)


def timed_rows(entries: Iterable[Logged], seqs: SequenceTracker, dt_s: float) -> list[tuple[str, bytes, int, int, int]]:
    """Each payload as :meth:`LogWriter.write_many` takes it: ``(key, payload, log time [ns],
    publish time [ns], sequence)``, the times from its header (the tick's time from ``k``
    when it has no ``t``); each ``seq`` counted by ``seqs``.

    A bundle's payloads in one loop, as the per-payload Python is the recorder's own share
    of a write. The typed header decode takes a well-formed header in C; a payload it
    refuses goes through :func:`payload_times`, so every payload gets the same numbers as
    from :func:`payload_times` alone (tests/unit/test_recorder_times.py).
    """
    rows = []
    see = seqs.see
    for entry in entries:
        key, payload = entry.key, entry.payload
        try:
            head = _times.decode(payload)
        except msgspec.DecodeError:
            seq, k, t_ns = payload_times(payload)
        else:
            seq, k, t = head.seq, head.k, head.t
            t_ns = 0 if t is None else round(t * 1e9)
        if t_ns == 0 and 0 <= k * dt_s < _MAX_T_S:
            t_ns = int(round(k * dt_s * 1e9))
        if seq >= 0:
            see(key, seq)
        rows.append((key, payload, entry.wall_ns, t_ns, max(seq, 0)))
    return rows


_world_log = msgspec.msgpack.Decoder(WorldLog)


def _write_world_log(key: str, payload: bytes, log: LogWriter, seqs: SequenceTracker, dt_s: float) -> bool:
    """Each payload of a :class:`WorldLog` on its own key; False if it is none (then it is
    logged as it came, like any payload)."""
    try:
        bundle = _world_log.decode(payload)
    except msgspec.DecodeError:  # also a ValidationError
        return False
    seqs.see(key, bundle.seq)  # a world_log lost in transport is a gap here
    log.write_many(timed_rows(bundle.entries, seqs, dt_s))
    return True


def _stop_of(payload: bytes) -> StopRecorder | None:
    """The :class:`StopRecorder` in ``payload``; None if it is none (then it is only recorded)."""
    try:
        return decode_as(payload, StopRecorder)
    except MessageError:
        return None


class _StatsPid(msgspec.Struct):
    """The pid a :class:`ProcessStats` names (-1: none readable)."""

    pid: int = -1


_stats_pid = msgspec.msgpack.Decoder(_StatsPid)


def _pid_of(payload: bytes) -> int:
    """The pid of a stats payload, -1 if it has none (it then ends nobody's part of the log)."""
    try:
        return _stats_pid.decode(payload).pid
    except msgspec.DecodeError:
        return -1


def _final_counts(run: str, log: LogWriter, pending: "queue.SimpleQueue[tuple[str, bytes, int]]",
                  seqs: SequenceTracker, dropped: list[int]) -> None:
    final = Event(seq=0, wall_s=0.0, k=-1, kind="recorder_stats", target="recorder",
                  detail={"lost_in_transport": seqs.lost, "lost_in_recorder": dropped[0] + pending.qsize(),
                          "recorded": log.count, "recorder_cpu_s": time.process_time()})
    log.write(keys.events(run), encode(final), log_time_ns=time.time_ns(), publish_time_ns=0)


def _queue(sample: zenoh.Sample, pending: "queue.SimpleQueue[tuple[str, bytes, int]]", dropped: list[int]) -> None:
    if pending.qsize() >= QUEUE_LIMIT:  # a writer that cannot keep up: count, never grow unbounded
        dropped[0] += 1
        return
    pending.put((str(sample.key_expr), sample.payload.to_bytes(), time.time_ns()))
