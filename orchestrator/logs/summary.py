"""``summary.json`` and ``trajectories.csv``, computed from the log and nothing else.

The world's ``world/state`` messages carry every pose and the world's own contact
counts; agents' ``status`` messages say what they did (each carries its command); ``events`` say what the
orchestrator saw. Deriving the outputs from the log means a summary can never claim
something the recording does not show. How the run ended (``ended``) is the exception:
the orchestrator knows it, the log's last ``end`` event repeats it for ``summarize``.

A run whose disk filled writes what it still can: ``trajectories.csv`` (removed again if
it did not fit, so no half file remains) and then ``summary.json``, whose
``ended.not_written`` names what is missing.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from typing import Any, Callable

import numpy as np

from commflock.bus.errors import CommflockError, LogError, ScenarioError
from commflock.bus.log import LogContents, read_log
import msgpack

from commflock.bus.messages import (R2R_FAMILIES, BaseReceived, Event, MessageError, ProcessStats, R2RFrames,
                                    RetiredMessage, Status, WorldState, decode, decode_as)
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.orchestrator.logs.diversity_log import diversity_summary
from commflock.orchestrator.logs.tunnel_log import tunnel_summary

__all__ = ["write_outputs", "rebuild_outputs", "summarize", "world_states", "EndOfRun"]

#: ``ended`` from the ticks the log holds: the run's own account of how it ended.
EndOfRun = Callable[[int], dict[str, Any]]


def world_states(log: LogContents, run: str | None = None) -> list[WorldState]:
    """Every decodable ``world/state`` message of the log, in tick order (last one wins)."""
    by_k = {msg.k: msg for msg in log.decoded("commflock/*/world/state", WorldState)}
    return [by_k[k] for k in sorted(by_k)]


def _events(log: LogContents) -> list[Event]:
    return list(log.decoded("commflock/*/events", Event))


def _events_file(path: Path) -> list[Event]:
    out = []
    try:
        lines = path.read_text().splitlines()
    except OSError:
        return out
    for line in lines:
        try:
            raw = json.loads(line)
            raw.pop("wall_ns", None)
            out.append(decode_as(msgpack.packb(raw), Event))
        except (ValueError, MessageError):
            continue
    return out


def _process_stats(log: LogContents) -> tuple[int, dict[str, int], dict[str, float], dict[str, float]]:
    """Rejects in all, rejects per process, and CPU seconds per role (summed over its
    processes): in all, and since each process's first tick (start-up excluded)."""
    total = 0
    by_process: dict[str, int] = {}
    cpu: dict[str, float] = {}
    ticking: dict[str, float] = {}
    for msg in log.decoded("commflock/*/stats/**", ProcessStats):
        by_process[f"{msg.role}/{msg.ident}"] = by_process.get(f"{msg.role}/{msg.ident}", 0) + msg.rejected
        total += msg.rejected
        cpu[msg.role] = cpu.get(msg.role, 0.0) + msg.cpu_s
        if msg.cpu_ticking_s > 0.0:
            ticking[msg.role] = ticking.get(msg.role, 0.0) + msg.cpu_ticking_s
    return total, by_process, cpu, ticking


