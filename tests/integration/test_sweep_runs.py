"""commflock sweep for real: two seeds run and each summary matches."""

import json

import pytest

from commflock.orchestrator.cli import main
from common import cars_file  # noqa: F401  (a fixture)


@pytest.mark.integration
def test_sweep_over_two_seeds_matches_each_runs_summary(cars_file, tmp_path, capsys):
    out = tmp_path / "sw"
    code = main(["sweep", str(cars_file), "--seeds", "3", "5", "--out", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    sweep = json.loads((out / "sweep.json").read_text())
    assert [r["seed"] for r in sweep["runs"]] == [3, 5] and [r["status"] for r in sweep["runs"]] == ["ok", "ok"]
    for row in sweep["runs"]:
        summary = json.loads((out / row["label"] / "summary.json").read_text())
        assert summary["seed"] == row["seed"]
        assert summary["collisions"] == {"agent_agent": row["contacts_agent_agent"],
                                         "agent_obstacle": row["contacts_agent_obstacle"]}
        assert summary["real_time_factor"] == row["real_time_factor"]
        assert summary["goal"]["all_reached_at_s"] == row["goal_reached_s"]
        assert row["footprint_checks"] > 0  # cars publish their safe regions
    table = (out / "sweep.md").read_text().splitlines()
    rows = [line for line in table if line.startswith("| seed")]
    assert [line.split("|")[2].strip() for line in rows] == ["3", "5"]
    assert sweep["summary"]["runs"] == 2 and "2 runs" in table[-1]
    assert "seed3" in printed and "seed5" in printed
