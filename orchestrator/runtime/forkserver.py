"""A fork server: one pre-loaded process that forks the run's children on request.

Importing zenoh, numpy, scipy, shapely, pymunk and the agents' compiled kernels costs
about a second of CPU; paid by each of a hundred processes on two cores, it would be
most of a launch. The fork server is a fresh interpreter (so it has opened no zenoh
session: forking after ``zenoh.open`` is unsafe) that imports :data:`PRELOAD` once and
then forks every child from there, so a child starts with the stack already loaded.

Both ends of its socket live here. The orchestrator side, :class:`ForkServer`, sends a
request per child (a ``"module:function"`` target, its pickled arguments, a process
title) and gets back, in order on the same stream, the child's pid and later its exit
code: the server is the children's parent, reaps them and relays what ``waitpid`` said,
and when it said it. The server is idle but for that, so it wakes at once on SIGCHLD and
its stamp is the exit's moment (to a fraction of a millisecond), even while the
orchestrator's threads are busy: a process killed from outside (``kill -9``) has its
death timed from its exit, as a planned kill is from its signal. (CLOCK_MONOTONIC, which
``time.monotonic`` reads, is one clock for every process of the machine.)
Each child asks the kernel to kill it when the server dies, and the server exits when
its socket reaches end-of-file, which the kernel brings about as soon as the
orchestrator dies, however it dies: no child outlives its orchestrator. (The server does
not use the kernel's parent-death signal itself: that is tied to the thread that started
it, and a run may be started from a thread that ends before the process does. An
orchestrator that dies during the preload leaves the server to finish importing, about a
second, before it sees the end-of-file.)
"""

from __future__ import annotations

import gc
import importlib
import os
import pickle
import selectors
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Any, Callable, NoReturn

__all__ = ["PRELOAD", "WARM_UP", "SINGLE_THREADED_BLAS", "ChildProcess", "ForkServer", "ForkServerGone", "Spawn",
           "shared_server", "main"]

#: What the server imports before it forks anything: the stack every child runs on.
PRELOAD = (
    "numpy",
    "scipy.spatial",
    "shapely",
    "pymunk",
    "msgpack",
    "zenoh",
    "commflock.bus.messages",
    "commflock.bus.scenario",
    "commflock.bus.proc",
    "commflock.agents.process",
    "commflock.agents.simple",
    "commflock.agents.flocking.behavior",
    "commflock.agents.station.behavior",
    "commflock.agents.formation.behavior",
    "commflock.agents.vehicles.twolevel",
    "commflock.world.process",
    "commflock.radio.process",
    "commflock.orchestrator.runtime.recorder",
)

#: What the server calls after the preload, before it forks anything (``module:function``):
#: work each child's start-up would otherwise repeat alike (the built-in behaviors' table,
#: the parameter records' fields; about 4 ms of CPU a flocking agent).
WARM_UP = ("commflock.agents.process:warm_up",)

#: Single-threaded BLAS in the server and so in every child, unless the user chose: a
#: robot's linear algebra is a few small matrices a tick, and an OpenBLAS pool that a
#: call during the preload starts spins on a core while the swarm launches (measured: the
#: preload's CPU 1.22-1.37 s with it, 1.01-1.22 s without).
SINGLE_THREADED_BLAS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

# Orchestrator to server: a header (request id, length of what follows) and the request,
# pickled; request 0 is the hello (sys.path and the preload list).
_REQUEST = struct.Struct("!II")
# Server to orchestrator: (kind, a, b, when), fixed size; ``when`` is an exit's
# time.monotonic_ns(), 0 for the others.
_REPLY = struct.Struct("!Biiq")
_STARTED, _FAILED, _EXITED = 1, 2, 3  # (request id, pid), (request id, errno), (pid, exit code, when)


@dataclass(frozen=True)
class Spawn:
    """One request: run ``target`` (``"module:function"``) with these arguments, titled so."""

    target: str
    args: tuple = ()
    kwargs: dict = field(default_factory=dict)
    title: str | None = None


