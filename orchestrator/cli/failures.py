"""What the user sees when a command fails: zenoh's message trimmed, internal errors as a crash report."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from commflock.bus.errors import CommflockError

__all__ = ["zenoh_message", "internal_error", "EXIT_INTERNAL"]


def zenoh_message(exc: Exception) -> str:
    """zenoh's message without the Rust source locations it appends (`` at /path/file.rs:12.``)."""
    import re

    return re.sub(r"\s+at \S+\.rs:\d+\.?", "", str(exc)).strip()


#: exit status of an internal error (EX_SOFTWARE of sysexits.h)
EXIT_INTERNAL = 70


def internal_error(args: argparse.Namespace, exc: BaseException) -> int:
    """Write the traceback to a crash report; print one line naming it."""
    import datetime
    import os
    import tempfile
    import traceback

    from commflock.orchestrator.runtime.live import state_dir

    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    text = (f"commflock {args.command}: {' '.join(sys.argv[1:])}\n"
            + "".join(traceback.format_exception(exc)))
    path = None
    for folder in (lambda: state_dir().parent / "crash", lambda: Path(tempfile.gettempdir())):
        try:
            path = folder() / f"crash-{stamp}-{os.getpid()}.txt"
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text)
            break
        except (OSError, CommflockError):  # the state folder may be what cannot be written
            path = None
    where = f"; the traceback is in {path}" if path else ""
    print(f"commflock: internal error ({exc.__class__.__name__}: {str(exc)[:200]}){where}", file=sys.stderr)
    return EXIT_INTERNAL
