"""Are two logs of one lock-step scenario the same records, apart from wall times?

``python bench/log_compare.py A/log.mcap B/log.mcap`` reads both in file order and compares

- every key's records, ``(sequence, payload)`` in file order, each payload with its wall-time
  fields taken out (a status's ``compute_ms`` and ``compute_cpu_ms``, a ``world/state``'s ``timing``, an event's
  ``wall_s`` and ``detail``, a process's CPU, an unresponsive verdict's ``silent_s``);
- the world's stream in file order (its clock, senses, statuses, ``world/state`` and
  verdicts), each record as its key and sequence, with each run of consecutive statuses
  sorted, as the agents' statuses of one tick reach the world in any order.

Prints one line per difference (the first 10) and exits 1 if there is any.
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

import msgpack

from commflock.bus.log import LogError, read_log

WALL_FIELDS = frozenset({"compute_ms", "compute_cpu_ms", "timing", "wall_s", "detail", "cpu_s", "cpu_ticking_s", "silent_s"})
WORLD_STREAM = ("/clock", "/sense", "/status", "/world/state", "/world/unresponsive")


def _strip(payload: bytes) -> object:
    """The payload decoded, without its wall-time fields (a payload that does not decode: its bytes)."""
    try:
        msg = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except Exception:  # a malformed payload is compared as its bytes
        return payload
    return _without_wall(msg)


def _without_wall(value: object) -> object:
    if isinstance(value, dict):
        return {k: _without_wall(v) for k, v in value.items() if k not in WALL_FIELDS}
    if isinstance(value, list):
        return [_without_wall(v) for v in value]
    return value


def _key(key: str) -> str:
    """The key without its run's prefix (two runs of one scenario have two names)."""
    return key.split("/", 2)[-1]


def _world_stream(records: list) -> list[tuple[str, int]]:
    out: list[tuple[str, int]] = []
    run: list[tuple[str, int]] = []
    for rec in records:
        if not rec.key.endswith(WORLD_STREAM):
            continue
        item = (_key(rec.key), rec.sequence)
        if rec.key.endswith("/status"):
            run.append(item)
            continue
        out.extend(sorted(run))
        run = []
        out.append(item)
    return out + sorted(run)


def compare(a: Path, b: Path) -> tuple[list[str], tuple[int, int]]:
    """The differences between the logs at ``a`` and ``b`` (empty: the same records), and
    how many records each holds."""
    logs = [read_log(p) for p in (a, b)]
    problems = [f"{p}: {log.problem}" for p, log in zip((a, b), logs) if log.problem]
    per_key = []
    for log in logs:
        keyed: dict[str, list] = defaultdict(list)
        for rec in log.records:
            keyed[_key(rec.key)].append((rec.sequence, _strip(rec.payload)))
        per_key.append(keyed)
    for key in sorted(set(per_key[0]) | set(per_key[1])):
        x, y = per_key[0].get(key, []), per_key[1].get(key, [])
        if len(x) != len(y):
            problems.append(f"{key}: {len(x)} records against {len(y)}")
            continue
        for i, (rx, ry) in enumerate(zip(x, y)):
            if rx != ry:
                problems.append(f"{key}: record {i} (seq {rx[0]} / {ry[0]}) differs")
                break
    sx, sy = (_world_stream(log.records) for log in logs)
    if len(sx) != len(sy):
        problems.append(f"world stream: {len(sx)} records against {len(sy)}")
    for i, (ix, iy) in enumerate(zip(sx, sy)):
        if ix != iy:
            problems.append(f"world stream: record {i} is {ix} against {iy}")
            break
    return problems, (len(logs[0].records), len(logs[1].records))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("a", type=Path)
    parser.add_argument("b", type=Path)
    args = parser.parse_args(argv)
    for path in (args.a, args.b):
        if not path.is_file():
            print(f"log_compare: {path}: no such file", file=sys.stderr)
            return 2
    try:
        problems, counts = compare(args.a, args.b)
    except LogError as exc:
        print(f"log_compare: {exc}", file=sys.stderr)
        return 2
    for line in problems[:10]:
        print(line)
    print(f"{'same' if not problems else 'differ'}: {counts[0]} and {counts[1]} records")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
