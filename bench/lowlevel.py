"""Benchmark of the car low-level controller (commflock.agents.vehicles.lowlevel, thesis §4.5.2, Fig. 4.18).

Measures, in one process and against the code before the fast containment check (loaded
from git at ``--baseline-rev`` under other module names, so both run side by side):

* a **full replan**: :func:`commflock.agents.vehicles.lowlevel.controller.lowlevel_step` from a fresh controller state
  (a new waypoint and a new W), median and p95 over ``--repeats`` runs per case;
* a **steady tick**: every tick of a closed loop (the exact model, up to ``--ticks``
  ticks) that did not replan; ticks that replanned inside the loop are counted apart;
* whether both implementations give the **same commands** along the whole closed loop.

Times are milliseconds of CPU time of this process by default (``--clock wall`` for
wall-clock time): on a shared machine they vary far less. The last lines give the median
and p95 of the replans over the hexagonal-cell cases and over all cases.

Cases: the 2.5 m x 1.2 m kinematic car (wheelbase 1.6 m, delta_max 0.6 rad, 1 m/s,
dt 0.1 s) in a hexagonal Voronoi cell of a d = 5 m formation (side 2.89 m) with waypoints
ahead (near, and 1.5 m: the front would leave the cell, so the car gets as close as it
can), to the side, behind and inside the turning circle, also turned and with the car
sticking out of its cell (W = cell ∪ own footprint, non-convex, as
:meth:`commflock.agents.vehicles.twolevel.TwoLevel._own_region` builds it); a narrow corridor; the three
Fig. 4.18 scenarios (dynamic car, dt 0.05 s).

Usage::

    python bench/lowlevel.py [--repeats 5] [--ticks 150] [--only hex] [--json out.json]
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import math
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType, SimpleNamespace

ROOT = Path(__file__).resolve().parents[1]

from shapely.geometry import Polygon, box

from commflock.agents.vehicles.lowlevel.controller import lowlevel_step
from commflock.agents.vehicles.lowlevel.state import initial_state
from commflock.agents.vehicles.models.bodies import DynamicCar, KinematicCar
from commflock.agents.vehicles.models.poses import PoseState

#: the code of this checkout, in the shape of the baseline's two modules
new_vehicles = SimpleNamespace(DynamicCar=DynamicCar, KinematicCar=KinematicCar, PoseState=PoseState)
new_lowlevel = SimpleNamespace(initial_state=initial_state, lowlevel_step=lowlevel_step)

#: the last commit of agents/lowlevel.py and agents/vehicles.py (their paths then) before the fast check
BASELINE_REV = "d28ebc973dedb15bd41f80b238784e0bc6ac3d95"


def load_baseline(rev: str) -> tuple[ModuleType, ModuleType]:
    """``commflock.agents.vehicles.models`` and ``commflock.agents.vehicles.lowlevel`` as of ``rev``, as separate modules."""

    def source(path: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], check=True,
                              capture_output=True, text=True).stdout

    def load(name: str, code: str) -> ModuleType:
        spec = importlib.util.spec_from_loader(name, loader=None)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module           # dataclasses look their module up
        exec(compile(code, f"<{rev[:10]}:{name}>", "exec"), module.__dict__)
        return module

    vehicles = load("_baseline_vehicles", source("agents/vehicles.py"))
    code = source("agents/lowlevel.py").replace("from agents.vehicles import",
                                                "from _baseline_vehicles import")
    lowlevel = load("_baseline_lowlevel", code)
    return vehicles, lowlevel


# ---------------------------------------------------------------------------------------
# cases
# ---------------------------------------------------------------------------------------
KIN = dict(length=2.5, width=1.2, wheelbase=1.6, delta_max=0.6, v_max=1.0)
DYN = dict(length=2.0, width=1.0, wheelbase=1.4, delta_max=0.6, v_max=1.0, a_max=0.5)   # Fig. 4.18


@dataclass(frozen=True)
class Case:
    name: str
    group: str                       # "hex", "corridor" or "fig4.18"
    dynamic: bool
    pose: tuple[float, float, float]
    waypoint: tuple[float, float]
    region: Polygon
    dt: float


def hexagon(centre=(0.0, 0.0), d: float = 5.0) -> Polygon:
    """Voronoi cell of a hexagonal lattice of spacing d (neighbours at 0, 60, ... degrees)."""
    r = 0.5 * d / math.cos(math.pi / 6.0)
    return Polygon([(centre[0] + r * math.cos(math.pi / 6 + k * math.pi / 3),
                     centre[1] + r * math.sin(math.pi / 6 + k * math.pi / 3)) for k in range(6)])


def own_region(cell: Polygon, pose, margin: float = 0.05) -> Polygon:
    """The cell made to hold the car's own footprint, as TwoLevel._own_region does."""
    car = new_vehicles.KinematicCar(**KIN)
    return cell.union(car.footprint(pose).buffer(margin))


