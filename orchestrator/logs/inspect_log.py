"""``commflock inspect``: what a log holds, like ``ros2 bag info``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from commflock.bus.log import read_log
from commflock.bus.messages import Event, MessageError, RetiredMessage, WorldState, decode
from commflock.bus.vehicles import CARS

__all__ = ["inspect_log", "format_inspection"]


def inspect_log(path: Path, *, footprints: bool | None = None) -> dict[str, Any]:
    """Duration, ticks, agents, per-key counts and sizes, events, rejected and lost messages.

    Messages of retired types (:data:`commflock.bus.messages.RETIRED_TYPES`, in logs
    recorded with them) are not rejected: ``retired`` counts them by type.

    ``footprints`` checks every vehicle footprint against its published safe region
    (:func:`commflock.orchestrator.logs.checks.footprint_violations`); by default only for runs with cars.
    """
    log = read_log(path)
    times = [r.log_time_ns for r in log.records]
    rejected = 0
    retired: dict[str, int] = {}
    ticks = -1
    agents = 0
    events = []
    recorder: dict[str, Any] = {}
    for rec in log.records:
        try:
            msg = decode(rec.payload)
        except RetiredMessage as old:
            retired[old.tag] = retired.get(old.tag, 0) + 1
            continue
        except MessageError:
            rejected += 1
            continue
        if isinstance(msg, WorldState):
            ticks = max(ticks, msg.k)
            agents = max(agents, len(msg.ids))
        elif isinstance(msg, Event):
            if msg.kind == "recorder_stats":
                recorder = dict(msg.detail)
            elif msg.kind != "launch":
                events.append({"wall_s": round(msg.wall_s, 4), "k": msg.k, "kind": msg.kind, "target": msg.target,
                               "detail": dict(msg.detail)})
    footprint: dict[str, Any] | None = None
    text = log.metadata.get("scenario_json")
    if footprints is None and text:
        import json

        footprints = any(g["vehicle"] in CARS for g in json.loads(text)["groups"])
    if footprints and text and not log.truncated:
        from commflock.orchestrator.logs.checks import footprint_report

        report = footprint_report(path)
        footprint = {"checks": report.checks, "violations": report.violations,
                     "first": [{"agent": v.agent, "k": v.k, "margin_m": v.margin_m} for v in report.first[:5]]}
    return {
        "footprints": footprint,
        "path": str(path),
        "truncated": log.truncated,
        "problem": log.problem,
        "corrupt_chunks": [{"offset": c.offset, "reason": c.reason, "messages": c.messages,
                            "description": c.describe()} for c in log.corrupt],
        "metadata": {k: v for k, v in log.metadata.items() if k != "scenario_json"},
        "duration_s": (max(times) - min(times)) / 1e9 if times else 0.0,
        "messages": len(log.records),
        "bytes": sum(len(r.payload) for r in log.records),
        "ticks": ticks + 1 if ticks >= 0 else 0,
        "agents": agents,
        "rejected": rejected,
        "retired": dict(sorted(retired.items())),
        "lost_in_transport": recorder.get("lost_in_transport"),
        "lost_in_recorder": recorder.get("lost_in_recorder"),
        "keys": {k: {"count": c, "bytes": b} for k, (c, b) in log.keys().items()},
        "events": events,
    }


def format_inspection(info: dict[str, Any]) -> str:
    lines = [
        f"log:        {info['path']}" + ("  (TRUNCATED: " + info["problem"] + ")" if info["truncated"] else ""),
        f"run:        {info['metadata'].get('run', '?')}  scenario {info['metadata'].get('scenario', '?')}  "
        f"seed {info['metadata'].get('seed', '?')}  mode {info['metadata'].get('mode', '?')}",
        f"duration:   {info['duration_s']:.3f} s wall, {info['ticks']} ticks, {info['agents']} agents",
        f"messages:   {info['messages']} ({info['bytes'] / 1024:.1f} KiB), rejected {info['rejected']}, "
        f"lost in transport {info['lost_in_transport']}, lost in recorder {info['lost_in_recorder']}",
    ]
    if info.get("retired"):
        lines.append("retired:    " + ", ".join(f"{tag} {n}" for tag, n in info["retired"].items())
                     + " (types this version no longer uses: skipped)")
    for chunk in info.get("corrupt_chunks", []):
        lines.append(f"CORRUPT:    {chunk['description']}")
    if info.get("footprints"):
        fp = info["footprints"]
        lines.append(f"footprints: {fp['checks']} checks against the published safe regions, "
                     f"{fp['violations']} outside" + (f" (first: {fp['first'][0]})" if fp["first"] else ""))
    lines.append("keys:")
    width = max((len(k) for k in info["keys"]), default=10)
    for key, entry in info["keys"].items():
        lines.append(f"  {key:{width}s} {entry['count']:8d} msgs {entry['bytes'] / 1024:10.1f} KiB")
    if info["events"]:
        lines.append("events:")
        for e in info["events"]:
            rest = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in e["detail"].items())
            lines.append(f"  {e['wall_s']:9.3f} s  tick {e['k']:5d}  {e['kind']:14s} {e['target']:12s} {rest}")
    return "\n".join(lines)
