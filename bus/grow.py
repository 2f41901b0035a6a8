"""What ``--agents`` grows so that a scenario holds more agents than it was written for.

A group given more agents than the scenario gives it keeps the shape and density of its
start: a grid's columns grow with the square root of the count ratio (so the grid keeps
its aspect, not one long strip), a random start's box grows about its centre so its area
grows with the count; a hexagonal patch or a line grows by itself. If the starts then leave
the map, each side they cross moves out to hold them with the smallest margin the
scenario's own starts keep from its bounds (at least one body's diameter). A group at its
own count or fewer, and a map its starts fit, are left exactly as written: the scenario's
own runs do not change.

:func:`grown_scenario` is what :meth:`commflock.bus.scenario.Scenario.with_overrides`
applies; :func:`growth_notes` names what it changed (``commflock validate`` and ``run``
print them).
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING

import numpy as np

from commflock.bus.starts import start_positions

if TYPE_CHECKING:
    from commflock.bus.scenario import GroupSpec, Scenario, StartSpec

__all__ = ["grown_start", "grown_scenario", "growth_notes"]


def grown_start(start: StartSpec, own: int, count: int) -> StartSpec:
    """``start`` grown from ``own`` agents to ``count`` at the same density (unchanged if ``count <= own``).

    Examples
    --------
    >>> from commflock.bus.scenario import StartSpec
    >>> grown_start(StartSpec(kind="grid", columns=5), 20, 1000).columns
    36
    >>> grown_start(StartSpec(kind="grid", columns=5), 20, 20).columns
    5
    """
    if count <= own:
        return start
    ratio = math.sqrt(count / own)
    if start.kind == "grid":
        return replace(start, columns=max(start.columns, math.ceil(start.columns * ratio)))
    if start.kind == "random":
        xmin, ymin, xmax, ymax = start.box
        cx, cy, hx, hy = (xmin + xmax) / 2, (ymin + ymax) / 2, ratio * (xmax - xmin) / 2, ratio * (ymax - ymin) / 2
        return replace(start, box=(cx - hx, cy - hy, cx + hx, cy + hy))
    return start  # hex patches and lines grow by themselves; explicit lists cannot


def _start_box(scenario: Scenario) -> tuple[np.ndarray, np.ndarray, float]:
    """The lower-left and upper-right corners [m] of the starts' bodies, and the largest radius [m]."""
    pts = np.asarray(start_positions(scenario), dtype=float).reshape(-1, 2)
    radii = np.array([scenario.agent_group(i).radius_m for i in range(len(pts))])
    return (pts - radii[:, None]).min(axis=0), (pts + radii[:, None]).max(axis=0), float(radii.max())


def grown_scenario(scenario: Scenario, groups: tuple[GroupSpec, ...]) -> Scenario:
    """``scenario`` with ``groups`` (its own, recounted), their starts and its map grown to hold them.

    Parameters
    ----------
    scenario : Scenario
        The scenario as written (its groups' counts are the "own" counts).
    groups : tuple of GroupSpec
        The same groups in the same order with their new counts.

    Returns
    -------
    Scenario
        Identical to ``scenario`` but for the counts where nothing needs to grow.
    """
    grown = tuple(replace(g, start=grown_start(g.start, old.count, g.count)) for old, g in zip(scenario.groups, groups))
    out = replace(scenario, groups=grown)
    if not scenario.groups or out.agent_count == 0:
        return out
    xmin, ymin, xmax, ymax = scenario.world.bounds
    lo, hi, radius = _start_box(out)
    if lo[0] >= xmin and lo[1] >= ymin and hi[0] <= xmax and hi[1] <= ymax:
        return out
    own_lo, own_hi, _ = _start_box(scenario)
    pad = max(2.0 * radius, float(min(own_lo[0] - xmin, own_lo[1] - ymin, xmax - own_hi[0], ymax - own_hi[1])))
    bounds = (min(xmin, float(lo[0]) - pad), min(ymin, float(lo[1]) - pad),
              max(xmax, float(hi[0]) + pad), max(ymax, float(hi[1]) + pad))
    return replace(out, world=replace(out.world, bounds=bounds))


def growth_notes(written: Scenario, grown: Scenario) -> list[str]:
    """One line per field ``--agents`` grew from ``written`` to ``grown`` (empty if none).

    Examples: ``groups[0].start.columns: 5 -> 36``, ``world.bounds: [0, 0, 160, 160] -> [...]``.
    """
    notes = []
    for i, (a, b) in enumerate(zip(written.groups, grown.groups)):
        if a.start.columns != b.start.columns and b.start.kind == "grid":
            notes.append(f"groups[{i}].start.columns: {a.start.columns} -> {b.start.columns}")
        if a.start.box != b.start.box and b.start.kind == "random":
            notes.append(f"groups[{i}].start.box: {_numbers(a.start.box)} -> {_numbers(b.start.box)}")
    if written.world.bounds != grown.world.bounds:
        notes.append(f"world.bounds: {_numbers(written.world.bounds)} -> {_numbers(grown.world.bounds)}")
    return notes


def _numbers(values: tuple[float, ...]) -> str:
    return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"
