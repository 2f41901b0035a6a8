"""What the supervisor's once-a-second sum of resident sets costs per process.

Over every process on the machine (the run's would be N + 4): the CPU of one sum by
``psutil.Process(pid).memory_info()`` (a Process object built per pid, reading
/proc/PID/stat and /proc/PID/statm) and by :func:`commflock.orchestrator.runtime.memory.rss_sum_mb`
(statm alone). Medians of ``--repeats``, after one warm-up.

    python bench/rss_sum.py
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import psutil

from commflock.orchestrator.runtime.memory import rss_sum_mb


def psutil_sum_mb(pids: list[int]) -> float:
    """The sum as psutil gives it [MB]."""
    total = 0
    for pid in pids:
        try:
            total += psutil.Process(pid).memory_info().rss
        except psutil.Error:
            continue
    return total / 2**20


def cpu_us_each(fn, pids: list[int], repeats: int) -> float:
    """Median CPU [us] per process of one ``fn(pids)``."""
    fn(pids)
    times = []
    for _ in range(repeats):
        start = time.process_time()
        fn(pids)
        times.append(time.process_time() - start)
    return 1e6 * statistics.median(times) / len(pids)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    pids = [int(p) for p in os.listdir("/proc") if p.isdigit()]
    print(f"{len(pids)} processes, load {os.getloadavg()[0]:.1f}: CPU per process of one RSS sum "
          f"psutil {cpu_us_each(psutil_sum_mb, pids, args.repeats):.1f} us, "
          f"statm {cpu_us_each(rss_sum_mb, pids, args.repeats):.1f} us")


if __name__ == "__main__":
    main()
