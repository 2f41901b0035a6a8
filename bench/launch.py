"""How long a swarm takes to come up from the command line, against a bare skeleton.

For N agents, ``commflock run`` of an open field of ``hold`` agents is started as a fresh
process, and its ``summary.json`` gives ``launch_s``: from the process's creation until
every agent's liveliness token is present (interpreter, imports, fork server, forks,
sessions, tokens), with ``prelaunch_s`` (up to the launch proper: imports, scenario) and
``spawn_s`` (the launch proper until every agent is forked) beside it.

The baseline, measured the same way in a fresh process of this file, is the least a
swarm of processes on zenoh can do: commflock's fork server, pre-loaded with zenoh,
numpy, scipy, shapely and pymunk only, forks N children; each opens a client session to a router in the
parent and declares a token; the figure is the time from the process's creation until
the parent sees all N tokens. Medians over repeats, interleaved.

    python bench/launch.py --sizes 20 100 --repeats 3
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SKELETON_PRELOAD = ("zenoh", "numpy", "scipy.spatial", "shapely", "pymunk")


def open_field_toml(n: int, behavior: str = "hold") -> str:
    """An open field of ``n`` agents on a 2 m grid (half a second simulated), goal beyond it."""
    columns = max(1, int(n ** 0.5 + 0.999))
    half = columns * 2.0
    return "\n".join([
        f'name = "launch-{n}"', "seed = 1", "duration_s = 0.5", "dt_s = 0.1", "",
        "[world]", f"bounds = [{-half - 5}, {-half - 5}, {half + 5}, {half + 5}]", "",
        "[goal]", f"position = [{half + 2}, {half + 2}]", "radius_m = 1.0", "",
        "[[groups]]", f"count = {n}", f'behavior = "{behavior}"', "radius_m = 0.2", "r_max_m = 3.0",
        f"start = {{ kind = \"grid\", origin = [{-half / 2}, {-half / 2}], spacing_m = 2.0, columns = {columns} }}",
        "",
    ])


def cli_launch(n: int, behavior: str = "hold") -> dict[str, float]:
    """``launch_s``, ``prelaunch_s`` and ``spawn_s`` [s] of one ``commflock run`` of n agents."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "launch.toml"
        path.write_text(open_field_toml(n, behavior))
        done = subprocess.run([sys.executable, "-m", "commflock.orchestrator.cli", "run", str(path), "--quiet",
                               "--out", str(Path(tmp) / "out")], capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"commflock run failed: {done.stderr[-2000:]}")
        summary = json.loads((Path(tmp) / "out" / "summary.json").read_text())
    return {key: float(summary[key]) for key in ("launch_s", "prelaunch_s", "spawn_s")}


def skeleton_launch(n: int) -> float:
    """Seconds from a fresh process of this file (``--skeleton n``) until it saw n tokens."""
    done = subprocess.run([sys.executable, __file__, "--skeleton", str(n)], capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"skeleton failed: {done.stderr[-2000:]}")
    return float(done.stdout.split()[-1])


def _skeleton_child(endpoint: str, ident: int) -> None:
    """In a child: a client session and a token, until the parent says stop."""
    import threading

    import zenoh

    from commflock.bus.session import BusConfig, zenoh_config

    stop = threading.Event()
    with zenoh.open(zenoh_config(BusConfig(mode="client", connect=(endpoint,)))) as session, \
            session.declare_subscriber("skeleton/stop", lambda sample: stop.set()), \
            session.liveliness().declare_token(f"skeleton/alive/{ident}"):
        stop.wait()


def _skeleton(n: int) -> None:
    """The baseline's parent: router, fork server, n children, time until n tokens; prints it."""
    import threading

    from commflock.orchestrator.runtime.run import command_started

    started = command_started()
    from commflock.orchestrator.runtime.forkserver import ForkServer, Spawn

    server = ForkServer(preload=(*SKELETON_PRELOAD, "launch"), warm_up=())  # this file too: the children's target
    import zenoh

    from commflock.bus.session import BusConfig, free_loopback_endpoint, zenoh_config

    seen: set[str] = set()
    all_seen = threading.Event()
    lock = threading.Lock()

    def on_token(sample: zenoh.Sample) -> None:
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                seen.add(str(sample.key_expr))
            if len(seen) >= n:
                all_seen.set()

    for attempt in range(5):  # a port found free can be taken before the router binds it
        endpoint = free_loopback_endpoint()
        try:
            session = zenoh.open(zenoh_config(BusConfig(mode="router", listen=(endpoint,))))
            break
        except zenoh.ZError as exc:
            if "Address already in use" not in str(exc) or attempt == 4:
                raise
    with session, session.liveliness().declare_subscriber("skeleton/alive/*", on_token, history=True):
        children = [server.spawn(Spawn("launch:_skeleton_child", (endpoint, i))) for i in range(n)]
        if not all_seen.wait(120):
            raise RuntimeError(f"only {len(seen)} of {n} tokens seen")
        elapsed = time.monotonic() - started
        session.put("skeleton/stop", b"")
        for child in children:
            child.join(10)
    server.close()
    print(f"{elapsed:.4f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sizes", type=int, nargs="+", default=[20, 100])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--behavior", default="hold",
                        help="the agents' behavior (flocking: the default scenario's, with its navigation function)")
    parser.add_argument("--skeleton", type=int, help=argparse.SUPPRESS)  # the baseline's own process
    args = parser.parse_args()
    if args.skeleton:
        _skeleton(args.skeleton)
        return
    print(f"commflock run of N {args.behavior} agents vs the bare skeleton, each a fresh process; "
          f"medians of {args.repeats}, interleaved")
    print(f"{'N':>5} {'launch s':>9} {'prelaunch':>9} {'spawn':>7} {'skeleton s':>10} {'ratio':>6}")
    for n in args.sizes:
        ours, base = [], []
        for _ in range(args.repeats):
            ours.append(cli_launch(n, args.behavior))
            base.append(skeleton_launch(n))
        m = {k: statistics.median(o[k] for o in ours) for k in ours[0]}
        b = statistics.median(base)
        print(f"{n:5d} {m['launch_s']:9.2f} {m['prelaunch_s']:9.2f} {m['spawn_s']:7.2f} {b:10.2f} "
              f"{m['launch_s'] / b:6.2f}", flush=True)
    print("launch: from the command's start until every agent's token is present (summary.json launch_s); "
          "prelaunch: until the launch proper began; spawn: from then until every agent was forked")
    print("ratio: launch / skeleton; target: 100 agents alive within 3 s")


if __name__ == "__main__":
    main()