class ForkServerGone(RuntimeError):
    """The fork server exited (or could not fork) before it started a child."""


class ChildProcess:
    """A child of the fork server as the orchestrator sees it: pid, exit, exit code.

    ``exitcode`` follows :mod:`multiprocessing`: None while running, the status it
    exited with, or ``-N`` for death by signal N; ``exited_at`` when it exited [s,
    ``time.monotonic()``], as the server reaped it (None if it never ran). ``on_exit`` is
    called on the server's reader thread as soon as the exit is known.
    """

    def __init__(self, on_exit: Callable[["ChildProcess"], None] | None = None) -> None:
        self.on_exit = on_exit
        self._pid: int | None = None
        self.exitcode: int | None = None
        self.exited_at: float | None = None
        self.problem: str | None = None
        self._started = threading.Event()
        self._exited = threading.Event()

    @property
    def pid(self) -> int | None:
        """The child's pid, once the server reported it (waits up to 60 s; None if it failed)."""
        self._started.wait(60.0)
        return self._pid

    def is_alive(self) -> bool:
        return self._started.is_set() and self._pid is not None and not self._exited.is_set()

    def join(self, timeout_s: float | None = None) -> bool:
        """Wait for the child's exit [s]; True if it has exited."""
        return self._exited.wait(timeout_s)

    def _set_started(self, pid: int | None, problem: str | None = None) -> None:
        self._pid, self.problem = pid, problem
        self._started.set()
        if pid is None:
            self._set_exited(None)

    def _set_exited(self, exitcode: int | None, exited_at: float | None = None) -> None:
        self.exitcode = exitcode
        self.exited_at = exited_at
        self._started.set()
        self._exited.set()
        if self.on_exit is not None:
            self.on_exit(self)


class ForkServer:
    """The orchestrator's end: start the server, ask it for children, hear of their exits.

    The server begins importing :data:`PRELOAD` as soon as this is constructed; requests
    sent meanwhile wait in the socket and are served once it is ready.
    """

    def __init__(self, preload: tuple[str, ...] = PRELOAD, warm_up: tuple[str, ...] = WARM_UP) -> None:
        ours, theirs = socket.socketpair()
        env = dict(os.environ)
        for name, value in SINGLE_THREADED_BLAS.items():
            env.setdefault(name, value)
        self._process = subprocess.Popen(
            [sys.executable, "-c", f"from {__name__} import main; main({theirs.fileno()})"],
            pass_fds=(theirs.fileno(),), stdin=subprocess.DEVNULL, env=env)
        theirs.close()
        self._sock = ours
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()
        self._next_id = 1
        self._waiting: dict[int, ChildProcess] = {}  # request id: its child, until the pid comes
        self._running: dict[int, ChildProcess] = {}  # pid: its child, until it exits
        self.closed = threading.Event()
        self._send(0, pickle.dumps({"sys_path": list(sys.path), "preload": tuple(preload),
                                      "warm_up": tuple(warm_up)}))
        threading.Thread(target=self._read, name="commflock-forkserver-reader", daemon=True).start()

    @property
    def pid(self) -> int:
        return self._process.pid

    def alive(self) -> bool:
        return not self.closed.is_set()

    def spawn(self, spawn: Spawn, on_exit: Callable[[ChildProcess], None] | None = None) -> ChildProcess:
        """Ask for a child running ``spawn``; returns at once, the pid follows."""
        child = ChildProcess(on_exit)
        blob = pickle.dumps(spawn, protocol=pickle.HIGHEST_PROTOCOL)
        with self._lock:
            if self.closed.is_set():
                raise ForkServerGone("the fork server has exited")
            request, self._next_id = self._next_id, self._next_id + 1
            self._waiting[request] = child
        try:
            self._send(request, blob)
        except OSError as exc:
            raise ForkServerGone(f"the fork server has exited ({exc})") from None
        return child

    def close(self) -> None:
        """Stop the server (its children, if any are left, die with it) and wait for it."""
        try:
            self._sock.shutdown(socket.SHUT_WR)  # the server's end-of-file
        except OSError:
            pass
        self._process.wait()
        self.closed.wait(5.0)
        self._sock.close()

    def _send(self, request: int, blob: bytes) -> None:
        with self._send_lock:
            self._sock.sendall(_REQUEST.pack(request, len(blob)) + blob)

    def _read(self) -> None:
        reader = self._sock.makefile("rb")
        while True:
            frame = reader.read(_REPLY.size)
            if len(frame) < _REPLY.size:
                break
            kind, a, b, when_ns = _REPLY.unpack(frame)
            with self._lock:
                if kind == _STARTED:
                    child = self._waiting.pop(a)
                    self._running[b] = child
                elif kind == _FAILED:
                    child = self._waiting.pop(a)
                else:
                    child = self._running.pop(a)
            if kind == _STARTED:
                child._set_started(b)
            elif kind == _FAILED:
                child._set_started(None, f"fork failed: {os.strerror(b)}")
            else:
                child._set_exited(b, when_ns / 1e9)
        with self._lock:
            self.closed.set()
            left = [*self._waiting.values(), *self._running.values()]
            self._waiting.clear()
            self._running.clear()
        for child in left:  # each was killed with the server (PR_SET_PDEATHSIG)
            if child._started.is_set():
                child._set_exited(-signal.SIGKILL, time.monotonic())
            else:
                child._set_started(None, "the fork server exited")


