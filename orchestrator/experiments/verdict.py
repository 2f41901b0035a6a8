"""The verdict policy: how a reproduction row compares its measurement with the thesis.

A row is split into *parts*, one per claim of the thesis it checks. A part carries the
thesis's value (or ``None`` for a qualitative claim), ours, and an accepted band whose
width follows from *how the thesis states the value* (:class:`Source`), never from how
close ours came:

- ``about``: the thesis says "about", "approximately" or "≈": ±20 % of its value; a ratio
  of two such values spans the ratios of their bands' ends;
- ``printed``: a number printed with its digits or an exact formula: ± half a unit in
  the last printed digit (``"17.7"`` → ±0.05);
- ``plot``: a value read off one of the thesis's figures: ± that figure's resolution,
  stated with the part;
- ``trials``: a share observed over ``n`` trials: the 95 % Agresti–Coull interval of
  that share at the thesis's ``n``;
- ``bound``: an inequality or a count the thesis states ("> 99.9 %", "no collisions"):
  checked as stated;
- ``qualitative``: no number in the thesis: a named metric of ours against a stated bar;
- ``sampled``: a share an exact formula predicts, measured over ``n`` samples of ours:
  the formula's value ± 1.96 binomial standard errors at our ``n``.

:func:`judge` turns the parts into the row's verdict: ``reproduced`` when every part
holds, ``differs`` when none does, ``partly`` (naming the parts that hold and those
that do not) otherwise; ``extension`` for a row the project added, whatever its parts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any, Sequence

__all__ = [
    "ABOUT_RELATIVE",
    "Part",
    "RAN_AS",
    "Source",
    "VERDICTS",
    "Verdict",
    "about",
    "about_ratio",
    "bound",
    "judge",
    "plot",
    "printed",
    "qualitative",
    "sampled",
    "trials",
]

#: relative half-width of the band of a value the thesis gives as "about"
ABOUT_RELATIVE = 0.20

VERDICTS = ("reproduced", "partly", "differs", "extension")

#: how a row ran: real swarm processes over zenoh, or the library functions in-process
RAN_AS = ("processes", "library")


class Source(str, Enum):
    """Where a part's accepted band comes from: the way the thesis states its value."""

    ABOUT = "about"
    PRINTED = "printed"
    PLOT = "plot"
    TRIALS = "trials"
    BOUND = "bound"
    QUALITATIVE = "qualitative"
    SAMPLED = "sampled"


@dataclass(frozen=True)
class Part:
    """One claim of a row: the thesis's value, ours, and the band that decides it.

    Attributes
    ----------
    name : str
        What is compared, e.g. ``"iterations to the goal"``.
    source : Source
        How the thesis states the value; fixes the band (module docstring).
    ours : float or None
        Our measured value, in ``unit``; ``None`` when the run never produced it (the
        part then does not hold).
    lo, hi : float
        The accepted band, inclusive, in ``unit`` (``-inf``/``inf`` for one-sided).
    thesis : float or None
        The thesis's value, ``None`` for a qualitative claim.
    tolerance : str
        The band in words with where it comes from, e.g. ``"about: ±20 %"``.
    unit : str
        Unit of ``ours``, ``thesis``, ``lo`` and ``hi`` (``""`` when dimensionless).
    metric : str
        For a qualitative claim, the metric's name (``"hexatic order |psi6|"``).
    """

    name: str
    source: Source
    ours: float | None
    lo: float
    hi: float
    thesis: float | None = None
    tolerance: str = ""
    unit: str = ""
    metric: str = ""

    @property
    def holds(self) -> bool:
        """Whether ``ours`` lies in ``[lo, hi]``."""
        return self.ours is not None and math.isfinite(self.ours) and self.lo <= self.ours <= self.hi

    def to_json(self) -> dict[str, Any]:
        """The part as a JSON object (``source`` as its name, ``holds`` added)."""
        return {
            "name": self.name, "source": self.source.value, "thesis": self.thesis, "ours": self.ours,
            "lo": _finite_or_none(self.lo), "hi": _finite_or_none(self.hi), "tolerance": self.tolerance,
            "unit": self.unit, "metric": self.metric, "holds": self.holds,
        }


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def about(name: str, thesis: float, ours: float | None, *, unit: str = "") -> Part:
    """A value the thesis gives as "about" ``thesis``: band ±:data:`ABOUT_RELATIVE` of it.

    >>> about("iterations", 500, 360).holds
    False
    >>> about("iterations", 500, 401).holds
    True
    """
    half = ABOUT_RELATIVE * abs(thesis)
    return Part(name, Source.ABOUT, ours, thesis - half, thesis + half, thesis,
                f"about: ±{100 * ABOUT_RELATIVE:.0f} %", unit)


