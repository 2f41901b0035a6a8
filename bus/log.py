"""The message log: an MCAP file with msgpack message encoding, one channel per key.

Writing: :class:`LogWriter` is a context manager; :meth:`LogWriter.write` takes the raw
payload as it came off the bus with the wall time it was received (``log_time``) and the
simulated time of its tick (``publish_time``), both integer nanoseconds;
:meth:`LogWriter.write_many` takes a batch of them (a tick's bundle) in one call. The writer
finishes a chunk and flushes the file at least every ``flush_every_s`` seconds, so a
SIGKILL of the recorder loses at most that much. A writer whose disk is full
(:meth:`LogWriter.write` or :meth:`LogWriter.flush` raised ``OSError``) is
abandoned (:meth:`LogWriter.abandon`): the file is cut back to its last complete chunk, which also
gives back the room the partial one took.

Reading: :func:`read_log` streams the records, so a file cut short by a crash is read up
to its last complete chunk and flagged ``truncated``. Every chunk's CRC is checked: a chunk
whose bytes changed on disk is left out whole and named in ``LogContents.corrupt`` (its
file offset and the keys its message indexes list), and the chunks around it are kept.
:meth:`LogContents.iter_messages` filters by key pattern and time range like ``mcap``'s
``iter_messages(topics, start, end)``.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Iterator, Sequence

from mcap.records import Channel, Chunk, Footer, Message as McapMessage, MessageIndex, Metadata
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from commflock.bus.errors import LogError

__all__ = ["LogWriter", "LogRecord", "LogContents", "CorruptChunk", "read_log", "key_matches",
           "MESSAGE_ENCODING"]

MESSAGE_ENCODING = "msgpack"
PROFILE = "commflock"


class _Sink:
    """The log file as the MCAP writer sees it: each write whole, or an ``OSError``.

    No buffer of its own (the writer hands over whole records and chunks), so after a
    failed write nothing is left in memory that a close would try to write again.
    """

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        self.pos = 0

    def write(self, data: bytes | memoryview) -> int:
        view = memoryview(data).cast("B")
        while view:
            written = os.write(self.fd, view)
            self.pos += written
            view = view[written:]
        return len(data)

    def tell(self) -> int:
        return self.pos

    def flush(self) -> None:
        pass

    def truncate(self, size: int) -> None:
        os.ftruncate(self.fd, size)
        self.pos = size

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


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
        self._file: _Sink | None = None
        self._complete = 0  # bytes of the file up to the end of the last complete chunk
        self._writer: Writer | None = None
        self._channels: dict[str, int] = {}
        self._last_flush = 0.0
        self.count = 0
        self.bytes = 0

    def __enter__(self) -> "LogWriter":
        self._file = _Sink(self.path)
        try:
            self._writer = Writer(self._file, chunk_size=256 * 1024, compression=CompressionType.LZ4)  # type: ignore[arg-type]
            self._writer.start(profile=PROFILE, library="commflock")
            if self._metadata:
                self._writer.add_metadata("run", {k: str(v) for k, v in self._metadata.items()})
        except BaseException:
            self.abandon()
            raise
        # the header is on disk at once (the sink has no buffer): a log killed before its
        # first chunk still reads
        self._complete = self._file.tell()
        self._last_flush = time.monotonic()
        return self

    def write(self, key: str, payload: bytes, *, log_time_ns: int, publish_time_ns: int, sequence: int = 0) -> None:
        """Append one message received on ``key``."""
        self.write_many(((key, payload, log_time_ns, publish_time_ns, sequence),))

    def write_many(self, messages: Iterable[tuple[str, bytes, int, int, int]]) -> None:
        """Append messages in order, each ``(key, payload, log time [ns], publish time [ns],
        sequence)``; the flush deadline is checked once, after the last."""
        writer, sink = self._writer, self._file
        if writer is None or sink is None:
            raise LogError("LogWriter used outside its 'with' block")
        channels, add = self._channels, writer.add_message
        complete, count, size = self._complete, 0, 0
        try:
            for key, payload, log_time_ns, publish_time_ns, sequence in messages:
                channel = channels.get(key)
                if channel is None:
                    channel = channels[key] = writer.register_channel(key, MESSAGE_ENCODING, 0)
                add(channel, log_time_ns, payload, publish_time_ns, sequence & 0xFFFFFFFF)
                # whole records only: a chunk that filled went out whole
                complete = sink.pos
                count += 1
                size += len(payload)
        finally:
            self._complete = complete
            self.count += count
            self.bytes += size
        if time.monotonic() - self._last_flush >= self.flush_every_s:
            self.flush()

    def flush(self) -> None:
        """Finish the current chunk and push it to the file."""
        if self._writer is not None and self._file is not None:
            self._writer.flush()
            self._complete = self._file.tell()
            self._last_flush = time.monotonic()

    def abandon(self) -> None:
        """Close the file as it was after the last complete chunk, without its summary
        section (after a failed write: the disk is full). A reader flags it truncated."""
        if self._file is not None:
            try:
                self._file.truncate(self._complete)
            except OSError:
                pass
            self._file.close()
        self._writer = None
        self._file = None

    def __exit__(self, exc_type: object = None, exc: object = None, tb: object = None) -> None:
        if isinstance(exc, OSError):  # a write failed (the disk is full): nothing more goes to the file
            self.abandon()
            return
        try:
            if self._writer is not None:
                self._writer.finish()
        except OSError:
            self.abandon()
            raise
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
class CorruptChunk:
    """A chunk of the log whose content does not match its CRC, or does not decompress.

    Its messages are left out of :attr:`LogContents.records`; ``messages`` counts them per
    key as the chunk's message indexes list them (empty when no index followed it).
    """

    offset: int
    reason: str
    messages: dict[str, int] = field(default_factory=dict)

    def describe(self) -> str:
        """One line: where the chunk is, why it is rejected, what it held (by key family)."""
        if not self.messages:
            return f"chunk at byte {self.offset}: {self.reason}; its keys are unknown (no index followed it)"
        families: dict[str, int] = {}
        for key, n in self.messages.items():
            family = "/".join("*" if part.isdigit() else part for part in key.split("/")[2:]) or key
            families[family] = families.get(family, 0) + n
        held = ", ".join(f"{family} {n}" for family, n in sorted(families.items()))
        return (f"chunk at byte {self.offset}: {self.reason}; "
                f"{sum(self.messages.values())} messages lost ({held})")


@dataclass
class LogContents:
    """What could be read from a log; ``truncated`` when it ended before its footer."""

    path: Path
    records: list[LogRecord] = field(default_factory=list)
    metadata: dict[str, str] = field(default_factory=dict)
    truncated: bool = False
    problem: str = ""
    corrupt: list[CorruptChunk] = field(default_factory=list)

    def require_intact(self, consequence: str) -> None:
        """Raise :class:`LogError` naming the first corrupt chunk, if the log has any.

        ``consequence`` says what the caller does not do because of it, e.g. "nothing was
        re-executed".
        """
        if self.corrupt:
            more = f" (and {len(self.corrupt) - 1} more corrupt chunks)" if len(self.corrupt) > 1 else ""
            raise LogError(f"{self.path}: the log is corrupt, {consequence}: {self.corrupt[0].describe()}{more}")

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
    """Read every complete, intact record of an MCAP log, tolerating a cut-off end.

    Chunks are read whole and their CRC checked before their messages are taken; a chunk
    that fails is recorded in :attr:`LogContents.corrupt` and skipped.

    Raises
    ------
    LogError
        If the file does not exist or is not an MCAP file at all.
    """
    path = Path(path)
    if not path.exists():
        raise LogError(f"{path}: no such log file")
    if path.is_dir():
        raise LogError(f"{path}: is a folder, not a log file")
    contents = LogContents(path=path)
    channels: dict[int, str] = {}
    saw_footer = False
    last_corrupt: CorruptChunk | None = None
    corrupt_ids: dict[int, dict[int, int]] = {}  # id(CorruptChunk) -> channel id -> messages
    # Keys are resolved at the end: a channel first declared in a corrupt chunk is declared
    # again in the summary section, and its later messages are still good.
    messages: list[McapMessage] = []
    with open(path, "rb") as fh:
        head = fh.read(8)
        if not head:
            raise LogError(f"{path}: the log is empty (its recorder died before writing anything)")
        if head[:5] != b"\x89MCAP":
            raise LogError(f"{path}: not an MCAP file (bad magic bytes); is this a commflock log?")
        fh.seek(0)
        reader = StreamReader(fh, emit_chunks=True, record_size_limit=256 * 2**20)
        offset = 8  # a record starts where the one before it ended; the first after the magic

        def take(record: object) -> None:
            nonlocal saw_footer
            if isinstance(record, Channel):
                channels[record.id] = record.topic
            elif isinstance(record, McapMessage):
                messages.append(record)
            elif isinstance(record, Metadata):
                contents.metadata.update(record.metadata)
            elif isinstance(record, Footer):
                saw_footer = True

        try:
            for record in reader.records:
                start, offset = offset, fh.tell()
                if isinstance(record, Chunk):
                    last_corrupt = None
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception as exc:  # a CRC mismatch, or bytes lz4 cannot decompress
                        last_corrupt = CorruptChunk(start, _chunk_reason(exc))
                        contents.corrupt.append(last_corrupt)
                        corrupt_ids[id(last_corrupt)] = {}
                        continue
                    for rec in inner:
                        take(rec)
                elif isinstance(record, MessageIndex):
                    if last_corrupt is not None:  # the indexes that follow a chunk describe it
                        corrupt_ids[id(last_corrupt)][record.channel_id] = len(record.records)
                else:
                    last_corrupt = None
                    take(record)
        except Exception as exc:  # a cut chunk or record: keep what was read before it
            contents.problem = f"{exc.__class__.__name__}: {exc}"[:200]
    contents.records = [LogRecord(channels[m.channel_id], m.log_time, m.publish_time, m.sequence, bytes(m.data))
                        for m in messages if m.channel_id in channels]
    for chunk in contents.corrupt:
        chunk.messages = {channels.get(cid, f"channel {cid}"): n for cid, n in corrupt_ids[id(chunk)].items()}
    contents.truncated = not saw_footer
    if contents.truncated and not contents.problem:
        contents.problem = "file ends before the MCAP footer (the writer was killed)"
    return contents


def _chunk_reason(exc: Exception) -> str:
    if exc.__class__.__name__ == "CRCValidationError":
        return "CRC mismatch (the bytes changed after they were written)"
    return f"does not decompress ({exc.__class__.__name__})"
