"""Sensitivity of the synthesised tracking controller (thesis §3.3.4, Fig. 3.12) to its settings.

For each synthesis setting (the thesis's, then one change at a time: ``alpha``, the SDP
tolerance, the discount placement ``R_eff = lambda R``) one run of relaxed value iteration
to the largest iteration count gives ``Pi_k`` at every count (they are the iterates of one
loop); for every count and every table policy the closed loop is simulated from rest
(:func:`commflock.agents.analysis.tracking_sim.simulate`, 80 s) and the limit cycle is
measured over 20-80 s: period [s], drive share, the mean stage cost ``x^T Q x + R u^2``
per sample with the setting's ``Q`` and ``R`` (the closed-loop cost
:func:`commflock.agents.tracking.choice.closed_loop_cost` uses), and whether the robot drives at all.
The rule's pick (:func:`commflock.agents.tracking.choice.choose`) within each setting is marked.

Usage::

    python bench/tracking_sweep.py [--markdown docs/tracking.md] [--cache DIR]

Synthesis results are cached under ``--cache`` (default the tracking cache directory), so
a second run only simulates.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

from commflock.agents.tracking.choice import CANDIDATE_COUNTS, candidate_table, choose, closed_loop_cost
from commflock.agents.tracking.model import POLICIES, THESIS_PARAMS, TrackingParams, default_cache_dir, rdp_iterates_or_load

THESIS_PERIOD = 5.6  # s, Fig. 3.12

SETTINGS: tuple[tuple[str, TrackingParams, float], ...] = (
    ("thesis (alpha 2, tol 1e-6, lambda V(f))", THESIS_PARAMS, 1e-6),
    ("alpha 1.5", replace(THESIS_PARAMS, alpha=1.5), 1e-6),
    ("alpha 2.5", replace(THESIS_PARAMS, alpha=2.5), 1e-6),
    ("tol 1e-4", THESIS_PARAMS, 1e-4),
    ("tol 1e-2", THESIS_PARAMS, 1e-2),
    ("R_eff = lambda R", replace(THESIS_PARAMS, r_weight=THESIS_PARAMS.discount * THESIS_PARAMS.r_weight), 1e-6),
)
"""(label, parameters, SDP tolerance) of each synthesis setting swept."""


def _row_status(m: dict) -> str:
    if m["drive_share"] is None or m["drive_share"] < 0.05:
        return "never drives"
    if m["period_s"] is None:
        return "drives, no cycle"
    band = abs(m["period_s"] - THESIS_PERIOD) <= 0.2 * THESIS_PERIOD and 0.4 <= m["drive_share"] <= 0.6
    return "drives, in band" if band else "drives, out of band"


def sweep(cache_dir: Path) -> list[dict]:
    """One row per (setting, iteration count, policy), with the rule's pick marked."""
    rows = []
    for label, params, tol in SETTINGS:
        start = time.perf_counter()
        results = rdp_iterates_or_load(params, CANDIDATE_COUNTS, cache_dir, tol=tol)
        print(f"{label}: synthesis {time.perf_counter() - start:.0f} s", file=sys.stderr)
        pick = choose(results, params)
        for k in CANDIDATE_COUNTS:
            for policy in POLICIES:
                m = closed_loop_cost(candidate_table(results[k], params, policy), params)
                rows.append({"setting": label, "iterations": k, "policy": policy, **m,
                             "status": _row_status(m), "n_k": int(results[k].n_k[-1]),
                             "picked": (k, policy) == (pick.iterations, pick.policy)})
    return rows


def _fmt(v, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def markdown(rows: list[dict]) -> str:
    """The rows as a markdown table."""
    out = ["| setting | iterations | N_k | policy | period [s] | drive share | cost / sample | status |",
           "|---|---:|---:|---|---:|---:|---:|---|"]
    for r in rows:
        mark = " **(rule's pick)**" if r["picked"] else ""
        out.append(f"| {r['setting']} | {r['iterations']} | {r['n_k']} | {r['policy']} | {_fmt(r['period_s'], '.1f')} | "
                   f"{_fmt(r['drive_share'], '.2f')} | {_fmt(r['cost'], '.3g')} | {r['status']}{mark} |")
    return "\n".join(out) + "\n"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--markdown", type=Path, help="replace the table between the markers in this file")
    ap.add_argument("--cache", type=Path, default=None, help="synthesis cache directory")
    args = ap.parse_args()
    table = markdown(sweep(args.cache or default_cache_dir()))
    if args.markdown is None:
        sys.stdout.write(table)
        return
    text = args.markdown.read_text()
    begin, end = "<!-- sweep:begin -->\n", "<!-- sweep:end -->\n"
    if begin not in text or end not in text:
        raise SystemExit(f"{args.markdown}: no '<!-- sweep:begin -->' / '<!-- sweep:end -->' markers to fill")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    args.markdown.write_text(head + begin + table + end + tail)


if __name__ == "__main__":
    main()
