"""What zenoh's runtime threads cost an agent: one client answering a router, per round.

This process is a router (as a run's orchestrator is) and plays the world: it puts a
400-byte message on ``s/0`` and waits for the 80-byte answer on ``st/0``. The agent is a
client process on the low-latency transport that takes the message from a ring channel
on its main thread and answers with one put, as :mod:`commflock.agents.process` does.
Each ``ZENOH_RUNTIME`` setting given (RON; "" for zenoh's own) runs ``--repeats`` times,
interleaved; per round the agent's CPU (``/proc/<pid>/task/*/schedstat``) and context
switches by thread (zenoh names its threads after their runtime: rx, tx, app, net, acc).

    python bench/agent_runtime.py --rounds 3000 --runtimes "" "(rx: (worker_threads: 1))" \
        "$(python -c 'from commflock.bus.session import ONE_RUNTIME; print(ONE_RUNTIME)')"
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time

import zenoh

from commflock.bus.session import LOW_LATENCY, BusConfig, free_loopback_endpoint, zenoh_config


def _threads(pid: int) -> dict[str, tuple[str, int, int]]:
    """Thread id -> (name, CPU [ns], context switches) of process ``pid``."""
    out = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        base = f"/proc/{pid}/task/{tid}"
        with open(f"{base}/comm") as f:
            name = f.read().strip()
        with open(f"{base}/schedstat") as f:
            ns = int(f.read().split()[0])
        with open(f"{base}/status") as f:
            switches = sum(int(line.split()[1]) for line in f if "ctxt_switches" in line)
        out[tid] = (name, ns, switches)
    return out


def agent(endpoint: str, runtime: str) -> None:
    """The answering client (a child process)."""
    if runtime:
        os.environ["ZENOH_RUNTIME"] = runtime
    with zenoh.open(zenoh_config(BusConfig(mode="client", connect=(endpoint,), extra=LOW_LATENCY))) as session:
        sub = session.declare_subscriber("s/0", zenoh.handlers.RingChannel(64))
        pub = session.declare_publisher("st/0", congestion_control=zenoh.CongestionControl.BLOCK)
        while sub.recv().payload.to_bytes() != b"stop":
            pub.put(b"z" * 80)


def measure(runtimes: list[str], rounds: int, repeats: int) -> dict[str, list[dict[str, tuple[float, float]]]]:
    """Per runtime setting, per repeat: thread kind -> (CPU [us], switches) per round."""
    endpoint = free_loopback_endpoint()
    results: dict[str, list] = {r: [] for r in runtimes}
    with zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,), extra=LOW_LATENCY))) as session:
        sub = session.declare_subscriber("st/0", zenoh.handlers.RingChannel(64))
        pub = session.declare_publisher("s/0", congestion_control=zenoh.CongestionControl.BLOCK)

        def ping(n: int) -> None:
            for _ in range(n):
                pub.put(b"q" * 400)
                sub.recv()
                time.sleep(0.0005)  # the agent sleeps between ticks, as in a run

        for _ in range(repeats):
            for runtime in runtimes:
                child = subprocess.Popen([sys.executable, __file__, "--agent", endpoint, runtime])
                time.sleep(1.5)
                ping(200)
                before = _threads(child.pid)
                ping(rounds)
                after = _threads(child.pid)
                pub.put(b"stop")
                child.wait()
                per: dict[str, list[float]] = {}
                for tid, (name, ns, switches) in after.items():
                    _, ns0, switches0 = before.get(tid, (name, 0, 0))
                    kind = "main" if not name.split("-")[-1].isdigit() else name.rsplit("-", 1)[0]
                    row = per.setdefault(kind, [0.0, 0.0])
                    row[0] += (ns - ns0) / rounds / 1e3
                    row[1] += (switches - switches0) / rounds
                results[runtime].append({k: (v[0], v[1]) for k, v in per.items()})
    return results


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=3000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--runtimes", nargs="+", default=[""], help="ZENOH_RUNTIME values ('' for zenoh's own)")
    parser.add_argument("--agent", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.agent:
        agent(*args.agent)
        return
    results = measure(args.runtimes, args.rounds, args.repeats)
    for runtime, runs in results.items():
        kinds = sorted({k for run in runs for k in run})
        total = statistics.median(sum(cpu for cpu, _ in run.values()) for run in runs)
        parts = ", ".join(f"{k} {statistics.median(run.get(k, (0, 0))[0] for run in runs):.1f} us "
                          f"{statistics.median(run.get(k, (0, 0))[1] for run in runs):.2f} cs" for k in kinds)
        print(f"[{runtime or 'zenoh default'}] {total:.1f} us of CPU a round (median of {len(runs)}): {parts}")


if __name__ == "__main__":
    main()
