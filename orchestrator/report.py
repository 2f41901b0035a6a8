"""``report.md``: for each reproduction, what the thesis shows, what we measured, the verdict."""

from __future__ import annotations

import json
from pathlib import Path

from orchestrator.reproduce import Reproduction

__all__ = ["write_report"]


def write_report(reg: dict[str, Reproduction], out_dir: Path) -> Path:
    """Write ``out_dir/report.md`` from the ``<id>.json`` files the reproductions left."""
    lines = ["# Reproduction report", "", "| id | thesis | measured | verdict |", "|---|---|---|---|"]
    for rid, rep in reg.items():
        path = out_dir / f"{rid}.json"
        if not path.exists():
            lines.append(f"| {rid} | {rep.thesis} | not run | — |")
            continue
        data = json.loads(path.read_text())
        lines.append(f"| [{rid}]({rid}.png) | {rep.thesis} | {data['note']} | {data['verdict']} |")
    out = out_dir / "report.md"
    out.write_text("\n".join(lines) + "\n")
    return out
