"""status_checks reads a real log: moves inside their region, NF lowered by more than ε."""

from __future__ import annotations

import math

import pytest

from commflock.bus import keys
from commflock.bus.log import LogWriter
from commflock.bus.messages import Status, encode
from commflock.orchestrator.logs.flock_status import status_checks

_SQUARE = ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (0.0, 1.0))
EPS = 0.01


def _status(k: int, agent: int, mode: str, waypoint, *, nf: float = 5.0, nf_next: float = 4.9,
            behavior: str = "flocking", region=_SQUARE) -> Status:
    return Status(seq=k, k=k, t=0.1 * k, id=agent, cmd_kind="velocity", u=(0.0, 0.0), yield_until=-1,
                  offered_bytes=0, behavior=behavior, mode=mode, waypoint=waypoint, safe_region=region,
                  buffer_bytes=0, lag_m=0.0, extra={"nf": nf, "nf_next": nf_next})


def _write(path, statuses) -> None:
    with LogWriter(path) as log:
        for st in statuses:
            log.write(keys.status("r", st.id), encode(st), log_time_ns=st.k * 100_000_000,
                      publish_time_ns=st.k * 100_000_000, sequence=st.seq)


def test_good_moves_count_and_break_nothing(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path, [_status(1, 0, "moving", (0.5, 0.5)), _status(1, 1, "mirrored", (1.0, 0.5), nf_next=4.0),
                  _status(2, 0, "stayed", (0.5, 0.5), nf_next=5.0)])
    c = status_checks(path, EPS)
    assert (c.steps, c.stayed, c.outside_region, c.nf_violations) == (2, 1, 0, 0)
    assert c.largest_outside_m == 0.0
    assert c.least_nf_decrease_m == pytest.approx(0.1)
    assert c.last_mode == {0: "stayed", 1: "mirrored"}


def test_a_waypoint_outside_its_region_is_counted_with_its_distance(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path, [_status(1, 0, "moving", (1.25, 0.5)), _status(1, 1, "moving", (1.0 + 1e-9, 0.5))])
    c = status_checks(path, EPS)
    assert c.outside_region == 1  # the second is within the round-off slack
    assert c.largest_outside_m == pytest.approx(0.25)


def test_a_step_lowering_nf_by_epsilon_or_less_violates_4_5(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path, [_status(1, 0, "moving", (0.5, 0.5), nf=5.0, nf_next=5.0 - EPS),  # (4.5) is strict
                  _status(1, 1, "moving", (0.5, 0.5), nf=5.0, nf_next=5.2),
                  _status(2, 0, "moving", (0.5, 0.5), nf=5.0, nf_next=4.5)])
    c = status_checks(path, EPS)
    assert (c.steps, c.nf_violations) == (3, 2)
    assert c.least_nf_decrease_m == pytest.approx(-0.2)


def test_yielding_other_behaviors_and_idle_statuses_are_not_moves(tmp_path):
    path = tmp_path / "log.mcap"
    _write(path, [_status(1, 0, "yielding", (9.0, 9.0), nf_next=6.0),
                  _status(1, 1, "driving", (9.0, 9.0), behavior="goto"),
                  _status(1, 2, "moving", None)])
    c = status_checks(path, EPS)
    assert (c.steps, c.stayed, c.outside_region, c.nf_violations) == (0, 0, 0, 0)
    assert math.isinf(c.least_nf_decrease_m)
    assert c.last_mode == {0: "yielding"}