def summarize(scenario: Scenario, log: LogContents, *, run: str, timings: dict[str, float] | None = None,
              interrupted: bool = False, events_path: Path | None = None) -> dict[str, Any]:
    """The summary of a run from its log (see docs/architecture.md for each figure).

    Faults and deaths come from the orchestrator's ``events.jsonl`` when it exists (it
    survives a killed recorder), otherwise from the log's ``events``.
    """
    timings = timings or {}
    states = world_states(log)
    events = _events(log)
    if events_path is not None and events_path.exists():
        recorder_events = [e for e in events if e.kind == "recorder_stats"]
        events = _events_file(events_path) + recorder_events
    n = scenario.agent_count
    last = states[-1] if states else None
    # Alive at the end: as the world saw it at the tick the orchestrator ended the run. A
    # world stopped mid-run may publish one more tick after the agents stopped (and their
    # tokens went), which would count them dead.
    end = next((e for e in reversed(events) if e.kind == "end" and e.target == "run"), None)
    at_end = [st for st in states if end is None or st.k <= end.k]
    alive_state = at_end[-1] if at_end else last
    ticks = last.k if last else 0
    sim_time = ticks * scenario.dt_s
    wall = float(timings.get("wall_s", math.nan))
    rejected = 0
    for rec in log.records:
        try:
            decode(rec.payload)
        except RetiredMessage:  # a type of older logs (uplink, yield, control): no fault of theirs
            pass
        except MessageError:
            rejected += 1
    recorder_stats = next((e.detail for e in reversed(events) if e.kind == "recorder_stats"), {})
    goal_radius = scenario.goal.radius_m
    goals = [scenario.agent_goal(i) for i in range(n)]
    reached_at = None
    reached_final: list[bool] = [False] * n
    if states and all(g is not None for g in goals):
        g = np.array(goals, dtype=float)
        for st in states:
            p = np.array(st.poses)[:, :2]
            dist = np.hypot(*(p - g).T)
            alive = np.array(st.alive, dtype=bool)
            considered = alive if alive.any() else np.ones(n, dtype=bool)
            if reached_at is None and bool(np.all(dist[considered] <= goal_radius)):
                reached_at = st.t
        p = np.array(last.poses)[:, :2]
        reached_final = [bool(d <= goal_radius) for d in np.hypot(*(p - g).T)]
    min_gap = min((st.min_gap_m for st in states), default=math.inf)
    faults = [{"target": e.target, **e.detail} for e in events if e.kind == "fault_summary"]
    _buffer_losses(log, faults)
    unplanned_deaths = [{"target": e.target, **e.detail} for e in events
                        if e.kind == "death" and "fault" not in e.detail]
    cmd_counts: dict[int, int] = {}
    for rec in log.iter_messages("commflock/*/agent/*/status"):  # each carries the tick's command
        agent = int(rec.key.split("/")[3])
        cmd_counts[agent] = cmd_counts.get(agent, 0) + 1
    base_totals: dict[str, int] = {}
    for base in log.decoded("commflock/*/radio/base", BaseReceived):
        base_totals = {str(i): int(b) for i, b in zip(base.ids, base.total_bytes)}
    r2r_counts = None
    for frames in log.decoded("commflock/*/radio/r2r", R2RFrames):  # cumulative: the last one counts
        r2r_counts = {f: {"sent": frames.sent.get(f, 0), "delivered": frames.delivered.get(f, 0),
                          "lost": frames.lost.get(f, 0)} for f in R2R_FAMILIES}
    key_counts = log.keys()
    process_rejected, rejected_by_process, cpu_by_role, cpu_ticking = _process_stats(log)
    if "recorder_cpu_s" in recorder_stats:
        cpu_by_role["recorder"] = float(recorder_stats["recorder_cpu_s"])
    if "orchestrator_cpu_s" in timings:
        cpu_by_role["orchestrator"] = float(timings["orchestrator_cpu_s"])
    return {
        "scenario": scenario.name,
        "run": run,
        "seed": scenario.seed,
        "mode": scenario.mode,
        "ticks": ticks,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "real_time_factor": sim_time / wall if wall and wall > 0 else None,
        "launch_s": timings.get("launch_s"),
        "spawn_s": timings.get("spawn_s"),
        "prelaunch_s": timings.get("prelaunch_s"),
        "peak_memory_mb": timings.get("peak_memory_mb"),
        "rss_sum_mb": timings.get("rss_sum_mb"),
        "agents_pss_mb": timings.get("agents_pss_mb"),
        "agent_transport": timings.get("agent_transport"),
        "bus": timings.get("bus"),
        "local_links": timings.get("local_links"),
        "cpu_s": {role: round(v, 3) for role, v in sorted(cpu_by_role.items())},
        "cpu_ticking_s": {role: round(v, 3) for role, v in sorted(cpu_ticking.items())},
        "interrupted": interrupted,
        "agents": {
            "total": n,
            "alive_at_end": int(sum(alive_state.alive)) if alive_state else 0,
            "commands": {str(k): v for k, v in sorted(cmd_counts.items())},
        },
        "collisions": {
            "agent_agent": last.contacts_agent_agent if last else 0,
            "agent_obstacle": last.contacts_agent_obstacle if last else 0,
        },
        "min_separation_m": min_gap if math.isfinite(min_gap) else None,
        "goal": {
            "position": list(scenario.goal.position) if scenario.goal.position else None,
            "radius_m": goal_radius,
            "reached": sum(reached_final),
            "all_reached_at_s": reached_at,
        },
        "deadline_misses": last.deadline_misses if last else 0,
        "messages": {
            "count": len(log.records),
            "bytes": sum(len(r.payload) for r in log.records),
            "rejected": rejected,
            "rejected_by_processes": process_rejected,
            "rejected_by_process": rejected_by_process,
            "refused_by_acl": timings.get("refused_by_acl"),
            "lost_in_transport": int(recorder_stats.get("lost_in_transport", 0)),
            "lost_in_recorder": int(recorder_stats.get("lost_in_recorder", 0)),
            "by_key_family": _families(key_counts),
        },
        "log": {"truncated": log.truncated, "problem": log.problem},
        "radio": {"base_received_bytes": base_totals,
                  "robot_to_robot": {"delivery": scenario.radio.robot_to_robot, "frames": r2r_counts}},
        "diversity": diversity_summary(scenario, log),
        "tunnel": tunnel_summary(scenario, log, faults),
        "faults": faults,
        "unplanned_deaths": unplanned_deaths,
    }


