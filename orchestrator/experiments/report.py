"""``report.md``: for each reproduction, what the thesis shows, what we measured, the verdict.

``python -m commflock.orchestrator.experiments.report RESULTS_DIR docs/reproduction.md --images docs/img/repro``
turns a ``commflock reproduce all`` folder into the table kept in the docs, copying the
pictures beside it. With ``--update`` only the rows of the reproductions found in
RESULTS_DIR are replaced (or added, in registry order); the rest of the page stays, so a
partial rerun (``commflock reproduce fig4.7 fig4.8 --out DIR``) can refresh its rows.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from commflock.orchestrator.experiments.reproduce import Reproduction, registry

__all__ = ["write_report", "report_lines", "update_rows"]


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


def _row_id(line: str) -> str | None:
    """The reproduction id of a table row (``| [fig4.7](...) | ...`` or ``| fig4.7 | ...``)."""
    if not line.startswith("| ") or line.startswith("| id |"):
        return None
    cell = line[2:].split(" |", 1)[0].strip()
    return cell[1:cell.index("]")] if cell.startswith("[") and "]" in cell else cell


def update_rows(page: str, new_rows: list[str], order: list[str]) -> str:
    """Replace the table rows of ``page`` whose ids have a new row; add the others in ``order``."""
    fresh = {_row_id(r): r for r in new_rows if _row_id(r)}
    lines = page.rstrip("\n").split("\n")
    seen = set()
    for i, line in enumerate(lines):
        rid = _row_id(line)
        if rid in fresh:
            lines[i] = fresh[rid]
            seen.add(rid)
    for rid in [r for r in order if r in fresh and r not in seen]:
        rank = order.index(rid)
        # After the last row whose id comes earlier in the registry.
        at = max((i for i, line in enumerate(lines) if _row_id(line) in order[:rank]), default=len(lines) - 1)
        lines.insert(at + 1, fresh[rid])
    return "\n".join(lines) + "\n"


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
    parser.add_argument("--update", action="store_true", help="replace only the rows of the results found")
    args = parser.parse_args()
    args.images.mkdir(parents=True, exist_ok=True)
    for png in args.results.glob("*.png"):
        shutil.copy(png, args.images / png.name)
    rel = Path(*[".."] * 0) / args.images.relative_to(args.out.parent)
    header = args.header.read_text().rstrip() + "\n\n" if args.header else ""
    reg = registry()
    if args.update:
        present = {rid: rep for rid, rep in reg.items() if (args.results / f"{rid}.json").exists()}
        rows = report_lines(present, args.results, image_dir=f"{rel.as_posix()}/")[2:]
        args.out.write_text(update_rows(args.out.read_text(), rows, list(reg)))
        return
    lines = report_lines(reg, args.results, image_dir=f"{rel.as_posix()}/")
    args.out.write_text(header + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
