"""Commands that plan or launch swarms: run, validate, scenarios, reproduce, sweep."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from commflock.bus.errors import CommflockError
from commflock.bus.grow import growth_notes
from commflock.orchestrator.cli.progress import ProgressBar

__all__ = ["run_command", "validate_command", "scenarios_command", "reproduce_command", "sweep_command"]


def run_command(args: argparse.Namespace) -> int:
    """``commflock run [SCENARIO]``: run a swarm and print its closing lines; the run's exit status."""
    from commflock.orchestrator.runtime.run import RunOptions, command_started, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario

    started = command_started()
    written = resolve_scenario(args.scenario)
    scenario = written.with_overrides(seed=args.seed, agents=args.agents, duration_s=args.duration,
                                      mode="realtime" if args.realtime else None)
    if not args.quiet:
        for note in growth_notes(written, scenario):
            print(f"--agents {scenario.agent_count} grew {note}", file=sys.stderr)
    out = args.out or Path("runs") / scenario.name
    from commflock.bus.session import split_endpoints

    foxglove = None
    if args.foxglove is not None:
        from commflock.orchestrator.views.foxglove_live import check_free, parse_address

        foxglove = parse_address(args.foxglove, allow_remote=args.foxglove_allow_remote)
        check_free(*foxglove)

    result = run_scenario(scenario, RunOptions(out_dir=out, quiet=args.quiet,
                                               listen=split_endpoints(args.listen), run_name=args.run_name,
                                               remote_agents=_id_list(args.remote_agents, scenario.agent_count),
                                               pin_agents=not args.no_pin, started_at=started,
                                               foxglove=foxglove, count_acl_refusals=args.count_acl_refusals))
    s = result.summary
    print(f"run {result.run}: {s['ticks']} ticks, {s['sim_time_s']:.1f} s simulated in "
          f"{s['wall_time_s']:.1f} s (RTF {s['real_time_factor'] or 0:.2f}); agents alive "
          f"{s['agents']['alive_at_end']}/{s['agents']['total']}; contacts agent-agent "
          f"{s['collisions']['agent_agent']}, agent-obstacle {s['collisions']['agent_obstacle']}; "
          f"goal reached by {s['goal']['reached']}; outputs in {out}")
    for line in result.not_written:
        print(f"commflock: error: {line}: not written", file=sys.stderr)
    if s["log"]["truncated"]:  # the recorder died (or was killed): what it had not flushed is gone
        print(f"commflock: warning: {out / 'log.mcap'} is truncated ({s['log']['problem']}); the summary and "
              f"trajectories cover what it holds", file=sys.stderr)
    ended = result.ended
    if ended["reason"] not in ("completed", "interrupted"):
        print(f"commflock: error: run {result.run} ended early ({ended['reason']}) after tick {ended['ticks_done']} "
              f"of {ended['ticks_planned']}: {ended['detail']}", file=sys.stderr)
    return result.exit_status


def _id_list(text: str | None, n: int) -> tuple[int, ...]:
    """'4,5,10-12' -> (4, 5, 10, 11, 12), each checked against the number of agents."""
    if not text:
        return ()
    out: list[int] = []
    for part in text.split(","):
        part = part.strip()
        try:
            if "-" in part:
                lo, hi = (int(v) for v in part.split("-", 1))
                out.extend(range(lo, hi + 1))
            elif part:
                out.append(int(part))
        except ValueError:
            raise CommflockError(f"--remote-agents: {part!r} is not an id or a range like 4-7") from None
    bad = [i for i in out if not 0 <= i < n]
    if bad:
        raise CommflockError(f"--remote-agents: ids {bad} are not agents of this scenario (0..{n - 1})")
    return tuple(sorted(set(out)))


