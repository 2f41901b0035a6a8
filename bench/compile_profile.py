"""Where compiling the flocking kernels spends its CPU: per numba dispatcher, and per half.

Run in a fresh process with an empty numba cache, on one core so that the warm-up
compiles everything itself (it forks no helper there):

    NUMBA_CACHE_DIR=$(mktemp -d) taskset -c 0 python bench/compile_profile.py --top 40

It prints the CPU [s] of each dispatcher's compilation, exclusive of the compilations
nested in it (a kernel's callees, numba's own implementations of the numpy functions it
calls) and inclusive, from numba's ``numba:compile`` events. ``--halves`` instead times
the warm-up's parts one by one (``_warm_cells``, ``_warm_rest``, ``_warm_open_step``),
each in a fresh process over one shared empty cache: the two halves the fork server
compiles side by side, and what it compiles after them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections import defaultdict

KERNELS = "commflock.agents.flocking.kernels"
PARTS = ("_warm_cells", "_warm_rest", "_warm_open_step")


def per_dispatcher(top: int) -> None:
    """Import the kernels (which compiles them) and print the CPU of each dispatcher [s]."""
    from numba.core import event

    stack: list[list[float]] = []  # [start, CPU of nested compiles] per open compile
    exclusive: dict[str, float] = defaultdict(float)
    inclusive: dict[str, float] = defaultdict(float)

    class Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            stack.append([time.process_time(), 0.0])

        def on_end(self, ev: event.Event) -> None:
            start, nested = stack.pop()
            func = ev.data["dispatcher"].py_func
            name = f"{func.__module__.rsplit('.', 1)[-1]}.{func.__name__}"
            spent = time.process_time() - start
            inclusive[name] += spent
            exclusive[name] += spent - nested
            if stack:
                stack[-1][1] += spent

    event.register("numba:compile", Listener())
    start = time.process_time()
    __import__(KERNELS)
    print(f"compile CPU {time.process_time() - start:.2f} s")
    print("exclusive inclusive dispatcher [s]")
    for name, spent in sorted(exclusive.items(), key=lambda kv: -kv[1])[:top]:
        print(f"{spent:9.2f} {inclusive[name]:9.2f} {name}")
    own = sum(v for k, v in exclusive.items() if not k.startswith("kernels."))
    print(f"numba's own implementations: {own:.2f} s")


def one_part(part: str) -> None:
    """Run one warm-up part of the kernels' module, executed without its ``warm_up()``."""
    import importlib.util
    import types

    import numba  # noqa: F401  (imported before the clock starts)

    path = importlib.util.find_spec(KERNELS).origin
    with open(path) as f:
        source = f.read().replace("\nwarm_up()\n", "\n")
    module = types.ModuleType(KERNELS)
    module.__file__ = path
    sys.modules[KERNELS] = module
    exec(compile(source, path, "exec"), module.__dict__)
    start = time.process_time()
    getattr(module, part)()
    print(f"{part}: {time.process_time() - start:.2f} s CPU")


def halves() -> None:
    """Each part in its own process, in order, over one empty cache."""
    env = dict(os.environ, NUMBA_CACHE_DIR=tempfile.mkdtemp(prefix="commflock-numba-"))
    for part in PARTS:
        subprocess.run([sys.executable, __file__, "--part", part], env=env, check=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--top", type=int, default=40, help="dispatchers to list")
    parser.add_argument("--halves", action="store_true", help="time the warm-up's parts instead")
    parser.add_argument("--part", choices=PARTS, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.part:
        one_part(args.part)
    elif args.halves:
        halves()
    else:
        per_dispatcher(args.top)


if __name__ == "__main__":
    main()
