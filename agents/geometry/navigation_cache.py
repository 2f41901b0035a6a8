"""Navigation functions cached on disk, keyed by a hash of map, goal and ξ.

The orchestrator builds each navigation function a run needs once, before it launches
the agents; every agent then loads the same cache entry instead of recomputing it (100
agents would otherwise each solve the same grid).

An entry is a directory ``<key>.nf1/`` holding everything the function needs
ready-made, as raw ``.npy`` files: the node values (``values.npy``), the final usable
cell mask (``cell_ok.npy``) and the per-cell corner table the kernels read
(``cell_vals.npy``), with the scalars (format, origin, ξ, goal, requested goal) in
``meta.json``. Loading therefore recomputes nothing, and the arrays are memory-mapped
copy-on-write (``mmap_mode="c"``): all agents share one copy of the pages through the
page cache instead of each holding a private one of several MB, and the arrays stay
writeable, so numba dispatches on the same array type as for a built function (a
read-only array would compile another specialisation in every agent).

An entry is written into a temporary directory and renamed into place, so a reader
never sees half an entry; when another process renamed its entry first, that one is
used. An entry that cannot be read (missing or truncated file, wrong shape) is rebuilt.
Files in another format (``<key>.npz``) are ignored and left alone.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import uuid
from collections.abc import Callable
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from shapely.geometry import Polygon

from commflock.agents.geometry.navigation import NavigationFunction, cache_key
from commflock.bus.scenario import Scenario

__all__ = ["default_cache_dir", "cached_navigation", "scenario_navigation", "read_entry", "write_entry"]

ENTRY_SUFFIX = ".nf1"
"""Name suffix of a cache entry; a new layout takes a new suffix, so code of two layouts
sharing a cache folder does not keep rebuilding the other's entries."""

_ENTRY_FORMAT = "commflock-nf-cache-v1"
_ARRAYS = ("values", "cell_ok", "cell_vals")
_META = "meta.json"

_DAMAGED = (OSError, ValueError, KeyError, TypeError, EOFError)
"""What reading a missing, truncated or mismatched entry raises (json and np.load errors
are ValueErrors; an empty ``.npy`` raises EOFError)."""


def default_cache_dir() -> Path:
    """``$COMMFLOCK_CACHE_DIR`` or ``~/.cache/commflock``, with a ``nav`` folder."""
    base = os.environ.get("COMMFLOCK_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "commflock")
    return Path(base) / "nav"


def _map_array(path: Path) -> NDArray:
    """The array of a ``.npy`` file, memory-mapped copy-on-write, as a plain ndarray.

    The ``np.memmap`` subclass is dropped (a view of the same pages): numba and the
    C-level dispatch then see exactly the type a built function has.
    """
    return np.load(path, mmap_mode="c", allow_pickle=False).view(np.ndarray)


def read_entry(path: str | Path) -> NavigationFunction:
    """Load a cache entry written by :func:`write_entry`, its arrays memory-mapped.

    Parameters
    ----------
    path : str or Path
        The entry's directory.

    Returns
    -------
    NavigationFunction
        Equal bit for bit to the function that was written.

    Raises
    ------
    OSError, ValueError, KeyError, TypeError, EOFError
        When the entry is missing, incomplete, truncated or of another format.
    """
    entry = Path(path)
    meta = json.loads((entry / _META).read_text())
    if meta["format"] != _ENTRY_FORMAT:
        raise ValueError(f"{entry}: format {meta['format']!r}, expected {_ENTRY_FORMAT!r}")
    arrays = {name: _map_array(entry / f"{name}.npy") for name in _ARRAYS}
    return NavigationFunction.from_cache_arrays(
        **arrays, origin=meta["origin"], xi=meta["xi"], goal=meta["goal"], requested_goal=meta["requested_goal"])


def write_entry(nav: NavigationFunction, path: str | Path) -> bool:
    """Store ``nav`` as the cache entry ``path``, atomically.

    The files go to a fresh temporary directory beside ``path``, which is then renamed
    to ``path`` in one step. Renaming a directory onto an existing entry fails, so when
    another process stored the entry first its entry is kept and this one dropped.

    Parameters
    ----------
    nav : NavigationFunction
    path : str or Path
        The entry's directory; its parent must exist.

    Returns
    -------
    bool
        True when this call's entry was installed, False when one was already there.
    """
    entry = Path(path)
    # A unique name of our own (mkdtemp's mode 0700 would hide the entry from other users).
    tmp = entry.with_name(f"{entry.name}.{uuid.uuid4().hex}.tmp")
    tmp.mkdir()
    try:
        for name, arr in nav.cache_arrays().items():
            with open(tmp / f"{name}.npy", "wb") as fh:
                np.save(fh, np.ascontiguousarray(arr), allow_pickle=False)
        # json writes floats with repr, which reads back to the same double.
        meta = {"format": _ENTRY_FORMAT, "origin": nav.origin.tolist(), "xi": nav.xi,
                "goal": nav.goal.tolist(), "requested_goal": nav.requested_goal.tolist()}
        (tmp / _META).write_text(json.dumps(meta, allow_nan=False))
        os.rename(tmp, entry)
        return True
    except OSError as exc:
        # Something is in place already: an entry (rename never replaces a non-empty
        # directory) or a stray file. Anything else is a real failure.
        if exc.errno in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR):
            return False
        raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)  # gone already after a successful rename


