"""Reaching a run that is going on, from another terminal.

Each run writes a small file ``<state dir>/runs/<run>.json`` with its router endpoints
and the current pid of each of its processes while it runs (rewritten after a restart,
removed at the end); ``commflock kill|freeze|thaw|restart RUN TARGET`` reads it, connects
to the run's router as a client and asks the orchestrator to apply the fault, so the
fault is recorded like a planned one.

A run's name is unique among the live runs of the machine: the run holds an exclusive
``flock`` on ``<state dir>/runs/<run>.lock`` for its whole life (:class:`LiveRun`), so a
second run asking for the same name is refused, and a run killed outright frees its name
with its last file descriptor.
"""

from __future__ import annotations

import fcntl
import json
import os
import time
from pathlib import Path

import zenoh

from commflock.bus import keys
from commflock.bus.errors import CommflockError
from commflock.bus.faults import FAULT_ACTIONS, process_name
from commflock.bus.messages import FaultRequest, FormationHeading
from commflock.bus.publish import SequencedPublishers
from commflock.bus.session import BusConfig, zenoh_config

__all__ = ["state_dir", "LiveRun", "RunNameInUse", "StateDirError", "find_run", "send_fault", "send_heading",
           "list_runs"]


class StateDirError(CommflockError):
    """The state folder (where live runs are listed) cannot be written."""

    def __init__(self, path: Path, reason: str) -> None:
        super().__init__(f"state folder {path} (set by $COMMFLOCK_STATE_DIR, default ~/.cache/commflock): "
                         f"cannot write there: {reason}")


class RunNameInUse(CommflockError):
    """Another live run on this machine has the name asked for."""

    def __init__(self, run: str, holder: dict) -> None:
        who = f" (orchestrator pid {holder['orchestrator_pid']})" if "orchestrator_pid" in holder else ""
        super().__init__(f"--run-name {run}: a live run of that name is on this machine{who}; "
                         "choose another name, or stop that run first ('commflock ps' lists them)")


def state_dir() -> Path:
    """Where live runs are listed: ``$COMMFLOCK_STATE_DIR`` or ``~/.cache/commflock``.

    Raises
    ------
    StateDirError
        If the folder cannot be created.
    """
    base = os.environ.get("COMMFLOCK_STATE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "commflock")
    path = Path(base) / "runs"
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StateDirError(Path(base), exc.strerror or str(exc)) from None
    return path


class LiveRun:
    """A run's entry among the live runs: its name held, its endpoints and pids listed.

    ``with LiveRun(run) as live:`` claims the name (raises :class:`RunNameInUse` if a live
    run holds it, :class:`StateDirError` if the state folder cannot be written); then
    :meth:`publish` (re)writes what ``commflock ps`` and ``kill`` read. Leaving the block
    removes the entry and frees the name.
    """

    def __init__(self, run: str) -> None:
        self.run = run
        self.folder = state_dir()
        self.info_path = self.folder / f"{run}.json"
        self.lock_path = self.folder / f"{run}.lock"
        self._fd: int | None = None

    def __enter__(self) -> "LiveRun":
        while True:
            try:
                fd = os.open(self.lock_path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
            except OSError as exc:
                raise StateDirError(self.folder.parent, exc.strerror or str(exc)) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                os.close(fd)
                raise RunNameInUse(self.run, _read_info(self.info_path)) from None
            # The holder before us may have removed the file between our open and our lock:
            # then we hold a lock on a name nobody can see, and must take the new file.
            try:
                same = os.stat(self.lock_path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                self._fd = fd
                break
            os.close(fd)
        try:
            self.publish((), None, {})
        except BaseException:
            self.__exit__()
            raise
        return self

    def publish(self, endpoints: tuple[str, ...], out_dir: Path | None, pids: dict[str, int | None], *,
                credentials: Path | None = None) -> None:
        """List the run with its router ``endpoints``, output folder and current ``pids``
        (None: not running), and on a closed bus the 0700 folder of its logins. Written
        whole and renamed into place, so a reader never sees half of it."""
        tmp = self.info_path.with_suffix(".json.tmp")
        try:
            tmp.write_text(json.dumps({"run": self.run, "endpoints": list(endpoints),
                                       "out_dir": None if out_dir is None else str(out_dir),
                                       "orchestrator_pid": os.getpid(), "pids": pids,
                                       "credentials": None if credentials is None else str(credentials)}))
            os.replace(tmp, self.info_path)
        except OSError as exc:
            tmp.unlink(missing_ok=True)
            raise StateDirError(self.folder.parent, exc.strerror or str(exc)) from None

    def __exit__(self, *exc: object) -> None:
        if self._fd is None:
            return
        self.info_path.unlink(missing_ok=True)
        self.lock_path.unlink(missing_ok=True)  # while still locked: see __enter__ for the other side
        os.close(self._fd)
        self._fd = None


def _read_info(path: Path) -> dict:
    try:
        info = json.loads(path.read_text())
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}


def client_config(info: dict) -> BusConfig:
    """How a live command joins the run ``info`` describes: its endpoints and, on a
    closed bus, the operator's login (readable only by the user who started the run)."""
    extra = ()
    if info.get("credentials"):
        from commflock.orchestrator.runtime.credentials import operator_settings

        extra = operator_settings(info["credentials"])
    connect = tuple(e.replace("0.0.0.0", "127.0.0.1").replace("[::]", "[::1]") for e in info["endpoints"])
    return BusConfig(mode="client", connect=connect, extra=extra)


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


#: how long a live command waits for a run that is listed but still opening its router [s]
ROUTER_OPEN_WAIT_S = 10.0


def find_run(run: str) -> dict:
    """The listing of live run ``run``, once its router is open (a run lists itself as it
    claims its name, a moment before the router listens)."""
    deadline = time.monotonic() + ROUTER_OPEN_WAIT_S
    while True:
        info = next((i for i in list_runs() if i["run"] == run), None)
        if info is None:
            names = ", ".join(i["run"] for i in list_runs()) or "none"
            raise CommflockError(f"no live run named {run!r} on this machine (live runs: {names})")
        if info.get("endpoints") and info.get("out_dir"):
            return info
        if time.monotonic() > deadline:
            raise CommflockError(f"run {run!r} has not opened its router in {ROUTER_OPEN_WAIT_S:g} s")
        time.sleep(0.05)  # the listing is a file the run rewrites: nothing to wait on but time


def _client(run: str) -> "zenoh.Session":
    return zenoh.open(zenoh_config(client_config(find_run(run))))


def send_heading(run: str, alpha: float) -> None:
    """Steer a running formation: publish the linear weight's heading alpha [rad] (eq. 4.14)."""
    with _client(run) as session, SequencedPublishers(session) as publishers:
        publishers.put(keys.operator_heading(run), FormationHeading, alpha=float(alpha))


def send_fault(run: str, action: str, target: str) -> None:
    """Ask the orchestrator of ``run`` to apply ``action`` to ``target`` now.

    ``target`` is ``agent/<id>``, ``radio``, ``world`` or ``recorder`` (``/0`` may follow
    the last three). Raises :class:`CommflockError` for another action or target.
    """
    if action not in FAULT_ACTIONS:
        raise CommflockError(f"unknown action {action!r}; use one of {', '.join(FAULT_ACTIONS)}")
    try:
        name = process_name(target)
    except ValueError as exc:
        raise CommflockError(str(exc)) from None
    with _client(run) as session, SequencedPublishers(session) as publishers:
        publishers.put(keys.operator_fault(run), FaultRequest, action=action, target=name)
