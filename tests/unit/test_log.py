"""The MCAP message log: round trip, filtering, and a file cut short by a crash."""

import pytest

from commflock.bus.errors import LogError
from commflock.bus.log import LogWriter, key_matches, read_log
from commflock.bus.messages import Clock, decode, encode


def _write(path, n=50, flush_every_s=0.5):
    with LogWriter(path, flush_every_s=flush_every_s, metadata={"scenario": "t"}) as log:
        for k in range(n):
            log.write("commflock/r/clock", encode(Clock(seq=k, k=k, t=k * 0.1, dt=0.1)),
                      log_time_ns=1000 + k, publish_time_ns=k * 100_000_000, sequence=k)
            log.write(f"commflock/r/agent/{k % 3}/cmd", b"\x80", log_time_ns=1000 + k, publish_time_ns=0)


def test_round_trip_and_filters(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path)
    log = read_log(path)
    assert not log.truncated and log.metadata == {"scenario": "t"}
    clocks = list(log.iter_messages("commflock/*/clock"))
    assert [decode(r.payload).k for r in clocks] == list(range(50))
    assert len(list(log.iter_messages("commflock/r/agent/*/cmd"))) == 50
    assert len(list(log.iter_messages(["commflock/r/agent/1/cmd"]))) == 17
    assert len(list(log.iter_messages("commflock/**", start_ns=1010, end_ns=1020))) == 20
    assert log.keys()["commflock/r/clock"][0] == 50


def test_a_batch_is_logged_as_its_messages_one_by_one(tmp_path):
    rows = [(f"commflock/r/agent/{i % 4}/status", bytes([0x80 + i % 16]) * 200, 5000 + i, i * 100, 2**32 + i)
            for i in range(3000)]  # 600 kB: over two chunks; sequences beyond 32 bits wrap as one by one
    with LogWriter(tmp_path / "batch.mcap") as log:
        log.write_many(rows[:1000])
        log.write_many(iter(rows[1000:]))
        batch_count, batch_bytes = log.count, log.bytes
    with LogWriter(tmp_path / "single.mcap") as log:
        for key, payload, log_time_ns, publish_time_ns, sequence in rows:
            log.write(key, payload, log_time_ns=log_time_ns, publish_time_ns=publish_time_ns, sequence=sequence)
        assert (log.count, log.bytes) == (batch_count, batch_bytes) == (3000, 600_000)
    assert read_log(tmp_path / "batch.mcap").records == read_log(tmp_path / "single.mcap").records


def test_key_matching():
    assert key_matches("commflock/r/agent/3/cmd", "commflock/*/agent/*/cmd")
    assert key_matches("commflock/r/agent/3/cmd", "commflock/**")
    assert key_matches("commflock/r/clock", "commflock/r/**/clock")
    assert not key_matches("commflock/r/agent/3/cmd", "commflock/*/cmd")


def test_truncated_file_keeps_complete_chunks(tmp_path):
    path = tmp_path / "log.mcap"
    writer = LogWriter(path, flush_every_s=0.0)
    writer.__enter__()
    for k in range(30):
        writer.write("commflock/r/clock", encode(Clock(seq=k, k=k, t=k * 0.1, dt=0.1)),
                     log_time_ns=k, publish_time_ns=k)
    writer.flush()
    size = path.stat().st_size
    # Simulate a SIGKILL: the footer is never written, and the last chunk is cut in half.
    data = path.read_bytes()
    for cut in (20, 150, size // 2):
        path.write_bytes(data[: size - cut])
        log = read_log(path)
        assert log.truncated and log.problem
        assert [decode(r.payload).k for r in log.records] == list(range(len(log.records)))
        assert len(log.records) >= 30 - cut // 60 - 2
    assert len(log.records) < 30


def test_not_mcap_is_a_clear_error(tmp_path):
    path = tmp_path / "junk.mcap"
    path.write_bytes(b"hello world, not a log")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(path)
    with pytest.raises(LogError, match="no such log"):
        read_log(tmp_path / "missing.mcap")


def test_corrupt_middle_keeps_what_can_be_read(tmp_path):
    path = tmp_path / "log.mcap"
    writer = LogWriter(path, flush_every_s=0.0)
    with writer:
        for k in range(40):
            writer.write("commflock/r/clock", encode(Clock(seq=k, k=k, t=k * 0.1, dt=0.1)),
                         log_time_ns=k, publish_time_ns=k)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle:middle + 40] = b"\xff" * 40  # a scribbled stretch in the middle
    path.write_bytes(bytes(data))
    log = read_log(path)
    assert log.truncated and log.problem
    assert 5 <= len(log.records) < 40
    assert [decode(r.payload).k for r in log.records] == list(range(len(log.records)))
