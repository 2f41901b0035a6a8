"""Kill/restart soak: does the router (the orchestrator) leak as agents die and come back?

Runs a lock-step scenario whose fault plan restarts agent 0 every other tick, CYCLES
times; the orchestrator records its own file descriptors and resident memory at every
fault. Prints them at a few points, the growth per 100 cycles, and /dev/shm before and
after.

    python bench/soak.py --cycles 500
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from commflock.bus.scenario import parse_scenario
from commflock.orchestrator.runtime.run import RunOptions, run_scenario


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cycles", type=int, default=500)
    args = parser.parse_args()
    faults = [{"action": "restart", "target": "agent/0", "at_tick": 5 + 2 * i} for i in range(args.cycles)]
    scenario = parse_scenario({
        "name": "soak", "seed": 1, "duration_s": (10 + 2 * args.cycles) * 0.1,
        "world": {"bounds": [-5.0, -5.0, 5.0, 5.0]},
        "groups": [{"count": 2, "behavior": "hold", "start": {"kind": "line", "origin": [0.0, 0.0]}}],
        "faults": faults,
    }, source="bench:soak")
    shm_before = sorted(os.listdir("/dev/shm"))
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_scenario(scenario, RunOptions(out_dir=Path(tmp), quiet=True)).summary
        events = [json.loads(line) for line in (Path(tmp) / "events.jsonl").read_text().splitlines()]
    wall = time.monotonic() - started
    samples = [(e["detail"]["router_fds"], e["detail"]["router_rss_mb"]) for e in events
               if e["kind"] == "fault" and "router_fds" in e["detail"]]
    back = [f for f in summary["faults"] if f.get("back_after_s") is not None]
    print(f"{args.cycles} kill/restart cycles of agent 0 in {wall:.1f} s; {len(back)} came back "
          f"(median {sorted(f['back_after_s'] for f in back)[len(back) // 2] * 1000:.0f} ms)")
    print(f"{'cycle':>7} {'router fds':>11} {'router RSS MB':>14}")
    for i in sorted({0, 10, len(samples) // 4, len(samples) // 2, 3 * len(samples) // 4, len(samples) - 1}):
        print(f"{i:7d} {samples[i][0]:11.0f} {samples[i][1]:14.1f}")
    if len(samples) > 20:
        first, last = samples[10], samples[-1]
        per100 = 100 / (len(samples) - 11)
        print(f"growth per 100 cycles after warm-up: {(last[0] - first[0]) * per100:+.2f} fds, "
              f"{(last[1] - first[1]) * per100:+.2f} MB")
    shm_after = sorted(os.listdir("/dev/shm"))
    print(f"/dev/shm entries: {len(shm_before)} before, {len(shm_after)} after")


if __name__ == "__main__":
    main()