def about_ratio(name: str, numerator: float, denominator: float, ours: float | None) -> Part:
    """The ratio of two values the thesis gives as "about": the band spans the ratios of their bands' ends.

    Both ends move by :data:`ABOUT_RELATIVE`, so the band is ``[(1 - r) / (1 + r), (1 + r) / (1 - r)]``
    times ``numerator / denominator``.

    >>> p = about_ratio("without / with", 500, 200, 1.7)
    >>> round(p.lo, 3), round(p.hi, 3), p.holds
    (1.667, 3.75, True)
    """
    r, thesis = ABOUT_RELATIVE, numerator / denominator
    return Part(name, Source.ABOUT, ours, thesis * (1 - r) / (1 + r), thesis * (1 + r) / (1 - r), thesis,
                f"about / about: each ±{100 * r:.0f} %", "")


def printed(name: str, thesis: str, ours: float | None, *, unit: str = "") -> Part:
    """A value printed as ``thesis`` (its digits as in the thesis): band ± half its last digit.

    >>> p = printed("rate", "17.7", 17.71, unit="kbit/s")
    >>> (p.lo, p.hi, p.holds)
    (17.65, 17.75, True)
    """
    value = float(thesis)
    decimals = len(thesis.split(".", 1)[1]) if "." in thesis else 0
    half = 0.5 * 10.0 ** (-decimals)
    return Part(name, Source.PRINTED, ours, round(value - half, decimals + 2), round(value + half, decimals + 2),
                value, f"printed {thesis}: ±{half:g}", unit)


def printed_over(name: str, amount: float, thesis: str, ours: float | None, *, what: str, unit: str = "") -> Part:
    """A rate implied by a printed quantity: ``amount / thesis``, the band ``amount`` over
    the printed value's own band (± half its last digit).

    The thesis prints a time, say, and the row compares a speed over a known distance.

    >>> p = printed_over("mean speed", 873.0, "165", 5.0, what="s over the route 873 m", unit="m/s")
    >>> round(p.thesis, 3), round(p.lo, 3), round(p.hi, 3), p.holds
    (5.291, 5.275, 5.307, False)
    """
    base = printed(name, thesis, None)
    return Part(name, Source.PRINTED, ours, amount / base.hi, amount / base.lo, amount / base.thesis,
                f"printed {thesis} {what}: ±{base.thesis - base.lo:g}", unit)


def plot(name: str, thesis: float, ours: float | None, *, resolution: float, unit: str = "", where: str = "") -> Part:
    """A value read off a thesis figure (``where``): band ± the figure's ``resolution``."""
    if resolution <= 0:
        raise ValueError(f"a plot's resolution must be positive, got {resolution!r}")
    text = f"plot, read off {where or 'the figure'}: ±{resolution:g}{(' ' + unit) if unit else ''}"
    return Part(name, Source.PLOT, ours, thesis - resolution, thesis + resolution, thesis, text, unit)


def trials(name: str, thesis_share: float, ours: float | None, *, n: int) -> Part:
    """A share the thesis observed over ``n`` trials: its 95 % Agresti–Coull interval.

    The interval is that of ``k = thesis_share n`` successes in ``n`` trials,
    ``p~ ± 1.96 sqrt(p~ (1 - p~) / (n + 4))`` with ``p~ = (k + 2) / (n + 4)``, clipped to
    [0, 1]: how precisely ``n`` trials fix the share.

    >>> p = trials("share >= 3 dB", 0.80, 0.95, n=20)
    >>> round(p.lo, 3), round(p.hi, 3), p.holds
    (0.577, 0.923, False)
    """
    if n < 1:
        raise ValueError(f"trials needs n >= 1, got {n!r}")
    z = 1.96
    k = thesis_share * n
    p = (k + 2.0) / (n + 4.0)
    half = z * math.sqrt(p * (1.0 - p) / (n + 4.0))
    return Part(name, Source.TRIALS, ours, max(0.0, p - half), min(1.0, p + half), thesis_share,
                f"trials: 95 % interval at n = {n}", "share")


