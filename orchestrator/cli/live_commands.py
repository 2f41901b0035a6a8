"""Commands that act on a live run: the faults (kill, term, freeze, thaw, restart), ps, watch, steer."""

from __future__ import annotations

import argparse

from commflock.bus.errors import CommflockError

__all__ = ["fault_command", "ps_command", "watch_command", "steer_command"]


def fault_command(args: argparse.Namespace) -> int:
    """``commflock kill|term|freeze|thaw|restart RUN TARGET``: ask the run's orchestrator to apply the fault now."""
    from commflock.orchestrator.runtime.live import send_fault

    send_fault(args.run, args.action, args.target)
    print(f"asked run {args.run} to {args.action} {args.target}")
    return 0


def ps_command(args: argparse.Namespace) -> int:
    """``commflock ps``: the live runs of this user, their router endpoints and current pids."""
    from commflock.orchestrator.runtime.live import list_runs

    runs = list_runs()
    if not runs:
        print("no live runs")
    for info in runs:
        print(f"{info['run']}  router {', '.join(info['endpoints'])}  out {info['out_dir']}")
        for name, pid in sorted(info["pids"].items()):
            print(f"    {name:12s} pid {pid}" if pid is not None else f"    {name:12s} not running")
    return 0



def watch_command(args: argparse.Namespace) -> int:
    """``commflock watch RUN``: draw a live run until it ends (exit 130 if interrupted)."""
    from commflock.bus.session import split_endpoints
    from commflock.orchestrator.views.watch import WatchOptions, watch_run

    if not args.interval > 0:
        raise CommflockError(f"--interval must be > 0 seconds, got {args.interval}")
    result = watch_run(args.run, WatchOptions(out_dir=args.out, interval_s=args.interval, once=args.once,
                                              connect=split_endpoints(args.connect), scenario=args.scenario))
    where = f"; last frame in {result.png}" if result.png else ""
    print(f"watch {args.run}: {result.frames} frame(s), last tick {result.last_tick}, "
          f"{result.rejected} payload(s) rejected; {result.reason}{where}")
    return 130 if result.reason == "interrupted" else 0



def steer_command(args: argparse.Namespace) -> int:
    """``commflock steer RUN ALPHA``: set a running formation's heading [rad, or degrees with --degrees]."""
    import math

    from commflock.orchestrator.runtime.live import send_heading

    alpha = math.radians(args.alpha) if args.degrees else args.alpha
    send_heading(args.run, alpha)
    print(f"run {args.run}: formation heading set to {alpha:.4f} rad")
    return 0