_SHARED: ForkServer | None = None
_SHARED_LOCK = threading.Lock()


def shared_server() -> ForkServer:
    """This process's fork server, started on first use (and again if it has exited).

    One per orchestrator process, so that its imports are paid once for every run the
    process makes (a test session, a sweep).
    """
    global _SHARED
    with _SHARED_LOCK:
        if _SHARED is None or not _SHARED.alive():
            _SHARED = ForkServer()
        return _SHARED


# -- the server -------------------------------------------------------------------------
def main(fd: int) -> None:
    """The server process: read the hello, import the preload, fork on request until EOF."""
    sock = socket.socket(fileno=fd)
    frames = _Frames(sock)
    hello = frames.next_blocking()
    if hello is None:
        return
    settings = pickle.loads(hello[1])
    sys.path[:] = settings["sys_path"]
    # A Ctrl-C reaches the whole process group; the orchestrator stops the children in order.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    for name in settings["preload"]:
        try:
            importlib.import_module(name)
        except ImportError:  # a child that needs it reports the error in its own traceback
            pass
    for target in settings["warm_up"]:
        module_name, _, function = target.partition(":")
        try:
            getattr(importlib.import_module(module_name), function)()
        except Exception:  # only work saved: each child then does it, or reports why it cannot
            pass
    # The preload's objects to the collector's permanent generation: a child's collections
    # then never walk them, nor write their headers, which would copy every page they lie on
    # (in a thousand children: seconds of page faults and a private copy of each page).
    gc.collect()
    gc.freeze()
    own_nice = _raise_priority()
    try:
        _serve(sock, frames, own_nice)
    except (BrokenPipeError, ConnectionResetError):
        pass  # the orchestrator died between a request and our answer; each child dies with us


#: The server's nice value while it serves, where the system permits it (root or
#: CAP_SYS_NICE): one process forking in turn would otherwise get the same share of the
#: CPU as each of the dozens of children starting up beside it (the orchestrator keeps
#: those to :data:`commflock.orchestrator.runtime.run.LAUNCH_WINDOW`). Each child goes
#: back to the nice value the server started with.
SERVER_NICE = -10


def _raise_priority() -> int:
    """Take :data:`SERVER_NICE` if permitted; return the nice value the children get."""
    own = os.getpriority(os.PRIO_PROCESS, 0)
    try:
        os.setpriority(os.PRIO_PROCESS, 0, min(own, SERVER_NICE))
    except OSError:  # not permitted: serve at the priority we have
        pass
    return own


