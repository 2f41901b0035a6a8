"""Benchmark one flocking step (Algorithm 2) against a grid-sampling reference.

Prints, for 6, 12 and 24 neighbours (rings of a jittered hexagonal lattice at spacing d,
all within R_max), with and without obstacles in view, the median time of
:func:`commflock.agents.flocking.step.waypoint.flocking_step`, and of the same step whose centroid is computed
the straightforward way of simple coverage-control examples: sample a square grid over
the cell's bounding box, keep the points inside, and average them with weights φ. Two
reference spacings are timed, each the coarsest d/2^k meeting an accuracy on every
configuration (errors against a grid of spacing d/2000): the 1e-3 d target ("ref@1e-3"),
and the error the quadrature actually achieves ("ref@equal"). Times are medians per
call, wall clock and process CPU (CPU time is less affected by other load on a shared
machine); ratios use CPU time. A last table gives the CPU median of the agent behavior's
whole planning step, :meth:`commflock.agents.flocking.behavior.Flocking.step` (observation in,
action with both status polygons out), on the same configurations.

Run: ``python bench/flocking_step.py [--repeats N]``
"""

from __future__ import annotations

import argparse
import tempfile
import time

import numpy as np
import shapely
from shapely.geometry import Polygon, box

from commflock.agents.behavior import AgentContext, Observation
from commflock.agents.flocking.step.centroid import region_centroid
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.region import safe_region
from commflock.agents.flocking.step.waypoint import constrained_waypoint, flocking_step
from commflock.agents.flocking.behavior import Flocking
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.bus.scenario import parse_scenario

BOUNDS = (0.0, 0.0, 20.0, 20.0)
OBSTACLES = [box(5.0, 2.0, 6.0, 9.0), Polygon([(7.0, 6.0), (9.0, 6.5), (8.0, 9.0)])]
GOAL = (18.0, 18.0)
PARAMS = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.3, body_radius=0.15, margin=0.03)
SITES = {"open": (13.0, 4.0), "obstacles": (6.62, 5.0)}


def flocking_behavior(cache_dir: str) -> Flocking:
    """The ``flocking`` behavior of agent 0 on the benchmark map, with ``PARAMS``."""
    scenario = parse_scenario({
        "name": "bench-flocking-step", "seed": 1, "duration_s": 1.0, "dt_s": 0.1,
        "world": {"bounds": list(BOUNDS),
                  "obstacles": [{"polygon": [list(p) for p in o.exterior.coords[:-1]]} for o in OBSTACLES]},
        "goal": {"position": list(GOAL), "radius_m": 0.5},
        "groups": [{"count": 1, "behavior": "flocking", "radius_m": PARAMS.body_radius, "v_max": 3.0,
                    "r_max_m": PARAMS.r_max,
                    "params": {"d": PARAMS.d, "k_phi": PARAMS.k_phi, "epsilon": PARAMS.epsilon,
                               "u_max": PARAMS.u_max, "margin_m": PARAMS.margin, "xi": 0.1},
                    "start": {"kind": "explicit", "positions": [list(GOAL)]}}],
    }, source="bench:flocking_step")
    behavior = Flocking(AgentContext(agent_id=0, scenario=scenario, group=scenario.groups[0], cache_dir=cache_dir))
    if behavior.params != PARAMS:
        raise RuntimeError(f"behavior parameters {behavior.params} differ from {PARAMS}")
    return behavior


def observation(q: np.ndarray, nbrs: np.ndarray) -> Observation:
    m = nbrs.shape[0]
    return Observation(k=1, t=0.1, pose=np.array([q[0], q[1], 0.0]), velocity=np.zeros(3),
                       neighbor_ids=np.arange(1, m + 1), neighbor_positions=nbrs,
                       neighbor_radii=np.full(m, PARAMS.body_radius), neighbor_silent=np.zeros(m, dtype=bool))


def lattice_neighbours(q: np.ndarray, count: int, d: float, rng: np.random.Generator) -> np.ndarray:
    """The ``count`` nearest sites of a hexagonal lattice at spacing d around q, jittered."""
    i, j = np.meshgrid(np.arange(-4, 5), np.arange(-4, 5))
    pts = d * np.stack([i + 0.5 * j, j * np.sqrt(3) / 2], axis=-1).reshape(-1, 2)
    r = np.hypot(pts[:, 0], pts[:, 1])
    order = np.argsort(r + 1e-6 * np.arctan2(pts[:, 1], pts[:, 0]))
    pts = pts[order[1 : count + 1]]
    return q + pts + rng.normal(0.0, 0.05 * d, pts.shape)


