"""Benchmark of the relaxed-DP synthesis of the tracking controller (thesis §3.3.3-§3.3.4).

Measures, in one process:

* the time to synthesise the controller with the thesis's parameters (100 iterations,
  ``alpha = 2``, ``lambda = 0.9``), median over ``--repeats`` runs, wall clock and CPU time
  of this process (the CPU time is what to compare on a shared machine), with the final
  ``N_k`` and how the candidates were settled (SDPs solved against pairwise rejections);
  each run alternates with a run of the rebuild SDP path (``sdp_backend =
  "clarabel-rebuild"``: a new CLARABEL solver with default settings for every SDP), and
  the ratio of the two medians is printed (same load for both, like for like);
* the same algorithm without the pairwise pre-test, and without any pre-test (every
  candidate to the SDP), over ``--baseline-iterations`` iterations, against the full
  algorithm over as many iterations (the ratios, of CPU times, are like for like);
* posing the SDP through cvxpy instead of directly for CLARABEL, over
  ``--backend-iterations`` iterations.

Every variant must reach the same ``N_k`` (the shortcuts never change a decision); the
script says so when they do not.

Usage::

    python bench/rdp.py [--repeats 3] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time
from dataclasses import asdict
from pathlib import Path

from commflock.agents.tracking.rdp.iteration import relaxed_value_iteration
from commflock.agents.tracking.rdp.result import RDPResult
from commflock.agents.tracking.model import THESIS_PARAMS


def _run(iterations: int, **options) -> tuple[float, float, RDPResult]:
    """Wall-clock seconds, CPU seconds of this process, and the result."""
    p = THESIS_PARAMS
    start = time.perf_counter()
    cpu = time.process_time()
    result = relaxed_value_iteration(
        p.modes(),
        p.Q,
        p.R,
        alpha_low=1.0 / p.alpha,
        alpha_high=p.alpha,
        discount=p.discount,
        iterations=iterations,
        **options,
    )
    return time.perf_counter() - start, time.process_time() - cpu, result


def _summary(seconds: float, cpu_seconds: float, result: RDPResult) -> dict:
    return {
        "seconds": round(seconds, 3),
        "cpu_seconds": round(cpu_seconds, 3),
        "n_k_final": int(result.n_k[-1]),
        "n_k_peak": int(result.n_k.max()),
        **asdict(result.stats),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs of the full synthesis (median)")
    parser.add_argument("--iterations", type=int, default=THESIS_PARAMS.iterations)
    parser.add_argument("--baseline-iterations", type=int, default=40)
    parser.add_argument("--backend-iterations", type=int, default=25)
    parser.add_argument("--json", type=Path, default=None, help="also write the results here")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")

    runs, rebuilt = [], []
    for _ in range(args.repeats):  # interleaved, so that a change of load hits both
        runs.append(_run(args.iterations))
        rebuilt.append(_run(args.iterations, sdp_backend="clarabel-rebuild"))
    times = [t for t, _, _ in runs]
    cpus = [c for _, c, _ in runs]
    full = runs[-1][2]
    old_cpu = statistics.median(c for _, c, _ in rebuilt)
    report: dict = {
        "synthesis": {
            "iterations": args.iterations,
            "repeats": args.repeats,
            "median_seconds": round(statistics.median(times), 3),
            "median_cpu_seconds": round(statistics.median(cpus), 3),
            "all_seconds": [round(t, 3) for t in times],
            "all_cpu_seconds": [round(c, 3) for c in cpus],
            "load_average_1min": round(os.getloadavg()[0], 2),
            **{k: v for k, v in _summary(times[-1], cpus[-1], full).items() if "seconds" not in k},
        },
        "rebuilt_sdp_solvers": {
            "median_seconds": round(statistics.median(t for t, _, _ in rebuilt), 3),
            "median_cpu_seconds": round(old_cpu, 3),
            "all_cpu_seconds": [round(c, 3) for _, c, _ in rebuilt],
            "cpu_speedup_persistent_vs_rebuilt": round(old_cpu / statistics.median(cpus), 2),
            "same_n_k": bool((rebuilt[-1][2].n_k == full.n_k).all()),
        },
    }

    k = args.baseline_iterations
    fast = _run(k)
    no_pair = _run(k, pairwise=False)
    plain = _run(k, pairwise=False, warm=False, sample_test=False)
    report["baseline"] = {
        "iterations": k,
        "full": _summary(*fast),
        "without_pairwise": _summary(*no_pair),
        "without_any_shortcut": _summary(*plain),
        "cpu_speedup_vs_without_pairwise": round(no_pair[1] / fast[1], 2),
        "cpu_speedup_vs_without_any_shortcut": round(plain[1] / fast[1], 2),
        "same_n_k": bool(
            (fast[2].n_k == no_pair[2].n_k).all() and (fast[2].n_k == plain[2].n_k).all()
        ),
    }

    kb = args.backend_iterations
    direct = _run(kb)
    via_cvxpy = _run(kb, sdp_backend="cvxpy")
    report["backend"] = {
        "iterations": kb,
        "clarabel_direct": _summary(*direct),
        "cvxpy": _summary(*via_cvxpy),
        "cpu_speedup_direct_vs_cvxpy": round(via_cvxpy[1] / direct[1], 2),
        "same_n_k": bool((direct[2].n_k == via_cvxpy[2].n_k).all()),
    }

    s = report["synthesis"]
    o = report["rebuilt_sdp_solvers"]
    b = report["baseline"]
    e = report["backend"]
    print(
        f"synthesis, {s['iterations']} iterations: median {s['median_seconds']:.2f} s wall, "
        f"{s['median_cpu_seconds']:.2f} s CPU over {s['repeats']} runs (wall {', '.join(f'{t:.2f}' for t in s['all_seconds'])}, CPU {', '.join(f'{t:.2f}' for t in s['all_cpu_seconds'])}; "
        f"load average {s['load_average_1min']}); N_k final {s['n_k_final']} (peak {s['n_k_peak']})"
    )
    print(
        f"  earlier SDP path (a new solver per SDP), interleaved: median {o['median_seconds']:.2f} s wall, "
        f"{o['median_cpu_seconds']:.2f} s CPU (CPU {', '.join(f'{t:.2f}' for t in o['all_cpu_seconds'])}); "
        f"persistent solvers x{o['cpu_speedup_persistent_vs_rebuilt']} in CPU; same N_k: {o['same_n_k']}"
    )
    print(
        f"  candidates {s['candidates']}: sample-accepted {s['sample_acceptances']}, pairwise-rejected "
        f"{s['pairwise_rejections']}, warm-rejected {s['warm_rejections']}, SDP-rejected {s['sdp_rejections']}; "
        f"SDPs solved {s['sdp_solved']}"
    )

    def line(name: str, d: dict) -> str:
        return f"{name} {d['cpu_seconds']:.2f} s CPU ({d['sdp_solved']} SDPs)"

    print(
        f"baseline, {k} iterations: {line('full', b['full'])}, {line('without pairwise', b['without_pairwise'])} "
        f"x{b['cpu_speedup_vs_without_pairwise']}, {line('without any pre-test', b['without_any_shortcut'])} "
        f"x{b['cpu_speedup_vs_without_any_shortcut']}; same N_k: {b['same_n_k']}"
    )
    print(
        f"SDP back end, {kb} iterations: {line('direct CLARABEL', e['clarabel_direct'])}, "
        f"{line('via cvxpy', e['cvxpy'])}, x{e['cpu_speedup_direct_vs_cvxpy']}; same N_k: {e['same_n_k']}"
    )
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if (b["same_n_k"] and e["same_n_k"] and o["same_n_k"]) else 1


if __name__ == "__main__":
    sys.exit(main())
