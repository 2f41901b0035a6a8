"""Imported by the launcher's forkserver as it starts: die with the orchestrator.

The forkserver forks every robot process and each of those dies with the forkserver
(``PR_SET_PDEATHSIG``, see :mod:`commflock.bus.proc`). The forkserver itself is only told that its
parent died when it next reads its "alive" pipe, and a SIGKILLed orchestrator was seen to
leave it running with the whole swarm. Importing this module in the forkserver (it is in
the preload list) asks the kernel to SIGKILL it as soon as the orchestrator goes. It acts
only in the process whose parent is the orchestrator named by
``COMMFLOCK_FORKSERVER_PARENT``, so importing it anywhere else does nothing.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys

PR_SET_PDEATHSIG = 1


def _guard() -> None:
    parent = os.environ.get("COMMFLOCK_FORKSERVER_PARENT")
    if not parent or not sys.platform.startswith("linux") or os.getppid() != int(parent):
        return
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        return
    if os.getppid() != int(parent):  # the orchestrator died before the request took hold
        os._exit(1)


_guard()
