"""Modules loaded on first attribute access (the standard library's ``LazyLoader``)."""

from __future__ import annotations

import importlib.util
import sys
from types import ModuleType

__all__ = ["lazy_module"]


def lazy_module(name: str) -> ModuleType:
    """``name``, imported now if it already is, else on first use of one of its attributes.

    For modules that cost a lot to import and that only some importers use: the compiled
    kernels load numba (about half a second) that the orchestrator, which imports the
    behaviors only to prepare their maps, never needs. Once loaded it is the plain module.
    An ``import`` statement of ``name`` anywhere loads it too (the import system reads
    the module's ``__spec__``), which is how a process that needs it loads it up front.
    """
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        raise ImportError(f"no module named {name!r}")
    loader = importlib.util.LazyLoader(spec.loader)
    spec.loader = loader
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    loader.exec_module(module)
    return module