def cases() -> list[Case]:
    cell = hexagon()
    out = []
    for tag, pose in (("", (0.0, 0.0, 0.0)), (" turned", (-0.3, 0.2, 0.7))):
        for where, wp in (("near", (0.4, 0.05)), ("ahead", (1.5, 0.3)), ("side", (0.3, 1.5)),
                          ("behind", (-1.5, -0.3)), ("close", (0.8, 0.6))):
            out.append(Case(f"hex {where}{tag}", "hex", False, pose, wp, cell, 0.1))
    pose = (0.8, 0.2, 0.3)                    # the front sticks out of the cell
    for where, wp in (("ahead", (1.2, 1.0)), ("behind", (-1.5, 0.5))):
        out.append(Case(f"hex {where} out", "hex", False, pose, wp, own_region(cell, pose), 0.1))
    corridor = box(-4.0, -1.3, 4.0, 1.3)
    out.append(Case("corridor behind", "corridor", False, (0.0, 0.0, 0.0), (-2.0, 0.3), corridor, 0.1))
    out.append(Case("corridor ahead", "corridor", False, (-2.0, 0.0, 0.0), (2.5, -0.6), corridor, 0.1))
    from commflock.orchestrator.experiments.reproductions.lowlevel import DT as FIG_DT, SCENARIOS

    for name, (start, wp, region, _) in SCENARIOS.items():
        out.append(Case(f"fig4.18 {name}", "fig4.18", True, (start.x, start.y, start.theta), wp, region,
                        FIG_DT))
    return out


# ---------------------------------------------------------------------------------------
# measurements
# ---------------------------------------------------------------------------------------
@dataclass
class Impl:
    name: str
    vehicles: ModuleType | SimpleNamespace
    lowlevel: ModuleType | SimpleNamespace

    def car(self, case: Case):
        return self.vehicles.DynamicCar(**DYN) if case.dynamic else self.vehicles.KinematicCar(**KIN)

    def pose(self, case: Case):
        return self.vehicles.PoseState(*case.pose)


#: the clock of the timings: CPU time of this process (steadier on a shared machine) or wall
CLOCK = {"cpu": time.process_time, "wall": time.perf_counter}


def time_replan(impl: Impl, case: Case, clock) -> tuple[float, str]:
    car, pose = impl.car(case), impl.pose(case)
    state = impl.lowlevel.initial_state(car)
    t0 = clock()
    state, _ = impl.lowlevel.lowlevel_step(state, pose, case.waypoint, case.region, case.dt)
    return clock() - t0, state.mode


def closed_loop(impl: Impl, case: Case, ticks: int, clock) -> dict:
    car, pose = impl.car(case), impl.pose(case)
    ll = impl.lowlevel
    state = ll.initial_state(car)
    steady, replans, commands = [], [], []
    for _ in range(ticks):
        t0 = clock()
        new, cmd = ll.lowlevel_step(state, pose, case.waypoint, case.region, case.dt)
        dt = clock() - t0
        (replans if new.replans != state.replans else steady).append(dt)
        commands.append(cmd)
        state, pose = new, car.step(pose, cmd, case.dt)
        if state.mode in ("arrived", "blocked") and abs(pose.speed) < 1e-9 and not state.retry:
            break
    return {"steady": steady, "replans": replans, "commands": commands, "mode": state.mode,
            "error": math.hypot(pose.x - case.waypoint[0], pose.y - case.waypoint[1])}


