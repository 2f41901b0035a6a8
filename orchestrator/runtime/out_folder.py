"""The output folder a run holds: locked for the run, with room kept for its summary.

Two runs writing one folder would interleave their logs and overwrite each other's
summary. A run takes an exclusive ``flock`` on ``DIR/.commflock.lock`` before it writes
anything there and keeps it until its outputs are written; a second run into the same
folder is refused with one line and touches nothing (the lock file exists already, and
opening it changes nothing). The lock goes with the process, however it ends.

A full disk must still leave a summary that says so. So the run also reserves
:data:`RESERVE_BYTES` in ``DIR/.commflock-reserve`` (allocated, not sparse) before it
launches, and frees it just before writing its outputs: whatever filled the disk
meanwhile, there is room for ``summary.json``. A folder that cannot hold the reserve,
or cannot be written at all, is refused before anything starts.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
from pathlib import Path

from commflock.bus.errors import CommflockError

__all__ = ["OutputFolder", "OutputInUse", "OutputNotWritable", "LOCK_NAME", "RESERVE_NAME", "RESERVE_BYTES",
           "is_disk_full"]

LOCK_NAME = ".commflock.lock"
RESERVE_NAME = ".commflock-reserve"
#: Room kept for the outputs written after a full disk [bytes] (a summary is a few KiB).
RESERVE_BYTES = 256 * 1024


class OutputInUse(CommflockError):
    """Another live run holds the output folder."""

    def __init__(self, folder: Path, holder: dict) -> None:
        who = ", ".join(f"{k} {holder[k]}" for k in ("run", "pid") if k in holder)
        super().__init__(f"--out {folder}: the output folder of a live run ({who or 'unknown run'}); "
                         "choose another folder or wait for that run to end")


class OutputNotWritable(CommflockError):
    """The output folder cannot be created or written, or has no room."""

    def __init__(self, folder: Path, reason: str) -> None:
        super().__init__(f"--out {folder}: cannot write there: {reason}")


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` says the disk (or the user's quota) is full."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT)


class OutputFolder:
    """``with OutputFolder(path, run) as out:`` holds ``path`` for run ``run``.

    Raises :class:`OutputInUse` or :class:`OutputNotWritable` on entry; call
    :meth:`free_reserve` just before writing the outputs.
    """

    def __init__(self, path: Path, run: str) -> None:
        self.path = Path(path)
        self.run = run
        self._fd: int | None = None

    def __enter__(self) -> "OutputFolder":
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path / LOCK_NAME, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError as exc:
            raise OutputNotWritable(self.path, exc.strerror or str(exc)) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _read_holder(fd)
            os.close(fd)
            raise OutputInUse(self.path, holder) from None
        self._fd = fd
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, json.dumps({"run": self.run, "pid": os.getpid()}).encode(), 0)
            self._reserve()
        except OSError as exc:
            self.__exit__()
            reason = "no space left for a run's outputs" if is_disk_full(exc) else exc.strerror or str(exc)
            raise OutputNotWritable(self.path, reason) from None
        return self

    def _reserve(self) -> None:
        fd = os.open(self.path / RESERVE_NAME, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_CLOEXEC, 0o644)
        try:
            os.posix_fallocate(fd, 0, RESERVE_BYTES)
        except OSError:
            os.close(fd)
            (self.path / RESERVE_NAME).unlink(missing_ok=True)
            raise
        os.close(fd)

    def free_reserve(self) -> None:
        """Give the reserved room back, for the outputs about to be written."""
        (self.path / RESERVE_NAME).unlink(missing_ok=True)

    def __exit__(self, *exc: object) -> None:
        if self._fd is None:
            return
        self.free_reserve()
        os.close(self._fd)  # the lock file stays: removing it would let two runs lock two files
        self._fd = None


def _read_holder(fd: int) -> dict:
    try:
        info = json.loads(os.pread(fd, 4096, 0) or b"{}")
        return info if isinstance(info, dict) else {}
    except (OSError, ValueError):
        return {}