def _serve(sock: socket.socket, frames: "_Frames", child_nice: int) -> None:
    wake_r, wake_w = os.pipe()
    os.set_blocking(wake_r, False)
    os.set_blocking(wake_w, False)
    signal.set_wakeup_fd(wake_w)  # SIGCHLD wakes the selector
    signal.signal(signal.SIGCHLD, lambda signum, frame: None)
    selector = selectors.DefaultSelector()
    selector.register(sock, selectors.EVENT_READ)
    selector.register(wake_r, selectors.EVENT_READ)
    me = os.getpid()
    pending = frames.take()  # requests that came in with the hello
    while True:
        for request, blob in pending:
            try:
                pid = os.fork()
            except OSError as exc:
                sock.sendall(_REPLY.pack(_FAILED, request, exc.errno or 0, 0))
                continue
            if pid == 0:
                selector.close()
                for fd in (wake_r, wake_w):
                    os.close(fd)
                sock.close()
                _child(blob, me, child_nice)
            sock.sendall(_REPLY.pack(_STARTED, request, pid, 0))
        pending = []
        for key, _ in selector.select():
            if key.fileobj is sock:
                requests = frames.read_available()
                if requests is None:
                    return  # the orchestrator is gone; each child dies with us
                pending.extend(requests)
            else:
                while True:
                    try:
                        if not os.read(wake_r, 512):
                            break
                    except BlockingIOError:
                        break
                _reap(sock)


def _reap(sock: socket.socket) -> None:
    while True:
        try:
            pid, status = os.waitpid(-1, os.WNOHANG)
        except ChildProcessError:
            return
        if pid == 0:
            return
        sock.sendall(_REPLY.pack(_EXITED, pid, os.waitstatus_to_exitcode(status), time.monotonic_ns()))


def _child(blob: bytes, server: int, nice: int) -> NoReturn:
    """In a freshly forked child: become the process asked for, run it, exit with its status."""
    if os.getpriority(os.PRIO_PROCESS, 0) != nice:
        os.setpriority(os.PRIO_PROCESS, 0, nice)  # raising one's nice value is always permitted
    signal.set_wakeup_fd(-1)
    signal.signal(signal.SIGCHLD, signal.SIG_DFL)
    code = 1
    try:
        from commflock.bus.proc import die_with_parent, set_title

        die_with_parent(server)
        spawn: Spawn = pickle.loads(blob)
        if spawn.title:
            set_title(spawn.title)
        module, _, name = spawn.target.partition(":")
        getattr(importlib.import_module(module), name)(*spawn.args, **spawn.kwargs)
        code = 0
    except SystemExit as exc:
        code = _exit_status(exc.code)
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except (OSError, ValueError):
                pass
        os._exit(code)


def _exit_status(code: Any) -> int:
    """What ``sys.exit(code)`` makes the exit status, as the interpreter does."""
    if code is None:
        return 0
    if isinstance(code, int):
        return code & 0xFF
    print(code, file=sys.stderr)
    return 1


class _Frames:
    """The server's reader of requests: whole frames out of what the socket gave."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buffer = bytearray()

    def take(self) -> list[tuple[int, bytes]]:
        """The whole frames in the buffer, taken out of it."""
        out = []
        while len(self.buffer) >= _REQUEST.size:
            request, size = _REQUEST.unpack_from(self.buffer)
            end = _REQUEST.size + size
            if len(self.buffer) < end:
                break
            out.append((request, bytes(self.buffer[_REQUEST.size:end])))
            del self.buffer[:end]
        return out

    def read_available(self) -> list[tuple[int, bytes]] | None:
        """The whole frames after one read; None at end-of-file."""
        data = self.sock.recv(1 << 16)
        if not data:
            return None
        self.buffer += data
        return self.take()

    def next_blocking(self) -> tuple[int, bytes] | None:
        """The next frame, waiting for it; None at end-of-file."""
        while True:
            if len(self.buffer) >= _REQUEST.size:
                request, size = _REQUEST.unpack_from(self.buffer)
                end = _REQUEST.size + size
                if len(self.buffer) >= end:
                    blob = bytes(self.buffer[_REQUEST.size:end])
                    del self.buffer[:end]
                    return request, blob
            data = self.sock.recv(1 << 16)
            if not data:
                return None
            self.buffer += data
