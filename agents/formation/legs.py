"""Steering a formation by position: the weight's heading for each leg of a route.

The thesis steers its formations with the linear weight (4.14) and turns its slope "over
time" (§4.4.4); a fixed clock only works if the formation keeps the pace it was tuned for
(fig4.16 strung out between the walls and the schedule turned before the stragglers had
cleared a gap). ``heading_legs`` instead lists the route as legs, each with the heading
``alpha`` of the weight and a finish line; every car switches to the next leg when *it*
has passed the line, judged from its own position (GPS) alone, so the steering is
decentralised and needs no clock and no messages. Leg progress is kept in the behavior's
state and only advances, so waypoint noise near a line cannot switch a car back.

A leg's finish line passes through its point ``past`` ``[x, y]`` (metres) perpendicular
to its heading; a car has passed it once it is on the heading's side (``(q - past) ·
(cos α, sin α) >= 0``). The last leg has no ``past``: either a heading the formation keeps,
or ``hold = true``, φ ≡ 1 (k_φ = 0 in §4.4.2), where the formation stops and keeps its
lattice (used at the exit of the labyrinth, so the cars gather there instead of piling up
against the far wall). On a hold leg the waypoint noise (4.15) is centred on zero: as
printed it is not zero-mean, and a standing formation would drift with its mean.

In a scenario (radians, metres)::

    heading_legs = [{ alpha = 0.0, past = [80.0, 0.0] },     # east until x >= 80
                    { alpha = 1.5708, past = [0.0, 52.0] },  # north until y >= 52
                    { hold = true }]                          # then stop
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

__all__ = ["Leg", "parse_legs", "parse_schedule", "leg_after"]

_LEG_KEYS = {"alpha", "past", "hold"}


@dataclass(frozen=True)
class Leg:
    """One leg of a route.

    Attributes
    ----------
    alpha : float or None
        Heading of the linear weight (4.14) on this leg, radians; None: hold (φ ≡ 1).
    past : (float, float) or None
        A point of the finish line, metres; None: the last leg, which never ends.
    """

    alpha: float | None
    past: tuple[float, float] | None = None

    def passed(self, q: Sequence[float]) -> bool:
        """Whether position ``q`` (metres) is on the far side of this leg's finish line."""
        if self.past is None or self.alpha is None:
            return False
        return ((q[0] - self.past[0]) * math.cos(self.alpha) + (q[1] - self.past[1]) * math.sin(self.alpha)) >= 0.0


def _finite(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def parse_legs(value: Any) -> tuple[Leg, ...]:
    """Validate ``heading_legs`` (see the module docstring) into legs.

    Parameters
    ----------
    value : list of tables
        ``[{alpha = rad, past = [x, y]}, ..., {alpha = rad} or {hold = true}]``.

    Returns
    -------
    tuple of Leg

    Raises
    ------
    ValueError
        Naming the leg (from 0) and what is wrong with it.

    Examples
    --------
    >>> legs = parse_legs([{"alpha": 0.0, "past": [80.0, 0.0]}, {"hold": True}])
    >>> legs[0].passed((79.0, 5.0)), legs[0].passed((80.5, 5.0))
    (False, True)
    """
    if not isinstance(value, (list, tuple)) or not value:
        raise ValueError("heading_legs: expected a non-empty list of legs [{alpha = rad, past = [x, y]}, ...]")
    legs = []
    for i, raw in enumerate(value):
        where = f"heading_legs[{i}]"
        last = i == len(value) - 1
        if not isinstance(raw, dict):
            raise ValueError(f"{where}: expected a table {{alpha = rad, past = [x, y]}}, got {raw!r}")
        unknown = set(raw) - _LEG_KEYS
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)}; a leg has {sorted(_LEG_KEYS)}")
        hold = raw.get("hold", False)
        if not isinstance(hold, bool):
            raise ValueError(f"{where}.hold: expected true or false, got {hold!r}")
        if hold and not last:
            raise ValueError(f"{where}: only the last leg may hold (the formation stops there for good)")
        if hold and "alpha" in raw:
            raise ValueError(f"{where}: a hold leg has no alpha (φ ≡ 1); drop one of them")
        alpha = raw.get("alpha")
        if not hold and not _finite(alpha):
            raise ValueError(f"{where}.alpha: expected the weight's heading in radians, got {alpha!r}")
        past = raw.get("past")
        if last and past is not None:
            raise ValueError(f"{where}: the last leg never ends; remove its past")
        if not last:
            ok = isinstance(past, (list, tuple)) and len(past) == 2 and all(_finite(c) for c in past)
            if not ok:
                raise ValueError(f"{where}.past: expected a point [x, y] in metres of the leg's finish line, "
                                 f"got {past!r}")
        legs.append(Leg(None if hold else float(alpha), None if last else (float(past[0]), float(past[1]))))
    return tuple(legs)


def parse_schedule(value: Any) -> tuple[tuple[float, float], ...]:
    """Validate ``heading_schedule`` ``[[t_s, alpha], ...]`` (seconds, radians, times not decreasing).

    Raises
    ------
    ValueError
        Naming the entry and what is wrong with it.
    """
    if not isinstance(value, (list, tuple)) or not value:
        raise ValueError("heading_schedule: expected a non-empty list [[t_s, alpha], ...]")
    out = []
    for i, entry in enumerate(value):
        if not (isinstance(entry, (list, tuple)) and len(entry) == 2 and all(_finite(v) for v in entry)):
            raise ValueError(f"heading_schedule[{i}]: expected [t_s, alpha] (seconds, radians), got {entry!r}")
        if out and entry[0] < out[-1][0]:
            raise ValueError(f"heading_schedule[{i}]: time {entry[0]} s is before the previous {out[-1][0]} s")
        out.append((float(entry[0]), float(entry[1])))
    return tuple(out)


def leg_after(legs: Sequence[Leg], leg: int, q: np.ndarray | Sequence[float]) -> int:
    """The leg a car at ``q`` (metres) is on after leg ``leg``: every finish line passed is left behind.

    Examples
    --------
    >>> legs = parse_legs([{"alpha": 0.0, "past": [10.0, 0.0]}, {"alpha": 1.57, "past": [0.0, 5.0]},
    ...                    {"hold": True}])
    >>> leg_after(legs, 0, (12.0, 6.0)), leg_after(legs, 0, (12.0, 1.0)), leg_after(legs, 2, (0.0, 0.0))
    (2, 1, 2)
    """
    while leg < len(legs) - 1 and legs[leg].passed(q):
        leg += 1
    return leg
