"""``report.md``: for each reproduction, what the thesis shows, what we measured, the verdict.

``python -m commflock.orchestrator.experiments.report RESULTS_DIR docs/reproduction.md --images docs/img/repro``
turns a ``commflock reproduce all`` folder into the table kept in the docs, copying the
pictures beside it. With ``--update`` only the rows of the reproductions found in
RESULTS_DIR are replaced (or added, in registry order), and a registered reproduction the
page lacks is added as ``not run``; the rest of the page stays, so a partial rerun
(``commflock reproduce fig4.7 fig4.8 --out DIR``) can refresh its rows.
"""

from __future__ import annotations

import argparse
import json
import shutil
from pathlib import Path

from commflock.orchestrator.experiments.reproduce import Reproduction, registry
from commflock.orchestrator.experiments.verdict import ABOUT_RELATIVE

__all__ = ["COLUMNS", "policy_lines", "report_lines", "row_line", "update_rows", "write_report"]


COLUMNS = ("id", "ran as", "the thesis", "part", "thesis value", "ours", "band (its source)", "verdict",
           "measured here")


def policy_lines() -> list[str]:
    """The verdict policy as a markdown section (the bands of :mod:`...experiments.verdict`)."""
    return [
        "## Verdict policy",
        "",
        "Every row splits the thesis's claim into parts. Each part sets the thesis's value beside ours with",
        "a band fixed by how the thesis states that value, not by how close ours came:",
        "",
        f"- **about** (\"about\", \"approximately\", ≈): ±{ABOUT_RELATIVE:.0%} of the thesis's value (a ratio a/b",
        f"  of two such values: {1 - ABOUT_RELATIVE:g}a/{1 + ABOUT_RELATIVE:g}b to {1 + ABOUT_RELATIVE:g}a/{1 - ABOUT_RELATIVE:g}b);",
        "- **printed** (a number with its digits, an exact formula): ± half a unit in its last printed digit;",
        "- **plot** (read off a thesis figure): ± that figure's resolution, stated in the row;",
        "- **trials** (a share observed over n trials): the 95 % Agresti–Coull interval of that share at",
        "  the thesis's n;",
        "- **bound** (an inequality or a count: \"> 99.9 %\", \"no collisions\"): checked as stated;",
        "- **qualitative** (no number): a named metric of ours against a bar stated in the row with its reason;",
        "- **sampled** (an extension's share that an exact formula predicts, measured over n samples of",
        "  ours): the formula's value ± 1.96 binomial standard errors at our n.",
        "",
        "The verdict follows from the parts alone: **reproduced** when every part holds, **differs** when",
        "none does, **partly** when some do (the row names which hold and which differ); **extension** marks",
        "a row of the project's own, not a claim of the thesis (its parts are still measured). *ran as*",
        "says whether the row is a run of the swarm (`processes`: every robot an OS process over zenoh,",
        "the world in pymunk, the radio a process, measured from the run's log) or library calls",
        "(`library`).",
        "",
    ]


def _fmt(x: object) -> str:
    if x is None:
        return "—"
    if isinstance(x, bool):
        return str(x)
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return f"{x:.4g}"
    return str(x)


def _band(part: dict) -> str:
    lo, hi = part["lo"], part["hi"]
    if lo is not None and hi is not None and lo == hi:
        span = f"= {_fmt(lo)}"
    elif lo is not None and hi is not None:
        span = f"[{_fmt(lo)}, {_fmt(hi)}]"
    elif lo is not None:
        span = f">= {_fmt(lo)}"
    else:
        span = f"<= {_fmt(hi)}"
    return f"{span} ({part['tolerance']})"


def _cell(text: str) -> str:
    return text.replace("|", "/").replace("\n", " ")


def row_line(rid: str, rep: Reproduction, data: dict, *, link: str) -> str:
    """One table row of a reproduction's ``<id>.json``; its parts one per line in their cells."""
    parts = data["parts"]
    unit = lambda p: f" {p['unit']}" if p["unit"] and p["unit"] != "share" else ""  # noqa: E731
    name = "<br>".join(_cell(p["name"] + (f" ({p['metric']})" if p["metric"] else "")) for p in parts)
    thesis = "<br>".join(_fmt(p["thesis"]) + (unit(p) if p["thesis"] is not None else "") for p in parts)
    ours = "<br>".join(f"{_fmt(p['ours'])}{unit(p)} {'✓' if p['holds'] else '✗'}" for p in parts)
    band = "<br>".join(_cell(_band(p)) for p in parts)
    cells = [link, data["ran_as"], _cell(rep.thesis), name, thesis, ours, band,
             f"**{_cell(data['verdict_text'])}**", _cell(data["note"])]
    return "| " + " | ".join(cells) + " |"


