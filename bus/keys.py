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
    "world_log",
    "recorded",
    "sense",
    "link",
    "inbox",
    "status",
    "events",
    "operator_heading",
    "operator_fault",
    "radio_rssi",
    "base_received",
    "radio_r2r",
    "control_stop",
    "control_stop_recorder",
    "control_resume",
    "control_all",
    "operator_all",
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
    """Everything a run publishes (the recorder takes part of it from the world: :func:`recorded`)."""
    return f"{ROOT}/{run}/**"


def clock(run: str) -> str:
    return f"{ROOT}/{run}/clock"


def world_state(run: str) -> str:
    return f"{ROOT}/{run}/world/state"


def unresponsive(run: str) -> str:
    """The world's verdict on agents that stopped answering (:class:`commflock.bus.messages.Unresponsive`)."""
    return f"{ROOT}/{run}/world/unresponsive"


def world_log(run: str) -> str:
    """World -> recorder: the senses it sent and the statuses it received, one message a tick."""
    return f"{ROOT}/{run}/world/log"


def recorded(run: str) -> tuple[str, ...]:
    """What the recorder subscribes to: every key of the run but the senses and statuses,
    whose copies come in :func:`world_log` (the router routes each of those to one session).
    """
    p = f"{ROOT}/{run}"
    return (f"{p}/clock", f"{p}/world/**", f"{p}/agent/*/link", f"{p}/agent/*/inbox", f"{p}/events",
            f"{p}/operator/**", f"{p}/radio/**", f"{p}/control/**", f"{p}/stats/**")


def sense(run: str, agent_id: int | str) -> str:
    return f"{ROOT}/{run}/agent/{agent_id}/sense"


def link(run: str, agent_id: int | str) -> str:
    return f"{ROOT}/{run}/agent/{agent_id}/link"


def inbox(run: str, agent_id: int | str) -> str:
    """Radio -> agent: the robot-to-robot frames that reached it (``robot_to_robot = "radio"``)."""
    return f"{ROOT}/{run}/agent/{agent_id}/inbox"


def status(run: str, agent_id: int | str) -> str:
    """An agent's decision each tick: its command and the state behind it (the world reads it)."""
    return f"{ROOT}/{run}/agent/{agent_id}/status"


def events(run: str) -> str:
    return f"{ROOT}/{run}/events"


def operator_heading(run: str) -> str:
    """Operator -> steerable agents: the formation's heading alpha (4.14), ``commflock steer``."""
    return f"{ROOT}/{run}/operator/heading"


def operator_fault(run: str) -> str:
    """Operator -> orchestrator: a live fault request (``commflock kill ...``)."""
    return f"{ROOT}/{run}/operator/fault"


def operator_all(run: str) -> str:
    """Every key the operator publishes on (what its login may put)."""
    return f"{ROOT}/{run}/operator/*"


def radio_rssi(run: str) -> str:
    """Queryable: RSSI at requested positions (maps and tools, not agents' decisions)."""
    return f"{ROOT}/{run}/radio/rssi"


def base_received(run: str) -> str:
    """The base station's received byte totals per agent."""
    return f"{ROOT}/{run}/radio/base"


def radio_r2r(run: str) -> str:
    """The radio's robot-to-robot frames of a tick and its counts (what was sent, delivered, lost)."""
    return f"{ROOT}/{run}/radio/r2r"


def control_stop(run: str) -> str:
    """Orchestrator -> agents, world, radio: the run ends."""
    return f"{ROOT}/{run}/control/stop"


def control_stop_recorder(run: str) -> str:
    """Orchestrator -> recorder, after the others stopped: close the log."""
    return f"{ROOT}/{run}/control/stop-recorder"


def control_resume(run: str) -> str:
    """Orchestrator -> world: a lock-step fault barrier's faults are applied."""
    return f"{ROOT}/{run}/control/resume"


def control_all(run: str) -> str:
    """Every key the orchestrator's control actions go on (what only it may put)."""
    return f"{ROOT}/{run}/control/*"


def stats(run: str, role: str, ident: int | str) -> str:
    """A process's own counts, published when it stops (e.g. payloads it rejected)."""
    return f"{stats_prefix(run)}{role}/{ident}"


def stats_prefix(run: str) -> str:
    """What every :func:`stats` key of ``run`` starts with (its process's name follows)."""
    return f"{ROOT}/{run}/stats/"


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
