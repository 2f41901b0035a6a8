"""A sweep's results as a table: cells, a summary, ``sweep.json``, ``sweep.md`` and a tidy table.

The rows are those of :func:`commflock.orchestrator.experiments.sweep.run_sweep`. The same cells feed the
markdown file and the table printed at the end of ``commflock sweep``. The tidy table
(:func:`sweep_table`: a row per run, a typed column per swept key and figure, units in the
names) is written as ``sweep.csv``, and as ``sweep.parquet`` where pyarrow is installed,
as ``commflock export --csv/--parquet`` writes a log's tables.
"""

from __future__ import annotations

import json
import statistics
from pathlib import Path
from typing import Any, Sequence

from commflock.orchestrator.export.table_files import Column, Table, parquet_available, write_table

__all__ = ["table_header", "table_cells", "sweep_summary", "summary_line", "sweep_table", "write_sweep"]

#: the figures of a run's row, after its label, seed and swept values
_FIGURES = (
    Column("status", "str", "ok | failed"), Column("error", "str", "why a failed run failed"),
    Column("agents", "int"), Column("contacts_agent_agent", "int", "the world's count"),
    Column("contacts_agent_obstacle", "int", "the world's count"), Column("min_gap_m", "float", "smallest surface gap [m]"),
    Column("footprint_checks", "int", "footprints checked against their safe regions"),
    Column("footprint_violations", "int", "footprints outside their safe regions"),
    Column("footprint_worst_margin_m", "float", "worst margin of a footprint inside its region [m]"),
    Column("goal_reached_s", "float", "simulated time the goal was reached [s] (null: never)"),
    Column("at_goal_at_end", "int", "agents at the goal at the end"),
    Column("final_nn_mean_m", "float", "mean nearest-neighbour distance at the end [m]"),
    Column("travel_m", "float", "distance the swarm's centroid travelled [m]"),
    Column("real_time_factor", "float", "simulated over wall time"), Column("wall_time_s", "float", "wall time [s]"),
)


def table_header(keys: Sequence[str]) -> list[str]:
    """Column names: the run, its seed, the swept keys, then the figures."""
    return ["run", "seed", *keys, "contacts agent-agent", "contacts agent-obstacle",
            "footprints outside / checked", "worst margin [m]", "goal [s]", "at goal (end)", "RTF", "wall [s]"]


def table_cells(row: dict, keys: Sequence[str]) -> list[str]:
    """One row of :func:`table_header` as text; a failed run says so in its figures' cells."""
    values = [_value(row["values"][k]) for k in keys]
    head = [row["label"], str(row["seed"]), *values]
    if row["status"] != "ok":
        return head + [f"failed: {row.get('error', '')}"] + [""] * 7
    checked = row["footprint_checks"]
    # agents that publish no safe region (no two levels) are not checked at all
    footprints = f"{row['footprint_violations']} / {checked}" if checked else "—"
    worst = "—" if row["footprint_worst_margin_m"] is None else f"{row['footprint_worst_margin_m']:+.3f}"
    goal = "—" if row["goal_reached_s"] is None else f"{row['goal_reached_s']:.1f}"
    rtf = "—" if row["real_time_factor"] is None else f"{row['real_time_factor']:.2f}"
    return head + [str(row["contacts_agent_agent"]), str(row["contacts_agent_obstacle"]), footprints, worst, goal,
                   f"{row['at_goal_at_end']} of {row['agents']}", rtf, f"{row['wall_time_s']:.0f}"]


def _value(v: Any) -> str:
    return json.dumps(v) if isinstance(v, (list, dict, bool)) else str(v)


