"""The world's part of a lock-step tick's critical path, read from a run's log.

The agents wait while the world integrates, publishes and puts their senses. The log's
senses and statuses carry the world's own wall times (a sense: when the world put it; a
status: when its main thread took it), so per tick k this reads, on one clock [ms]:

- ``to_senses``: from the last status of tick k-1 taken to the last sense of tick k put
  (the world's serial work between the agents' commands and their next senses);
- ``senses``: from the first sense of tick k put to the last.

    python bench/critical_path.py --sizes 20 100 --behavior flocking --duration 30
    python bench/critical_path.py --log RUN/log.mcap

Each size runs ``scale.py``'s open field (lock-step, dt 0.1 s); medians over the ticks
(tick 0 left out: it ends every agent's start-up).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

import msgspec

from commflock.bus.log import LogError, read_log
from commflock.orchestrator.runtime.run import RunOptions, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402  (the bench's own field)


class _Tick(msgspec.Struct):
    k: int = -1


_tick = msgspec.msgpack.Decoder(_Tick)


def critical_path(log_path: Path) -> dict[str, float]:
    """Medians over the ticks [ms] of ``to_senses`` and ``senses`` (module docstring)."""
    first: dict[int, int] = {}
    last: dict[int, int] = {}
    status_last: dict[int, int] = {}
    for rec in read_log(log_path).records:
        if rec.key.endswith("/sense"):
            k = _tick.decode(rec.payload).k
            first[k] = min(first.get(k, rec.log_time_ns), rec.log_time_ns)
            last[k] = max(last.get(k, rec.log_time_ns), rec.log_time_ns)
        elif rec.key.endswith("/status"):
            try:
                k = _tick.decode(rec.payload).k
            except msgspec.DecodeError:
                continue
            status_last[k] = max(status_last.get(k, rec.log_time_ns), rec.log_time_ns)
    ticks = [k for k in sorted(last) if k >= 1 and k - 1 in status_last]
    return {"to_senses": statistics.median(1e-6 * (last[k] - status_last[k - 1]) for k in ticks),
            "senses": statistics.median(1e-6 * (last[k] - first[k]) for k in ticks),
            "ticks": float(len(ticks))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--behavior", default="flocking")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--log", type=Path, help="read this log instead of running")
    args = parser.parse_args()
    if args.log is not None:
        if not args.log.is_file():
            raise SystemExit(f"critical_path: --log {args.log}: no such file")
        try:
            print(critical_path(args.log))
        except (LogError, msgspec.DecodeError, statistics.StatisticsError) as exc:
            raise SystemExit(f"critical_path: --log {args.log}: not a lock-step run's log ({exc})")
        return
    print(f"{'N':>5} {'RTF':>7} {'to_senses':>10} {'senses':>8}  [ms, medians over the ticks]")
    for n in args.sizes:
        with tempfile.TemporaryDirectory() as tmp:
            s = run_scenario(open_field(n, args.behavior, args.duration, seed=0),
                             RunOptions(out_dir=Path(tmp), quiet=True, pin_agents=True)).summary
            m = critical_path(Path(tmp) / "log.mcap")
        print(f"{n:5d} {s['real_time_factor']:7.2f} {m['to_senses']:10.3f} {m['senses']:8.3f}", flush=True)


if __name__ == "__main__":
    main()
