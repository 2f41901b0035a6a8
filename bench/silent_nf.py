"""What one navigation-function rebuild for a new set of silent bodies costs.

A flocking agent that senses a body gone silent needs the navigation function of its map
plus one disc (the body's radius plus its clearance) per silent body. This times one such
rebuild with 1, 3 and 8 silent bodies (agents of the start formation, from the middle
out) on ``scale.py``'s open fields of N = 100 and N = 1000 and on fig4.7's and fig4.9's
maps, four ways, in one sitting:

- ``cached``: :func:`~commflock.agents.geometry.navigation_cache.cached_navigation` of map +
  discs on a miss: the full build, its cache entry written and mapped back;
- ``full``: ``NavigationFunction.build(map + discs)`` alone;
- ``added``: :meth:`commflock.agents.geometry.navigation_added.AddedObstacles.build` (the
  same function to the bit);
- ``added+entry``: that, its cache entry written and mapped back.

Each (map, bodies, way) runs in a fresh child process that loads the map's function from
its cache entry (memory-mapped) and has built nothing yet; it reports the growth of its
peak RSS (``ru_maxrss``) and of its anonymous RSS over the first rebuild (the result
kept), the Python heap's peak over a rebuild (tracemalloc), the median CPU and wall time
of ``--repeats`` more (each on a fresh cache folder where an entry is written), and for
``added`` the CPU of the map's free-cell mask, made once per agent before its first rebuild.
A last table gives the resident memory of the 8 functions an agent keeps
(``SURROUNDINGS_KEPT``, successive sets) as private arrays and as mapped cache entries.

    python bench/silent_nf.py --repeats 7
"""

from __future__ import annotations

import argparse
import json
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np
from shapely.geometry import Point

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402

from commflock.agents.geometry.navigation import NavigationFunction  # noqa: E402
from commflock.agents.geometry.navigation_added import AddedObstacles  # noqa: E402
from commflock.agents.geometry.navigation_cache import cached_navigation, read_entry, write_entry  # noqa: E402
from commflock.agents.process import make_behavior  # noqa: E402
from commflock.bus.scenario import start_positions  # noqa: E402
from commflock.orchestrator.scenarios import resolve_scenario  # noqa: E402

MAPS = ("N=100", "N=1000", "fig4.7", "fig4.9")
BODIES = (1, 3, 8)
WAYS = ("cached", "full", "added", "added+entry")


def _scenario(name: str):
    if name.startswith("N="):
        return open_field(int(name[2:]), "flocking", 1.0, 0)
    return resolve_scenario(name)


def _anon_mb() -> float:
    with open("/proc/self/status") as fh:
        return next(int(line.split()[1]) for line in fh if line.startswith("RssAnon")) / 1024


def _maxrss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def child(name: str, bodies: int, way: str, repeats: int, cache: str) -> dict:
    """One (map, bodies, way) in this process: the figures of the module docstring."""
    sc = _scenario(name)
    agent = make_behavior(0, sc.to_dict(), cache)  # the map's function, mapped from its entry
    starts = np.asarray(start_positions(sc), dtype=float)
    middle = starts.mean(axis=0)
    near = starts[np.argsort(np.hypot(*(starts - middle).T), kind="stable")[1:bodies + 1]]
    radius = sc.agent_group(0).radius_m + agent.params.clearance
    discs = [Point(x, y).buffer(radius, quad_segs=8) for x, y in near]
    obstacles = agent.map_obstacles + discs
    added = AddedObstacles(agent.nav, agent.map_obstacles, agent.bounds)
    work = Path(tempfile.mkdtemp(dir=cache))
    c0 = time.process_time()
    if way.startswith("added"):
        added.map_free()  # once per agent, on its first silent set
    map_free_ms = 1e3 * (time.process_time() - c0)

    def once(k: int):
        folder = work / str(k)
        if way == "cached":
            return cached_navigation(obstacles, agent.bounds, agent.ctx.goal, agent.xi, folder)
        if way == "full":
            return NavigationFunction.build(obstacles, agent.bounds, agent.ctx.goal, agent.xi)
        nav = added.build(discs)
        if way == "added+entry":
            folder.mkdir()
            write_entry(nav, folder / "e.nf1")
            nav = read_entry(folder / "e.nf1")
        return nav

    rss0, anon0 = _maxrss_mb(), _anon_mb()
    kept = once(0)
    out = {"peak_rss_mb": _maxrss_mb() - rss0, "anon_kept_mb": _anon_mb() - anon0}
    del kept
    tracemalloc.start()
    once(1)
    out["heap_peak_mb"] = tracemalloc.get_traced_memory()[1] / 2**20
    tracemalloc.stop()
    cpu, wall = [], []
    for k in range(repeats):
        c0, t0 = time.process_time(), time.perf_counter()
        once(2 + k)
        cpu.append(time.process_time() - c0)
        wall.append(time.perf_counter() - t0)
        shutil.rmtree(work / str(2 + k), ignore_errors=True)
    out.update(map_free_ms=map_free_ms, cpu_ms=1e3 * statistics.median(cpu), wall_ms=1e3 * statistics.median(wall),
               grid=list(agent.nav.shape))
    shutil.rmtree(work, ignore_errors=True)
    return out


