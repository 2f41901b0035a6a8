"""Key expressions of a run: every process builds its keys here and nowhere else.

All keys live under ``commflock/<run>/``. The table of who publishes what is in
``docs/messages.md`` (generated from :mod:`commflock.bus.messages`).
"""

from __future__ import annotations

import re

__all__ = [
    "ROOT",
    "run_prefix",
    "all_keys",
    "clock",
    "world_state",
    "unresponsive",
    "sense",
    "link",
    "uplink",
    "status",
    "events",
    "yield_notice",
    "formation_heading",
    "radio_rssi",
    "base_received",
    "control",
    "stats",
    "alive",
    "alive_all",
    "alive_role",
    "parse_alive",
    "validate_run_name",
]

ROOT = "commflock"
_RUN_NAME = re.compile(r"^[A-Za-z0-9_.-]{1,64}$")


def validate_run_name(run: str) -> str:
    """Return ``run`` if it is a usable run name (letters, digits, ``_.-``), else raise."""
    if not _RUN_NAME.match(run):
        raise ValueError(f"run name {run!r} must be 1-64 characters of letters, digits, '_', '.', '-'")
    return run


def run_prefix(run: str) -> str:
    return f"{ROOT}/{run}"


def all_keys(run: str) -> str:
    """Everything a run publishes (what the recorder subscribes to)."""
    return f"{ROOT}/{run}/**"


def clock(run: str) -> str:
    return f"{ROOT}/{run}/clock"


def world_state(run: str) -> str:
    return f"{ROOT}/{run}/world/state"


def unresponsive(run: str) -> str:
    """The world's verdict on agents that stopped answering (:class:`commflock.bus.messages.Unresponsive`)."""
    return f"{ROOT}/{run}/world/unresponsive"


def sense(run: str, agent_id: int | str) -> str:
    return f"{ROOT}/{run}/agent/{agent_id}/sense"


def link(run: str, agent_id: int | str) -> str:
    return f"{ROOT}/{run}/agent/{agent_id}/link"


def uplink(run: str, agent_id: int | str) -> str:
    return f"{ROOT}/{run}/agent/{agent_id}/uplink"


def status(run: str, agent_id: int | str) -> str:
    """An agent's decision each tick: its command and the state behind it (the world reads it)."""
    return f"{ROOT}/{run}/agent/{agent_id}/status"


def yield_notice(run: str, agent_id: int | str) -> str:
    """Deadlock yielding (thesis §4.3.3): an agent announces it stands still."""
    return f"{ROOT}/{run}/agent/{agent_id}/yield"


def events(run: str) -> str:
    return f"{ROOT}/{run}/events"


def formation_heading(run: str) -> str:
    """Operator steering of the linear weight (4.14): the heading alpha."""
    return f"{ROOT}/{run}/formation/heading"


def radio_rssi(run: str) -> str:
    """Queryable: RSSI at requested positions (maps and tools, not agents' decisions)."""
    return f"{ROOT}/{run}/radio/rssi"


def base_received(run: str) -> str:
    """The base station's received byte totals per agent."""
    return f"{ROOT}/{run}/radio/base"


def control(run: str) -> str:
    """Orchestrator -> processes: stop the run."""
    return f"{ROOT}/{run}/control"


def stats(run: str, role: str, ident: int | str) -> str:
    """A process's own counts, published when it stops (e.g. payloads it rejected)."""
    return f"{ROOT}/{run}/stats/{role}/{ident}"


def alive(run: str, role: str, ident: int | str) -> str:
    """Liveliness token of one process: it disappears when the process dies."""
    return f"{ROOT}/{run}/alive/{role}/{ident}"


def alive_all(run: str) -> str:
    return f"{ROOT}/{run}/alive/**"


def alive_role(run: str, role: str) -> str:
    return f"{ROOT}/{run}/alive/{role}/*"


def agent_of(key: str) -> int:
    """``commflock/<run>/agent/<id>/<what>`` -> ``id``: who published, by the key alone.

    The key is what the router's access control checked; a payload's own ``id`` is not.
    """
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "agent" or not parts[3].isdigit():
        raise ValueError(f"not an agent's key: {key!r}")
    return int(parts[3])


def parse_alive(key: str) -> tuple[str, str]:
    """``commflock/<run>/alive/<role>/<id>`` -> ``(role, id)``."""
    parts = key.split("/")
    if len(parts) != 5 or parts[0] != ROOT or parts[2] != "alive":
        raise ValueError(f"not a liveliness key: {key!r}")
    return parts[3], parts[4]
