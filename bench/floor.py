"""The floor under a lock-step swarm of Python processes on zenoh, against commflock's own.

A bare lock-step loop with nothing in it but messages: a world process publishes one
sense-sized payload to each of N agent processes per tick; each agent answers with one
command-sized payload; the world waits for all N, then ticks again. Every process is a
zenoh client of a router in this process, as in a run. ``--recorder`` adds a process
that subscribes to everything, as commflock's recorder does (it only counts). The
real-time factor at dt = 0.1 s is ticks per second over ten.

In the same process, commflock runs the same N with the ``hold`` behavior (its messaging
floor: a sense and a status carrying the command per agent and tick, the recorder writing every
message to the log), so the ratio says what commflock's messaging costs over the bare
minimum of one process per robot on this machine. Medians over repeats, interleaved.

    python bench/floor.py --sizes 20 100 --ticks 300 --repeats 3
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

SENSE_BYTES = 400  # a sense with a handful of neighbours
CMD_BYTES = 80


def _client(endpoint: str):
    import zenoh

    from commflock.bus.session import BusConfig, zenoh_config

    return zenoh.open(zenoh_config(BusConfig(mode="client", connect=(endpoint,))))


def _agent(endpoint: str, ident: int, ready, stop) -> None:
    import zenoh

    from commflock.bus.session import BLOCK

    with _client(endpoint) as session:
        pub = session.declare_publisher(f"floor/cmd/{ident}", congestion_control=BLOCK)
        reply = bytes(CMD_BYTES)

        def on_sense(sample: zenoh.Sample) -> None:
            sample.payload.to_bytes()
            pub.put(reply)

        sub = session.declare_subscriber(f"floor/sense/{ident}", on_sense)
        ready.release()
        stop.wait()
        sub.undeclare()


def _recorder(endpoint: str, ready, stop, counted) -> None:
    import zenoh

    with _client(endpoint) as session:
        seen = [0]

        def on_any(sample: zenoh.Sample) -> None:
            sample.payload.to_bytes()
            seen[0] += 1

        sub = session.declare_subscriber("floor/**", on_any)
        ready.release()
        stop.wait()
        sub.undeclare()
        counted.value = seen[0]


def _world(endpoint: str, n: int, ticks: int, ready, go, result) -> None:
    from commflock.bus.session import BLOCK

    with _client(endpoint) as session:
        cond = threading.Condition()
        answered = [0]

        def on_cmd(sample) -> None:
            sample.payload.to_bytes()
            with cond:
                answered[0] += 1
                if answered[0] >= n:
                    cond.notify()

        sub = session.declare_subscriber("floor/cmd/*", on_cmd)
        pubs = [session.declare_publisher(f"floor/sense/{i}", congestion_control=BLOCK) for i in range(n)]
        payload = bytes(SENSE_BYTES)
        ready.release()
        go.wait()
        time.sleep(0.5)  # the agents' subscriptions have reached the router
        started = time.monotonic()
        for _ in range(ticks):
            with cond:
                answered[0] = 0
            for pub in pubs:
                pub.put(payload)
            with cond:
                if not cond.wait_for(lambda: answered[0] >= n, timeout=10.0):
                    raise RuntimeError(f"only {answered[0]} of {n} commands in 10 s")
        result.value = time.monotonic() - started
        sub.undeclare()


def floor_rtf(n: int, ticks: int, recorder: bool) -> float:
    """Real-time factor at dt = 0.1 s of the bare lock-step loop with n agent processes."""
    import zenoh

    from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config
    import multiprocessing as mp

    from commflock.orchestrator.runtime.forkserver import PRELOAD

    # multiprocessing's forkserver, pre-loaded as commflock's own: the floor's processes
    # share semaphores and values, which only multiprocessing gives them
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    endpoint = free_loopback_endpoint()
    with zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,)))):
        ready, stop, go = ctx.Semaphore(0), ctx.Event(), ctx.Event()
        wall, counted = ctx.Value("d", 0.0), ctx.Value("q", 0)
        procs = [ctx.Process(target=_agent, args=(endpoint, i, ready, stop)) for i in range(n)]
        if recorder:
            procs.append(ctx.Process(target=_recorder, args=(endpoint, ready, stop, counted)))
        world = ctx.Process(target=_world, args=(endpoint, n, ticks, ready, go, wall))
        for p in procs + [world]:
            p.start()
        for _ in procs + [world]:
            ready.acquire()
        go.set()
        world.join()
        stop.set()
        for p in procs:
            p.join(10)
        if world.exitcode != 0 or wall.value <= 0:
            raise RuntimeError("the floor's world failed")
    return ticks / wall.value / 10.0


def commflock_hold_rtf(n: int, ticks: int) -> float:
    """commflock's own real-time factor for n ``hold`` agents (bench/scale.py's open field)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from scale import open_field

    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    with tempfile.TemporaryDirectory() as tmp:
        summary = run_scenario(open_field(n, "hold", ticks * 0.1, seed=1),
                               RunOptions(out_dir=Path(tmp), quiet=True)).summary
    return float(summary["real_time_factor"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"lock-step floor: {args.ticks} ticks, dt 0.1 s, sense {SENSE_BYTES} B, cmd {CMD_BYTES} B; "
          f"medians of {args.repeats}, interleaved")
    print(f"{'N':>5} {'floor RTF':>10} {'+recorder':>10} {'commflock hold':>15} {'hold/floor+rec':>15}")
    for n in args.sizes:
        bare, recorded, ours = [], [], []
        for _ in range(args.repeats):
            bare.append(floor_rtf(n, args.ticks, recorder=False))
            recorded.append(floor_rtf(n, args.ticks, recorder=True))
            ours.append(commflock_hold_rtf(n, args.ticks))
        b, r, o = (statistics.median(v) for v in (bare, recorded, ours))
        print(f"{n:5d} {b:10.2f} {r:10.2f} {o:15.2f} {o / r:15.2f}", flush=True)
    print("floor: one sense out and one command back per agent and tick, nothing computed, nothing logged; "
          "+recorder: a process also receives every message")


if __name__ == "__main__":
    main()
