"""Who carries a diversity group's traffic: the rule every member applies to the same reports.

Selection diversity (thesis §2.4.2, §3.2.4): of the group's members, the one with the
highest SNR to the base station carries the group's data. A member knows its own SNR and
the reports the others told it by radio; each applies :func:`carrier` to the reports of
one tick, so members that heard the same reports name the same carrier.

Examples
--------
>>> carrier({3: 10.0, 1: 12.5, 2: 12.5})
1
>>> carrier({}) is None
True
"""

from __future__ import annotations

import math
from typing import Mapping

__all__ = ["carrier", "reports_of_tick"]


def carrier(reports: Mapping[int, float]) -> int | None:
    """The member with the highest reported SNR [dB]; the lowest id among equals.

    Parameters
    ----------
    reports : mapping of int to float
        Member id -> its SNR to the base station [dB] (NaN reports are ignored).

    Returns
    -------
    int or None
        The carrier's id, None when there is no usable report.
    """
    usable = [(snr, i) for i, snr in reports.items() if not math.isnan(snr)]
    if not usable:
        return None
    best = max(snr for snr, _ in usable)
    return min(i for snr, i in usable if snr == best)


def reports_of_tick(heard: Mapping[int, tuple[float, int]], members: range, tick: int) -> dict[int, float]:
    """The SNR [dB] of each member whose newest report heard was measured at ``tick``.

    Parameters
    ----------
    heard : mapping of int to (float, int)
        Sender id -> (SNR [dB], tick measured), as a robot's inbox holds them.
    members : range
        The group's agent ids (other senders are ignored).
    tick : int
        The tick whose measurements are compared.

    Examples
    --------
    >>> reports_of_tick({0: (9.0, 4), 1: (11.0, 3), 7: (20.0, 4)}, range(0, 3), 4)
    {0: 9.0}
    """
    return {i: float(v) for i, (v, k) in heard.items() if i in members and k == tick}
