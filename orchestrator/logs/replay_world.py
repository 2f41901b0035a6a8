"""Re-executing the world and the radio from a log, bit for bit.

:func:`check_world` rebuilds the world's pure step (:mod:`commflock.world.step`) as the
world process did and feeds it what the log recorded of its inputs; every ``world/state``
and every ``sense`` it publishes is encoded again and compared with the recorded bytes.
:func:`check_radio` does the same for the radio (:mod:`commflock.radio.step`) and its
``link`` and ``radio/base`` messages. Both are called by
:func:`commflock.orchestrator.logs.replay.check_log`.

What the world's inputs are, read back from the log:

- the tokens present at each publication: the ``alive`` flags of the recorded state;
- the command each body integrated: the status of that tick whose ``seq`` the next
  state names in ``applied`` (-1: braked; a status that came after the deadline is in
  the log but was not integrated, and only ``applied`` says so);
- the yield notices heard before a publication: the statuses recorded between the
  world's previous state and this one, in the order the recorder received them (the
  world's own order of arrival is not recorded; the two differ only for a status that
  came late and announced a yield);
- the wall-clock ``timing`` each state relays, which nothing can recompute: it is taken
  from the record and the rest of the bytes are compared.

A world process restarted from a recorded state starts a new *incarnation* (its
``world/state`` seq starts again from 0). The first incarnation is rebuilt from the
scenario, each later one from its own first state, as the orchestrator restored it
(the restarted world heard no status before its first publication). In real time an
agent whose token went during a tick and that sent no fresh command is counted by
the world against the tokens present when it integrated, which the log does not hold;
the check counts against those present at the tick's publication.

The radio's inputs are the world states: each answer (its ``radio/base`` message and
the links before it) answered the newest state of its tick recorded before it; a
restarted radio (its seq starts again) starts from nothing delivered, as the process does.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import msgspec
from msgspec.structs import replace

from commflock.bus.log import LogContents, LogRecord
from commflock.bus.messages import BaseReceived, Inbox, Link, Message, MessageError, R2RFrames, Sense, Status, \
    WorldState, decode_as, encode
from commflock.bus.scenario import scenario_from_dict

__all__ = ["RoleCheck", "check_world", "check_radio", "first_difference"]


@dataclass
class RoleCheck:
    """What one role's re-execution did: ticks stepped, the first mismatch, spans left out."""

    steps: int = 0
    mismatch: tuple[int, str, Any, Any] | None = None  # (k, what, recorded, recomputed)
    skipped: list[str] = field(default_factory=list)
    incarnations: int = 0


def first_difference(recorded: Any, recomputed: Any, path: str = "") -> tuple[str, Any, Any] | None:
    """The first place where two plain values (maps, lists, numbers) differ, as (path, a, b)."""
    if isinstance(recorded, dict) and isinstance(recomputed, dict):
        for key in list(recorded) + [k for k in recomputed if k not in recorded]:
            found = first_difference(recorded.get(key), recomputed.get(key), f"{path}.{key}" if path else str(key))
            if found is not None:
                return found
        return None
    if isinstance(recorded, (list, tuple)) and isinstance(recomputed, (list, tuple)):
        for i, (a, b) in enumerate(zip(recorded, recomputed)):
            found = first_difference(a, b, f"{path}[{i}]")
            if found is not None:
                return found
        if len(recorded) != len(recomputed):
            return f"{path} (length)", len(recorded), len(recomputed)
        return None
    if type(recorded) is not type(recomputed) or recorded != recomputed:
        return path, recorded, recomputed
    return None


def _same_bytes(rec: LogRecord, recorded: Message, recomputed: Message, what: str,
                **taken: Any) -> tuple[str, Any, Any] | None:
    """None if ``recomputed`` (with the recorded seq and ``taken`` fields) encodes to the record's
    bytes; else (what.field, recorded value, recomputed value)."""
    mine = replace(recomputed, seq=recorded.seq, **taken)
    if encode(mine) == rec.payload:
        return None
    diff = first_difference(msgspec.to_builtins(recorded), msgspec.to_builtins(mine))
    if diff is None:  # equal values, other bytes (an int for a float): name the message
        return what, rec.payload, encode(mine)
    return f"{what} {diff[0]}", diff[1], diff[2]


def _decode(rec: LogRecord, cls: type) -> Any:
    try:
        return decode_as(rec.payload, cls)
    except MessageError:
        return None


@dataclass
class _Incarnation:
    """One world process's records: its states (with the statuses heard before each) and senses."""

    states: list[tuple[LogRecord, WorldState, list[Status]]] = field(default_factory=list)
    senses: dict[tuple[int, int], tuple[LogRecord, Sense]] = field(default_factory=dict)  # (agent, k)
    # (agent, k, seq) -> a status recorded while this world ran: the commands it may have integrated
    statuses: dict[tuple[int, int, int], Status] = field(default_factory=dict)