def validate_command(args: argparse.Namespace) -> int:
    """``commflock validate SCENARIO``: every check ``run`` makes, then what the scenario resolves to."""
    from commflock.bus.scenario import start_positions
    from commflock.orchestrator.scenarios import resolve_scenario
    from commflock.orchestrator.validation import validate_for_run

    written = resolve_scenario(args.scenario)
    scenario = written.with_overrides(seed=args.seed, agents=args.agents, duration_s=args.duration)
    validate_for_run(scenario)
    print(f"{scenario.source}: ok — scenario '{scenario.name}', {scenario.agent_count} agents in "
          f"{len(scenario.groups)} group(s), {scenario.ticks} ticks of {scenario.dt_s} s ({scenario.mode}), "
          f"{len(scenario.world.obstacles)} obstacle(s), seed {scenario.seed}")
    for note in growth_notes(written, scenario):
        print(f"--agents {scenario.agent_count} grew {note}")
    first = start_positions(scenario)[:3]
    print("first start positions:", json.dumps([[round(x, 3), round(y, 3)] for x, y in first]))
    return 0


def scenarios_command(args: argparse.Namespace) -> int:
    """``commflock scenarios``: the built-in scenarios, one line each."""
    from commflock.orchestrator.scenarios import DEFAULT_SCENARIO, builtin_descriptions

    for name, text in builtin_descriptions().items():
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name:14s} {text}{mark}")
    return 0


def reproduce_command(args: argparse.Namespace) -> int:
    """``commflock reproduce IDS --out DIR``: reproduce thesis results and print each verdict."""
    from commflock.orchestrator.experiments.reproduce import registry, run_reproduction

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
    with ProgressBar("reproducing") as tick:
        for rid in ids:
            result = run_reproduction(reg[rid], args.out)
            print(f"{rid:12s} {reg[rid].verdict(result)} [{reg[rid].ran_as}]: {result.note}")
            tick(len(ids))
    from commflock.orchestrator.experiments.report import write_report

    if args.ids == ["all"]:
        write_report(reg, args.out)
    return 1 if failed else 0


def sweep_command(args: argparse.Namespace) -> int:
    """``commflock sweep SCENARIO``: runs over seeds and settings, one table (exit 1 if a run failed)."""
    from rich.console import Console
    from rich.table import Table

    from commflock.orchestrator.scenarios import scenario_table
    from commflock.orchestrator.experiments.sweep import parse_setting, plan_sweep, run_sweep
    from commflock.orchestrator.experiments.sweep_table import sweep_summary, summary_line, table_cells, table_header, write_sweep

    settings = [parse_setting(text) for text in args.set]
    table, source = scenario_table(args.scenario)
    runs = plan_sweep(table, source, args.seeds, settings)
    keys = [s.key for s in settings]
    command = " ".join(["commflock sweep", args.scenario, "--seeds", *map(str, args.seeds),
                        *(f"--set {t}" for t in args.set), "--out", str(args.out)])
    meta = {"scenario": runs[0].scenario.name, "source": source, "command": command, "seeds": list(args.seeds),
            "settings": {s.key: list(s.values) for s in settings}}

    done: list[dict] = []

    def on_run(i: int, row: dict) -> None:
        cells = dict(zip(table_header(keys), table_cells(row, keys)))
        text = ", ".join(f"{k} {v}" for k, v in list(cells.items())[2 + len(keys):] if v)
        print(f"[{i + 1}/{len(runs)}] {row['label']}: {text}", flush=True)
        done.append(row)
        write_sweep(args.out, meta, done)  # a sweep stopped half-way keeps the table of its finished runs

    rows, interrupted = run_sweep(runs, args.out, on_run=on_run)
    written = write_sweep(args.out, meta, rows)
    out = Table(title=f"sweep of {meta['scenario']}")
    for name in table_header(keys):
        out.add_column(name)
    for row in rows:
        out.add_row(*table_cells(row, keys))
    console = Console()
    if not console.is_terminal:  # a file or a pipe: the whole table, not squeezed into 80 columns
        console = Console(width=240)
    console.print(out)
    summary = sweep_summary(rows)
    console.print(summary_line(summary), highlight=False)
    print(f"wrote {', '.join(map(str, written))}")
    if interrupted:
        return 130
    return 1 if summary["failed"] else 0
