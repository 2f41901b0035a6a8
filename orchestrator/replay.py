"""Replaying logs: republish them on zenoh, or re-execute every agent's step and compare.

:func:`check_log` is the determinism contract shipped as a function (the tests and
``commflock replay --check`` both call it): for every agent it rebuilds the behavior as
the agent process did, feeds it the inputs it received (``sense``, ``link``, earlier
the yielding neighbours each ``sense`` reports) in the order it answered them, and compares every output with the
recorded ``status`` bit for bit: the command it carries and the mode, waypoint and safe
region (which neighbours yield comes with each ``sense``). A restarted agent (its sequence numbers
start again from 0) is re-created at the tick it rejoined, as the real one was.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bus.errors import LogError
from bus.log import LogContents, key_matches, read_log
from bus.messages import Link, Sense, Status

__all__ = ["Mismatch", "CheckReport", "check_log", "replay_log"]


@dataclass(frozen=True)
class Mismatch:
    """The first output of one agent that the re-execution did not reproduce."""

    agent: int
    k: int
    what: str
    recorded: Any
    recomputed: Any


@dataclass
class CheckReport:
    agents: int = 0
    steps: int = 0
    mismatches: list[Mismatch] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.mismatches and self.steps > 0


def _run_of(log: LogContents) -> str:
    run = log.metadata.get("run")
    if run:
        return run
    for rec in log.records:
        return rec.key.split("/")[1]
    raise LogError(f"{log.path}: empty log")


def _scenario_dict(log: LogContents, run: str) -> dict:
    """The resolved scenario the run used (recorded in the log by the orchestrator)."""
    import json

    text = log.metadata.get("scenario_json")
    if not text:
        raise LogError(f"{log.path}: the log does not carry its scenario (recorded by an older commflock?)")
    return json.loads(text)


def check_log(path: Path) -> CheckReport:
    """Re-execute every agent's steps from the log and compare with what it published."""
    from agents.process import make_behavior, observation_from, safe_step

    log = read_log(path)
    run = _run_of(log)
    scenario_dict = _scenario_dict(log, run)
    n = sum(g["count"] for g in scenario_dict["groups"])
    report = CheckReport(agents=n)
    for agent in range(n):
        vehicle = _vehicle_of(scenario_dict, agent)
        step = lambda b, s, o, v=vehicle: safe_step(b, s, o, v)  # noqa: E731
        mismatch = _check_agent(log, run, agent, scenario_dict, report, make_behavior, observation_from, step)
        if mismatch is not None:
            report.mismatches.append(mismatch)
    return report


def _decoded(log: LogContents, key: str, cls: type) -> list:
    return list(log.decoded(key, cls))


def _vehicle_of(scenario_dict: dict, agent: int) -> str:
    first = 0
    for g in scenario_dict["groups"]:
        if agent < first + g["count"]:
            return g["vehicle"]
        first += g["count"]
    return "disc"


def _check_agent(log, run, agent, scenario_dict, report, make_behavior, observation_from, step):
    prefix = f"commflock/{run}/agent/{agent}"
    senses: dict[int, list[Sense]] = {}
    for s in _decoded(log, f"{prefix}/sense", Sense):
        senses.setdefault(s.k, []).append(s)
    links = {m.k: m for m in _decoded(log, f"{prefix}/link", Link)}
    statuses = _decoded(log, f"{prefix}/status", Status)
    behavior = state = None
    used: dict[int, int] = {}
    for st in statuses:
        if st.seq == 0 or behavior is None:  # a new incarnation of the agent
            behavior = make_behavior(agent, scenario_dict)
            state = behavior.initial_state()
        candidates = senses.get(st.k, [])
        nth = used.get(st.k, 0)
        if nth >= len(candidates):
            return Mismatch(agent, st.k, "sense", "a status for this tick", "no recorded sense")
        used[st.k] = nth + 1
        sense = candidates[nth]
        heading = float(st.extra["heading_in"]) if "heading_in" in st.extra else None  # the operator's input it had
        obs = observation_from(sense, links.get(st.k) if behavior.needs_radio else None, heading)
        state, action = step(behavior, state, obs)
        report.steps += 1
        recomputed = (action.cmd_kind, (float(action.u[0]), float(action.u[1])))
        if (st.cmd_kind, st.u) != recomputed:
            return Mismatch(agent, st.k, "cmd", (st.cmd_kind, st.u), recomputed)
        got = (action.mode, action.waypoint and tuple(map(float, action.waypoint)),
               tuple(tuple(map(float, p)) for p in action.safe_region))
        want = (st.mode, st.waypoint, st.safe_region)
        if got != want:
            return Mismatch(agent, st.k, "status", want, got)
    return None


def replay_log(path: Path, *, rate: float = 1.0, start_s: float | None = None, end_s: float | None = None,
               pattern: str | None = None, session: Any = None, progress: Any = None) -> int:
    """Republish a log's messages with their original timing scaled by ``rate``.

    Parameters
    ----------
    path : Path
        The ``log.mcap`` to replay.
    rate : float
        Speed-up factor: 2 plays twice as fast (``inf`` for as fast as possible).
    start_s, end_s : float, optional
        Window in seconds since the first message (receive time).
    pattern : str, optional
        Only keys matching this zenoh-style pattern.
    session : zenoh.Session
        Where to publish.

    Returns
    -------
    int
        The number of messages published.
    """
    if not rate > 0:
        raise ValueError(f"rate must be > 0, got {rate}")
    log = read_log(path)
    if not log.records:
        return 0
    t0 = log.records[0].log_time_ns
    pubs: dict[str, Any] = {}
    wall0 = time.monotonic()
    first_offset = None
    sent = 0
    for rec in log.records:
        offset = (rec.log_time_ns - t0) / 1e9
        if start_s is not None and offset < start_s:
            continue
        if end_s is not None and offset >= end_s:
            break
        if pattern and not key_matches(rec.key, pattern):
            continue
        if first_offset is None:
            first_offset = offset
        delay = (offset - first_offset) / rate - (time.monotonic() - wall0)
        if delay > 0:
            time.sleep(delay)
        pub = pubs.get(rec.key)
        if pub is None:
            import zenoh

            pub = session.declare_publisher(rec.key, congestion_control=zenoh.CongestionControl.BLOCK)
            pubs[rec.key] = pub
        pub.put(rec.payload)
        sent += 1
        if progress is not None:
            progress(sent)
    for pub in pubs.values():
        pub.undeclare()
    return sent
