"""The floor under a lock-step swarm of Python processes on zenoh, and designs that lower it.

A bare lock-step loop with nothing in it but messages: a world process publishes one
sense-sized payload to each of N agent processes per tick; each agent answers with one
command-sized payload; the world waits for all N, then ticks again. The real-time factor
at dt = 0.1 s is ticks per second over ten.

Each :class:`Design` carries that round another way: ``commflock-like`` is commflock's own
path in skeleton form (every process a client of a router in this process, agents on the
low-latency transport, an agent's sense handed from zenoh-python's callback thread to its
main thread through a queue, a recorder process receiving every message); the others
change one thing from it (where the agent answers, one batched sense message, the world's
session as the router, the recording subscriber inside the router), ``one-hop`` the last
two together (``one-hop-recv`` with ``recv``), ``combined`` all of them; ``bare`` is the
least: no recorder, the answer in the callback, ordinary transport. ``world-peer-recv``
keeps the router but makes the world and the agents peers with a direct link each (the
world listens, every agent connects to it and to the router; no gossip, so no mesh among
the agents), so a sense and a status take one hop while everything else goes through the
router; ``-norec`` designs have no recorder process, as in a commflock run, whose recorder
takes its copy of the senses and statuses in the world's one ``world/log`` a tick. ``pipes``
has no zenoh at all: two OS pipes between the world and each agent (the least a
kernel-mediated local path costs). All designs run
interleaved in one sitting; the ratios are against the first given, of the real-time
factor and of the CPU per tick all the processes used (this one's router included; on a
loaded machine the CPU is the figure to read). ``--hold`` adds commflock's own ``hold``
run at the same N.

    python bench/floor.py --sizes 20 100 --ticks 300 --repeats 3 --hold
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

SENSE_BYTES = 400  # a sense with a handful of neighbours
CMD_BYTES = 80


@dataclass(frozen=True)
class Design:
    """One way of carrying the lock-step round (each field one choice of the data path).

    Attributes
    ----------
    name : str
        The row's label.
    handoff : str
        Where an agent answers its sense: ``queue`` (zenoh-python's callback thread puts
        the payload on a SimpleQueue, the main thread answers: commflock's agent),
        ``callback`` (in zenoh-python's callback thread), ``direct`` (in zenoh's own rx
        thread: ``Callback(indirect=False)``), ``recv`` (the main thread takes the sample
        from a FIFO channel handler: no Python callback).
    batched : bool
        The world puts one message a tick holding every agent's sense; each agent
        subscribes to it and keeps its own slice.
    world_router : bool
        The world's session is the router (agents and recorder its clients): a sense and a
        status take one hop instead of two, and no other process relays them.
    low_latency : bool
        Agents (and the router) on zenoh's low-latency transport, as in a commflock run.
    recorder : str
        ``none``, ``process`` (a client receiving every message, as commflock's recorder)
        or ``router`` (a subscriber in the router's own session: no socket hop).
    world_peer : bool
        The world and the agents peers of the router with a direct link each (the world
        listens on a port of its own): a sense and a status take one hop, and the router
        stays the run's for everything else.
    transport : str
        ``zenoh``, or ``pipes``: no zenoh at all, each agent joined to the world by two OS
        pipes of its own (one each way, so a command's sender is its pipe, not a field),
        the world waiting on all of them with epoll: the least a kernel-mediated local
        path could cost (the other fields do not apply).
    """

    name: str
    handoff: str = "queue"
    batched: bool = False
    world_router: bool = False
    low_latency: bool = True
    recorder: str = "process"
    world_peer: bool = False
    transport: str = "zenoh"


#: commflock's data path in skeleton form, then each design changed from it alone, then together
DESIGNS = {d.name: d for d in (
    Design("commflock-like"),
    Design("bare", handoff="callback", low_latency=False, recorder="none"),
    Design("callback", handoff="callback"),
    Design("direct", handoff="direct"),
    Design("recv", handoff="recv"),
    Design("batched", batched=True),
    Design("world-router", world_router=True),
    Design("rec-in-router", recorder="router"),
    Design("one-hop", world_router=True, recorder="router"),
    Design("one-hop-recv", handoff="recv", world_router=True, recorder="router"),
    Design("combined", handoff="direct", batched=True, world_router=True, recorder="router"),
    Design("world-peer-recv", handoff="recv", world_peer=True),
    Design("recv-norec", handoff="recv", recorder="none"),
    Design("pipes", recorder="none", transport="pipes"),
    Design("world-peer-recv-norec", handoff="recv", world_peer=True, recorder="none"),
)}


#: a peer that gossips would connect to every peer it hears of: N agents in a full mesh
NO_MESH = (("scouting/gossip/enabled", "false"),)


def _client(endpoint: str, low_latency: bool = False, world_endpoint: str = ""):
    """A client of the router at ``endpoint``; with ``world_endpoint``, a peer linked to the
    router and to the world."""
    import zenoh

    from commflock.bus.session import BusConfig, LOW_LATENCY, zenoh_config

    extra = LOW_LATENCY if low_latency else ()
    if world_endpoint:
        return zenoh.open(zenoh_config(BusConfig(mode="peer", connect=(endpoint, world_endpoint),
                                                 extra=extra + NO_MESH)))
    return zenoh.open(zenoh_config(BusConfig(mode="client", connect=(endpoint,), extra=extra)))


def _sense_key(design: Design, ident: int) -> str:
    return "floor/senses" if design.batched else f"floor/sense/{ident}"


def _agent(endpoint: str, ident: int, design: Design, ready, world_endpoint: str = "") -> None:
    import queue

    import zenoh

    from commflock.bus.session import BLOCK

    lo, hi = ident * SENSE_BYTES, (ident + 1) * SENSE_BYTES
    done = threading.Event()
    with _client(endpoint, design.low_latency, world_endpoint) as session:
        pub = session.declare_publisher(f"floor/cmd/{ident}", congestion_control=BLOCK)
        reply = bytes(CMD_BYTES)
        key = _sense_key(design, ident)

        def answer(payload: bytes) -> bool:
            if not payload:  # the world's last message: the end
                done.set()
                return False
            payload[lo:hi] if design.batched else payload  # noqa: B018 - an agent keeps its slice
            pub.put(reply)
            return True

        if design.handoff == "recv":
            sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(16))
            ready.release()
            while answer(sub.recv().payload.to_bytes()):
                pass
        elif design.handoff == "queue":
            senses: "queue.SimpleQueue[bytes]" = queue.SimpleQueue()
            sub = session.declare_subscriber(key, lambda s: senses.put(s.payload.to_bytes()))
            ready.release()
            while answer(senses.get()):
                pass
        else:
            handler = zenoh.handlers.Callback(lambda s: answer(s.payload.to_bytes()),
                                              indirect=design.handoff == "callback")
            sub = session.declare_subscriber(key, handler)
            ready.release()
            done.wait()
        sub.undeclare()


def _counting(session):
    """A subscriber to every floor message that only counts (what a recorder must at least do)."""
    seen = [0]

    def on_any(sample) -> None:
        sample.payload.to_bytes()
        seen[0] += 1

    return session.declare_subscriber("floor/**", on_any), seen


def _recorder(endpoint: str, ready, stop, counted) -> None:
    with _client(endpoint) as session:
        sub, seen = _counting(session)
        ready.release()
        stop.wait()
        sub.undeclare()
        counted.value = seen[0]


def _world(endpoint: str, n: int, ticks: int, design: Design, up, ready, go, result, finished, release,
           world_endpoint: str = "") -> None:
    import zenoh

    from commflock.bus.session import BLOCK, LOW_LATENCY, BusConfig, router_limits, zenoh_config

    if design.world_router:
        extra = router_limits(n + 4) + (LOW_LATENCY if design.low_latency else ())
        conf = zenoh_config(BusConfig(mode="router", listen=(endpoint,), extra=extra))
    elif design.world_peer:
        extra = router_limits(n + 4) + (LOW_LATENCY if design.low_latency else ()) + NO_MESH
        conf = zenoh_config(BusConfig(mode="peer", connect=(endpoint,), listen=(world_endpoint,), extra=extra))
    else:
        conf = zenoh_config(BusConfig(mode="client", connect=(endpoint,)))
    with zenoh.open(conf) as session:
        recording = _counting(session)[0] if design.recorder == "router" and design.world_router else None
        up.set()
        cond = threading.Condition()
        answered = [0]

        def on_cmd(sample) -> None:
            sample.payload.to_bytes()
            with cond:
                answered[0] += 1
                if answered[0] >= n:
                    cond.notify()

        sub = session.declare_subscriber("floor/cmd/*", on_cmd)
        keys = ["floor/senses"] if design.batched else [f"floor/sense/{i}" for i in range(n)]
        pubs = [session.declare_publisher(k, congestion_control=BLOCK) for k in keys]
        payload = bytes(SENSE_BYTES * (n if design.batched else 1))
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
        finished.set()
        release.wait(30)  # the bench reads every process's CPU first
        for pub in pubs:
            pub.put(b"")  # the end, for the agents
        time.sleep(0.2)
        sub.undeclare()
        if recording is not None:
            recording.undeclare()


def _pipes_agent(sense_in: int, cmd_out: int) -> None:
    """An agent of the ``pipes`` design: read a sense, answer with a command, until the end (EOF)."""
    cmd = bytes(CMD_BYTES)
    while os.read(sense_in, 65536):
        os.write(cmd_out, cmd)


def _pipes_world(pipes: list, ticks: int, ready: int, go: int) -> None:
    """The world of the ``pipes`` design: a sense into each agent's pipe, then every command
    off theirs (epoll), ``ticks`` times; its wall time [s] written to ``ready``."""
    import select

    poll = select.epoll()
    for _, (cmd_r, _) in pipes:
        poll.register(cmd_r, select.EPOLLIN)
    sense, n = bytes(SENSE_BYTES), len(pipes)
    os.write(ready, b"r")
    os.read(go, 1)
    started = time.monotonic()
    for _ in range(ticks):
        for (_, sense_w), _ in pipes:
            os.write(sense_w, sense)
        got = 0
        while got < n:
            for fd, _ in poll.poll():
                got += len(os.read(fd, 65536)) // CMD_BYTES
    os.write(ready, repr(time.monotonic() - started).encode())


def _forked(run: Callable[[], None], keep: set[int], fds: list[int]) -> int:
    """A forked child that closes the ``fds`` not in ``keep``, calls ``run`` and exits; its pid."""
    pid = os.fork()
    if pid == 0:
        code = 1
        try:
            for fd in fds:
                if fd not in keep:
                    os.close(fd)
            run()
            code = 0
        finally:
            os._exit(code)
    return pid


def _pipes_run(n: int, ticks: int) -> tuple[float, float]:
    """:func:`floor_run` of the ``pipes`` design: N forked agents with two pipes each and a
    forked world; the CPU of all of them."""
    from round_time import cpu_between, cpu_snapshot

    pipes = [(os.pipe(), os.pipe()) for _ in range(n)]  # ((sense r, sense w), (cmd r, cmd w))
    (ready_r, ready_w), (go_r, go_w) = os.pipe(), os.pipe()
    fds = [fd for pair in pipes for ends in pair for fd in ends] + [ready_r, ready_w, go_r, go_w]
    pids = [_forked(lambda s=sense_r, c=cmd_w: _pipes_agent(s, c), {sense_r, cmd_w}, fds)
            for (sense_r, _), (_, cmd_w) in pipes]
    world_keeps = {fd for (_, sense_w), (cmd_r, _) in pipes for fd in (sense_w, cmd_r)} | {ready_w, go_r}
    pids.append(_forked(lambda: _pipes_world(pipes, ticks, ready_w, go_r), world_keeps, fds))
    for fd in fds:
        if fd not in (ready_r, go_w):
            os.close(fd)
    os.read(ready_r, 1)
    cpu0 = cpu_snapshot()
    os.write(go_w, b"g")
    reply = os.read(ready_r, 64)
    cpu1 = cpu_snapshot()
    os.close(go_w)
    for pid in pids:  # the world's exit closes the senses' pipes: the agents' end
        os.waitpid(pid, 0)
    os.close(ready_r)
    if not reply:
        raise RuntimeError("the pipes design's world failed")
    return ticks / float(reply) / 10.0, 1e3 * cpu_between(cpu0, cpu1) / ticks


def floor_run(n: int, ticks: int, design: Design) -> tuple[float, float]:
    """The real-time factor at dt = 0.1 s of ``design``'s lock-step loop with n agent processes,
    and the CPU per tick [ms] of all its processes (the router in this one included)."""
    if design.transport == "pipes":
        return _pipes_run(n, ticks)
    from round_time import cpu_between, cpu_snapshot
    import zenoh

    from commflock.bus.session import BusConfig, LOW_LATENCY, free_loopback_endpoint, router_limits, zenoh_config
    import multiprocessing as mp

    from commflock.orchestrator.runtime.forkserver import PRELOAD

    # multiprocessing's forkserver, pre-loaded as commflock's own: the floor's processes
    # share semaphores and values, which only multiprocessing gives them
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(PRELOAD))
    endpoint = free_loopback_endpoint()
    with contextlib.ExitStack() as stack:
        if not design.world_router:
            extra = router_limits(n + 4) + (LOW_LATENCY if design.low_latency else ())
            router = stack.enter_context(zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,),
                                                                           extra=extra))))
            if design.recorder == "router":
                stack.callback(_counting(router)[0].undeclare)
        ready, stop, go, up = ctx.Semaphore(0), ctx.Event(), ctx.Event(), ctx.Event()
        finished, release = ctx.Event(), ctx.Event()
        wall, counted = ctx.Value("d", 0.0), ctx.Value("q", 0)
        world_endpoint = free_loopback_endpoint() if design.world_peer else ""
        world = ctx.Process(target=_world, args=(endpoint, n, ticks, design, up, ready, go, wall, finished, release,
                                                 world_endpoint))
        world.start()
        if not up.wait(60):
            raise RuntimeError("the floor's world did not open its session")
        procs = [ctx.Process(target=_agent, args=(endpoint, i, design, ready, world_endpoint)) for i in range(n)]
        if design.recorder == "process":
            procs.append(ctx.Process(target=_recorder, args=(endpoint, ready, stop, counted)))
        for p in procs:
            p.start()
        for _ in procs + [world]:
            ready.acquire()
        cpu0 = cpu_snapshot()
        go.set()
        finished.wait()
        cpu1 = cpu_snapshot()
        release.set()
        world.join()
        stop.set()
        for p in procs:
            p.join(10)
            if p.is_alive():
                p.kill()
        if world.exitcode != 0 or wall.value <= 0:
            raise RuntimeError("the floor's world failed")
    return ticks / wall.value / 10.0, 1e3 * cpu_between(cpu0, cpu1) / ticks


def commflock_hold(n: int, ticks: int) -> tuple[float, float]:
    """commflock's own real-time factor for n ``hold`` agents (bench/scale.py's open field) and
    its CPU per tick [ms], all processes (the orchestrator's whole run, the others' ticking)."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from scale import open_field

    from commflock.orchestrator.runtime.run import RunOptions, run_scenario

    with tempfile.TemporaryDirectory() as tmp:
        summary = run_scenario(open_field(n, "hold", ticks * 0.1, seed=1),
                               RunOptions(out_dir=Path(tmp), quiet=True)).summary
    cpu = {**summary.get("cpu_s", {}), **summary.get("cpu_ticking_s", {})}
    return float(summary["real_time_factor"]), 1e3 * sum(cpu.values()) / max(1, int(summary["ticks"]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--ticks", type=int, default=300)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--designs", nargs="+", default=list(DESIGNS), choices=list(DESIGNS),
                        help="the skeleton's data paths to run (interleaved; ratios against the first)")
    parser.add_argument("--hold", action="store_true", help="also run commflock's own hold at each N")
    args = parser.parse_args()
    designs = [DESIGNS[d] for d in args.designs]
    print(f"lock-step floor: {args.ticks} ticks, dt 0.1 s, sense {SENSE_BYTES} B, cmd {CMD_BYTES} B; "
          f"medians of {args.repeats}, interleaved; load {os.getloadavg()[0]:.1f}")
    for n in args.sizes:
        rtfs: dict[str, list[float]] = {d.name: [] for d in designs}
        cpus: dict[str, list[float]] = {d.name: [] for d in designs}
        if args.hold:
            rtfs["commflock hold"], cpus["commflock hold"] = [], []
        for _ in range(args.repeats):
            for d in designs:
                rtf, cpu = floor_run(n, args.ticks, d)
                rtfs[d.name].append(rtf)
                cpus[d.name].append(cpu)
            if args.hold:
                rtf, cpu = commflock_hold(n, args.ticks)
                rtfs["commflock hold"].append(rtf)
                cpus["commflock hold"].append(cpu)
        base_rtf, base_cpu = (statistics.median(v[designs[0].name]) for v in (rtfs, cpus))
        print(f"N = {n}   {'design':16} {'RTF':>7} {'x RTF':>7} {'CPU ms/tick':>12} {'1 / x CPU':>10}   RTF of each run")
        for name, values in rtfs.items():
            m, c = statistics.median(values), statistics.median(cpus[name])
            print(f"         {name:16} {m:7.2f} {m / base_rtf:7.2f} {c:12.2f} {base_cpu / c:10.2f}   "
                  f"{' '.join(f'{v:.2f}' for v in values)}", flush=True)
    print(f"load at the end {os.getloadavg()[0]:.1f}; designs: see Design in bench/floor.py")


if __name__ == "__main__":
    main()