def sampled(name: str, expected: float, ours: float | None, *, n: int, formula: str) -> Part:
    """A share the exact ``formula`` predicts as ``expected``, measured by us over ``n`` samples.

    The band is ``expected ± 1.96 sqrt(expected (1 - expected) / n)``, clipped to [0, 1]:
    how far ``n`` independent samples of a share ``expected`` stray, 95 % of the time.

    >>> p = sampled("outage", 0.25, 0.27, n=400, formula="(1 - e^-1)^3")
    >>> round(p.lo, 4), round(p.hi, 4), p.holds
    (0.2076, 0.2924, True)
    """
    if n < 1:
        raise ValueError(f"sampled needs n >= 1, got {n!r}")
    if not 0.0 <= expected <= 1.0:
        raise ValueError(f"a share must lie in [0, 1], got {expected!r}")
    half = 1.96 * math.sqrt(expected * (1.0 - expected) / n)
    return Part(name, Source.SAMPLED, ours, max(0.0, expected - half), min(1.0, expected + half), expected,
                f"sampled: {formula} ± 1.96 binomial s.e. at n = {n}", "share")


def bound(name: str, ours: float | None, *, at_least: float = -math.inf, at_most: float = math.inf,
          unit: str = "", thesis: float | None = None) -> Part:
    """An inequality or count the thesis states, checked as stated (``at_least <= ours <= at_most``)."""
    if at_least == -math.inf and at_most == math.inf:
        raise ValueError(f"bound {name!r} states neither at_least nor at_most")
    text = ("= " + f"{at_least:g}" if at_least == at_most else
            " and ".join(s for s in (f">= {at_least:g}" if at_least > -math.inf else "",
                                     f"<= {at_most:g}" if at_most < math.inf else "") if s))
    return Part(name, Source.BOUND, ours, at_least, at_most, thesis, f"bound as stated: {text}", unit)


def qualitative(name: str, metric: str, ours: float | None, *, at_least: float = -math.inf,
                at_most: float = math.inf, why: str, unit: str = "") -> Part:
    """A qualitative claim measured by ``metric``, held to a bar stated with ``why``."""
    if at_least == -math.inf and at_most == math.inf:
        raise ValueError(f"qualitative part {name!r} states no bar")
    if not why:
        raise ValueError(f"qualitative part {name!r} must say why its bar is where it is")
    bar = " and ".join(s for s in (f">= {at_least:g}" if at_least > -math.inf else "",
                                   f"<= {at_most:g}" if at_most < math.inf else "") if s)
    return Part(name, Source.QUALITATIVE, ours, at_least, at_most, None, f"qualitative, bar {bar}: {why}", unit, metric)


@dataclass(frozen=True)
class Verdict:
    """A row's verdict and the parts behind it."""

    kind: str
    held: tuple[str, ...] = ()
    failed: tuple[str, ...] = ()

    def __str__(self) -> str:
        if self.kind == "partly":
            return f"partly (holds: {', '.join(self.held)}; differs: {', '.join(self.failed)})"
        return self.kind


def judge(parts: Sequence[Part], *, extension: bool = False) -> Verdict:
    """The verdict of a row from its parts (the policy of the module docstring).

    Parameters
    ----------
    parts : sequence of Part
        The row's claims, at least one.
    extension : bool, default False
        The row checks something the thesis does not claim (a project addition).

    Returns
    -------
    Verdict
        ``extension`` if ``extension``; else ``reproduced`` (all parts hold), ``differs``
        (none holds) or ``partly`` with the names of the parts that hold and fail.

    >>> str(judge([about("a", 10, 10.5), about("b", 10, 13)]))
    'partly (holds: a; differs: b)'
    """
    if not parts:
        raise ValueError("a row needs at least one part to be judged")
    held = tuple(p.name for p in parts if p.holds)
    failed = tuple(p.name for p in parts if not p.holds)
    if extension:
        return Verdict("extension", held, failed)
    if not failed:
        return Verdict("reproduced", held)
    if not held:
        return Verdict("differs", (), failed)
    return Verdict("partly", held, failed)
