"""The message log: an MCAP file with msgpack message encoding, one channel per key.

Writing: :class:`LogWriter` is a context manager; :meth:`LogWriter.write` takes the raw
payload as it came off the bus with the wall time it was received (``log_time``) and the
simulated time of its tick (``publish_time``), both integer nanoseconds. The writer
finishes a chunk and flushes the file at least every ``flush_every_s`` seconds, so a
SIGKILL of the recorder loses at most that much.

Reading: :func:`read_log` streams the records, so a file cut short by a crash is read up
to its last complete chunk and flagged ``truncated``; :meth:`LogContents.iter_messages`
filters by key pattern and time range like ``mcap``'s ``iter_messages(topics, start, end)``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO, Iterator, Sequence

from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Message as McapMessage, Metadata
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from commflock.bus.errors import LogError

__all__ = ["LogWriter", "LogRecord", "LogContents", "read_log", "key_matches", "MESSAGE_ENCODING"]

MESSAGE_ENCODING = "msgpack"
PROFILE = "commflock"


def key_matches(key: str, pattern: str) -> bool:
    """Zenoh-style match: ``*`` is one chunk, ``**`` any number of chunks."""
    return _match(key.split("/"), pattern.split("/"))


def _match(key: list[str], pat: list[str]) -> bool:
    if not pat:
        return not key
    head = pat[0]
    if head == "**":
        return any(_match(key[i:], pat[1:]) for i in range(len(key) + 1))
    if not key:
        return False
    if head == "*" or head == key[0]:
        return _match(key[1:], pat[1:])
    return False


class LogWriter:
    """Writes bus messages to an MCAP file; use as ``with LogWriter(path) as log:``.

    Parameters
    ----------
    path : Path
        The ``.mcap`` file to create (overwritten).
    flush_every_s : float
        Longest wall time [s] a message may wait in memory before it is on disk.
    metadata : dict, optional
        Run metadata (scenario name, seed, ...) stored as an MCAP metadata record.
    """

    def __init__(self, path: Path, *, flush_every_s: float = 0.5, metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.flush_every_s = flush_every_s
        self._metadata = metadata or {}
        self._file: BinaryIO | None = None
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._last_flush = 0.0
        self.count = 0
        self.bytes = 0

    def __enter__(self) -> "LogWriter":
        self._file = open(self.path, "wb")
        self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.LZ4)
        self._writer.start(profile=PROFILE, library="commflock")
        if self._metadata:
            self._writer.add_metadata("run", {k: str(v) for k, v in self._metadata.items()})
        self._last_flush = time.monotonic()
        return self

    def write(self, key: str, payload: bytes, *, log_time_ns: int, publish_time_ns: int, sequence: int = 0) -> None:
        """Append one message received on ``key``."""
        if self._writer is None:
            raise LogError("LogWriter used outside its 'with' block")
        channel = self._channels.get(key)
        if channel is None:
            channel = self._writer.register_channel(key, MESSAGE_ENCODING, 0)
            self._channels[key] = channel
        self._writer.add_message(channel, log_time_ns, payload, publish_time_ns, sequence=sequence & 0xFFFFFFFF)
        self.count += 1
        self.bytes += len(payload)
        now = time.monotonic()
        if now - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        """Finish the current chunk and push it to the file."""
        if self._writer is not None and self._file is not None:
            self._writer.flush()
            self._file.flush()
            self._last_flush = time.monotonic()

    def __exit__(self, *exc: object) -> None:
        if self._writer is not None:
            self._writer.finish()
        if self._file is not None:
            self._file.close()
        self._writer = None
        self._file = None


@dataclass(frozen=True)
class LogRecord:
    """One logged message: its key, times [ns] and raw msgpack payload."""

    key: str
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    payload: bytes


@dataclass
class LogContents:
    """What could be read from a log; ``truncated`` when it ended before its footer."""

    path: Path
    records: list[LogRecord] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    truncated: bool = False
    problem: str = ""

    def iter_messages(
        self,
        keys: Sequence[str] | str | None = None,
        start_ns: int | None = None,
        end_ns: int | None = None,
    ) -> Iterator[LogRecord]:
        """Records whose key matches one of ``keys`` and whose log time is in [start, end)."""
        patterns = [keys] if isinstance(keys, str) else list(keys or [])
        for rec in self.records:
            if patterns and not any(key_matches(rec.key, p) for p in patterns):
                continue
            if start_ns is not None and rec.log_time_ns < start_ns:
                continue
            if end_ns is not None and rec.log_time_ns >= end_ns:
                continue
            yield rec

    def decoded(self, keys: Sequence[str] | str | None, cls: type) -> Iterator:
        """The messages of type ``cls`` on matching keys, decoded; malformed ones are skipped.

        Analyses use this; a count of what did not decode is ``summary.messages.rejected``.
        """
        from commflock.bus.messages import MessageError, decode_as

        for rec in self.iter_messages(keys):
            try:
                yield decode_as(rec.payload, cls)
            except MessageError:
                continue

    def keys(self) -> dict[str, tuple[int, int]]:
        """Per key: (message count, payload bytes)."""
        out: dict[str, list[int]] = {}
        for rec in self.records:
            entry = out.setdefault(rec.key, [0, 0])
            entry[0] += 1
            entry[1] += len(rec.payload)
        return {k: (v[0], v[1]) for k, v in sorted(out.items())}


def read_log(path: Path) -> LogContents:
    """Read every complete record of an MCAP log, tolerating a cut-off end.

    Raises
    ------
    LogError
        If the file does not exist or is not an MCAP file at all.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log file")
    contents = LogContents(path=path)
    channels: dict[int, str] = {}
    saw_footer = False
    with open(path, "rb") as fh:
        head = fh.read(8)
        if head[:5] != b"\x89MCAP":
            raise LogError(f"{path}: not an MCAP file (bad magic bytes); is this a commflock log?")
        fh.seek(0)
        reader = StreamReader(fh, record_size_limit=256 * 2**20)
        try:
            for record in reader.records:
                if isinstance(record, Channel):
                    channels[record.id] = record.topic
                elif isinstance(record, McapMessage):
                    key = channels.get(record.channel_id)
                    if key is None:
                        continue
                    contents.records.append(
                        LogRecord(key, record.log_time, record.publish_time, record.sequence, bytes(record.data))
                    )
                elif isinstance(record, Metadata):
                    contents.metadata.update(record.metadata)
                elif isinstance(record, Footer):
                    saw_footer = True
        except (McapError, EOFError, ValueError, OSError, KeyError, IndexError) as exc:
            contents.problem = f"{exc.__class__.__name__}: {exc}"[:200]
        except Exception as exc:  # the stream reader raises assorted errors on a cut chunk
            contents.problem = f"{exc.__class__.__name__}: {exc}"[:200]
    contents.truncated = not saw_footer
    if contents.truncated and not contents.problem:
        contents.problem = "file ends before the MCAP footer (the writer was killed)"
    return contents
