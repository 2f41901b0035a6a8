"""One root exception for everything commflock reports to a user, with subclasses that
write their own message: what was wrong, where, and how to fix it."""

from __future__ import annotations

__all__ = ["CommflockError", "ScenarioError", "MessageError", "LogError"]


class CommflockError(Exception):
    """Root of every error commflock reports to a user (the CLI prints it, no traceback)."""


class ScenarioError(CommflockError):
    """A scenario file is wrong: names the file, the field and the problem."""

    def __init__(self, source: str, field: str, problem: str) -> None:
        self.source = source
        self.field = field
        self.problem = problem
        super().__init__(f"{source}: field '{field}': {problem}")


class MessageError(CommflockError):
    """A payload did not decode or failed validation; the receiver drops and counts it."""


class LogError(CommflockError):
    """A message log cannot be read (not MCAP, or corrupt before any complete chunk)."""
