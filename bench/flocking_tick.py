"""Where open-field flocking's tick goes from cold caches: each piece timed apart.

Before each sample 16 MB are walked (``--evict``), as a run's other processes do between an
agent's ticks on two cores (bench/README.md, "What bounds a run"); then one call of the piece
is timed by thread CPU. The pieces take turns sample by sample, so a change of the machine's
speed reaches them all alike. Each piece alone is colder than inside a tick (the pieces
before it warm the interpreter's paths), so read the column as an order, not as a sum.

    python bench/flocking_tick.py --samples 600 --evict 16
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from agent_tick import _sense  # noqa: E402
from scale import open_field  # noqa: E402

from commflock.agents.flocking.behavior import region_vertices  # noqa: E402
from commflock.agents.flocking.step.waypoint import open_field_inputs, open_field_step  # noqa: E402
from commflock.agents.geometry.visibility import as_obstacle_map  # noqa: E402
from commflock.agents.process import make_behavior, observation_from  # noqa: E402
from commflock.bus.messages import Sense, decoder_of  # noqa: E402


def pieces() -> dict:
    """The pieces of an inner agent's tick (the open field's sense: 8 neighbours), as calls."""
    payload = _sense(3, 0)
    decoder = decoder_of(Sense)
    sense = decoder.decode(payload)
    behavior = make_behavior(0, open_field(100, "flocking", 30.0, 1).to_dict())
    state = behavior.initial_state()
    obs = observation_from(sense, None, None)
    q, nbrs, p = obs.pose[:2], obs.neighbor_positions, behavior.params
    nav, omap = behavior.surroundings((), q)
    regions = open_field_step(q, nbrs, nav, p, behavior.bounds, omap).regions

    def observe() -> None:
        o = observation_from(sense, None, None)
        o.pose, o.neighbor_positions, o.any_silent

    return {
        "decode the sense": lambda: decoder.decode(payload),
        "observation, pose, positions": observe,
        "behavior.step": lambda: behavior.step(state, observation_from(sense, None, None)),
        "open_field_step": lambda: open_field_step(q, nbrs, nav, p, behavior.bounds, omap),
        "open_field_inputs": lambda: open_field_inputs(p, nav),
        "obstacle test (no obstacle)": lambda: as_obstacle_map(omap).empty,
        "region_vertices x2": lambda: (region_vertices(regions, shrunk=True), region_vertices(regions, shrunk=False)),
        "(the timing alone)": lambda: None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=600)
    parser.add_argument("--evict", type=float, default=16.0, help="MB walked before each sample")
    args = parser.parse_args()
    calls = pieces()
    junk = np.zeros(int(args.evict * 2**20) // 8 or 1)
    spent: dict[str, list[int]] = {name: [] for name in calls}
    for _ in range(args.samples):
        for name, call in calls.items():
            if args.evict:
                junk += 1.0
            t0 = time.thread_time_ns()
            call()
            spent[name].append(time.thread_time_ns() - t0)
    skip = args.samples // 10
    for name, ns in spent.items():
        print(f"{name:30s} {statistics.median(ns[skip:]) / 1e3:7.1f} us (thread CPU, median of {len(ns) - skip})")


if __name__ == "__main__":
    main()
