"""Commands that read a log: inspect, summarize, replay, render, export."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from commflock.orchestrator.cli.progress import ProgressBar

__all__ = ["inspect_command", "summarize_command", "replay_command", "render_command", "export_command",
           "export_ros_and_tables"]


def inspect_command(args: argparse.Namespace) -> int:
    """``commflock inspect LOG``: what a log holds; exit 1 if it has corrupt chunks."""
    from commflock.orchestrator.logs.inspect_log import format_inspection, inspect_log

    info = inspect_log(args.log)
    print(json.dumps(info, indent=2) if args.json else format_inspection(info))
    return 1 if info["corrupt_chunks"] else 0  # the rest was read, but the file is damaged


def summarize_command(args: argparse.Namespace) -> int:
    """``commflock summarize LOG``: rebuild summary.json and trajectories.csv from the log."""
    from commflock.orchestrator.logs.summary import rebuild_outputs

    summary = rebuild_outputs(args.log, args.out)
    out = args.out if args.out is not None else args.log.parent
    state = summary["rebuilt_from_log"]
    notes = [note for note, bad in (("log truncated", state["truncated"]),
                                    (f"{len(state['corrupt_chunks'])} corrupt chunk(s) left out",
                                     state["corrupt_chunks"])) if bad]
    print(f"wrote {out / 'summary.json'} and {out / 'trajectories.csv'}: {summary['ticks']} ticks"
          + (f" ({'; '.join(notes)})" if notes else ""))
    return 0


def replay_command(args: argparse.Namespace) -> int:
    """``commflock replay LOG``: republish a log, or with ``--check`` re-execute every process.

    Exit 1 when a re-executed process differs from the log.
    """
    from commflock.bus.session import BusConfig, free_loopback_endpoint, split_endpoints, zenoh_config
    from commflock.orchestrator.logs.replay import check_log, replay_log

    if args.check:
        report = check_log(args.log)
        for m in report.mismatches:
            print(f"{m.role} {m.agent}: first mismatch at tick {m.k} in {m.what}: recorded {m.recorded!r}, "
                  f"recomputed {m.recomputed!r}")
        for span in report.skipped:
            print(f"not re-executed: {span}")
        verdict = "ok" if report.ok else "MISMATCH"
        lost = f", {report.lost} status(es) lost in transport (steps placed from the senses)" if report.lost else ""
        cut = f"; the log is truncated ({report.truncated}): its end was not checked" if report.truncated else ""
        print(f"replay check {verdict}: {report.steps} steps of {report.agents} agents, "
              f"{report.world_ticks} world ticks ({report.world_incarnations} process(es)) and "
              f"{report.radio_ticks} radio ticks ({report.radio_incarnations} process(es)) re-executed, "
              f"{len(report.mismatches)} process(es) differ{lost}{cut}")
        return 0 if report.ok else 1
    import zenoh

    connect = split_endpoints(args.connect)
    if connect:
        conf = BusConfig(mode="client", connect=connect)
    else:
        listen = split_endpoints(args.listen) or (free_loopback_endpoint(),)
        conf = BusConfig(mode="router", listen=listen)
        print(f"replaying on router {', '.join(listen)}", file=sys.stderr)
    server = _replay_server(args) if args.foxglove is not None else None
    try:
        with zenoh.open(zenoh_config(conf)) as session:
            subs = []
            if server is not None:
                from commflock.orchestrator.views.foxglove_live import subscribe

                subs = subscribe(session, "*", server, replay=True)  # the replay's own puts reach its own subscribers
                print(f"foxglove: replay live on {server.url}; it starts when a client subscribes",
                      file=sys.stderr, flush=True)
                server.serve_until(server.channels.subscribed, poll_s=0.1)
            sent = replay_log(args.log, rate=args.rate, start_s=args.start, end_s=args.end, pattern=args.keys,
                              session=session)
            for sub in subs:
                sub.undeclare()
    finally:
        if server is not None:
            server.stop()
    print(f"replayed {sent} messages")
    return 0


def _replay_server(args: argparse.Namespace):
    """The Foxglove server of ``replay --foxglove``, for the scenario the log carries."""
    from commflock.bus.errors import CommflockError
    from commflock.bus.log import read_log
    from commflock.bus.scenario import scenario_from_dict
    from commflock.orchestrator.views.foxglove_live import LiveServer, parse_address

    host, port = parse_address(args.foxglove, allow_remote=args.foxglove_allow_remote)
    text = read_log(args.log).metadata.get("scenario_json")
    if not text:
        raise CommflockError(f"{args.log}: the log does not carry its scenario; --foxglove cannot draw the map")
    return LiveServer(scenario_from_dict(json.loads(text)), host, port, name=f"commflock replay {args.log.name}")


def render_command(args: argparse.Namespace) -> int:
    """``commflock render LOG --out FILE``: a picture or an animation of the run, and optional plots."""
    from commflock.orchestrator.views.render import render_log

    with ProgressBar("rendering", quiet=args.out.suffix.lower() == ".png") as tick:
        out = render_log(args.log, args.out, nav=_navigation_for(args.log), max_frames=args.max_frames,
                         radio=args.radio, progress=tick)
    print(f"wrote {out}")
    if args.plots:
        from commflock.orchestrator.views.plots import write_plots

        series = [s.strip() for s in args.plots.split(",") if s.strip()]
        for path in write_plots(args.log, args.out.parent, series):
            print(f"wrote {path}")
    return 0



def _navigation_for(log: Path):
    """The run's navigation function for contours, if its scenario has a goal and flocking exists."""
    try:
        from commflock.orchestrator.views.navigation import navigation_for_log
    except ImportError:
        return None
    return navigation_for_log(log)


