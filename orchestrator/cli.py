"""The ``commflock`` command line. Argument parsing lives here and only here."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from bus.errors import CommflockError

__all__ = ["main", "build_parser"]

EPILOG_RUN = """examples:
  commflock run                          # the default scenario, outputs in runs/<scenario>
  commflock run crossing --out /tmp/x    # a built-in scenario by name
  commflock run my.toml --seed 3 --agents 30 --duration 60
"""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="commflock",
        description="Swarm runtime and simulator: every robot its own process over zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("run", help="run a scenario with a real swarm of processes",
                       description="Launch the world, the agents (and radio) as OS processes over zenoh, "
                                   "record every message to DIR/log.mcap and write DIR/summary.json and "
                                   "DIR/trajectories.csv.",
                       epilog=EPILOG_RUN, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", nargs="?", help="a scenario file or built-in name (default: the default scenario)")
    p.add_argument("--out", type=Path, help="output folder (default: runs/<scenario>)")
    p.add_argument("--seed", type=int, help="override the scenario's seed")
    p.add_argument("--agents", type=int, help="override the number of agents (groups scale)")
    p.add_argument("--duration", type=float, help="override the duration [s of simulated time]")
    p.add_argument("--realtime", action="store_true", help="pace ticks to the wall clock instead of lock-step")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.add_argument("--listen", action="append", help="router listen endpoint (default: a free loopback port)")
    p.add_argument("--run-name", help="the run's name on the bus (default: <scenario>-<random>)")

    p = sub.add_parser("validate", help="check a scenario file and print what it resolves to",
                       description="Validate a scenario; errors name the field and the problem.",
                       epilog="example:\n  commflock validate scenarios/crossing.toml",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario")

    sub.add_parser("scenarios", help="list the built-in scenarios",
                   description="List the built-in scenarios with one line each.",
                   epilog="example:\n  commflock scenarios", formatter_class=argparse.RawDescriptionHelpFormatter)

    p = sub.add_parser("reproduce", help="reproduce figures and propositions of the thesis",
                       description="Run registered reproductions; each writes DIR/<ID>.png, DIR/<ID>.json "
                                   "and, with a time series, DIR/<ID>.csv.",
                       epilog="examples:\n  commflock reproduce --list\n  commflock reproduce fig2.7 fig3.9 --out out\n"
                              "  commflock reproduce all --out out",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ids", nargs="*", help="reproduction ids, or 'all'")
    p.add_argument("--out", type=Path, default=Path("reproductions"), help="output folder")
    p.add_argument("--list", action="store_true", help="list the registered reproductions")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return _COMMANDS[args.command](args)
    except CommflockError as exc:
        print(f"commflock: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("commflock: interrupted", file=sys.stderr)
        return 130


def _cmd_run(args: argparse.Namespace) -> int:
    from orchestrator.run import RunOptions, run_scenario
    from orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(args.scenario).with_overrides(
        seed=args.seed, agents=args.agents, duration_s=args.duration,
        mode="realtime" if args.realtime else None,
    )
    out = args.out or Path("runs") / scenario.name
    from bus.session import split_endpoints

    result = run_scenario(scenario, RunOptions(out_dir=out, quiet=args.quiet,
                                               listen=split_endpoints(args.listen), run_name=args.run_name))
    s = result.summary
    print(f"run {result.run}: {s['ticks']} ticks, {s['sim_time_s']:.1f} s simulated in "
          f"{s['wall_time_s']:.1f} s (RTF {s['real_time_factor'] or 0:.2f}); agents alive "
          f"{s['agents']['alive_at_end']}/{s['agents']['total']}; contacts agent-agent "
          f"{s['collisions']['agent_agent']}, agent-obstacle {s['collisions']['agent_obstacle']}; "
          f"goal reached by {s['goal']['reached']}; outputs in {out}")
    return 130 if result.interrupted else 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from bus.scenario import start_positions
    from orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(args.scenario)
    print(f"{scenario.source}: ok — scenario '{scenario.name}', {scenario.agent_count} agents in "
          f"{len(scenario.groups)} group(s), {scenario.ticks} ticks of {scenario.dt_s} s ({scenario.mode}), "
          f"{len(scenario.world.obstacles)} obstacle(s), seed {scenario.seed}")
    first = start_positions(scenario)[:3]
    print("first start positions:", json.dumps([[round(x, 3), round(y, 3)] for x, y in first]))
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from orchestrator.scenarios import DEFAULT_SCENARIO, builtin_descriptions

    for name, text in builtin_descriptions().items():
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name:14s} {text}{mark}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from orchestrator.reproduce import registry, run_reproduction

    reg = registry()
    if args.list or not args.ids:
        for rid, rep in reg.items():
            print(f"{rid:12s} {rep.title}")
        return 0
    ids = list(reg) if args.ids == ["all"] else args.ids
    unknown = [i for i in ids if i not in reg]
    if unknown:
        raise CommflockError(f"unknown reproduction(s) {', '.join(unknown)}; see 'commflock reproduce --list'")
    failed = 0
    for rid in ids:
        result = run_reproduction(reg[rid], args.out)
        print(f"{rid:12s} {result.verdict:10s} {result.note}")
    from orchestrator.report import write_report

    if args.ids == ["all"]:
        write_report(reg, args.out)
    return 1 if failed else 0


_COMMANDS = {
    "run": _cmd_run,
    "validate": _cmd_validate,
    "scenarios": _cmd_scenarios,
    "reproduce": _cmd_reproduce,
}


if __name__ == "__main__":
    sys.exit(main())
