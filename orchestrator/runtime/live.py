"""Reaching a run that is going on, from another terminal.

Each run writes a small file ``<state dir>/runs/<run>.json`` with its router endpoints
and the pids of its processes while it runs (removed at the end); ``commflock
kill|freeze|thaw|restart RUN TARGET`` reads it, connects to the run's router as a client
and asks the orchestrator to apply the fault, so the fault is recorded like a planned one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import zenoh

from commflock.bus import keys
from commflock.bus.errors import CommflockError
from commflock.bus.messages import Control, encode
from commflock.bus.scenario import FAULT_ACTIONS
from commflock.bus.session import BLOCK, BusConfig, zenoh_config

__all__ = ["state_dir", "register_run", "unregister_run", "find_run", "send_fault", "send_heading", "list_runs"]


def state_dir() -> Path:
    """Where live runs are listed: ``$COMMFLOCK_STATE_DIR`` or ``~/.cache/commflock``."""
    base = os.environ.get("COMMFLOCK_STATE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "commflock")
    path = Path(base) / "runs"
    path.mkdir(parents=True, exist_ok=True)
    return path


def register_run(run: str, endpoints: tuple[str, ...], out_dir: Path, pids: dict[str, int | None], *,
                 credentials: Path | None = None) -> Path:
    """List a live run for ``ps``, ``kill``, ``steer`` and ``watch`` (``credentials``: the
    0700 folder with its operator login, on a closed bus)."""
    path = state_dir() / f"{run}.json"
    path.write_text(json.dumps({"run": run, "endpoints": list(endpoints), "out_dir": str(out_dir),
                                "orchestrator_pid": os.getpid(), "pids": pids,
                                "credentials": str(credentials) if credentials else None}))
    return path


def client_config(info: dict) -> BusConfig:
    """How a live command joins the run ``info`` describes: its endpoints and, on a
    closed bus, the operator's login (readable only by the user who started the run)."""
    extra = ()
    if info.get("credentials"):
        from commflock.orchestrator.runtime.credentials import operator_settings

        extra = operator_settings(info["credentials"])
    return BusConfig(mode="client", connect=tuple(e.replace("0.0.0.0", "127.0.0.1") for e in info["endpoints"]),
                     extra=extra)


def unregister_run(run: str) -> None:
    (state_dir() / f"{run}.json").unlink(missing_ok=True)


def list_runs() -> list[dict]:
    out = []
    for path in sorted(state_dir().glob("*.json")):
        try:
            info = json.loads(path.read_text())
        except (OSError, ValueError):
            continue
        if _pid_alive(info.get("orchestrator_pid", -1)):
            out.append(info)
        else:
            path.unlink(missing_ok=True)  # a run that was killed outright left it behind
    return out


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        return True
    except (ProcessLookupError, PermissionError, OverflowError):
        return False


def find_run(run: str) -> dict:
    for info in list_runs():
        if info["run"] == run:
            return info
    names = ", ".join(i["run"] for i in list_runs()) or "none"
    raise CommflockError(f"no live run named {run!r} on this machine (live runs: {names})")


def _client(run: str) -> "zenoh.Session":
    return zenoh.open(zenoh_config(client_config(find_run(run))))


def send_heading(run: str, alpha: float) -> None:
    """Steer a running formation: publish the linear weight's heading alpha [rad] (eq. 4.14)."""
    from commflock.bus.messages import FormationHeading

    with _client(run) as session:
        pub = session.declare_publisher(keys.formation_heading(run), congestion_control=BLOCK)
        pub.put(encode(FormationHeading(seq=0, alpha=float(alpha))))


def send_fault(run: str, action: str, target: str) -> None:
    """Ask the orchestrator of ``run`` to apply ``action`` to ``target`` now."""
    if action not in FAULT_ACTIONS:
        raise CommflockError(f"unknown action {action!r}; use one of {', '.join(FAULT_ACTIONS)}")
    name = target if "/" in target else f"{target}/0"
    with _client(run) as session:
        pub = session.declare_publisher(keys.control(run), congestion_control=BLOCK)
        pub.put(encode(Control(seq=0, command=f"fault {action} {name}")))