def report_lines(reg: dict[str, Reproduction], results: Path, *, image_dir: str = "") -> list[str]:
    """The table: one row per registered reproduction, ``not run`` where ``results`` has no json."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    for rid, rep in reg.items():
        path = results / f"{rid}.json"
        if not path.exists():
            empty = ["—"] * (len(COLUMNS) - 4)
            lines.append("| " + " | ".join([rid, rep.ran_as, _cell(rep.thesis), *empty, "not run"]) + " |")
            continue
        data = json.loads(path.read_text())
        link = f"[{rid}]({image_dir}{rid}.png)" if (results / f"{rid}.png").exists() else rid
        lines.append(row_line(rid, rep, data, link=link))
    return lines


def _row_id(line: str) -> str | None:
    """The reproduction id of a table row (``| [fig4.7](...) | ...`` or ``| fig4.7 | ...``)."""
    if not line.startswith("| ") or line.startswith("| id |"):
        return None
    cell = line[2:].split(" |", 1)[0].strip()
    return cell[1:cell.index("]")] if cell.startswith("[") and "]" in cell else cell


def _main_table(lines: list[str]) -> range:
    """The line numbers of the rows of the page's reproduction table (after its ``| id |`` header).

    Other tables of the page (an extension's measurements, say) may start their rows with a
    reproduction's id too; only this one is the registry's.
    """
    head = next((i for i, line in enumerate(lines) if line.startswith("| id |")), None)
    if head is None:
        return range(len(lines), len(lines))
    end = head + 1
    while end < len(lines) and lines[end].startswith("|"):
        end += 1
    return range(head + 2, end)  # past the header and its |---| line


def update_rows(page: str, new_rows: list[str], order: list[str]) -> str:
    """Replace the rows of ``page``'s reproduction table whose ids have a new row; add the others in ``order``."""
    fresh = {_row_id(r): r for r in new_rows if _row_id(r)}
    lines = page.rstrip("\n").split("\n")
    seen = set()
    for i in _main_table(lines):
        rid = _row_id(lines[i])
        if rid in fresh:
            lines[i] = fresh[rid]
            seen.add(rid)
    for rid in [r for r in order if r in fresh and r not in seen]:
        rank = order.index(rid)
        table = _main_table(lines)
        # After the last row whose id comes earlier in the registry, else at the table's top.
        at = max((i for i in table if _row_id(lines[i]) in order[:rank]), default=table.start - 1)
        lines.insert(at + 1, fresh[rid])
    return "\n".join(lines) + "\n"


def update_page(page: str, reg: dict[str, Reproduction], results: Path, *, image_dir: str = "") -> str:
    """``page`` with the rows of the reproductions ``results`` holds replaced or added, and a
    ``not run`` row added for every registered reproduction the page lacks."""
    on_page = {_row_id(line) for line in page.split("\n")}
    wanted = {rid: rep for rid, rep in reg.items() if (results / f"{rid}.json").exists() or rid not in on_page}
    return update_rows(page, report_lines(wanted, results, image_dir=image_dir)[2:], list(reg))


def write_report(reg: dict[str, Reproduction], out_dir: Path) -> Path:
    """Write ``out_dir/report.md`` from the ``<id>.json`` files the reproductions left."""
    lines = ["# Reproduction report", ""] + policy_lines() + report_lines(reg, out_dir)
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
    parser.add_argument("--umax", type=Path, nargs="*", default=[],
                        help="umax.json files of experiments.umax_sweep: a u_max section below the table")
    parser.add_argument("--umax-command", default="python -m commflock.orchestrator.experiments.umax_sweep ...",
                        help="the command that made the --umax files, quoted in the section")
    args = parser.parse_args()
    args.images.mkdir(parents=True, exist_ok=True)
    for png in args.results.glob("*.png"):
        shutil.copy(png, args.images / png.name)
    rel = Path(*[".."] * 0) / args.images.relative_to(args.out.parent)
    header = args.header.read_text().rstrip() + "\n\n" if args.header else ""
    reg = registry()
    if args.update:
        args.out.write_text(update_page(args.out.read_text(), reg, args.results, image_dir=f"{rel.as_posix()}/"))
        return
    lines = policy_lines() + report_lines(reg, args.results, image_dir=f"{rel.as_posix()}/")
    if args.umax:
        from commflock.orchestrator.experiments.umax_sweep import umax_lines

        rows = [row for path in args.umax for row in json.loads(path.read_text())]
        rows.sort(key=lambda r: (r["scenario"], r["u_max_m"]))
        lines += [""] + umax_lines(rows, command=args.umax_command)
    args.out.write_text(header + "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