def _world_incarnations(log: LogContents, run: str, n: int) -> list[_Incarnation]:
    prefix = f"commflock/{run}/"
    state_key = prefix + "world/state"
    out: list[_Incarnation] = []
    heard: list[Status] = []
    last_seq = -1
    for rec in log.records:
        key = rec.key
        if key == state_key:
            st = _decode(rec, WorldState)
            if st is None:
                continue
            if not out or st.seq <= last_seq:
                out.append(_Incarnation())
                heard = []  # a restarted world heard nothing before its first publication
            last_seq = st.seq
            out[-1].states.append((rec, st, heard))
            heard = []
        elif not key.startswith(prefix + "agent/"):
            continue
        elif key.endswith("/status"):
            status = _decode(rec, Status)
            if status is None or not 0 <= status.id < n:
                continue
            heard.append(status)
            if out:
                out[-1].statuses[(status.id, status.k, status.seq)] = status
        elif key.endswith("/sense") and out:
            sense = _decode(rec, Sense)
            if sense is not None:
                out[-1].senses.setdefault((sense.id, sense.k), (rec, sense))
    return out


def check_world(log: LogContents, run: str, scenario_dict: dict) -> RoleCheck:
    """Re-execute every incarnation of the world from the log and compare its messages."""
    from commflock.world import step as world_step

    scenario = scenario_from_dict(scenario_dict)
    n = scenario.agent_count
    result = RoleCheck()
    incarnations = _world_incarnations(log, run, n)
    result.incarnations = len(incarnations)
    for number, inc in enumerate(incarnations):
        first_rec, first, _ = inc.states[0]
        if number == 0 and first.k == 0:
            state = world_step.initial_state(scenario)
        else:
            state = world_step.initial_state(scenario, restore=first.to_wire())
        state, out = world_step.publish(state, first.alive, (), first.timing)
        found = _check_tick(inc, first_rec, first, out, n, result)
        for rec, recorded, heard in inc.states[1:]:
            if found is not None:
                break
            if recorded.k != state.k + 1:
                result.skipped.append(f"world incarnation {number + 1}: ticks {state.k + 1}..{recorded.k - 1} "
                                      f"and after: no world/state recorded for them (lost in transport)")
                break
            held, missing = _held(inc, state.k, recorded, n)
            if missing is not None:
                result.skipped.append(f"world incarnation {number + 1}: ticks {state.k}..: the status "
                                      f"{missing} the world integrated is not in the log")
                break
            state, out = world_step.step(state, held, recorded.alive, heard, recorded.timing)
            found = _check_tick(inc, rec, recorded, out, n, result)
        if found is not None:
            result.mismatch = found
            return result
    return result


def _held(inc: _Incarnation, k: int, after: WorldState, n: int) -> tuple[list[Status | None], str | None]:
    """The status each body integrated at tick k, by the seqs ``after`` (tick k + 1) names."""
    held: list[Status | None] = []
    for i in range(n):
        seq = after.applied[i] if len(after.applied) == n else -1
        if seq < 0:
            held.append(None)
            continue
        status = inc.statuses.get((i, k, seq))
        if status is None:
            return held, f"of agent {i} at tick {k} (seq {seq})"
        held.append(status)
    return held, None


def _check_tick(inc: _Incarnation, rec: LogRecord, recorded: WorldState, out: Any, n: int,
                result: RoleCheck) -> tuple[int, str, Any, Any] | None:
    result.steps += 1
    diff = _same_bytes(rec, recorded, out.state, "world/state", timing=recorded.timing)
    if diff is not None:
        return recorded.k, diff[0], diff[1], diff[2]
    for sense in out.senses:
        found = inc.senses.get((sense.id, sense.k))
        if found is None:
            continue  # lost in transport: the world state says what it held
        diff = _same_bytes(found[0], found[1], sense, f"sense of agent {sense.id}")
        if diff is not None:
            return recorded.k, diff[0], diff[1], diff[2]
    return None