def _buffer_losses(log: LogContents, faults: list[dict[str, Any]]) -> None:
    """Add ``buffer_lost_bytes`` to agent kills: what the agent's last status said it held."""
    hits = [f for f in faults
            if f.get("action") in ("kill", "restart") and str(f["target"]).startswith("agent/")]
    history: dict[str, list[tuple[int, int]]] = {}  # each agent's statuses, read once
    for fault in hits:
        agent = fault["target"].split("/")[1]
        if agent not in history:
            history[agent] = [(st.k, st.buffer_bytes)
                              for st in log.decoded(f"commflock/*/agent/{agent}/status", Status)]
        tick = fault.get("tick", -1)
        fault["buffer_lost_bytes"] = next((b for k, b in reversed(history[agent]) if k <= tick), 0)


def _families(key_counts: dict[str, tuple[int, int]]) -> dict[str, int]:
    """Message counts per key with agent ids folded: ``agent/*/status`` etc."""
    out: dict[str, int] = {}
    for key, (count, _) in key_counts.items():
        parts = key.split("/")[2:]
        if parts and parts[0] == "agent" and len(parts) > 2:
            parts[1] = "*"
        elif parts and parts[0] == "stats" and len(parts) > 2:
            parts[2] = "*"
        name = "/".join(parts)
        out[name] = out.get(name, 0) + count
    return dict(sorted(out.items()))


def write_outputs(scenario: Scenario, out_dir: Path, *, run: str, timings: dict[str, float],
                  interrupted: bool, ended: EndOfRun) -> tuple[dict[str, Any], tuple[str, ...]]:
    """Read ``out_dir/log.mcap``; write ``trajectories.csv`` and ``summary.json``.

    ``ended`` gives the summary's ``ended`` from the number of ticks the log holds. A log
    that cannot be read at all (its recorder died before writing it) gives a summary of
    nothing recorded, with the reason in ``log.problem``.

    Returns
    -------
    summary : dict
        As written to ``summary.json``.
    not_written : tuple of str
        One line per output that could not be written (``path: reason``).
    """
    try:
        log = read_log(out_dir / "log.mcap")
    except LogError as exc:
        log = LogContents(path=out_dir / "log.mcap", problem=str(exc))
    summary = summarize(scenario, log, run=run, timings=timings, interrupted=interrupted,
                        events_path=out_dir / "events.jsonl")
    summary["ended"] = ended(summary["ticks"])
    return summary, _write(out_dir, summary, log)


