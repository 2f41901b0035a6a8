"""Replaying logs: republish them on zenoh, or re-execute every process's step and compare.

:func:`check_log` is the determinism contract shipped as a function (the tests and
``commflock replay --check`` both call it): for every agent it rebuilds the behavior as
the agent process did, feeds it the inputs it received (``sense``, ``link``, earlier
the yielding neighbours each ``sense`` reports) in the order it answered them, and compares every output with the
recorded ``status`` bit for bit: the command it carries and the mode, waypoint and safe
region (which neighbours yield comes with each ``sense``). A restarted agent (its sequence numbers
start again from 0) is re-created at the tick it rejoined, as the real one was.

A status lost in transport (a gap in the agent's status ``seq``: a session the router
dropped on an overloaded machine, a lossy link between sites) is not a mismatch of the
agent's: the agent planned a tick the log has no answer for. The checker then tries the
recorded senses between the statuses either side of the gap, in order, for the one(s)
the agent must have planned — the one after which its next status is reproduced — and
goes on from there; the report counts the statuses lost (``CheckReport.lost``).

The world and the radio are re-executed too (:mod:`commflock.orchestrator.logs.replay_world`):
the world from its first recorded state (each restarted world from its own) with the
statuses it integrated, the radio from the recorded world states; every ``world/state``,
``sense``, ``link`` and ``radio/base`` they publish is compared bit for bit. Spans that
cannot be re-executed (a world state lost in transport, ...) are listed in
``CheckReport.skipped`` with the reason.
"""

from __future__ import annotations

import copy
import itertools
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from commflock.bus.errors import LogError
from commflock.bus.log import LogContents, key_matches, read_log
from commflock.bus.messages import Inbox, Link, Sense, Status
from commflock.bus.scenario import scenario_from_dict
from commflock.bus.vehicles import VehicleKind

__all__ = ["Mismatch", "CheckReport", "check_log", "replay_log"]


@dataclass(frozen=True)
class Mismatch:
    """The first output of one process that the re-execution did not reproduce.

    ``agent`` is the process's id within its ``role`` (agent, world or radio: the world
    and the radio are 0); ``what`` names the message and field.
    """

    agent: int
    k: int
    what: str
    recorded: Any
    recomputed: Any
    role: str = "agent"


#: at most this many ways to place the lost statuses of one gap are tried
MAX_GAP_TRIALS = 256


@dataclass
class CheckReport:
    """What :func:`check_log` re-executed: steps, first mismatch per process, statuses lost.

    ``steps`` counts the agents' steps; ``world_ticks`` and ``radio_ticks`` the world's
    publications and the radio's answers re-executed (over ``world_incarnations`` and
    ``radio_incarnations`` processes: restarts start new ones); ``skipped`` names each span
    that could not be re-executed and why.
    """

    agents: int = 0
    steps: int = 0
    mismatches: list[Mismatch] = field(default_factory=list)
    lost: int = 0
    #: why the log ends early ("" for a complete log): only what it holds was checked
    truncated: str = ""
    world_ticks: int = 0
    radio_ticks: int = 0
    world_incarnations: int = 0
    radio_incarnations: int = 0
    skipped: list[str] = field(default_factory=list)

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
    from commflock.agents.process import make_behavior, observation_from, safe_step

    log = read_log(path)
    log.require_intact("nothing was re-executed")  # a damaged file must not read as an agent's mismatch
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
    report.truncated = log.problem if log.truncated else ""
    if report.steps == 0:
        cut = f" (the log is truncated: {log.problem})" if log.truncated else ""
        raise LogError(f"{path}: the log holds no agent step to re-execute{cut}")
    _check_world_and_radio(log, run, scenario_dict, report)
    return report


def _check_world_and_radio(log: LogContents, run: str, scenario_dict: dict, report: CheckReport) -> None:
    from commflock.orchestrator.logs.replay_world import check_radio, check_world

    world = check_world(log, run, scenario_dict)
    report.world_ticks, report.world_incarnations = world.steps, world.incarnations
    radio = check_radio(log, run, scenario_dict)
    report.radio_ticks, report.radio_incarnations = radio.steps, radio.incarnations
    for role, done in (("world", world), ("radio", radio)):
        report.skipped.extend(done.skipped)
        if done.mismatch is not None:
            report.mismatches.append(Mismatch(0, *done.mismatch, role=role))


def _decoded(log: LogContents, key: str, cls: type) -> list:
    return list(log.decoded(key, cls))


