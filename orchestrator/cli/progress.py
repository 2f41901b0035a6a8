"""A progress bar for long commands, on a terminal only."""

from __future__ import annotations

import sys

__all__ = ["ProgressBar"]


class ProgressBar:
    """A rich progress bar on a terminal (nothing otherwise); ``tick(total)`` advances it by one."""

    def __init__(self, label: str, *, quiet: bool = False) -> None:
        self.label = label
        self.quiet = quiet or not sys.stderr.isatty()
        self.progress = None
        self.task = None

    def __enter__(self):
        if not self.quiet:
            from rich.progress import Progress

            self.progress = Progress(transient=True)
            self.progress.start()
        return self.tick

    def tick(self, total: int) -> None:
        if self.progress is None:
            return
        if self.task is None:
            self.task = self.progress.add_task(self.label, total=total)
        self.progress.advance(self.task)

    def __exit__(self, *exc: object) -> None:
        if self.progress is not None:
            self.progress.stop()
