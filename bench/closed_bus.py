"""What closing the local bus costs, and what counting its refusals adds: the same runs
with and without, interleaved in one sitting.

For each N, ``--repeats`` pairs of runs of bench/scale.py's open field (flocking, dt 0.1 s),
the order alternating within the pairs so that a drift of the machine's speed hits both
sides alike. ``--compare closed`` (the default) pairs a closed bus (per-run logins, the
router's access control, the world's key-and-tick checks) with ``RunOptions(closed_bus=False)``;
``--compare counting`` pairs a closed bus that counts what its access control refuses
(``RunOptions(count_acl_refusals=True)``) with one that does not. Each run is a fresh
interpreter, as ``commflock run`` is: zenoh's tracing, once set up for counting, stays on
in its process. Prints the median real-time factor and launch time of each side and their
ratio.

    python bench/closed_bus.py --sizes 20 100 --repeats 4
    python bench/closed_bus.py --compare counting --sizes 20 100 --repeats 4
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

from commflock.orchestrator.runtime.run import RunOptions, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402  (the same field as bench/scale.py)

#: ``--compare``: (label of the baseline, label of the measured side, RunOptions of each)
SIDES = {
    "closed": ("open", "closed", {"closed_bus": False}, {"closed_bus": True, "count_acl_refusals": False}),
    "counting": ("closed", "counted", {"closed_bus": True, "count_acl_refusals": False},
                 {"closed_bus": True, "count_acl_refusals": True}),
}


def one_run(n: int, duration_s: float, seed: int, options: dict) -> dict:
    """The summary of one run with ``RunOptions(**options)``, in this process."""
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_scenario(open_field(n, "flocking", duration_s, seed=seed),
                               RunOptions(out_dir=Path(tmp), quiet=True, **options)).summary
    assert summary["bus"] == ("closed" if options["closed_bus"] else "open")
    assert (summary["messages"]["refused_by_acl"] is not None) == options.get("count_acl_refusals", False)
    return summary


def fresh_run(n: int, duration_s: float, seed: int, options: dict) -> dict:
    """:func:`one_run` in a fresh interpreter: RTF, launch time, the orchestrator's CPU per tick
    (the router's threads and the trace's reader are in it: a figure a loaded machine spoils less)."""
    out = subprocess.run([sys.executable, __file__, "--one", json.dumps([n, duration_s, seed, options])],
                         check=True, capture_output=True, text=True).stdout
    return json.loads(out.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--repeats", type=int, default=4, help="pairs of runs per size")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    parser.add_argument("--compare", choices=sorted(SIDES), default="closed")
    parser.add_argument("--one", help=argparse.SUPPRESS)  # [n, duration, seed, options]: one run, JSON out
    args = parser.parse_args()
    if args.one:
        n, duration_s, seed, options = json.loads(args.one)
        summary = one_run(n, duration_s, seed, options)
        print(json.dumps({"rtf": summary["real_time_factor"], "launch_s": summary["launch_s"],
                          "orchestrator_ms_per_tick": 1e3 * summary["cpu_s"]["orchestrator"] / summary["ticks"]}))
        return
    base, measured, base_options, measured_options = SIDES[args.compare]
    print(f"flocking open field, dt 0.1 s, {args.duration} s simulated, {args.repeats} interleaved pairs; medians")
    print(f"{'N':>5} {'RTF ' + base:>11} {'RTF ' + measured:>12} {measured + '/' + base:>15} "
          f"{'launch ' + base:>14} {'launch ' + measured:>15} {'orch ms/tick':>13}  (RTF of each pair, {base}/{measured})")
    for n in args.sizes:
        results: dict[bool, list[dict]] = {True: [], False: []}
        for r in range(args.repeats):
            for side in ((False, True) if r % 2 == 0 else (True, False)):
                results[side].append(fresh_run(n, args.duration, r, measured_options if side else base_options))
        rtf = {c: [s["rtf"] for s in results[c]] for c in results}
        launch = {c: statistics.median(s["launch_s"] for s in results[c]) for c in results}
        med = {c: statistics.median(v) for c, v in rtf.items()}
        cpu = {c: statistics.median(s["orchestrator_ms_per_tick"] for s in results[c]) for c in results}
        pairs = " ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(rtf[False], rtf[True]))
        print(f"{n:5d} {med[False]:11.2f} {med[True]:12.2f} {med[True] / med[False]:15.3f} {launch[False]:14.2f} "
              f"{launch[True]:15.2f} {cpu[False]:6.2f}/{cpu[True]:<6.2f}  ({pairs})", flush=True)
    print(f"target: {measured}/{base} RTF within 5 % (>= 0.95)")


if __name__ == "__main__":
    main()
