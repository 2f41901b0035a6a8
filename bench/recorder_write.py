"""The recorder's write path in a hot loop: CPU per logged message, by part.

Takes a run's ``log.mcap`` (e.g. one of ``scale.py``'s ``hold`` runs), rebuilds the
world's ``world/log`` bundles from it (each tick's senses and statuses, with their
logged wall times, in one :class:`commflock.bus.messages.WorldLog`) and the other
payloads of the tick (``world/state``, the clock, ...), and feeds them to the installed
recorder's write path into a fresh log, as its main thread would after a drain. Prints,
per logged message [µs of process CPU], medians over ``--repeats``:

- ``recorder``: the whole path (bundle decode, header times, loss count, the MCAP write,
  the log's finish);
- ``add_message``: mcap's ``Writer.add_message`` alone on the same records, with the
  log's options and others (``WRITER_OPTIONS``: what compression, the message indexes,
  statistics and CRCs cost);

and the log's size. Run it from each side's venv in one sitting to compare two commits
(``--keep`` saves the log written, whose records two sides must have alike)::

    python bench/recorder_write.py --log OUT/log.mcap --repeats 5 --keep /tmp/side.mcap
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

from mcap.writer import CompressionType, IndexType, Writer

from commflock.bus import keys
from commflock.bus.log import LogWriter, read_log
from commflock.bus.messages import Logged, WorldLog, encode
from commflock.orchestrator.runtime import recorder

BUNDLED = ("sense", "status")  # the last part of the keys whose payloads come in a WorldLog


def _ticks(path: Path, dt_s: float, limit: int) -> tuple[str, list[list[tuple[str, bytes, int]]]]:
    """The run's name and, per tick, the (key, payload, wall ns) the recorder's queue would hold."""
    contents = read_log(path)
    if not contents.records:
        sys.exit(f"{path}: no messages to replay")
    run = contents.records[0].key.split("/")[1]
    by_tick: dict[int, tuple[list[Logged], list[tuple[str, bytes, int]]]] = {}
    for rec in contents.records:
        k = int(round(rec.publish_time_ns / 1e9 / dt_s))
        bundle, others = by_tick.setdefault(k, ([], []))
        if rec.key.rsplit("/", 1)[-1] in BUNDLED:
            bundle.append(Logged(rec.key, rec.log_time_ns, rec.payload))
        else:
            others.append((rec.key, rec.payload, rec.log_time_ns))
    ticks = []
    for seq, k in enumerate(sorted(by_tick)[:limit]):
        bundle, others = by_tick[k]
        queued = list(others)
        if bundle:
            world_log = WorldLog(seq=seq, k=k, t=k * dt_s, entries=tuple(bundle))
            queued.insert(0, (keys.world_log(run), encode(world_log), bundle[0].wall_ns))
        ticks.append(queued)
    return run, ticks


def _recorder_once(run: str, ticks: list, dt_s: float, out: Path) -> tuple[float, int, int]:
    """CPU [s] of the recorder's write path over every tick, the messages logged, the file's bytes."""
    log_key = keys.world_log(run)
    seqs = recorder.SequenceTracker()
    start = time.process_time()
    with LogWriter(out) as log:
        for queued in ticks:
            for key, payload, wall_ns in queued:
                if key == log_key and recorder._write_world_log(key, payload, log, seqs, dt_s):
                    continue
                recorder._write(key, payload, wall_ns, log, seqs, dt_s)
        count = log.count
    return time.process_time() - start, count, out.stat().st_size


def _add_message_once(records: list, options: dict, out: Path) -> tuple[float, int]:
    """CPU [s] of mcap's writer alone on the log's records (channels registered first), the file's bytes."""
    with open(out, "wb") as fh:
        writer = Writer(fh, chunk_size=256 * 1024, **options)
        writer.start(profile="commflock", library="bench")
        channels = {}
        for rec in records:
            if rec.key not in channels:
                channels[rec.key] = writer.register_channel(rec.key, "msgpack", 0)
        rows = [(channels[r.key], r.log_time_ns, r.payload, r.publish_time_ns, r.sequence) for r in records]
        add = writer.add_message
        start = time.process_time()
        for channel, log_time, data, publish_time, sequence in rows:
            add(channel, log_time, data, publish_time, sequence=sequence)
        writer.finish()
        spent = time.process_time() - start
    return spent, out.stat().st_size


#: the writer's options compared by ``--parts``: the log's (LZ4, every index) first
WRITER_OPTIONS = {
    "lz4": {"compression": CompressionType.LZ4},
    "lz4, no message indexes": {"compression": CompressionType.LZ4,
                                "index_types": IndexType.ALL & ~IndexType.MESSAGE},
    "lz4, no statistics, no CRCs": {"compression": CompressionType.LZ4, "use_statistics": False,
                                    "enable_crcs": False},
    "zstd": {"compression": CompressionType.ZSTD},
    "none": {"compression": CompressionType.NONE},
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--log", type=Path, required=True, help="a run's log.mcap")
    parser.add_argument("--dt", type=float, default=0.1, help="the run's tick [s]")
    parser.add_argument("--ticks", type=int, default=10_000, help="at most this many ticks")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--parts", action="store_true", help="also mcap's add_message alone per compression")
    parser.add_argument("--keep", type=Path, help="copy the recorder's last log here (to compare two sides' logs)")
    args = parser.parse_args()
    if not args.log.is_file():
        sys.exit(f"--log: {args.log}: no such file")
    if args.repeats < 1 or args.ticks < 1 or not args.dt > 0:
        sys.exit("--repeats, --ticks and --dt must be positive")
    run, ticks = _ticks(args.log, args.dt, args.ticks)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "log.mcap"
        spent, sizes, count = [], [], 0
        for _ in range(args.repeats):
            cpu, count, size = _recorder_once(run, ticks, args.dt, out)
            spent.append(cpu)
            sizes.append(size)
        if args.keep:
            shutil.copyfile(out, args.keep)
        per = [1e6 * s / count for s in spent]
        print(f"recorder: {len(ticks)} ticks, {count} messages, {count / len(ticks):.1f} a tick; "
              f"{statistics.median(per):.2f} µs a message (min {min(per):.2f}, max {max(per):.2f}); "
              f"{1e3 * statistics.median(spent) / len(ticks):.3f} ms a tick; log {sizes[-1] / 1e6:.2f} MB")
        if args.parts:
            records = read_log(out).records
            for name, options in WRITER_OPTIONS.items():
                runs = [_add_message_once(records, options, out) for _ in range(args.repeats)]
                per = [1e6 * cpu / len(records) for cpu, _ in runs]
                print(f"add_message, {name}: {statistics.median(per):.2f} µs a message "
                      f"(min {min(per):.2f}, max {max(per):.2f}); log {runs[-1][1] / 1e6:.2f} MB")

if __name__ == "__main__":
    main()
