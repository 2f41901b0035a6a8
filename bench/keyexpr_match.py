"""What a message on an undeclared key costs a session that holds many resources.

The world's session holds N sense publishers and one wildcard subscriber of the agents'
statuses. Here, in one process, a router, a "world" client with N publishers and that
subscriber, and an "agents" client that puts one message on each of N status keys a round;
the CPU of a round (all three sessions) with the status keys undeclared in the world's
session, and declared there (``declare_keyexpr``, as ``world/process.py`` does).

    python bench/keyexpr_match.py --sizes 100 300 1000
"""

from __future__ import annotations

import argparse
import contextlib
import statistics
import threading
import time

import zenoh

from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config


def round_cpu_ms(n: int, declared: bool, rounds: int = 5) -> float:
    """Median CPU [ms] of a round of n puts, after one round of warm-up."""
    endpoint = free_loopback_endpoint()
    with contextlib.ExitStack() as stack:
        stack.enter_context(zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,)))))
        world = stack.enter_context(zenoh.open(zenoh_config(BusConfig(connect=(endpoint,)))))
        agents = stack.enter_context(zenoh.open(zenoh_config(BusConfig(connect=(endpoint,)))))
        for i in range(n):
            stack.enter_context(world.declare_publisher(f"commflock/r/agent/{i}/sense"))
        got, done = [0], threading.Event()

        def on_status(sample: zenoh.Sample) -> None:
            got[0] += 1
            if got[0] % n == 0:
                done.set()

        stack.enter_context(world.declare_subscriber("commflock/r/agent/*/status", on_status))
        if declared:
            for i in range(n):
                stack.callback(world.undeclare, world.declare_keyexpr(f"commflock/r/agent/{i}/status"))
        pubs = [stack.enter_context(agents.declare_publisher(f"commflock/r/agent/{i}/status")) for i in range(n)]
        cpu = []
        for _ in range(rounds + 1):
            done.clear()
            start = time.process_time()
            for pub in pubs:
                pub.put(b"x" * 100)
            if not done.wait(30.0):
                raise SystemExit(f"n={n}: a round's messages did not all arrive in 30 s")
            cpu.append(1e3 * (time.process_time() - start))
        return statistics.median(cpu[1:])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[100, 300, 1000])
    args = parser.parse_args()
    print(f"{'N':>6} {'undeclared [ms]':>16} {'declared [ms]':>14}")
    for n in args.sizes:
        print(f"{n:6d} {round_cpu_ms(n, False):16.1f} {round_cpu_ms(n, True):14.1f}", flush=True)


if __name__ == "__main__":
    main()
