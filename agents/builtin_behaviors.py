"""The table of built-in behaviors (each module is imported only when a run uses it)."""

from __future__ import annotations

from agents.behavior import register_behavior

__all__ = ["register_all"]


def register_all() -> None:
    def hold() -> type:
        from agents.simple import Hold

        return Hold

    def goto() -> type:
        from agents.simple import GoTo

        return GoTo

    register_behavior("hold", hold)
    register_behavior("goto", goto)