def _vehicle_of(scenario_dict: dict, agent: int) -> VehicleKind:
    first = 0
    for g in scenario_dict["groups"]:
        if agent < first + g["count"]:
            return VehicleKind(g["vehicle"])
        first += g["count"]
    return VehicleKind.DISC


def _check_agent(log, run, agent, scenario_dict, report, make_behavior, observation_from, step):
    prefix = f"commflock/{run}/agent/{agent}"
    senses: dict[int, list[Sense]] = {}
    for s in _decoded(log, f"{prefix}/sense", Sense):
        senses.setdefault(s.k, []).append(s)
    links = {m.k: m for m in _decoded(log, f"{prefix}/link", Link)}
    by_radio = scenario_from_dict(scenario_dict).radio.r2r_by_radio
    inboxes = {m.k: m for m in _decoded(log, f"{prefix}/inbox", Inbox) if m.id == agent}
    statuses = _decoded(log, f"{prefix}/status", Status)
    behavior = state = None
    used: dict[int, int] = {}
    previous: Status | None = None

    def run_step(state_in: Any, sense: Sense, st: Status | None) -> tuple[Any, Any]:
        # the operator's heading the agent had is in its status; a lost status took it along
        heading = float(st.extra["heading_in"]) if st is not None and "heading_in" in st.extra else None
        # with robot-to-robot radio, no inbox recorded is an empty one, as the agent took it
        inbox = (inboxes.get(sense.k) or Inbox(seq=0, k=sense.k, t=sense.t, id=agent)) if by_radio else None
        obs = observation_from(sense, links.get(sense.k) if behavior.needs_radio else None, heading, inbox)
        return step(behavior, state_in, obs)

    for st in statuses:
        if st.seq == 0 or behavior is None:  # a new incarnation of the agent
            behavior = make_behavior(agent, scenario_dict)
            state = behavior.initial_state()
            previous = None
        candidates = senses.get(st.k, [])
        nth = used.get(st.k, 0)
        if nth >= len(candidates):
            return Mismatch(agent, st.k, "sense", "a status for this tick", "no recorded sense")
        used[st.k] = nth + 1
        sense = candidates[nth]
        gap = st.seq - previous.seq - 1 if previous is not None else 0
        if gap > 0:
            resumed = _resynchronised(state, gap, senses, previous, st, sense, run_step)
            if resumed is None:
                return Mismatch(agent, st.k, "lost", f"{gap} status(es) lost before this one",
                                "no recorded senses between reproduce it")
            state, action = resumed
            report.steps += gap
            report.lost += gap
        else:
            state, action = run_step(state, sense, st)
        report.steps += 1
        mismatch = _compare(agent, st, action)
        if mismatch is not None:
            return mismatch
        previous = st
    return None


def _compare(agent: int, st: Status, action: Any) -> Mismatch | None:
    """The first field of the recorded status ``st`` that ``action`` does not reproduce."""
    recomputed = (action.cmd_kind, (float(action.u[0]), float(action.u[1])))
    if (st.cmd_kind, st.u) != recomputed:
        return Mismatch(agent, st.k, "cmd", (st.cmd_kind, st.u), recomputed)
    got = (action.mode, action.waypoint and tuple(map(float, action.waypoint)),
           tuple(tuple(map(float, p)) for p in action.safe_region))
    want = (st.mode, st.waypoint, st.safe_region)
    if got != want:
        return Mismatch(agent, st.k, "status", want, got)
    return None


def _resynchronised(state: Any, gap: int, senses: dict[int, list[Sense]], before: Status, st: Status,
                    sense: Sense, run_step: Callable[[Any, Sense, Status | None], tuple[Any, Any]],
                    ) -> tuple[Any, Any] | None:
    """The agent's state and action after the ``gap`` steps whose statuses were lost and the
    step of ``st`` itself.

    The lost steps planned ``gap`` of the senses recorded after the tick of ``before`` and
    before ``st.k``, in order (the rest the agent skipped, acting on the newest), with the
    operator's heading of ``before`` (what they had is lost with them). The placement
    kept is the first after which the status ``st`` is reproduced; None if none is (or
    more than :data:`MAX_GAP_TRIALS` would have to be tried).
    """
    between = [s for k in sorted(senses) if before.k < k < st.k for s in senses[k]]
    for trial, chosen in enumerate(itertools.combinations(between, gap)):
        if trial >= MAX_GAP_TRIALS:
            return None
        trial_state = copy.deepcopy(state)  # a behavior's state may hold mutable parts
        for lost in chosen:
            trial_state, _ = run_step(trial_state, lost, before)
        after, action = run_step(trial_state, sense, st)
        if _compare(-1, st, action) is None:
            return after, action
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
