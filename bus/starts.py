"""Where a scenario's agents start: grids, lines, hexagonal patches, seeded random boxes."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from commflock.bus.errors import ScenarioError

if TYPE_CHECKING:
    from commflock.bus.scenario import Scenario, StartSpec

__all__ = ["start_positions", "hex_patch"]


def start_positions(scenario: Scenario) -> list[tuple[float, float]]:
    """Every agent's start position [m], seeded by the scenario's seed for ``random`` starts."""
    rng = np.random.default_rng([scenario.seed, 0x5EED])
    out: list[tuple[float, float]] = []
    for gi, group in enumerate(scenario.groups):
        s = group.start
        if s.kind == "explicit":
            out.extend(s.positions[: group.count])
        elif s.kind == "hex":
            out.extend(hex_patch(group.count, s.spacing_m, s.origin, s.direction_rad))
        elif s.kind in ("grid", "line"):
            cols = s.columns if s.kind == "grid" else group.count
            c, sn = math.cos(s.direction_rad), math.sin(s.direction_rad)
            for j in range(group.count):
                row, col = divmod(j, cols)
                dx, dy = col * s.spacing_m, row * s.spacing_m
                out.append((s.origin[0] + c * dx - sn * dy, s.origin[1] + sn * dx + c * dy))
        else:
            out.extend(_random_start(s, group.count, rng, scenario.source, gi))
        if s.jitter_m > 0.0:
            # a stream of its own per group: the random starts' draws stay as they were
            jitter = np.random.default_rng([scenario.seed, 0x717, gi])
            r = s.jitter_m * np.sqrt(jitter.uniform(size=group.count))
            a = jitter.uniform(0.0, 2.0 * math.pi, size=group.count)
            first = len(out) - group.count
            out[first:] = [(x + dr * math.cos(da), y + dr * math.sin(da))
                           for (x, y), dr, da in zip(out[first:], r, a)]
    return out


def hex_patch(n: int, spacing: float, origin: tuple[float, float], rotation: float = 0.0):
    """The ``n`` points of a hexagonal lattice of side ``spacing`` [m] nearest ``origin``.

    Ties in distance are broken by angle, so a patch grows ring by ring, deterministically.
    """
    rings = int(math.ceil(math.sqrt(n))) + 2
    pts = []
    for row in range(-rings, rings + 1):
        for col in range(-rings, rings + 1):
            x = (col + 0.5 * (row % 2)) * spacing
            y = row * spacing * math.sqrt(3) / 2
            pts.append((x, y))
    pts.sort(key=lambda p: (round(math.hypot(*p), 9), round(math.atan2(p[1], p[0]) % (2 * math.pi), 9)))
    c, s = math.cos(rotation), math.sin(rotation)
    return [(origin[0] + c * x - s * y, origin[1] + s * x + c * y) for x, y in pts[:n]]


def _random_start(s: StartSpec, n: int, rng: np.random.Generator, source: str, gi: int):
    xmin, ymin, xmax, ymax = s.box
    pts: list[tuple[float, float]] = []
    tries = 0
    while len(pts) < n:
        tries += 1
        if tries > 20000 * n:
            raise ScenarioError(source, f"groups[{gi}].start.box",
                                f"cannot place {n} agents {s.min_separation_m} m apart; enlarge the box")
        p = (float(rng.uniform(xmin, xmax)), float(rng.uniform(ymin, ymax)))
        if all(math.hypot(p[0] - q[0], p[1] - q[1]) >= s.min_separation_m for q in pts):
            pts.append(p)
    return pts