def grid_centroid(region, nav: NavigationFunction, k_phi: float, h: float) -> np.ndarray:
    """Reference centroid: weighted mean of grid points of spacing h inside the region."""
    x0, y0, x1, y1 = region.bounds
    xs = np.arange(x0 + 0.5 * h, x1, h)
    ys = np.arange(y0 + 0.5 * h, y1, h)
    X, Y = np.meshgrid(xs, ys)
    X, Y = X.ravel(), Y.ravel()
    keep = shapely.contains_xy(region, X, Y)
    P = np.stack([X[keep], Y[keep]], axis=1)
    f = nav(P)
    fin = np.isfinite(f)
    w = np.zeros(P.shape[0])
    w[fin] = np.exp(-k_phi * (f[fin] - f[fin].min()))
    return (w @ P) / w.sum()


def reference_step(q, nbrs, nav, omap, h):
    sr = safe_region(q, nbrs, PARAMS, bounds=BOUNDS, obstacles=omap)
    c = grid_centroid(sr.region, nav, PARAMS.k_phi, h)
    return constrained_waypoint(q, sr, c, nav, PARAMS)


def timed(fn, repeats: int) -> tuple[float, float]:
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return float(np.median(wall)), float(np.median(cpu))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=300)
    args = ap.parse_args()

    t0 = time.perf_counter()
    nav = NavigationFunction.build(OBSTACLES, BOUNDS, GOAL, 0.1)
    omap = ObstacleMap.from_geometries(OBSTACLES)
    print(f"map: NF grid {nav.shape[0]}x{nav.shape[1]} (xi={nav.xi} m) built in {time.perf_counter() - t0:.3f} s")
    rng = np.random.default_rng(7)
    cases = []
    for m in (6, 12, 24):
        for label, site in SITES.items():
            q = np.asarray(site)
            cases.append((m, label, q, lattice_neighbours(q, m, PARAMS.d, rng)))

    # Centroid accuracy of both methods against a very fine grid, on the same W.
    d = PARAMS.d
    ladder = [d / 2**k for k in range(3, 11)]
    err_quad = []
    err_grid = {h: [] for h in ladder}
    for m, label, q, nb in cases:
        sr = safe_region(q, nb, PARAMS, bounds=BOUNDS, obstacles=omap)
        truth = grid_centroid(sr.region, nav, PARAMS.k_phi, d / 2000)
        err_quad.append(np.linalg.norm(region_centroid(sr, nav, PARAMS) - truth))
        for h in ladder:
            err_grid[h].append(np.linalg.norm(grid_centroid(sr.region, nav, PARAMS.k_phi, h) - truth))
    target = 1e-3 * d
    ok = [h for h in ladder if max(err_grid[h]) <= target]
    h_ref = ok[0] if ok else ladder[-1]
    ok_eq = [h for h in ladder if max(err_grid[h]) <= max(err_quad)]
    h_eq = ok_eq[0] if ok_eq else ladder[-1]
    print(f"centroid error vs d/2000 grid: quadrature max {max(err_quad):.2e} m "
          f"(median {np.median(err_quad):.2e}); target {target:.0e} m")
    print(f"ref@1e-3 grid spacing d/{d / h_ref:.0f}: max error {max(err_grid[h_ref]):.2e} m")
    eq_note = "" if ok_eq else " (finest tried; still less accurate than the quadrature)"
    print(f"ref@equal grid spacing d/{d / h_eq:.0f}: max error {max(err_grid[h_eq]):.2e} m{eq_note}")
    print()
    print(f"{'neighbours':>10} {'view':>9} | {'step ms':>8} {'cpu ms':>7} {'method':>8} | "
          f"{'ref@1e-3':>8} {'ratio':>6} | {'ref@equal':>9} {'ratio':>6}")
    for m, label, q, nb in cases:
        fast = timed(lambda: flocking_step(q, nb, nav, PARAMS, obstacles=omap, bounds=BOUNDS), args.repeats)
        ref = timed(lambda: reference_step(q, nb, nav, omap, h_ref), max(10, args.repeats // 10))
        method = flocking_step(q, nb, nav, PARAMS, obstacles=omap, bounds=BOUNDS).method
        line = (f"{m:>10} {label:>9} | {1e3 * fast[0]:8.3f} {1e3 * fast[1]:7.3f} {method:>8} | "
                f"{1e3 * ref[1]:8.3f} {ref[1] / fast[1]:5.1f}x |")
        if m == 12:  # the fine reference is slow: time it for one neighbour count only
            eq = timed(lambda: reference_step(q, nb, nav, omap, h_eq), 3)
            line += f" {1e3 * eq[1]:9.1f} {eq[1] / fast[1]:5.0f}x"
        print(line)
    print("\n(ms columns after 'method' are CPU medians; ratios are reference / step)")

    print()
    print(f"{'neighbours':>10} {'view':>9} | {'Flocking.step cpu ms':>20}   (behavior: observation -> action)")
    with tempfile.TemporaryDirectory() as cache:
        agent = flocking_behavior(cache)
        memory = agent.initial_state()
        for m, label, q, nb in cases:
            obs = observation(q, nb)
            behav = timed(lambda: agent.step(memory, obs), args.repeats)
            print(f"{m:>10} {label:>9} | {1e3 * behav[1]:20.3f}")


if __name__ == "__main__":
    main()
