"""How many robot processes run in real time on this machine.

For N agent processes flocking (or another behavior) in an open field in lock-step, one
planning round per tick (dt = 0.1 s), this prints the real-time factor (median over
repeats), the launch time until every agent's token is present, memory (peak total RSS
of the run and the agents' PSS at mid-run), and where a round's time goes: the world's
publishing and physics, the slowest agent's step, and the rest of the wait (the bus).

    python bench/scale.py --sizes 10 20 50 100 --repeats 3 --duration 10
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import numpy as np

from bus.log import read_log
from bus.messages import MessageError, Status, WorldState, decode_as
from bus.scenario import parse_scenario
from orchestrator.run import RunOptions, run_scenario


def open_field(n: int, behavior: str, duration_s: float, seed: int):
    side = int(np.ceil(np.sqrt(n)))
    spacing = 2.0
    half = side * spacing
    return parse_scenario({
        "name": f"scale-{n}", "seed": seed, "duration_s": duration_s, "dt_s": 0.1, "deadline_s": 5.0,
        "world": {"bounds": [-half - 40, -half - 40, half + 60, half + 60]},
        "goal": {"position": [half + 50, half + 50], "radius_m": 2.0},
        "groups": [{"count": n, "behavior": behavior, "radius_m": 0.2, "v_max": 1.0, "r_max_m": 3.0,
                    "start": {"kind": "grid", "origin": [-half / 2, -half / 2], "spacing_m": spacing,
                              "columns": side},
                    "params": {"d": 2.0, "k_phi": 1.0}}],
    }, source="bench:scale")


def breakdown(log_path: Path) -> dict[str, float]:
    """Medians per tick [ms]: world publish, physics, wait; slowest agent step; bus."""
    log = read_log(log_path)
    world = {"publish_ms": [], "physics_ms": [], "wait_ms": []}
    for rec in log.iter_messages("commflock/*/world/state"):
        try:
            st = decode_as(rec.payload, WorldState)
        except MessageError:
            continue
        for key in world:
            if key in st.timing:
                world[key].append(st.timing[key])
    slowest: dict[int, float] = {}
    for rec in log.iter_messages("commflock/*/agent/*/status"):
        try:
            st = decode_as(rec.payload, Status)
        except MessageError:
            continue
        slowest[st.k] = max(slowest.get(st.k, 0.0), float(st.extra.get("compute_ms", 0.0)))
    out = {k: statistics.median(v) if v else float("nan") for k, v in world.items()}
    out["slowest_agent_ms"] = statistics.median(slowest.values()) if slowest else float("nan")
    out["bus_ms"] = out["wait_ms"] - out["slowest_agent_ms"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50, 100])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated seconds per run")
    parser.add_argument("--behavior", default="flocking")
    args = parser.parse_args()
    print(f"behavior {args.behavior}, dt 0.1 s, {args.duration} s simulated, {args.repeats} repeats")
    print(f"{'N':>5} {'RTF':>7} {'launch s':>9} {'RSS MB':>8} {'PSS MB':>8} {'publish':>8} {'physics':>8} "
          f"{'slowest':>8} {'bus':>8}   (medians; per-tick ms)")
    baseline = None
    for n in args.sizes:
        rtfs, launches, rss, pss, parts = [], [], [], [], []
        for r in range(args.repeats):
            with tempfile.TemporaryDirectory() as tmp:
                s = run_scenario(open_field(n, args.behavior, args.duration, seed=r),
                                 RunOptions(out_dir=Path(tmp), quiet=True, measure_pss=True)).summary
                rtfs.append(s["real_time_factor"])
                launches.append(s["launch_s"])
                rss.append(s["peak_memory_mb"])
                pss.append(s["agents_pss_mb"] or float("nan"))
                parts.append(breakdown(Path(tmp) / "log.mcap"))
        med = {k: statistics.median(p[k] for p in parts) for k in parts[0]}
        rtf = statistics.median(rtfs)
        baseline = baseline or rtf * n
        print(f"{n:5d} {rtf:7.2f} {statistics.median(launches):9.2f} {statistics.median(rss):8.0f} "
              f"{statistics.median(pss):8.0f} {med['publish_ms']:8.2f} {med['physics_ms']:8.2f} "
              f"{med['slowest_agent_ms']:8.2f} {med['bus_ms']:8.2f}")
    print("targets: N=20 RTF >= 10, N=100 RTF >= 1, N=200 RTF >= 0.5, 100 agents alive < 3 s, 100 agents < 2 GB PSS")


if __name__ == "__main__":
    main()