def export_command(args: argparse.Namespace) -> int:
    """``commflock export LOG --foxglove OUT``: the run as a Foxglove scene in MCAP
    (and/or ``--rosbag2 DIR``, ``--parquet DIR``, ``--csv DIR``: :func:`export_ros_and_tables`)."""
    from commflock.orchestrator.views.foxglove import export_foxglove

    if args.foxglove is None:
        return export_ros_and_tables(args)

    result = export_foxglove(args.log, args.foxglove)
    per_agent = sum(n for t, n in result.messages.items() if t.startswith("/plots/agent/"))
    fixed = ", ".join(f"{t} ({n})" for t, n in result.messages.items() if not t.startswith("/plots/agent/"))
    print(f"wrote {result.out}: {result.ticks} ticks of {result.agents} agents on {fixed} and "
          f"/plots/agent/<i>/{{status,link}} ({per_agent})")
    return export_ros_and_tables(args)


def export_ros_and_tables(args: argparse.Namespace) -> int:
    """``commflock export LOG --rosbag2 DIR --parquet DIR --csv DIR``: whichever are given."""
    from commflock.bus.errors import CommflockError

    if args.foxglove is None and args.rosbag2 is None and args.parquet is None and args.csv is None:
        raise CommflockError("export: say what to write: --foxglove OUT.mcap, --rosbag2 DIR, --parquet DIR "
                             "or --csv DIR")
    if args.rosbag2 is not None:
        from commflock.orchestrator.export.rosbag import export_rosbag2

        bag = export_rosbag2(args.log, args.rosbag2)
        print(f"wrote the ROS 2 bag {bag.out}: {bag.ticks} ticks of {bag.agents} agents, "
              f"{sum(bag.messages.values())} messages on {len(bag.messages)} topics")
    from commflock.orchestrator.export.tables import export_tables

    for fmt, folder in (("parquet", args.parquet), ("csv", args.csv)):
        if folder is not None:
            files = export_tables(args.log, folder, fmt)
            print(f"wrote {len(files)} {fmt} tables into {folder}: {', '.join(files)}")
    return 0
