"""One agent's tick in one process: thread CPU of taking a sense and answering it.

Builds an agent's :class:`~commflock.agents.process.AgentIO` and
:class:`~commflock.agents.process.Planner` on a zenoh peer session of its own (nothing
connected: a put goes nowhere), puts a sense like the open field's (bench/scale.py: 8
neighbours) on the agent's sense key session-locally, and times ``next_sense`` +
``plan`` by thread CPU, ``--ticks`` times. ``--evict MB`` walks that much memory between
ticks, as the other processes of a run on two cores do between an agent's ticks (the
run's cost is mostly cold caches: bench/README.md, "What bounds a run"); 0 is a hot loop.

    python bench/agent_tick.py --behavior hold --ticks 3000 --evict 0 16
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import zenoh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from scale import open_field  # noqa: E402

from commflock.agents.process import AgentIO, Planner, make_behavior  # noqa: E402
from commflock.bus import keys  # noqa: E402
from commflock.bus.messages import Sense, encode  # noqa: E402
from commflock.bus.scenario import scenario_from_dict  # noqa: E402
from commflock.bus.session import BusConfig, zenoh_config  # noqa: E402


def _sense(k: int, agent_id: int) -> bytes:
    """The open field's sense of an inner agent: 8 neighbours on the 2 m grid."""
    offsets = [(dx, dy) for dx in (-2.0, 0.0, 2.0) for dy in (-2.0, 0.0, 2.0) if (dx, dy) != (0.0, 0.0)]
    return encode(Sense(seq=k, k=k, t=0.1 * k, id=agent_id, pose=(1.0, 1.0, 0.0), velocity=(0.0, 0.0, 0.0),
                        neighbor_ids=tuple(range(1, 9)),
                        neighbor_positions=tuple((1.0 + dx, 1.0 + dy) for dx, dy in offsets),
                        neighbor_radii=(0.2,) * 8, neighbor_yielding=(False,) * 8, neighbor_silent=(False,) * 8))


def measure(behavior_name: str, ticks: int, evict_mb: float) -> list[float]:
    """Thread CPU [us] of each tick (take the sense, plan, publish)."""
    scenario_dict = open_field(100, behavior_name, 30.0, 1).to_dict()
    agent_id = 0
    behavior = make_behavior(agent_id, scenario_dict)
    scenario = scenario_from_dict(scenario_dict)
    vehicle = scenario.agent_group(agent_id).vehicle
    junk = np.zeros(int(evict_mb * 2**20) // 8 or 1)
    with zenoh.open(zenoh_config(BusConfig(mode="peer"))) as session:
        io = AgentIO("bench", agent_id, session, radio=behavior.needs_radio,
                     heading=bool(getattr(behavior, "steerable", False)))
        planner = Planner(behavior, vehicle, io)
        payloads = [_sense(k, agent_id) for k in range(ticks)]
        key = keys.sense("bench", agent_id)
        out = []
        for payload in payloads:
            session.put(key, payload, allowed_destination=zenoh.Locality.SESSION_LOCAL)
            if evict_mb:
                junk += 1.0
            time.sleep(0.0002)  # the sample reaches the ring channel
            t0 = time.thread_time()
            sense = io.next_sense()
            planner.plan(sense)
            out.append(1e6 * (time.thread_time() - t0))
        io.close()
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--behavior", default="hold")
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--evict", type=float, nargs="+", default=[0.0, 16.0], help="MB walked between ticks")
    args = parser.parse_args()
    for mb in args.evict:
        t = measure(args.behavior, args.ticks, mb)[args.ticks // 10:]
        print(f"{args.behavior} evict {mb:g} MB: median {statistics.median(t):.1f} us, "
              f"p25 {np.percentile(t, 25):.1f}, p75 {np.percentile(t, 75):.1f} (thread CPU a tick, {len(t)} ticks)")


if __name__ == "__main__":
    main()