def sweep_summary(rows: Sequence[dict]) -> dict:
    """Counts over the runs: failed, with any contact, with any footprint outside; goal times [s]."""
    ok = [r for r in rows if r["status"] == "ok"]
    times = sorted(r["goal_reached_s"] for r in ok if r["goal_reached_s"] is not None)
    return {
        "runs": len(rows), "failed": len(rows) - len(ok),
        "with_contact": sum(1 for r in ok if r["contacts_agent_agent"] + r["contacts_agent_obstacle"] > 0),
        "with_footprint_outside": sum(1 for r in ok if r["footprint_violations"] > 0),
        "footprint_checked": sum(1 for r in ok if r["footprint_checks"] > 0),
        "goal_reached": len(times),
        "goal_s_min": times[0] if times else None,
        "goal_s_median": statistics.median(times) if times else None,
        "goal_s_max": times[-1] if times else None,
    }


def summary_line(s: dict) -> str:
    """:func:`sweep_summary` in one sentence."""
    failed = f" ({s['failed']} failed)" if s["failed"] else ""
    goal = (f"goal reached in {s['goal_reached']} of {s['runs'] - s['failed']}, after "
            f"{s['goal_s_min']:.1f} / {s['goal_s_median']:.1f} / {s['goal_s_max']:.1f} s (min / median / max)"
            if s["goal_reached"] else "goal reached in none")
    outside = (f"{s['with_footprint_outside']} with a footprint outside its region" if s["footprint_checked"]
               else "no safe regions published (footprints not checked)")
    runs = f"{s['runs']} run" + ("" if s["runs"] == 1 else "s")
    return f"{runs}{failed}; {s['with_contact']} with a contact; {outside}; {goal}."


def sweep_table(meta: dict, rows: Sequence[dict]) -> Table:
    """The sweep as a tidy table named ``sweep``: a row per run; null where a failed run has no figure.

    A swept key's column is an integer, float or boolean column when all its values are,
    else text (lists and tables as JSON).
    """
    keys = list(meta["settings"])
    swept = tuple(Column(key, _kind([r["values"][key] for r in rows]), "swept value") for key in keys)
    table = Table("sweep", (Column("run", "str", "the run's folder"), Column("seed", "int"), *swept, *_FIGURES))
    for r in rows:
        values = [r["values"][c.name] if c.kind != "str" else _text(r["values"][c.name]) for c in swept]
        figures = [r.get(c.name) for c in _FIGURES]
        table.append(r["label"], r["seed"], *values, *figures)
    return table


def _kind(values: list[Any]) -> str:
    if values and all(isinstance(v, bool) for v in values):
        return "bool"
    if values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if values and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values):
        return "float"
    return "str"


def _text(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v)


def write_sweep(out_dir: Path, meta: dict, rows: Sequence[dict]) -> tuple[Path, ...]:
    """Write ``out_dir/sweep.json`` (``meta``, the rows, the summary), ``sweep.md``, ``sweep.csv``
    and, where pyarrow is installed, ``sweep.parquet``; their paths in that order."""
    keys = list(meta["settings"])
    summary = sweep_summary(rows)
    out_dir.mkdir(parents=True, exist_ok=True)
    json_path, md_path = out_dir / "sweep.json", out_dir / "sweep.md"
    json_path.write_text(json.dumps({**meta, "summary": summary, "runs": list(rows)}, indent=2, default=_plain) + "\n")
    header = table_header(keys)
    lines = [f"Sweep of `{meta['scenario']}` ({meta['source']}): `{meta['command']}`", "",
             "| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(c.replace("|", "\\|") for c in table_cells(r, keys)) + " |" for r in rows]
    lines += ["", summary_line(summary)]
    md_path.write_text("\n".join(lines) + "\n")
    table = sweep_table(meta, rows)
    tables = [write_table(table, out_dir, fmt) for fmt in ("csv", "parquet") if fmt == "csv" or parquet_available()]
    return (json_path, md_path, *tables)


def _plain(value: Any) -> Any:
    if hasattr(value, "item"):  # numpy scalars from the figures
        return value.item()
    raise TypeError(f"not JSON-serialisable: {type(value).__name__}")