def _rss_mb() -> tuple[float, float]:
    """The process's anonymous and file-backed resident memory, MB."""
    with open("/proc/self/status") as fh:
        rows = {line.split(":")[0]: int(line.split()[1]) / 1024 for line in fh if line.startswith(("RssAnon", "RssFile"))}
    return rows["RssAnon"], rows["RssFile"]


def kept_child(name: str, way: str, cache: str) -> dict:
    """Resident memory of ``SURROUNDINGS_KEPT`` functions of successive sets kept, each
    evaluated near the agent, as private arrays (``added``) or mapped entries (``added+entry``)."""
    from commflock.agents.flocking.behavior import SURROUNDINGS_KEPT

    sc = _scenario(name)
    agent = make_behavior(0, sc.to_dict(), cache)
    added = AddedObstacles(agent.nav, agent.map_obstacles, agent.bounds)
    work = Path(tempfile.mkdtemp(dir=cache))
    near = np.array([[0.0, 0.0], [1.0, 1.0]])
    anon0, file0 = _rss_mb()
    kept = []
    for k in range(SURROUNDINGS_KEPT):
        nav = added.build([Point(2.0 * m, 2.0 * k).buffer(0.3) for m in range(k + 1)])
        if way == "added+entry":
            write_entry(nav, work / f"{k}.nf1")
            del nav
            nav = read_entry(work / f"{k}.nf1")
        nav(near)
        kept.append(nav)
    anon1, file1 = _rss_mb()
    shutil.rmtree(work, ignore_errors=True)
    return {"kept": len(kept), "anon_mb": anon1 - anon0, "file_mb": file1 - file0}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7, help="timed rebuilds per case (median)")
    ap.add_argument("--maps", nargs="+", default=list(MAPS), choices=MAPS)
    ap.add_argument("--child", nargs=4, metavar=("MAP", "BODIES", "WAY", "CACHE"), help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        name, bodies, way, cache = args.child
        one = kept_child(name, way, cache) if bodies == "kept" else child(name, int(bodies), way, args.repeats, cache)
        print(json.dumps(one))
        return
    cache = tempfile.mkdtemp(prefix="silent-nf-")

    def run_child(name: str, bodies: str, way: str) -> dict:
        done = subprocess.run([sys.executable, __file__, "--repeats", str(args.repeats), "--child", name, bodies, way,
                               cache], capture_output=True, text=True, check=True)
        return json.loads(done.stdout.strip().splitlines()[-1])

    try:
        print(f"{'map':7} {'grid':>9} {'bodies':>6} {'way':>12} {'CPU ms':>8} {'wall ms':>8} "
              f"{'heap peak MB':>12} {'peak RSS +MB':>12} {'anon kept MB':>12} {'map free ms':>11}")
        for name in args.maps:
            sc = _scenario(name)
            make_behavior(0, sc.to_dict(), cache)  # the map's entry, before any child
            for bodies in BODIES:
                for way in WAYS:
                    r = run_child(name, str(bodies), way)
                    grid = "x".join(map(str, r["grid"]))
                    print(f"{name:7} {grid:>9} {bodies:>6} {way:>12} {r['cpu_ms']:8.2f} {r['wall_ms']:8.2f} "
                          f"{r['heap_peak_mb']:12.2f} {r['peak_rss_mb']:12.1f} {r['anon_kept_mb']:12.1f} "
                          f"{r['map_free_ms'] if way.startswith('added') else float('nan'):11.2f}",
                          flush=True)
        print(f"\n{'map':7} {'kept as':>12} {'functions':>9} {'anon +MB':>9} {'file-backed +MB':>15}")
        for name in args.maps:
            for way in ("added", "added+entry"):
                r = run_child(name, "kept", way)
                print(f"{name:7} {way:>12} {r['kept']:9} {r['anon_mb']:9.1f} {r['file_mb']:15.1f}", flush=True)
    finally:
        shutil.rmtree(cache, ignore_errors=True)


if __name__ == "__main__":
    main()
