"""The ``commflock`` command line: parse, dispatch to one command, turn failures into one line.

Parsing is in :mod:`.parser`; each command lives with its family (swarm, live, log, site).
"""

from __future__ import annotations

import argparse
import sys
from typing import Callable, Sequence

from commflock.bus.errors import CommflockError
from commflock.orchestrator.cli.failures import internal_error, zenoh_message
from commflock.orchestrator.cli.live_commands import fault_command, ps_command, steer_command, watch_command
from commflock.orchestrator.cli.log_commands import (export_command, inspect_command, render_command, replay_command,
                                                     summarize_command)
from commflock.orchestrator.cli.parser import build_parser
from commflock.orchestrator.cli.site_commands import agent_command, router_command, security_init_command
from commflock.orchestrator.cli.swarm_commands import (reproduce_command, run_command, scenarios_command,
                                                       sweep_command, validate_command)

__all__ = ["main", "build_parser"]

#: Commands that launch swarms: they start the fork server first thing, so its
#: imports (about a second) run on the other core while this process imports the rest.
_SWARM_COMMANDS = frozenset({"run", "reproduce", "sweep"})


def main(argv: Sequence[str] | None = None) -> int:
    """Run one ``commflock`` command and return its exit status.

    0 ok, 1 a check that failed, 2 a user's mistake, 70 a bug (a crash report), 130 interrupted.
    """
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
            return internal_error(args, exc)
        # a path the user gave that cannot be read or written
        print(f"commflock: error: {exc.filename}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except Exception as exc:
        if exc.__class__.__name__ == "ZError":  # zenoh refused an endpoint or found no router there
            print(f"commflock: error: zenoh: {zenoh_message(exc)}", file=sys.stderr)
            return 2
        return internal_error(args, exc)  # a bug, not the user's mistake: one line, the traceback in a file



_COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "steer": steer_command,
    "router": router_command,
    "agent": agent_command,
    "security-init": security_init_command,
    "render": render_command,
    "export": export_command,
    "watch": watch_command,
    "inspect": inspect_command,
    "summarize": summarize_command,
    "replay": replay_command,
    "kill": fault_command,
    "term": fault_command,
    "freeze": fault_command,
    "thaw": fault_command,
    "restart": fault_command,
    "ps": ps_command,
    "run": run_command,
    "validate": validate_command,
    "scenarios": scenarios_command,
    "reproduce": reproduce_command,
    "sweep": sweep_command,
}
