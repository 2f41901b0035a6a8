"""What closing the local bus costs: the same runs with and without the run's own logins
and access control, interleaved in one sitting.

For each N, ``--repeats`` pairs of runs of bench/scale.py's open field (flocking, dt 0.1 s),
one on a closed bus (the default: per-run logins, the router's access control, the world's
key-and-tick checks) and one with ``RunOptions(closed_bus=False)``, the order alternating
within the pairs so that a drift of the machine's speed hits both sides alike. Prints the
median real-time factor and launch time of each side and their ratio.

    python bench/closed_bus.py --sizes 20 100 --repeats 4
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from commflock.orchestrator.runtime.run import RunOptions, run_scenario

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402  (the same field as bench/scale.py)


def one_run(n: int, duration_s: float, seed: int, closed: bool) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_scenario(open_field(n, "flocking", duration_s, seed=seed),
                               RunOptions(out_dir=Path(tmp), quiet=True, closed_bus=closed)).summary
    assert summary["bus"] == ("closed" if closed else "open")
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--repeats", type=int, default=4, help="pairs of runs per size")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"flocking open field, dt 0.1 s, {args.duration} s simulated, {args.repeats} interleaved pairs; medians")
    print(f"{'N':>5} {'RTF open':>9} {'RTF closed':>11} {'closed/open':>12} {'launch open':>12} {'launch closed':>14}"
          f"  (RTF of each pair, open/closed)")
    for n in args.sizes:
        results: dict[bool, list[dict]] = {True: [], False: []}
        for r in range(args.repeats):
            for closed in ((False, True) if r % 2 == 0 else (True, False)):
                results[closed].append(one_run(n, args.duration, seed=r, closed=closed))
        rtf = {c: [s["real_time_factor"] for s in results[c]] for c in results}
        launch = {c: statistics.median(s["launch_s"] for s in results[c]) for c in results}
        med = {c: statistics.median(v) for c, v in rtf.items()}
        pairs = " ".join(f"{a:.2f}/{b:.2f}" for a, b in zip(rtf[False], rtf[True]))
        print(f"{n:5d} {med[False]:9.2f} {med[True]:11.2f} {med[True] / med[False]:12.3f} {launch[False]:12.2f} "
              f"{launch[True]:14.2f}  ({pairs})", flush=True)
    print("target: closed/open RTF within 5 % (>= 0.95)")


if __name__ == "__main__":
    main()
