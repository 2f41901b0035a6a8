"""The ``commflock`` command line. Argument parsing lives here and only here."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Sequence

from commflock.bus.errors import CommflockError

__all__ = ["main", "build_parser"]

EPILOG_RUN = """examples:
  commflock run                          # the default scenario, outputs in runs/<scenario>
  commflock run crossing --out /tmp/x    # a built-in scenario by name
  commflock run my.toml --seed 3 --agents 30 --duration 60
"""


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line: the command, the problem, where to read more."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def _endpoints(text: str) -> str:
    """An option's comma-separated zenoh endpoints, each checked (argparse type)."""
    from commflock.bus.session import check_endpoint

    for part in (p.strip() for p in text.split(",")):
        if part:
            try:
                check_endpoint(part)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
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
    p.add_argument("--listen", action="append", type=_endpoints, help="router listen endpoint (default: a free loopback port)")
    p.add_argument("--run-name", help="the run's name on the bus (default: <scenario>-<random>)")
    p.add_argument("--remote-agents", help="agent ids (e.g. '4,5' or '10-19') that join from elsewhere with "
                                           "'commflock agent' instead of being spawned here")
    p.add_argument("--no-pin", action="store_true",
                   help="let the scheduler move agent processes between CPUs (default: each agent is kept on "
                        "one CPU, round-robin, which makes big swarms faster on few cores)")

    p = sub.add_parser("validate", help="check a scenario file and print what it resolves to",
                       description="Run every check 'commflock run' runs before it starts anything (and build "
                                   "what the behaviors prepare, e.g. navigation functions, into their cache); "
                                   "errors name the file, the field and the problem.",
                       epilog="examples:\n  commflock validate scenarios/crossing.toml\n"
                              "  commflock validate fig4.7 --agents 50 --seed 3",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario")
    p.add_argument("--seed", type=int, help="override the scenario's seed, as 'run --seed'")
    p.add_argument("--agents", type=int, help="override the number of agents, as 'run --agents'")
    p.add_argument("--duration", type=float, help="override the duration [s of simulated time], as 'run --duration'")

    sub.add_parser("scenarios", help="list the built-in scenarios",
                   description="List the built-in scenarios with one line each.",
                   epilog="example:\n  commflock scenarios", formatter_class=argparse.RawDescriptionHelpFormatter)

    for action, text in (("kill", "SIGKILL"), ("term", "SIGTERM"), ("freeze", "SIGSTOP"), ("thaw", "SIGCONT"),
                         ("restart", "kill if running, then start again under the same id")):
        p = sub.add_parser(action, help=f"{action} a process of a live run ({text})",
                           description=f"Ask a live run's orchestrator to {action} TARGET now ({text}); the fault "
                                       "is recorded in the run's events and summary like a planned one.",
                           epilog=f"example:\n  commflock {action} crossing-1a2b3c agent/3",
                           formatter_class=argparse.RawDescriptionHelpFormatter)
        p.add_argument("run", help="the run's name (see 'commflock ps')")
        p.add_argument("target", help="agent/<id>, world, radio or recorder")
        p.set_defaults(action=action)

    p = sub.add_parser("inspect", help="what a log holds: duration, ticks, keys, events, losses",
                       description="Summarise a log like 'ros2 bag info'; a log cut short by a crash is read up "
                                   "to its last complete chunk and flagged as truncated.",
                       epilog="example:\n  commflock inspect runs/crossing/log.mcap --json",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path)
    p.add_argument("--json", action="store_true", help="machine-readable output")

    p = sub.add_parser("summarize", help="rebuild summary.json and trajectories.csv from a log",
                       description="Compute a run's summary.json and trajectories.csv from its log alone, e.g. "
                                   "after the orchestrator was killed. A truncated log is read up to its last "
                                   "complete chunk; corrupt chunks are left out and named in the summary.",
                       epilog="example:\n  commflock summarize runs/fig4.7/log.mcap --out /tmp/fig4.7",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path)
    p.add_argument("--out", type=Path, default=None, help="output folder (default: the log's folder)")

    p = sub.add_parser("replay", help="republish a log on zenoh, or --check it by re-executing every process",
                       description="Republish the recorded messages with their original timing scaled by "
                                   "--rate, on a router of its own (or --connect); with --check, re-execute "
                                   "every agent's step, the world (each restarted world from its first state) and the "
                                   "radio from their recorded inputs and compare their messages bit for bit.",
                       epilog="examples:\n  commflock replay runs/crossing/log.mcap --rate 4\n"
                              "  commflock replay runs/crossing/log.mcap --check",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path)
    p.add_argument("--check", action="store_true", help="re-execute and compare instead of publishing")
    p.add_argument("--rate", type=_positive_float, default=1.0, help="speed-up factor (default 1)")
    p.add_argument("--start", type=float, help="start at this many seconds into the log")
    p.add_argument("--end", type=float, help="stop at this many seconds into the log")
    p.add_argument("--keys", help="only keys matching this pattern, e.g. 'commflock/*/world/state'")
    p.add_argument("--listen", action="append", type=_endpoints, help="router endpoint to publish on (default: free loopback port)")
    p.add_argument("--connect", action="append", type=_endpoints, help="publish through an existing router instead")

    p = sub.add_parser("render", help="draw a run: final state (.png) or an animation (.gif, .mp4)",
                       description="Draw obstacles, navigation-function contours, bodies, safe regions, "
                                   "waypoints, the goal and killed agents from a log.",
                       epilog="examples:\n  commflock render runs/fig4.7/log.mcap --out fig.png\n"
                              "  commflock render runs/fig4.7/log.mcap --out run.gif",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path)
    p.add_argument("--out", type=Path, required=True, help="output file: .png, .gif or .mp4")
    p.add_argument("--max-frames", type=int, default=300, help="most animation frames")
    p.add_argument("--radio", action="store_true", help="shade the received power around the base stations")
    p.add_argument("--plots", help="also write time series as PNGs beside OUT: a comma list of "
                                   "buffer,lag,mode,rssi,distances")

    p = sub.add_parser("export", help="convert a log for other tools: --foxglove writes a Foxglove scene",
                       description="Write the run recorded in LOG as a Foxglove 3D/2D scene: an MCAP file of "
                                   "foxglove.SceneUpdate messages (JSON, with Foxglove's JSON schemas) on "
                                   "/scene/obstacles, /scene/goal, /scene/bodies and /scene/regions, stamped "
                                   "with the simulated time of each tick. Open it in Foxglove Studio and add "
                                   "a 3D panel.",
                       epilog="example:\n  commflock export runs/crossing/log.mcap --foxglove crossing-scene.mcap",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="a run's log.mcap")
    p.add_argument("--foxglove", type=Path, required=True, metavar="OUT.mcap",
                   help="write the Foxglove scene to this .mcap file")

    p = sub.add_parser("watch", help="watch a live run: a window, or a self-refreshing PNG and HTML page",
                       description="Subscribe to a live run's world/state and agent statuses and redraw the "
                                   "bodies, safe regions and waypoints: in a window when a display is "
                                   "available, else DIR/watch.png (re-rendered at most every --interval "
                                   "seconds) and DIR/watch.html, a page that reloads itself. Ends when the "
                                   "run ends or on Ctrl-C.",
                       epilog="examples:\n  commflock watch crossing-1a2b3c --scenario crossing\n"
                              "  commflock watch crossing-1a2b3c --once --out /tmp/look\n"
                              "  commflock watch field-1a2b3c --connect tcp/10.0.0.5:7447 --out watch",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="the run's name (see 'commflock ps')")
    p.add_argument("--out", type=Path, metavar="DIR",
                   help="folder for watch.png and watch.html (default: the run's output folder + /watch; with "
                        "--connect to a run not listed here, ./watch-RUN)")
    p.add_argument("--interval", type=float, default=1.0, metavar="S",
                   help="shortest time between redraws [s] (default 1)")
    p.add_argument("--once", action="store_true", help="write one frame after the first state arrives, then exit")
    p.add_argument("--connect", action="append", type=_endpoints, metavar="ENDPOINT",
                   help="the run's router endpoint (skips the lookup of live runs)")
    p.add_argument("--scenario", metavar="NAME_OR_FILE",
                   help="the run's scenario (file or built-in name) to draw the map and body shapes; without it "
                        "bodies are dots on a plain axis")

    p = sub.add_parser("router", help="run a standalone zenoh router (a 'site' for agents on other machines)",
                       description="Run a zenoh router until Ctrl-C. Agents on this machine connect to it with "
                                   "'commflock agent --connect'; --connect links it to another site's router. "
                                   "TLS, logins and access control: see docs/security.md.",
                       epilog="examples:\n  commflock router --listen tcp/127.0.0.1:7448 --connect tcp/127.0.0.1:7447\n"
                              "  commflock router --listen tls/0.0.0.0:7448 --connect tls/site-a.lan:7447 "
                              "--tls-ca ca.pem --tls-cert site-b.pem --tls-key site-b.key --usrpwd-dict usrpwd.txt "
                              "--acl-run field-1 --acl-agents 4,5 --acl-routers site-a",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--listen", action="append", type=_endpoints, required=True, help="endpoint to listen on")
    p.add_argument("--connect", action="append", type=_endpoints, help="another router to link to")
    _add_security_args(p, router=True)

    p = sub.add_parser("agent", help="run one agent that joins a run from another machine",
                       description="Run one agent process in the foreground, connected to a router, as part of a "
                                   "run started with 'commflock run --remote-agents'.",
                       epilog="example:\n  commflock agent --connect tcp/10.0.0.5:7447 --run field-1a2b3c --id 4 "
                              "--scenario fig4.7",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", action="append", type=_endpoints, required=True, help="router endpoint")
    p.add_argument("--run", required=True, help="the run's name")
    p.add_argument("--id", type=int, required=True, help="this agent's id")
    p.add_argument("--scenario", required=True, help="the run's scenario (file or built-in name)")
    p.add_argument("--seed", type=int)
    p.add_argument("--agents", type=int)
    _add_security_args(p, router=False)

    p = sub.add_parser("security-init", help="write a throwaway CA, certificates and passwords for a first try",
                       description="Write DIR/ca.pem, a certificate and key per site and agent, DIR/passwords/<name> "
                                   "and DIR/usrpwd.txt, for the TLS + login + access-control setup of "
                                   "docs/security.md. For production, use your own CA.",
                       epilog="example:\n  commflock security-init secrets --agents 4,5 --sites site-a,site-b "
                              "--hosts localhost,127.0.0.1",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("dir", type=Path)
    p.add_argument("--agents", required=True, help="agent ids, e.g. 4,5 or 10-19")
    p.add_argument("--sites", default="site-a,site-b", help="router names (certificate common names)")
    p.add_argument("--hosts", default="localhost,127.0.0.1",
                   help="host names / addresses the routers are reached at (in every certificate)")
    p.add_argument("--days", type=int, default=30, help="certificate validity (default 30)")

    p = sub.add_parser("steer", help="steer a running formation: set the heading of its linear weight",
                       description="Publish the heading alpha of the linear weight (4.14) to a live run; every "
                                   "agent with the formation behavior and weight 'linear' follows it from its "
                                   "next step.",
                       epilog="example:\n  commflock steer fig4-14-1a2b3c 90 --degrees",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run")
    p.add_argument("alpha", type=float, help="heading (radians, or degrees with --degrees)")
    p.add_argument("--degrees", action="store_true")

    sub.add_parser("ps", help="list the live runs on this machine and their processes",
                   description="List live runs with their router endpoints and process ids.",
                   epilog="example:\n  commflock ps", formatter_class=argparse.RawDescriptionHelpFormatter)

    p = sub.add_parser("reproduce", help="reproduce figures and propositions of the thesis",
                       description="Run registered reproductions; each writes DIR/<ID>.png, DIR/<ID>.json "
                                   "and, with a time series, DIR/<ID>.csv.",
                       epilog="examples:\n  commflock reproduce --list\n  commflock reproduce fig2.7 fig3.9 --out out\n"
                              "  commflock reproduce all --out out",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("ids", nargs="*", help="reproduction ids, or 'all'")
    p.add_argument("--out", type=Path, default=Path("reproductions"), help="output folder")
    p.add_argument("--list", action="store_true", help="list the registered reproductions")

    p = sub.add_parser("sweep", help="run a scenario over seeds and swept parameter values, one table",
                       description="Run SCENARIO once per seed and per combination of --set values (the cross "
                                   "product), one after the other, each into DIR/<label>/ (log.mcap, "
                                   "summary.json); then write DIR/sweep.json and DIR/sweep.md: contacts (the "
                                   "world's count), footprints outside their safe regions, goal time, agents at "
                                   "the goal, real-time factor. Exit status 0 when every run completed, "
                                   "contacts or not; 1 when a run failed.",
                       epilog="examples:\n  commflock sweep fig4.20 --seeds 1 2 3 4 5 --out sweeps/fig4.20\n"
                              "  commflock sweep fig4.16 --seeds 1 2 3 --set reverse_budget=4,8,12 --out sw\n"
                              "  commflock sweep fig4.20 --seeds 1 2 3 --set groups.start.jitter_m=2 --out sw  # vary the starts",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("scenario", help="a scenario file or built-in name")
    p.add_argument("--seeds", type=int, nargs="+", required=True, metavar="SEED", help="the seeds to run")
    p.add_argument("--set", action="append", default=[], metavar="KEY=V1,V2",
                   help="sweep KEY over the values (TOML values): a params key of the groups "
                        "(reverse_budget=4,8,12); groups.PATH for a field of every group (groups.start.jitter_m=1, "
                        "groups.params.KEY where the scenario does not set it); or a scenario field, dotted for "
                        "tables (duration_s=60, world.ground_noise.position_std=0.02); repeat for a cross product")
    p.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    return parser


def _add_security_args(p: argparse.ArgumentParser, *, router: bool) -> None:
    g = p.add_argument_group("security (docs/security.md; all off by default)")
    g.add_argument("--tls-ca", type=Path, metavar="FILE",
                   help="CA certificate that signed the other side's certificate" +
                        (" (a router with tls/ --listen then requires client certificates: mTLS)" if router else ""))
    g.add_argument("--tls-cert", type=Path, metavar="FILE", help="this node's certificate (PEM)")
    g.add_argument("--tls-key", type=Path, metavar="FILE", help="this node's private key (PEM)")
    g.add_argument("--user", metavar="NAME", help="login user name" + (" towards the router it connects to" if router
                                                                      else " (agent-<id> for the access control)"))
    g.add_argument("--password-file", type=Path, metavar="FILE", help="file with the password on its first line")
    if router:
        g.add_argument("--usrpwd-dict", type=Path, metavar="FILE", help="admit only the user:password lines of FILE")
        g.add_argument("--acl-run", metavar="RUN", help="enforce the run's access control: each agent publishes "
                                                        "only on its own keys")
        g.add_argument("--acl-agents", metavar="IDS", help="the agents that connect to this router, e.g. 4,5 or 10-19")
        g.add_argument("--acl-routers", metavar="NAMES",
                       help="certificate common names of the linked routers (other sites), e.g. site-a")
        g.add_argument("--acl-match", choices=("username", "cert", "both"), default="username",
                       help="recognise agents by login user name (default), certificate common name, or both")


def _security_options(args: argparse.Namespace):
    from commflock.orchestrator.runtime.security_options import SecurityOptions, parse_ids, parse_names

    return SecurityOptions(
        tls_ca=args.tls_ca, tls_cert=args.tls_cert, tls_key=args.tls_key, user=args.user,
        password_file=args.password_file, usrpwd_dict=getattr(args, "usrpwd_dict", None),
        acl_run=getattr(args, "acl_run", None), acl_agents=parse_ids(getattr(args, "acl_agents", None)),
        acl_routers=parse_names(getattr(args, "acl_routers", None)), acl_match=getattr(args, "acl_match", "username"))


def _report_security(setup) -> None:
    for line in setup.summary:
        print(f"security: {line}", flush=True)
    for line in setup.warnings:
        print(f"commflock: warning: {line}", file=sys.stderr, flush=True)


#: Commands that launch swarms: they start the fork server first thing, so its
#: imports (about a second) run on the other core while this process imports the rest.
_SWARM_COMMANDS = frozenset({"run", "reproduce", "sweep"})


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    if args.command in _SWARM_COMMANDS:
        from commflock.orchestrator.runtime.launcher import warm_up

        warm_up()
    try:
        return _COMMANDS[args.command](args)
    except CommflockError as exc:
        print(f"commflock: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("commflock: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # output piped into `head` and the like
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:
        if exc.filename is None:
            return _internal_error(args, exc)
        # a path the user gave that cannot be read or written
        print(f"commflock: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if exc.__class__.__name__ == "ZError":  # zenoh refused an endpoint or found no router there
            print(f"commflock: error: zenoh: {_zenoh_message(exc)}", file=sys.stderr)
            return 2
        return _internal_error(args, exc)  # a bug, not the user's mistake: one line, the traceback in a file


def _zenoh_message(exc: Exception) -> str:
    """zenoh's message without the Rust source locations it appends (`` at /path/file.rs:12.``)."""
    import re

    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).strip()


#: exit status of an internal error (EX_SOFTWARE of sysexits.h)
EXIT_INTERNAL = 70


def _internal_error(args: argparse.Namespace, exc: BaseException) -> int:
    """Write the traceback to a crash report; print one line naming it."""
    import datetime
    import os
    import tempfile
    import traceback

    from commflock.orchestrator.runtime.live import state_dir

    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    text = (f"commflock {args.command}: {' '.join(sys.argv[1:])}\n"
            + "".join(traceback.format_exception(exc)))
    path = None
    for folder in (lambda: state_dir().parent / "crash", lambda: Path(tempfile.gettempdir())):
        try:
            path = folder() / f"crash-{stamp}-{os.getpid()}.txt"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            break
        except (OSError, CommflockError):  # the state folder may be what cannot be written
            path = None
    where = f"; the traceback is in {path}" if path else ""
    print(f"commflock: internal error ({exc.__class__.__name__}: {str(exc)[:200]}){where}", file=sys.stderr)
    return EXIT_INTERNAL


def _cmd_run(args: argparse.Namespace) -> int:
    from commflock.orchestrator.runtime.run import RunOptions, command_started, run_scenario
    from commflock.orchestrator.scenarios import resolve_scenario

    started = command_started()
    scenario = resolve_scenario(args.scenario).with_overrides(
        seed=args.seed, agents=args.agents, duration_s=args.duration,
        mode="realtime" if args.realtime else None,
    )
    out = args.out or Path("runs") / scenario.name
    from commflock.bus.session import split_endpoints

    result = run_scenario(scenario, RunOptions(out_dir=out, quiet=args.quiet,
                                               listen=split_endpoints(args.listen), run_name=args.run_name,
                                               remote_agents=_id_list(args.remote_agents, scenario.agent_count),
                                               pin_agents=not args.no_pin, started_at=started))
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


def _cmd_validate(args: argparse.Namespace) -> int:
    from commflock.bus.scenario import start_positions
    from commflock.orchestrator.scenarios import resolve_scenario
    from commflock.orchestrator.validation import validate_for_run

    scenario = resolve_scenario(args.scenario).with_overrides(seed=args.seed, agents=args.agents,
                                                              duration_s=args.duration)
    validate_for_run(scenario)
    print(f"{scenario.source}: ok — scenario '{scenario.name}', {scenario.agent_count} agents in "
          f"{len(scenario.groups)} group(s), {scenario.ticks} ticks of {scenario.dt_s} s ({scenario.mode}), "
          f"{len(scenario.world.obstacles)} obstacle(s), seed {scenario.seed}")
    first = start_positions(scenario)[:3]
    print("first start positions:", json.dumps([[round(x, 3), round(y, 3)] for x, y in first]))
    return 0


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from commflock.orchestrator.scenarios import DEFAULT_SCENARIO, builtin_descriptions

    for name, text in builtin_descriptions().items():
        mark = " (default)" if name == DEFAULT_SCENARIO else ""
        print(f"{name:14s} {text}{mark}")
    return 0


def _cmd_reproduce(args: argparse.Namespace) -> int:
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
    with _progress_bar("reproducing") as tick:
        for rid in ids:
            result = run_reproduction(reg[rid], args.out)
            print(f"{rid:12s} {result.verdict:10s} {result.note}")
            tick(len(ids))
    from commflock.orchestrator.experiments.report import write_report

    if args.ids == ["all"]:
        write_report(reg, args.out)
    return 1 if failed else 0


def _cmd_sweep(args: argparse.Namespace) -> int:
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
    json_path, md_path = write_sweep(args.out, meta, rows)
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
    print(f"wrote {json_path} and {md_path}")
    if interrupted:
        return 130
    return 1 if summary["failed"] else 0


def _cmd_fault(args: argparse.Namespace) -> int:
    from commflock.orchestrator.runtime.live import send_fault

    send_fault(args.run, args.action, args.target)
    print(f"asked run {args.run} to {args.action} {args.target}")
    return 0


def _cmd_ps(args: argparse.Namespace) -> int:
    from commflock.orchestrator.runtime.live import list_runs

    runs = list_runs()
    if not runs:
        print("no live runs")
    for info in runs:
        print(f"{info['run']}  router {', '.join(info['endpoints'])}  out {info['out_dir']}")
        for name, pid in sorted(info["pids"].items()):
            print(f"    {name:12s} pid {pid}" if pid is not None else f"    {name:12s} not running")
    return 0


def _cmd_inspect(args: argparse.Namespace) -> int:
    from commflock.orchestrator.logs.inspect_log import format_inspection, inspect_log

    info = inspect_log(args.log)
    print(json.dumps(info, indent=2) if args.json else format_inspection(info))
    return 1 if info["corrupt_chunks"] else 0  # the rest was read, but the file is damaged


def _cmd_summarize(args: argparse.Namespace) -> int:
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


def _cmd_replay(args: argparse.Namespace) -> int:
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
    with zenoh.open(zenoh_config(conf)) as session:
        sent = replay_log(args.log, rate=args.rate, start_s=args.start, end_s=args.end, pattern=args.keys,
                          session=session)
    print(f"replayed {sent} messages")
    return 0


def _cmd_render(args: argparse.Namespace) -> int:
    from commflock.orchestrator.views.render import render_log

    with _progress_bar("rendering", quiet=args.out.suffix.lower() == ".png") as tick:
        out = render_log(args.log, args.out, nav=_navigation_for(args.log), max_frames=args.max_frames,
                         radio=args.radio, progress=tick)
    print(f"wrote {out}")
    if args.plots:
        from commflock.orchestrator.views.plots import write_plots

        series = [s.strip() for s in args.plots.split(",") if s.strip()]
        for path in write_plots(args.log, args.out.parent, series):
            print(f"wrote {path}")
    return 0


class _progress_bar:
    """A rich progress bar on a terminal (nothing otherwise); ``tick(total)`` advances it by one."""

    def __init__(self, label: str, *, quiet: bool = False) -> None:
        self.label = label
        self.quiet = quiet or not sys.stderr.isatty()
        self.progress = None
        self.task = None

    def __enter__(self):
        if not self.quiet:
            from rich.progress import Progress

            self.progress = Progress(transient=True)
            self.progress.start()
        return self.tick

    def tick(self, total: int) -> None:
        if self.progress is None:
            return
        if self.task is None:
            self.task = self.progress.add_task(self.label, total=total)
        self.progress.advance(self.task)

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()


def _navigation_for(log: Path):
    """The run's navigation function for contours, if its scenario has a goal and flocking exists."""
    try:
        from commflock.orchestrator.views.navigation import navigation_for_log
    except ImportError:
        return None
    return navigation_for_log(log)


def _cmd_export(args: argparse.Namespace) -> int:
    from commflock.orchestrator.views.foxglove import export_foxglove

    result = export_foxglove(args.log, args.foxglove)
    print(f"wrote {result.out}: {result.ticks} ticks of {result.agents} agents as foxglove.SceneUpdate on "
          f"{', '.join(f'{t} ({n})' for t, n in result.messages.items())}")
    return 0


def _cmd_watch(args: argparse.Namespace) -> int:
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


def _cmd_router(args: argparse.Namespace) -> int:
    import signal
    import threading

    import zenoh

    from commflock.bus.session import BusConfig, split_endpoints, zenoh_config

    from commflock.orchestrator.runtime.security_options import router_setup

    listen, connect = split_endpoints(args.listen), split_endpoints(args.connect)
    setup = router_setup(_security_options(args), listen, connect)
    conf = BusConfig(mode="router", listen=listen, connect=connect, extra=setup.extra)
    done = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: done.set())
    signal.signal(signal.SIGINT, lambda *a: done.set())
    try:
        session = zenoh.open(zenoh_config(conf))
    except zenoh.ZError as exc:
        if not setup.extra:
            raise
        raise CommflockError(f"the router did not start: {exc}; check the --tls-* files (PEM certificate and "
                             "its key) and that the --listen ports are free") from None
    with session:
        print(f"router listening on {', '.join(conf.listen)}" +
              (f", linked to {', '.join(conf.connect)}" if conf.connect else ""), flush=True)
        _report_security(setup)
        # a timed wait: a SIGTERM that lands on one of zenoh's threads only sets Python's
        # pending flag, which an untimed wait in the main thread would never look at
        while not done.wait(0.5):
            pass
    return 0


def _cmd_agent(args: argparse.Namespace) -> int:
    from commflock.agents.process import main as agent_main
    from commflock.bus.keys import validate_run_name
    from commflock.bus.session import BusConfig, split_endpoints
    from commflock.orchestrator.scenarios import resolve_scenario

    scenario = resolve_scenario(args.scenario).with_overrides(seed=args.seed, agents=args.agents)
    if not 0 <= args.id < scenario.agent_count:
        raise CommflockError(f"--id {args.id}: scenario {scenario.name!r} has agents 0..{scenario.agent_count - 1}")
    from commflock.orchestrator.runtime.security_options import client_setup

    connect = split_endpoints(args.connect)
    setup = client_setup(_security_options(args), connect)
    _report_security(setup)
    import zenoh

    try:
        agent_main(validate_run_name(args.run), args.id, scenario.to_dict(),
                   BusConfig(mode="client", connect=connect, extra=setup.extra))
    except zenoh.ZError as exc:
        if not setup.extra:
            raise
        raise CommflockError(f"agent {args.id} could not join {', '.join(connect)}: {exc}; check that --tls-ca is "
                             "the CA that signed the router's certificate and that the certificate names the host "
                             "in --connect, that the router demands no client certificate you did not give "
                             "(--tls-cert/--tls-key), and --user/--password-file") from None
    return 0


def _cmd_security_init(args: argparse.Namespace) -> int:
    from commflock.orchestrator.runtime.security_options import parse_ids, parse_names, security_init

    agents = parse_ids(args.agents, "--agents")
    sites = parse_names(args.sites)
    written = security_init(args.dir, agents=agents, sites=sites, hosts=parse_names(args.hosts), days=args.days)
    print(f"wrote CA {written['ca']}, certificates for {', '.join(sites)} and agents {list(agents)}, passwords in "
          f"{written['passwords']}/ and the routers' dictionary {written['dictionary']}. Keep {args.dir}/ca.key off "
          "the robots; see docs/security.md for the commands.")
    return 0


def _cmd_steer(args: argparse.Namespace) -> int:
    import math

    from commflock.orchestrator.runtime.live import send_heading

    alpha = math.radians(args.alpha) if args.degrees else args.alpha
    send_heading(args.run, alpha)
    print(f"run {args.run}: formation heading set to {alpha:.4f} rad")
    return 0


_COMMANDS = {
    "steer": _cmd_steer,
    "router": _cmd_router,
    "agent": _cmd_agent,
    "security-init": _cmd_security_init,
    "render": _cmd_render,
    "export": _cmd_export,
    "watch": _cmd_watch,
    "inspect": _cmd_inspect,
    "summarize": _cmd_summarize,
    "replay": _cmd_replay,
    "kill": _cmd_fault,
    "term": _cmd_fault,
    "freeze": _cmd_fault,
    "thaw": _cmd_fault,
    "restart": _cmd_fault,
    "ps": _cmd_ps,
    "run": _cmd_run,
    "validate": _cmd_validate,
    "scenarios": _cmd_scenarios,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
}


if __name__ == "__main__":
    sys.exit(main())
