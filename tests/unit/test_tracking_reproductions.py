"""The tracking reproductions run end to end (with a quickly synthesised controller)."""

from __future__ import annotations

import csv
import json

import pytest

from commflock.agents.tracking.model import TrackingParams
from commflock.orchestrator.experiments.reproduce import registry, run_reproduction


@pytest.fixture()
def quick(monkeypatch, tmp_path):
    from commflock.orchestrator.experiments.reproductions import tracking as repro

    monkeypatch.setattr(repro, "PARAMS", TrackingParams(iterations=20))
    monkeypatch.setattr(repro, "CACHE_DIR", tmp_path / "cache")
    monkeypatch.setattr(repro, "COUNTS", (10, 15, 20))
    repro.clear_synthesis_cache()
    yield repro
    repro.clear_synthesis_cache()


def test_tracking_reproductions_are_registered():
    reg = registry()
    for rid in ("fig3.9", "fig3.10", "fig3.11", "fig3.12", "fig3.13", "track-naive"):
        assert rid in reg


def test_fig3_12_writes_picture_json_and_csv(quick, tmp_path):
    out = tmp_path / "out"
    result = run_reproduction(registry()["fig3.12"], out)
    assert (out / "fig3.12.png").stat().st_size > 0
    payload = json.loads((out / "fig3.12.json").read_text())
    assert payload["verdict"] in ("reproduced", "partly", "differs")
    assert [part["name"] for part in payload["parts"]][:2] == ["limit cycle period", "time driving"]
    figures = payload["figures"]
    assert figures["period_s"] > 0.0 and 0.0 < figures["drive_share"] < 1.0
    assert set(figures["naive_policies_80s"]) == {"relaxed_dp", "never_stop", "stop_when_buffered"}
    assert figures["controller"]["iterations"] in (10, 15, 20)  # the rule's pick among the counts
    assert set(figures["candidates_from_rest"]) == {"thesis", "sequence", "lookahead"}
    with open(out / "fig3.12.csv") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["t_s", "mode", "delta", "phi", "z"]
    assert len(rows) - 1 == len(result.csv_rows) == 800
    assert {r[1] for r in rows[1:]} <= {"0", "1"}


def test_fig3_9_reports_n_k_per_iteration(quick, tmp_path):
    out = tmp_path / "out"
    result = run_reproduction(registry()["fig3.9"], out)
    assert result.figures["iterations"] == 20
    assert [int(r[0]) for r in result.csv_rows] == list(range(1, 21))
    assert all(float(r[2]) == 2.0 ** int(r[0]) for r in result.csv_rows)
    exact = result.figures["criterion_3_10_exact"]
    assert exact["cap"] == 20 and exact["held_at"] is None and exact["failed"] == 20  # never holds early on
    assert registry()["fig3.9"].verdict(result).kind in ("partly", "differs")
    assert "never held up to the cap of k = 20" in result.note
