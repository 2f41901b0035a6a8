"""The grammar of faults: the actions and the process names they target.

One place for both users of it: a scenario's ``[[faults]]`` entries
(:mod:`commflock.bus.scenario`) and the operator's live
:class:`commflock.bus.messages.FaultRequest`, so a name the scenario accepts is a name
the bus accepts.
"""

from __future__ import annotations

import re
from typing import Literal

__all__ = ["FAULT_ACTIONS", "FaultAction", "AGENT_TARGET", "PROCESS_NAME", "SINGLE_ROLES", "process_name"]

#: What a fault does to its process (SIGKILL, SIGTERM, SIGSTOP, SIGCONT, kill and start again).
FAULT_ACTIONS = ("kill", "term", "freeze", "thaw", "restart")
FaultAction = Literal["kill", "term", "freeze", "thaw", "restart"]

#: The roles a run has one process of (``<role>/0``).
SINGLE_ROLES = ("radio", "world", "recorder")

#: ``agent/<id>`` with a whole id written without leading zeros.
AGENT_TARGET = re.compile(r"agent/(0|[1-9][0-9]*)")

#: One process of a run by its name: ``agent/<id>``, ``radio/0``, ``world/0`` or
#: ``recorder/0`` (a regular expression, anchored, as msgspec's ``Meta(pattern=...)`` takes it).
PROCESS_NAME = rf"^(?:{AGENT_TARGET.pattern}|(?:{'|'.join(SINGLE_ROLES)})/0)$"
_PROCESS_NAME = re.compile(PROCESS_NAME)


def process_name(target: str) -> str:
    """The process name of a fault target: ``radio`` -> ``radio/0``; ``agent/3`` unchanged.

    Raises
    ------
    ValueError
        If ``target`` names no single process (one line that says what is accepted).

    Examples
    --------
    >>> process_name("world")
    'world/0'
    >>> process_name("agent/12")
    'agent/12'
    """
    name = f"{target}/0" if target in SINGLE_ROLES else target
    if not _PROCESS_NAME.match(name):
        raise ValueError(f"target {target!r} is not agent/<id> (a whole id) or one of {', '.join(SINGLE_ROLES)}")
    return name
