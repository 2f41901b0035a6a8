"""The in-process router's access-control trace, read off file descriptor 1.

zenoh's Rust side writes its tracing lines to the process's fd 1, not to Python's
``logging``, and its tracing subscriber is set once per process. So, once per process,
fd 1 becomes a pipe that a thread reads, while ``sys.stdout`` is pointed at a duplicate of
the original fd 1: Python's own output goes straight where it went before, the lines of
zenoh's access-control target go to the counter of the run being counted (or nowhere),
and any other line written to fd 1 (another zenoh target the user asked for in
``RUST_LOG``, a child's output) is passed on to the original unchanged. Nothing of the
trace reaches the terminal, whether stdout is a terminal, a pipe or a file.

The fork server of :mod:`commflock.orchestrator.runtime.launcher` is started before any
run opens its router, so the run's processes keep the original stdout.
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import itertools
import os
import sys
import threading
from typing import Iterator

import zenoh

from commflock.bus.acl_trace import ACL_DIRECTIVE, ACL_TARGET, AclTraceCounter

__all__ = ["RouterTrace", "router_trace"]

_TARGET = ACL_TARGET.encode()
_SYNC = b"\x00commflock-trace-sync "
#: room for a burst of trace lines while the reader waits for the GIL (F_SETPIPE_SZ)
_PIPE_BYTES = 1 << 20
_SYNC_TIMEOUT_S = 10.0


class RouterTrace:
    """fd 1 as a pipe read by a daemon thread; access-control lines go to :meth:`counting`'s counter."""

    def __init__(self) -> None:
        sys.stdout.flush()
        self._original = os.dup(1)
        read_fd, write_fd = os.pipe()
        with contextlib.suppress(OSError):  # a smaller pipe only means shorter bursts
            fcntl.fcntl(write_fd, getattr(fcntl, "F_SETPIPE_SZ", 1031), _PIPE_BYTES)
        os.dup2(write_fd, 1)
        os.close(write_fd)
        self._redirect_python_stdout()
        self._lock = threading.Lock()
        self._counter: AclTraceCounter | None = None
        self._seen_sync = 0
        self._synced = threading.Condition(self._lock)
        self._sync_numbers = itertools.count(1)
        self._start_tracing()
        threading.Thread(target=self._read, args=(read_fd,), name="commflock-router-trace", daemon=True).start()

    def _redirect_python_stdout(self) -> None:
        stdout = sys.stdout
        try:
            on_fd1 = stdout is not None and stdout.fileno() == 1
        except (AttributeError, OSError, ValueError):  # replaced by a test harness or a GUI: leave it
            on_fd1 = False
        if on_fd1:
            raw = io.FileIO(self._original, "w", closefd=False)
            sys.stdout = io.TextIOWrapper(raw, encoding=stdout.encoding, errors=stdout.errors,
                                          line_buffering=stdout.line_buffering or raw.isatty())

    @staticmethod
    def _start_tracing() -> None:
        """zenoh's tracing at the access-control target's trace level, plus what ``RUST_LOG`` asks."""
        previous = os.environ.get("RUST_LOG")
        os.environ["RUST_LOG"] = f"{previous},{ACL_DIRECTIVE}" if previous else ACL_DIRECTIVE
        try:
            zenoh.init_log_from_env_or("error")  # a no-op where the process's subscriber was set already
        finally:
            if previous is None:
                del os.environ["RUST_LOG"]
            else:
                os.environ["RUST_LOG"] = previous

    def _read(self, fd: int) -> None:
        pending = b""
        while True:
            chunk = os.read(fd, 1 << 16)
            if not chunk:
                return
            *lines, pending = (pending + chunk).split(b"\n")
            for line in lines:
                self._line(line)

    def _line(self, line: bytes) -> None:
        if line.startswith(_SYNC):
            with self._lock:
                self._seen_sync = int(line[len(_SYNC):])
                self._synced.notify_all()
        elif _TARGET in line:
            with self._lock:
                if self._counter is not None:
                    self._counter.feed(line.decode("utf-8", "replace"))
        else:
            with contextlib.suppress(OSError):  # the original stdout closed: nothing to pass on to
                os.write(self._original, line + b"\n")

    def sync(self) -> bool:
        """Wait until every line written to fd 1 before this call has been read (False: timed out)."""
        number = next(self._sync_numbers)
        os.write(1, _SYNC + str(number).encode() + b"\n")
        with self._lock:
            return self._synced.wait_for(lambda: self._seen_sync >= number, timeout=_SYNC_TIMEOUT_S)

    @contextlib.contextmanager
    def counting(self, counter: AclTraceCounter) -> Iterator[AclTraceCounter]:
        """Feed ``counter`` the access-control lines until the block ends (read up to its end)."""
        with self._lock:
            self._counter = counter
        try:
            yield counter
        finally:
            self.sync()
            with self._lock:
                self._counter = None


_TRACE: list[RouterTrace] = []  # the process's one capture (zenoh's subscriber is per process)
_TRACE_LOCK = threading.Lock()


def router_trace() -> RouterTrace:
    """The process's :class:`RouterTrace`, set up on the first call."""
    with _TRACE_LOCK:
        if not _TRACE:
            _TRACE.append(RouterTrace())
        return _TRACE[0]
