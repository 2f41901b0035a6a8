"""The ``commflock`` argument parser: every command, option and argument type."""

from __future__ import annotations

import argparse
from pathlib import Path

__all__ = ["build_parser", "endpoints_arg", "positive_float_arg"]

EPILOG_RUN = """examples:
  commflock run                          # the default scenario, outputs in runs/<scenario>
  commflock run crossing --out /tmp/x    # a built-in scenario by name
  commflock run my.toml --seed 3 --agents 30 --duration 60
  commflock run crossing --foxglove      # and watch it in Foxglove at ws://127.0.0.1:8765
"""


def _add_foxglove_live(p: argparse.ArgumentParser, what: str) -> None:
    """``--foxglove [HOST:PORT]`` and ``--foxglove-allow-remote`` of ``run`` and ``replay``."""
    p.add_argument("--foxglove", nargs="?", const="", default=None, metavar="HOST:PORT",
                   help=f"serve {what} live on a Foxglove WebSocket server (default 127.0.0.1:8765; port 0: any "
                        "free port); open it in Foxglove with 'Open connection'")
    p.add_argument("--foxglove-allow-remote", action="store_true",
                   help="let --foxglove listen on a non-loopback address (its server has no login: anyone "
                        "who reaches it sees the whole run)")


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line: the command, the problem, where to read more."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see '{self.prog} --help')\n")


def endpoints_arg(text: str) -> str:
    """An option's comma-separated zenoh endpoints, each checked (argparse type)."""
    from commflock.bus.session import check_endpoint

    for part in (p.strip() for p in text.split(",")):
        if part:
            try:
                check_endpoint(part)
            except ValueError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def positive_float_arg(text: str) -> float:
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
    p.add_argument("--listen", action="append", type=endpoints_arg, help="router listen endpoint (default: a free loopback port)")
    p.add_argument("--run-name", help="the run's name on the bus (default: <scenario>-<random>)")
    p.add_argument("--remote-agents", help="agent ids (e.g. '4,5' or '10-19') that join from elsewhere with "
                                           "'commflock agent' instead of being spawned here")
    p.add_argument("--no-pin", action="store_true",
                   help="let the scheduler move agent processes between CPUs (default: each agent is kept on "
                        "one CPU, round-robin, which makes big swarms faster on few cores)")
    p.add_argument("--count-acl-refusals", action="store_true",
                   help="count what the run's router refuses by its access control (login, message kind, key) "
                        "into summary.json's messages.refused_by_acl; costs speed, as zenoh then traces every "
                        "message it judges")
    _add_foxglove_live(p, "the run")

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
    p.add_argument("--rate", type=positive_float_arg, default=1.0, help="speed-up factor (default 1)")
    p.add_argument("--start", type=float, help="start at this many seconds into the log")
    p.add_argument("--end", type=float, help="stop at this many seconds into the log")
    p.add_argument("--keys", help="only keys matching this pattern, e.g. 'commflock/*/world/state'")
    p.add_argument("--listen", action="append", type=endpoints_arg, help="router endpoint to publish on (default: free loopback port)")
    p.add_argument("--connect", action="append", type=endpoints_arg, help="publish through an existing router instead")
    _add_foxglove_live(p, "the replay (it starts when a Foxglove client subscribes)")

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

    p = sub.add_parser("export", help="convert a log for other tools: Foxglove, a ROS 2 bag, tables",
                       description="Write the run recorded in LOG for other tools (docs/ecosystem.md), one or "
                                   "more of: --foxglove, an MCAP file for Foxglove written through its SDK (the "
                                   "scene as foxglove.SceneUpdate and FrameTransforms, plots as JSON with JSON "
                                   "schemas); --rosbag2, a ROS 2 bag (MCAP storage, CDR); --parquet or --csv, "
                                   "one tidy table per message family. Times are the simulated time of each tick.",
                       epilog="examples:\n  commflock export runs/crossing/log.mcap --foxglove crossing-scene.mcap\n"
                              "  commflock export runs/crossing/log.mcap --rosbag2 crossing-bag --csv crossing-tables",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("log", type=Path, help="a run's log.mcap")
    p.add_argument("--foxglove", type=Path, required=False, metavar="OUT.mcap",
                   help="write the Foxglove scene to this .mcap file")
    add_table_export_args(p)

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
    p.add_argument("--connect", action="append", type=endpoints_arg, metavar="ENDPOINT",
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
    p.add_argument("--listen", action="append", type=endpoints_arg, required=True, help="endpoint to listen on")
    p.add_argument("--connect", action="append", type=endpoints_arg, help="another router to link to")
    add_security_args(p, router=True)

    p = sub.add_parser("agent", help="run one agent that joins a run from another machine",
                       description="Run one agent process in the foreground, connected to a router, as part of a "
                                   "run started with 'commflock run --remote-agents'.",
                       epilog="example:\n  commflock agent --connect tcp/10.0.0.5:7447 --run field-1a2b3c --id 4 "
                              "--scenario fig4.7",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--connect", action="append", type=endpoints_arg, required=True, help="router endpoint")
    p.add_argument("--run", required=True, help="the run's name")
    p.add_argument("--id", type=int, required=True, help="this agent's id")
    p.add_argument("--scenario", required=True, help="the run's scenario (file or built-in name)")
    p.add_argument("--seed", type=int)
    p.add_argument("--agents", type=int)
    add_security_args(p, router=False)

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


def add_table_export_args(p: argparse.ArgumentParser) -> None:
    """``export``'s ROS 2 bag and table options (docs/ecosystem.md)."""
    g = p.add_argument_group("ROS 2 and tables (docs/ecosystem.md)")
    g.add_argument("--rosbag2", type=Path, metavar="DIR",
                   help="write a ROS 2 bag (MCAP storage, CDR) into the new folder DIR: /clock, /tf, "
                        "/agent_<id>/odom|status|link, /markers/obstacles|goal|regions")
    g.add_argument("--parquet", type=Path, metavar="DIR",
                   help="write one Parquet table per message family into DIR: poses, statuses, senses, "
                        "links, events (needs pyarrow: pip install 'commflock[tables]')")
    g.add_argument("--csv", type=Path, metavar="DIR", help="the same tables as CSV files (no extra dependency)")


def add_security_args(p: argparse.ArgumentParser, *, router: bool) -> None:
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
