"""Chunk CRCs: a byte changed on disk is found, named, and costs only its own chunk."""

import io
import json

import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader

from commflock.bus.errors import LogError
from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import Clock, decode, encode
from commflock.orchestrator.logs.inspect_log import format_inspection, inspect_log
from commflock.orchestrator.logs.replay import check_log

TICKS = 60


def _write(path, metadata=None):
    with LogWriter(path, flush_every_s=0.0, metadata=metadata) as log:  # a chunk per tick
        for k in range(TICKS):
            log.write("commflock/r/clock", encode(Clock(seq=k, k=k, t=k * 0.1, dt=0.1)),
                      log_time_ns=1000 + k, publish_time_ns=k, sequence=k)
            log.write(f"commflock/r/agent/{k % 3}/status", b"\x80", log_time_ns=1000 + k, publish_time_ns=k)


def _chunks(data: bytes) -> list[tuple[int, int]]:
    """(start, end) byte offsets of the file's chunk records, found independently of read_log."""
    stream = io.BytesIO(data)
    offset, found = 8, []
    for record in StreamReader(stream, emit_chunks=True).records:
        start, offset = offset, stream.tell()
        if isinstance(record, Chunk):
            found.append((start, offset))
    return found


def _flip_in_chunk(path, index: int) -> int:
    data = bytearray(path.read_bytes())
    start, end = _chunks(bytes(data))[index]
    data[end - 3] ^= 0x01  # inside the chunk's compressed records, not its length fields
    path.write_bytes(bytes(data))
    return start


def test_an_intact_log_has_no_corrupt_chunk(tmp_path):
    _write(tmp_path / "log.mcap")
    log = read_log(tmp_path / "log.mcap")
    assert log.corrupt == [] and not log.truncated and len(log.records) == 2 * TICKS


def test_one_flipped_byte_is_named_and_the_rest_kept(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path)
    assert len(_chunks(path.read_bytes())) >= 10
    start = _flip_in_chunk(path, 4)
    log = read_log(path)
    assert len(log.corrupt) == 1
    chunk = log.corrupt[0]
    assert chunk.offset == start
    lost = sum(chunk.messages.values())
    assert lost >= 1 and set(chunk.messages) <= {"commflock/r/clock", *(f"commflock/r/agent/{i}/status" for i in range(3))}
    assert len(log.records) == 2 * TICKS - lost
    ticks = [decode(r.payload).k for r in log.records if r.key.endswith("clock")]
    assert ticks == sorted(ticks) and len(ticks) == TICKS - chunk.messages.get("commflock/r/clock", 0)
    assert not log.truncated  # the file still ends with its footer: only that chunk is bad
    line = chunk.describe()
    assert f"byte {start}" in line and "\n" not in line and "lost" in line


def test_require_intact_says_corrupt_in_one_line(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path)
    _flip_in_chunk(path, 2)
    with pytest.raises(LogError) as err:
        read_log(path).require_intact("nothing was done")
    assert "corrupt" in str(err.value) and "nothing was done" in str(err.value) and "\n" not in str(err.value)
    assert read_log(path).corrupt  # reading itself never raises for a bad chunk


def test_replay_check_blames_the_file_not_an_agent(tmp_path):
    path = tmp_path / "log.mcap"
    scenario = {"name": "t", "groups": [{"count": 3}]}
    _write(path, metadata={"run": "r", "scenario_json": json.dumps(scenario)})
    _flip_in_chunk(path, 3)
    with pytest.raises(LogError, match="the log is corrupt, nothing was re-executed"):
        check_log(path)


def test_inspect_names_the_corrupt_chunk(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path)
    start = _flip_in_chunk(path, 1)
    info = inspect_log(path)
    assert [c["offset"] for c in info["corrupt_chunks"]] == [start]
    assert f"CORRUPT:    chunk at byte {start}" in format_inspection(info)
    assert inspect_log(tmp_path / "log.mcap")["messages"] == 2 * TICKS - sum(info["corrupt_chunks"][0]["messages"].values())


def test_an_empty_file_is_named_empty(tmp_path):
    (tmp_path / "log.mcap").write_bytes(b"")
    with pytest.raises(LogError, match="the log is empty"):
        read_log(tmp_path / "log.mcap")


def test_the_header_is_on_disk_before_the_first_chunk(tmp_path):
    path = tmp_path / "log.mcap"
    with LogWriter(path, flush_every_s=60.0, metadata={"run": "r"}):
        log = read_log(path)  # as a reader sees a recorder killed now
        assert log.truncated and log.records == [] and log.metadata == {"run": "r"}