def rebuild_outputs(log_path: Path, out_dir: Path | None = None) -> dict[str, Any]:
    """``summary.json`` and ``trajectories.csv`` of any log, also of a run whose orchestrator died.

    The scenario comes from the log's own metadata; ``events.jsonl`` beside the log is used
    when it is there. What only the orchestrator measured (launch time, memory, its CPU) is
    not in the log and stays null; the wall time is the span of the log's receive times.
    The summary's ``rebuilt_from_log`` says so, with the log's state (truncated, corrupt
    chunks).

    Parameters
    ----------
    log_path : Path
        The ``log.mcap`` to read.
    out_dir : Path, optional
        Where to write; by default the log's own folder.
    """
    log = read_log(log_path)
    text = log.metadata.get("scenario_json")
    if not text:
        raise LogError(f"{log_path}: the log does not carry its scenario, so no summary can be computed")
    try:
        scenario = scenario_from_dict(json.loads(text))
    except (ValueError, KeyError, TypeError, ScenarioError) as exc:
        raise LogError(f"{log_path}: the scenario recorded in the log does not parse: {exc}") from None
    run = log.metadata.get("run") or (log.records[0].key.split("/")[1] if log.records else "")
    times = [rec.log_time_ns for rec in log.records]
    timings = {"wall_s": (max(times) - min(times)) / 1e9} if len(times) > 1 else {}
    out_dir = Path(out_dir) if out_dir is not None else Path(log_path).parent
    summary = summarize(scenario, log, run=run, timings=timings, interrupted=False,
                        events_path=Path(log_path).parent / "events.jsonl")
    summary["ended"] = _ended_from_log(log, summary["ticks"], scenario.ticks)
    summary["rebuilt_from_log"] = {
        "log": str(log_path),
        "truncated": log.truncated,
        "problem": log.problem,
        "corrupt_chunks": [chunk.describe() for chunk in log.corrupt],
        "not_in_log": ["launch_s", "spawn_s", "prelaunch_s", "peak_memory_mb", "rss_sum_mb", "agents_pss_mb",
                       "agent_transport", "bus", "local_links", "messages.refused_by_acl",
                       "orchestrator cpu", "interrupted"],
    }
    out_dir.mkdir(parents=True, exist_ok=True)
    not_written = _write(out_dir, summary, log)
    if not_written:
        raise CommflockError("; ".join(not_written))
    return summary


def _ended_from_log(log: LogContents, ticks: int, planned: int) -> dict[str, Any]:
    """``ended`` as the log's last ``end`` event tells it (none: the orchestrator died first)."""
    end = next((e for e in reversed(_events(log)) if e.kind == "end" and e.target == "run"), None)
    if end is None:
        reason, detail = "unknown", "the log has no end event: its orchestrator did not stop it"
    else:
        reason = str(end.detail.get("reason", "interrupted" if end.detail.get("interrupted") else "completed"))
        detail = end.detail.get("detail")
    return {"reason": reason, "detail": detail, "ticks_done": ticks, "ticks_planned": planned}


def _write(out_dir: Path, summary: dict[str, Any], log: LogContents) -> tuple[str, ...]:
    """Write the trajectories, then the summary (which says what could not be written)."""
    not_written, missing = [], []
    path = out_dir / "trajectories.csv"
    try:
        with open(path, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(["t_s", "agent", "x", "y", "theta"])
            for st in world_states(log):
                for agent, (x, y, th) in zip(st.ids, st.poses):
                    writer.writerow([f"{st.t:.6f}", agent, repr(x), repr(y), repr(th)])
    except OSError as exc:
        path.unlink(missing_ok=True)  # no half file that looks like a whole one
        not_written.append(f"{path}: {exc.strerror or exc}")
        missing.append(path.name)
    if missing and isinstance(summary.get("ended"), dict):
        summary["ended"]["not_written"] = missing
    path = out_dir / "summary.json"
    try:
        path.write_text(json.dumps(summary, indent=2) + "\n")
    except OSError as exc:
        path.unlink(missing_ok=True)
        not_written.append(f"{path}: {exc.strerror or exc}")
    return tuple(not_written)
