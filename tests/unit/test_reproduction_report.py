"""The report lists every registered row with every column; no row widens its own band."""

from __future__ import annotations

import ast
import json
import pkgutil
from pathlib import Path

from commflock.orchestrator.experiments import reproductions
from commflock.orchestrator.experiments.report import COLUMNS, policy_lines, report_lines, update_page
from commflock.orchestrator.experiments.reproduce import ReproductionResult, registry
from commflock.orchestrator.experiments.verdict import RAN_AS, about, qualitative

_MODULES = [Path(reproductions.__path__[0]) / f"{m.name}.py" for m in pkgutil.iter_modules(reproductions.__path__)]


def _write(results: Path, rid: str, result: ReproductionResult) -> None:
    rep = registry()[rid]
    verdict = rep.verdict(result)
    payload = {"id": rid, "ran_as": rep.ran_as, "verdict": verdict.kind, "verdict_text": str(verdict),
               "parts": [p.to_json() for p in result.parts], "note": result.note, "figures": {}}
    (results / f"{rid}.json").write_text(json.dumps(payload))


def test_report_lists_every_row_with_all_columns(tmp_path):
    reg = registry()
    for rid in reg:
        parts = [about("iterations", 500, 360),
                 qualitative("lattice", "hexatic order |psi6|", 0.95, at_least=0.9, why="almost perfect")]
        _write(tmp_path, rid, ReproductionResult({}, parts, "measured | something"))
    lines = report_lines(reg, tmp_path)
    header, rows = lines[0], lines[2:]
    assert header == "| " + " | ".join(COLUMNS) + " |"
    assert len(rows) == len(reg)
    for rid, row in zip(reg, rows):
        cells = row[2:-2].split(" | ")
        assert len(cells) == len(COLUMNS), row
        assert cells[0] == rid and cells[1] in RAN_AS
        assert "iterations<br>lattice (hexatic order /psi6/)" == cells[3]
        assert cells[4] == "500<br>—"  # the qualitative part has no thesis value
        assert "about: ±20 %" in cells[6] and "qualitative, bar >= 0.9: almost perfect" in cells[6]
        expected = "extension" if reg[rid].extension else "partly (holds: lattice; differs: iterations)"
        assert cells[7] == f"**{expected}**"


def test_rows_not_run_are_listed():
    reg = registry()
    rows = report_lines(reg, Path("/nonexistent"))[2:]
    assert len(rows) == len(reg) and all(r.endswith("| not run |") for r in rows)


def test_update_replaces_rows_run_keeps_the_others_and_adds_missing_ones_as_not_run(tmp_path):
    reg = registry()
    first, second, third, *_ = reg
    _write(tmp_path, second, ReproductionResult({}, [about("iterations", 500, 480)], "measured"))
    old = [f"| {first} | library | kept | — | — | — | — | **reproduced** | old |",
           f"| {second} | library | stale | — | — | — | — | **differs** | old |"]
    page = "\n".join(["intro", "", "| " + " | ".join(COLUMNS) + " |", "|---|", *old, "", "outro"]) + "\n"
    lines = update_page(page, reg, tmp_path).split("\n")
    assert old[0] in lines and old[1] not in lines
    row = next(line for line in lines if line.startswith(f"| {second} |"))
    assert "**reproduced**" in row
    added = next(line for line in lines if line.startswith(f"| {third} |"))
    assert added.endswith("| not run |") and lines.index(added) == lines.index(row) + 1
    assert lines[0] == "intro" and "outro" in lines


def test_policy_section_states_every_source():
    text = "\n".join(policy_lines())
    for source in ("about", "printed", "plot", "trials", "bound", "qualitative"):
        assert f"**{source}**" in text
    for verdict in ("reproduced", "partly", "differs", "extension"):
        assert f"**{verdict}**" in text


def test_extensions_are_the_projects_rows():
    reg = registry()
    assert {rid for rid, rep in reg.items() if rep.extension} == {"los-pairs", "track-naive", "track-radio", "yielding-stall",
                                                                        "fig1.6-tunnel", "sec3.2.4-indep", "sec3.2.4-corr",
                                                                        "sec3.2.4-shadow", "sec3.2.4-combined", "r2r-fig4.7",
                                                                        "r2r-fig4.14"}
    assert all(rep.ran_as in RAN_AS for rep in reg.values())


def test_no_reproduction_sets_its_own_band():
    """Bands come only from the policy's constructors: no Part built by hand, no lo/hi passed,
    no module-level factor or tolerance that could widen them."""
    for path in _MODULES:
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.Call):
                name = getattr(node.func, "id", getattr(node.func, "attr", ""))
                assert name != "Part", f"{path.name}:{node.lineno} builds a Part by hand"
                assert not {k.arg for k in node.keywords} & {"lo", "hi", "tolerance"}, \
                    f"{path.name}:{node.lineno} sets a band by hand"
        for node in tree.body:
            targets = node.targets if isinstance(node, ast.Assign) else [getattr(node, "target", None)]
            for t in targets:
                name = getattr(t, "id", "")
                assert not any(w in name.upper() for w in ("FACTOR", "TOLERANCE", "_TOL")), \
                    f"{path.name}:{node.lineno} defines {name}"


def test_with_u_max_sets_the_step_and_the_speed_together():
    from commflock.orchestrator.experiments.umax_sweep import with_u_max
    from commflock.orchestrator.scenarios import resolve_scenario

    base = resolve_scenario("fig4.9")
    swept = with_u_max(base, 0.5)
    assert swept.groups[0].settings.behavior.u_max == 0.5
    assert swept.groups[0].v_max * base.dt_s == 0.5
    assert base.groups[0].settings.behavior.u_max is None  # the scenario itself is untouched


def test_umax_section_has_one_table_per_scenario():
    from commflock.orchestrator.experiments.umax_sweep import umax_lines

    row = {"scenario": "fig4.7", "u_max_m": 0.1, "u_max_over_d": 0.1, "converged_tick": 360, "nn_mean_over_d": 0.3,
           "psi6": 0.2, "six_neighbour_share": 0.0, "best_six_neighbour_share": 0.35, "contacts": 0}
    lines = umax_lines([row, {**row, "scenario": "fig4.9", "converged_tick": None}], command="CMD")
    text = "\n".join(lines)
    assert "`CMD`" in text and "**fig4.7**" in text and "**fig4.9**" in text
    assert "| 0.1 | 0.10 | 360 | 0.300 | 0.20 | 0.00 (0.35) | 0 |" in lines
    assert any("not within the run" in line for line in lines)


def test_update_leaves_other_tables_whose_rows_start_with_an_id_alone(tmp_path):
    reg = registry()
    first, second, *_ = reg
    _write(tmp_path, first, ReproductionResult({}, [about("iterations", 500, 480)], "measured"))
    table = ["| " + " | ".join(COLUMNS) + " |", "|---|", f"| {second} | library | kept | — | — | — | — | **reproduced** | old |"]
    extension = ["| figure | delivery |", "|---|---|", f"| {first} | ideal |", f"| {second} | radio |"]
    page = "\n".join(["intro", "", *table, "", "## Extension", "", *extension, ""]) + "\n"
    lines = update_page(page, reg, tmp_path).split("\n")
    assert lines[lines.index("## Extension") + 2:][:4] == extension
    added = next(line for line in lines if line.startswith(f"| {first} | {reg[first].ran_as}"))
    assert lines.index(added) == 4  # the first of the registry, at the top of its own table