def _discard(entry: Path) -> None:
    """Remove a damaged entry: renamed aside first (one step, so other readers see the
    whole entry or none), then deleted. Another process may have removed it already."""
    aside = entry.with_name(f"{entry.name}.{uuid.uuid4().hex}.old")
    try:
        os.rename(entry, aside)
        if aside.is_dir():
            shutil.rmtree(aside, ignore_errors=True)
        else:
            aside.unlink()
    except OSError:
        pass  # another reader discarded it first, or it cannot be removed: the rebuild copes


def cached_navigation(obstacles: list[Polygon], bounds: tuple[float, float, float, float],
                      goal: tuple[float, float], xi: float, cache_dir: str | Path | None = None, *,
                      build: Callable[[], NavigationFunction] | None = None) -> NavigationFunction:
    """Load the navigation function for (map, goal, ξ [m]) from the cache, or build and store it.

    Parameters
    ----------
    obstacles : list of Polygon
        Obstacles, metres.
    bounds : (xmin, ymin, xmax, ymax)
        World rectangle, metres.
    goal : (x, y)
        Goal, metres.
    xi : float
        Grid spacing ξ, metres.
    cache_dir : str or Path, optional
        Cache folder; default :func:`default_cache_dir`.
    build : callable, optional
        Makes the function on a miss; it must return exactly what
        ``NavigationFunction.build(obstacles, bounds, goal, xi)`` does (the default), such as
        :meth:`commflock.agents.geometry.navigation_added.AddedObstacles.build`.

    Returns
    -------
    NavigationFunction
        Its arrays memory-mapped from the entry (unless the entry cannot be read back).
    """
    folder = Path(cache_dir) if cache_dir else default_cache_dir()
    folder.mkdir(parents=True, exist_ok=True)
    entry = folder / f"{cache_key(obstacles, bounds, goal, xi)}{ENTRY_SUFFIX}"
    if os.path.lexists(entry):
        try:
            return read_entry(entry)
        except _DAMAGED:
            _discard(entry)  # a damaged entry is rebuilt
    nav = build() if build is not None else NavigationFunction.build(obstacles, bounds, goal, xi)
    write_entry(nav, entry)  # False: another process stored it first, theirs is used
    try:
        # Mapped from the entry (ours or theirs) rather than the arrays just built: the
        # same pages as every other process, and the private copies are freed.
        return read_entry(entry)
    except _DAMAGED:
        return nav  # unreadable after all (theirs damaged): ours is as good


def scenario_navigation(scenario: Scenario, goal: tuple[float, float], xi: float,
                        cache_dir: str | Path | None = None) -> NavigationFunction:
    """The navigation function of the scenario's map towards ``goal``."""
    obstacles = [Polygon(o.polygon) for o in scenario.world.obstacles]
    return cached_navigation(obstacles, scenario.world.bounds, goal, xi, cache_dir)
