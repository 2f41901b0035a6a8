"""``report.md``: for each reproduction, what the thesis shows, what we measured, the verdict.

``python -m orchestrator.report RESULTS_DIR docs/reproduction.md --images docs/img/repro``
turns a ``commflock reproduce all`` folder into the table kept in the docs, copying the
pictures beside it.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from orchestrator.reproduce import Reproduction, registry

__all__ = ["write_report", "report_lines"]


def report_lines(reg: dict[str, Reproduction], results: Path, *, image_dir: str = "") -> list[str]:
    lines = ["| id | the thesis | measured here | verdict |", "|---|---|---|---|"]
    for rid, rep in reg.items():
        path = results / f"{rid}.json"
        if not path.exists():
            lines.append(f"| {rid} | {rep.thesis} | not run | — |")
            continue
        data = json.loads(path.read_text())
        link = f"[{rid}]({image_dir}{rid}.png)" if (results / f"{rid}.png").exists() else rid
        note = data["note"].replace("|", "/")
        lines.append(f"| {link} | {rep.thesis} | {note} | **{data['verdict']}** |")
    return lines


def write_report(reg: dict[str, Reproduction], out_dir: Path) -> Path:
    """Write ``out_dir/report.md`` from the ``<id>.json`` files the reproductions left."""
    lines = ["# Reproduction report", ""] + report_lines(reg, out_dir)
    out = out_dir / "report.md"
    out.write_text("\n".join(lines) + "\n")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("results", type=Path)
    parser.add_argument("out", type=Path)
    parser.add_argument("--images", type=Path, required=True)
    parser.add_argument("--header", type=Path, help="markdown to put above the table")
    args = parser.parse_args()
    args.images.mkdir(parents=True, exist_ok=True)
    for png in args.results.glob("*.png"):
        shutil.copy(png, args.images / png.name)
    rel = Path(*[".."] * 0) / args.images.relative_to(args.out.parent)
    header = args.header.read_text().rstrip() + "\n\n" if args.header else ""
    lines = report_lines(registry(), args.results, image_dir=f"{rel.as_posix()}/")
    args.out.write_text(header + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
