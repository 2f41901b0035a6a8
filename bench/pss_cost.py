"""What one memory sample of a running swarm costs: the RSS sum against the total PSS.

Starts a run of N agents (``scale.py``'s open field, ``--behavior``) in a process of its
own, waits until its agents' processes are there, then times ``--samples`` samples of each kind over the run's
processes as the supervisor takes them (psutil: ``memory_info`` reads /proc/PID/statm,
``memory_full_info`` /proc/PID/smaps_rollup). Prints the CPU [ms] and wall time [ms] of
one sample, and, once the run is over, its summary's ``peak_memory_mb`` (total PSS),
``rss_sum_mb`` and ``agents_pss_mb``.

    python bench/pss_cost.py --agents 100
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from pathlib import Path

import psutil

#: the child: one run of scale.py's open field into a folder, under a given run name
_RUN = ("import sys; from pathlib import Path; from scale import open_field; "
        "from commflock.orchestrator.runtime.run import RunOptions, run_scenario; "
        "n, behavior, duration, name, out = sys.argv[1:]; "
        "run_scenario(open_field(int(n), behavior, float(duration), seed=0), "
        "RunOptions(out_dir=Path(out), quiet=True, run_name=name))")


def run_processes(run_name: str) -> list[psutil.Process]:
    """The processes whose title names the run (``commflock <role> <id> run=<run>``)."""
    found = []
    for proc in psutil.process_iter(["cmdline"]):
        try:
            if f"run={run_name}" in " ".join(proc.info["cmdline"] or []):
                found.append(proc)
        except psutil.Error:
            continue
    return found


def time_samples(procs: list[psutil.Process], pss: bool, samples: int) -> tuple[float, float]:
    """Median CPU [ms] and wall time [ms] of one sample over ``procs``."""
    cpu, wall = [], []
    for _ in range(samples):
        c0, w0 = time.process_time(), time.perf_counter()
        for proc in procs:
            try:
                proc.memory_full_info() if pss else proc.memory_info()
            except psutil.Error:
                continue
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
    return statistics.median(cpu), statistics.median(wall)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--agents", type=int, default=100)
    parser.add_argument("--samples", type=int, default=20)
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds of the run")
    parser.add_argument("--behavior", default="flocking")
    args = parser.parse_args()
    run_name = f"psscost-{uuid.uuid4().hex[:6]}"
    with tempfile.TemporaryDirectory() as tmp:
        child = subprocess.Popen(
            [sys.executable, "-c", _RUN, str(args.agents), args.behavior, str(args.duration), run_name, tmp],
            cwd=Path(__file__).parent, start_new_session=True)
        try:
            deadline = time.monotonic() + 300.0
            procs = run_processes(run_name)
            # polling is fine in a bench: it waits for the launch, it times nothing
            while sum("agent" in " ".join(p.cmdline()) for p in procs) < args.agents:
                if child.poll() is not None or time.monotonic() > deadline:
                    raise SystemExit(f"the run ended or did not launch (status {child.returncode})")
                time.sleep(0.5)
                procs = run_processes(run_name)
            rss = time_samples(procs, False, args.samples)
            pss = time_samples(procs, True, args.samples)
            print(f"{len(procs)} processes; one sample: RSS sum {rss[0]:.1f} ms CPU, {rss[1]:.1f} ms wall; "
                  f"total PSS {pss[0]:.1f} ms CPU, {pss[1]:.1f} ms wall")
            child.wait(timeout=1800)
        finally:
            if child.poll() is None:
                os.killpg(child.pid, signal.SIGINT)
                child.wait(timeout=60)
        summary = json.loads((Path(tmp) / "summary.json").read_text())
        print(f"summary: peak_memory_mb (total PSS) {summary['peak_memory_mb']:.0f}, rss_sum_mb "
              f"{summary['rss_sum_mb']:.0f}, agents_pss_mb {summary['agents_pss_mb']:.0f}, "
              f"real-time factor {summary['real_time_factor']:.2f}")


if __name__ == "__main__":
    main()