def check_radio(log: LogContents, run: str, scenario_dict: dict) -> RoleCheck:
    """Re-execute the radio on the recorded world states and compare its links and totals."""
    from commflock.radio import step as radio_step
    from commflock.radio.model import RadioModel

    scenario = scenario_from_dict(scenario_dict)
    n = scenario.agent_count
    result = RoleCheck()
    prefix = f"commflock/{run}/"
    state_key, base_key = prefix + "world/state", prefix + "radio/base"
    link_keys = {prefix + f"agent/{i}/link": i for i in range(n)}
    # Every world state of each tick: a restarted world publishes its first tick again.
    # The recorder may receive the radio's answer before the state it answers (they
    # reach it by different links), so the states are gathered first.
    of_tick: dict[int, list[WorldState]] = {}
    for rec in log.iter_messages(state_key):
        st = _decode(rec, WorldState)
        if st is not None:
            of_tick.setdefault(st.k, []).append(st)
    used: dict[int, int] = {}                      # per tick, how many of its states were answered
    links: dict[int, tuple[LogRecord, Link]] = {}  # each agent's newest link (the radio's order is kept)
    # robot-to-robot: they follow the tick's radio/base, so they are gathered first (by tick)
    told = _radio_told(log, prefix, n)
    model = state = None
    last_seq = -1
    for rec in log.records:
        key = rec.key
        if key in link_keys:
            link = _decode(rec, Link)
            if link is not None:
                links[link.id] = (rec, link)
            continue
        if key != base_key:
            continue
        base = _decode(rec, BaseReceived)
        if base is None:
            continue
        if model is None:
            model = RadioModel(scenario)
        if state is None or base.seq <= last_seq:
            state = radio_step.initial_state(n, scenario.radio.r2r_by_radio)
            result.incarnations += 1
        elif base.seq != last_seq + 1:
            result.skipped.append(f"radio incarnation {result.incarnations}: from tick {base.k} on: "
                                  f"{base.seq - last_seq - 1} answer(s) lost in transport before it")
            return result
        last_seq = base.seq
        candidates = of_tick.get(base.k, [])[used.get(base.k, 0):]
        if not candidates:
            result.skipped.append(f"radio incarnation {result.incarnations}: from tick {base.k} on: "
                                  f"the world state it answered is not in the log")
            return result
        # Of the tick's states not yet answered, the radio answered the first it got: the
        # first whose answer is reproduced (the others stay for a later answer of the tick).
        first = None
        for index, world in enumerate(candidates):
            after, out = radio_step.step(model, state, world)
            diff = _radio_difference(rec, base, out, links) or _told_difference(out, told)
            if diff is None:
                break
            first = first or diff
        else:
            result.steps += 1
            result.mismatch = (base.k, *first)
            return result
        used[base.k] = used.get(base.k, 0) + index + 1
        state = after
        result.steps += 1
    return result


def _radio_told(log: LogContents, prefix: str, n: int) -> dict[tuple[str, int, int], list]:
    """The recorded inboxes (by agent and tick) and robot-to-robot records (agent -1), each as
    the (record, message) pairs of that tick."""
    keys = {prefix + f"agent/{i}/inbox": i for i in range(n)}
    r2r_key = prefix + "radio/r2r"
    out: dict[tuple[str, int, int], list] = {}
    for rec in log.records:
        if rec.key in keys:
            msg = _decode(rec, Inbox)
            if msg is not None:
                out.setdefault(("inbox", msg.id, msg.k), []).append((rec, msg))
        elif rec.key == r2r_key:
            msg = _decode(rec, R2RFrames)
            if msg is not None:
                out.setdefault(("r2r", -1, msg.k), []).append((rec, msg))
    return out


def _told_difference(out: Any, told: dict[tuple[str, int, int], list]) -> tuple[str, Any, Any] | None:
    """Where the recomputed inboxes and robot-to-robot record differ from every recorded one
    of their tick (none recorded: lost in transport, not compared)."""
    if out is None:
        return None
    computed = [(("inbox", m.id, m.k), m, f"inbox of agent {m.id}") for m in out.inboxes]
    if out.r2r is not None:
        computed.append((("r2r", -1, out.r2r.k), out.r2r, "radio/r2r"))
    for key, message, what in computed:
        diffs = [_same_bytes(rec, msg, message, what) for rec, msg in told.get(key, [])]
        if diffs and all(d is not None for d in diffs):
            return diffs[0]
    return None


def _radio_difference(rec: LogRecord, base: BaseReceived, out: Any,
                      links: dict[int, tuple[LogRecord, Link]]) -> tuple[str, Any, Any] | None:
    """Where a recomputed answer differs from the recorded ``base`` and the links before it."""
    if out is None:
        return "radio/base", "an answer", "none (the world state has another number of bodies)"
    diff = _same_bytes(rec, base, out.base, "radio/base")
    if diff is not None:
        return diff
    for computed in out.links:
        found = links.get(computed.id)
        if found is None or found[1].k != base.k:
            continue  # lost in transport
        diff = _same_bytes(found[0], found[1], computed, f"link of agent {computed.id}")
        if diff is not None:
            return diff
    return None
