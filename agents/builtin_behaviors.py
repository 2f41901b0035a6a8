"""The table of built-in behaviors (each module is imported only when a run uses it)."""

from __future__ import annotations

import importlib

from commflock.agents.behavior import register_behavior

__all__ = ["BUILTIN", "register_all"]

#: behavior name -> "module:Class"
BUILTIN = {
    "hold": "commflock.agents.simple:Hold",
    "goto": "commflock.agents.simple:GoTo",
    "station": "commflock.agents.station.behavior:Station",
    "flocking": "commflock.agents.flocking.behavior:Flocking",
    "formation": "commflock.agents.formation.behavior:Formation",
    "track": "commflock.agents.tracking.behavior:Track",
    "diversity": "commflock.agents.diversity.behavior:Diversity",
    "sensor": "commflock.agents.tunnel.behavior:Sensor",
    "relay": "commflock.agents.tunnel.behavior:Relay",
}


def _loader(path: str):
    module, _, attr = path.partition(":")
    return lambda: getattr(importlib.import_module(module), attr)


def register_all() -> None:
    for name, path in BUILTIN.items():
        register_behavior(name, _loader(path))