def quantiles(xs: list[float]) -> tuple[float, float]:
    """Median and p95 (nearest rank), milliseconds."""
    if not xs:
        return math.nan, math.nan
    s = sorted(xs)
    return 1e3 * statistics.median(s), 1e3 * s[min(len(s) - 1, math.ceil(0.95 * len(s)) - 1)]


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5, help="full replans timed per case and implementation")
    ap.add_argument("--ticks", type=int, default=150, help="most ticks of each closed loop")
    ap.add_argument("--baseline-rev", default=BASELINE_REV, help="git revision of the baseline")
    ap.add_argument("--no-baseline", action="store_true", help="time the current code only")
    ap.add_argument("--only", default="", help="run the cases whose name contains this")
    ap.add_argument("--clock", choices=sorted(CLOCK), default="cpu",
                    help="CPU time of this process (default) or wall-clock time")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args(argv)

    clock = CLOCK[args.clock]
    impls = [Impl("new", new_vehicles, new_lowlevel)]
    if not args.no_baseline:
        impls.insert(0, Impl("old", *load_baseline(args.baseline_rev)))
    todo = [c for c in cases() if args.only in c.name]
    results = []
    head = (f"{'case':<20} {'mode':<9} " + " ".join(
        f"{'replan ' + i.name + ' med/p95 ms':>22}" for i in impls)
        + (f" {'ratio':>6}" if len(impls) > 1 else "") + " " + " ".join(
        f"{'tick ' + i.name + ' med/p95':>17}" for i in impls) + f" {'loop':>6} {'same':>5}")
    print(f"milliseconds of {args.clock} time; replan: lowlevel_step on a new waypoint and W, "
          f"{args.repeats} repeats; tick: steady ticks of a closed loop (at most {args.ticks})")
    print(head)
    for case in todo:
        times = {i.name: [] for i in impls}
        modes = {}
        for _ in range(args.repeats):
            for impl in impls:               # interleaved: both see the same machine load
                t, modes[impl.name] = time_replan(impl, case, clock)
                times[impl.name].append(t)
        loops = {i.name: closed_loop(i, case, args.ticks, clock) for i in impls}
        same = len({tuple(loop["commands"]) for loop in loops.values()}) == 1
        row = {"case": case.name, "group": case.group, "mode": modes["new"], "same_commands": same,
               "loop_ticks": len(loops["new"]["commands"]), "loop_mode": loops["new"]["mode"]}
        for name in times:
            row[f"replan_{name}_ms"] = quantiles(times[name])
            row[f"tick_{name}_ms"] = quantiles(loops[name]["steady"])
            row[f"loop_replans_{name}_ms"] = [round(1e3 * t, 2) for t in loops[name]["replans"]]
            row[f"replan_{name}_all_s"] = times[name]
        ratio = ""
        if len(impls) > 1:
            row["ratio"] = statistics.median(times["old"]) / statistics.median(times["new"])
            ratio = f" {row['ratio']:6.1f}"
        rep = " ".join("{:10.1f} /{:9.1f}".format(*row[f"replan_{i.name}_ms"]) for i in impls)
        tick = " ".join("{:7.2f} /{:7.2f}".format(*row[f"tick_{i.name}_ms"]) for i in impls)
        print(f"{case.name:<20} {modes['new']:<9} {rep}{ratio} {tick} {row['loop_ticks']:>6} "
              f"{'yes' if same else 'NO':>5}", flush=True)
        results.append(row)

    print()
    for group in ("hex", "all"):
        rows = [r for r in results if group == "all" or r["group"] == group]
        if not rows:
            continue
        parts = []
        for impl in impls:
            xs = [t for r in rows for t in r[f"replan_{impl.name}_all_s"]]
            med, p95 = quantiles(xs)
            parts.append(f"{impl.name} median {med:.1f} ms, p95 {p95:.1f} ms")
        print(f"replan over {group} cases ({len(rows)}): " + "; ".join(parts))
    if len(impls) > 1:
        bad = [r["case"] for r in results if not r["same_commands"]]
        print("same commands along every closed loop" if not bad else f"commands differ in: {', '.join(bad)}")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
