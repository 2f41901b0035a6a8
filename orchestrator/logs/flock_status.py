"""What the flocking agents' ``status`` messages of a log say about Props. 4.3.1 and 4.3.2.

Every planning step of Algorithm 2 publishes its waypoint, the safe region it planned in
and the navigation function's value before and after the step (``extra["nf"]``,
``extra["nf_next"]``); this module reads them back and counts the steps that break
either proposition's premise.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import shapely

from commflock.bus.keys import ROOT
from commflock.bus.log import read_log
from commflock.bus.messages import Status

__all__ = ["StatusChecks", "status_checks"]

#: the status keys of every run and agent in a log
_STATUS_KEYS = f"{ROOT}/*/agent/*/status"


@dataclass(frozen=True)
class StatusChecks:
    """Counts over a log's flocking statuses (see :func:`status_checks`).

    Attributes
    ----------
    steps : int
        Statuses of a planned move (mode ``moving`` or ``mirrored``).
    stayed : int
        Statuses with no feasible step (mode ``stayed``).
    outside_region : int
        Moves whose waypoint lies farther than the slack outside the safe region the
        status carries.
    largest_outside_m : float
        The largest distance of a waypoint outside its region [m] (0 when none is).
    nf_violations : int
        Moves whose planned step fails ``nf_next < nf - epsilon`` (constraint (4.5)).
    least_nf_decrease_m : float
        The smallest planned decrease ``nf - nf_next`` over the moves [m] (``inf`` when
        there is none).
    last_mode : dict
        Per agent id, the mode of its last flocking status.
    """

    steps: int
    stayed: int
    outside_region: int
    largest_outside_m: float
    nf_violations: int
    least_nf_decrease_m: float
    last_mode: dict[int, str]


def status_checks(log_path: Path, epsilon: float, *, slack_m: float = 1e-6) -> StatusChecks:
    """Check every flocking ``status`` of a log against Props. 4.3.1 and 4.3.2.

    Parameters
    ----------
    log_path : Path
        A run's ``log.mcap``.
    epsilon : float
        ε of constraint (4.5) [m].
    slack_m : float, default 1e-6
        How far outside its safe region a waypoint may lie before it counts [m]: the
        round-off of the region's vertices as published.

    Returns
    -------
    StatusChecks
        The counts; statuses of other behaviors, without a waypoint, or of an agent
        standing still to yield (§4.3.3) are not moves and count in neither.

    Examples
    --------
    A log without statuses has no moves:

    >>> import tempfile
    >>> from commflock.bus.log import LogWriter
    >>> path = Path(tempfile.mkdtemp()) / "log.mcap"
    >>> with LogWriter(path):
    ...     pass
    >>> status_checks(path, 0.01).steps
    0
    """
    steps = stayed = outside = violations = 0
    worst_out, least_drop = 0.0, float("inf")
    last_mode: dict[int, str] = {}
    for st in read_log(log_path).decoded(_STATUS_KEYS, Status):
        if st.behavior != "flocking" or st.waypoint is None:
            continue
        last_mode[st.id] = st.mode
        if st.mode == "stayed":
            stayed += 1
            continue
        if st.mode == "yielding":
            continue
        steps += 1
        if len(st.safe_region) >= 3:
            dist = float(shapely.distance(shapely.Polygon(st.safe_region), shapely.Point(st.waypoint)))
            worst_out = max(worst_out, dist)
            outside += int(dist > slack_m)
        if "nf" in st.extra and "nf_next" in st.extra:
            drop = float(st.extra["nf"]) - float(st.extra["nf_next"])
            if np.isfinite(drop):
                least_drop = min(least_drop, drop)
                # (4.5) is strict: a step that lowers NF by exactly ε fails it
                violations += int(not drop > epsilon)
    return StatusChecks(steps, stayed, outside, worst_out, violations, least_drop, last_mode)
