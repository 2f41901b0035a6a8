"""``commflock sweep``: the --set parser, the cross product, and a real two-seed sweep."""

import json
import re

import pytest

from commflock.bus.errors import CommflockError, ScenarioError
from commflock.orchestrator.cli import main
from commflock.orchestrator.scenarios import scenario_table
from commflock.orchestrator.experiments.sweep import Setting, apply_setting, parse_setting, plan_sweep
from common import cars_file  # noqa: F401  (a fixture)

def test_parse_setting_reads_toml_values():
    assert parse_setting("reverse_budget=4,8,12.5") == Setting("reverse_budget", (4, 8, 12.5))
    assert parse_setting("yielding=true,false").values == (True, False)
    assert parse_setting("weight=linear,'navigation'").values == ("linear", "navigation")
    assert parse_setting("noise=[0.0, 0.1],[0.0,0.2]").values == ([0.0, 0.1], [0.0, 0.2])
    assert parse_setting("reverse_budget=inf").values == (float("inf"),)
    assert parse_setting("world.ground_noise.position_std=0.02").key == "world.ground_noise.position_std"


@pytest.mark.parametrize("text,says", [
    ("reverse_budget", "expected KEY=V1,V2"),
    ("=4", "expected KEY=V1,V2"),
    ("reverse_budget=4,,8", "field 'reverse_budget' has an empty value"),
    ("reverse budget=4", "is not a field name"),
    ("seed=1,2", "--seeds"),
])
def test_parse_setting_rejects_bad_input(text, says):
    with pytest.raises(CommflockError, match=says):
        parse_setting(text)


def test_apply_setting_targets_group_params_then_fields():
    table = {"name": "x", "groups": [{"count": 1, "params": {"d": 5.0}}, {"count": 1}]}
    out = apply_setting(table, "d", 7.0, "t")
    assert out["groups"][0]["params"]["d"] == 7.0 and "params" not in out["groups"][1]
    assert table["groups"][0]["params"]["d"] == 5.0  # a copy
    out = apply_setting(table, "groups.params.reverse_budget", 4.0, "t")
    assert [g["params"]["reverse_budget"] for g in out["groups"]] == [4.0, 4.0]
    assert apply_setting(table, "world.ground_noise.position_std", 0.1, "t")["world"] == {
        "ground_noise": {"position_std": 0.1}}
    assert apply_setting(table, "duration_s", 3.0, "t")["duration_s"] == 3.0


def test_plan_is_the_cross_product_values_outer_seeds_inner(cars_file):
    table, source = scenario_table(str(cars_file))
    runs = plan_sweep(table, source, [1, 2], [parse_setting("reverse_budget=4,12"), parse_setting("d=5,6")])
    assert [(r.values["reverse_budget"], r.values["d"], r.seed) for r in runs] == [
        (4, 5, 1), (4, 5, 2), (4, 6, 1), (4, 6, 2), (12, 5, 1), (12, 5, 2), (12, 6, 1), (12, 6, 2)]
    assert [r.scenario.seed for r in runs[:2]] == [1, 2]
    assert runs[2].scenario.groups[0].params["d"] == 6 and runs[2].scenario.groups[0].params["reverse_budget"] == 4
    assert len({r.label for r in runs}) == 8 and runs[0].label == "reverse_budget=4-d=5-seed1"


@pytest.mark.parametrize("setting,field", [
    ("revers_budget=4", "'revers_budget'"),                        # no such key
    ("reverse_budget=-4", "'groups[0].params.reverse_budget'"),    # rejected by the low level
    ("duration_s=0", "'duration_s'"),                              # rejected by the scenario parser
    ("world.ground_noise.position_sd=0.1", "'world.ground_noise.position_sd'"),
])
def test_plan_rejects_keys_and_values_naming_the_field(cars_file, setting, field):
    table, source = scenario_table(str(cars_file))
    with pytest.raises(ScenarioError, match=re.escape(field)):
        plan_sweep(table, source, [1], [parse_setting(setting)])


def test_cli_error_is_one_line_naming_the_field(cars_file, tmp_path, capsys):
    code = main(["sweep", str(cars_file), "--seeds", "1", "--set", "reverse_budget=-1", "--out", str(tmp_path / "o")])
    err = capsys.readouterr().err.strip()
    assert code == 2 and "\n" not in err and "Traceback" not in err
    assert err.startswith("commflock: error:") and "groups[0].params.reverse_budget" in err
    assert not (tmp_path / "o").exists()


def test_group_paths_reach_every_groups_table(cars_file):
    table, source = scenario_table(str(cars_file))
    runs = plan_sweep(table, source, [1, 2], [parse_setting("groups.start.jitter_m=1.5")])
    assert runs[0].scenario.groups[0].start.jitter_m == 1.5 and runs[0].label == "jitter_m=1.5-seed1"
    with pytest.raises(ScenarioError, match=re.escape("'groups[0].start.jitter_m'")):
        plan_sweep(table, source, [1], [parse_setting("groups.start.jitter_m=-1")])


def test_a_run_that_fails_to_start_is_reported_and_exits_1(cars_file, tmp_path, capsys, monkeypatch):
    import commflock.orchestrator.experiments.reproductions.cars as cars
    import commflock.orchestrator.runtime.run as run

    def fake_run(scenario, options):
        if scenario.seed == 2:
            raise RuntimeError("the recorder did not come up")
        summary = {"real_time_factor": 2.0, "wall_time_s": 1.0, "agents": {"alive_at_end": 3},
                   "ended": {"reason": "completed", "detail": "", "ticks_done": 200, "ticks_planned": 200}}
        return run.RunResult(run="r", out_dir=options.out_dir, summary=summary)

    def fake_figures(scenario, out_dir, summary):
        return {"contacts_agent_agent": 1, "contacts_agent_obstacle": 0, "footprint_checks": 10,
                "footprint_violations": 0, "footprint_worst_margin_m": float("inf"), "goal_reached_s": None,
                "at_goal_at_end": 0, "agents": 3, "real_time_factor": summary["real_time_factor"]}

    monkeypatch.setattr(run, "run_scenario", fake_run)
    monkeypatch.setattr(cars, "car_figures", fake_figures)
    out = tmp_path / "sw"
    assert main(["sweep", str(cars_file), "--seeds", "1", "2", "3", "--out", str(out)]) == 1
    sweep = json.loads((out / "sweep.json").read_text())
    assert [r["status"] for r in sweep["runs"]] == ["ok", "failed", "ok"]
    assert "recorder did not come up" in sweep["runs"][1]["error"]
    assert sweep["runs"][0]["footprint_worst_margin_m"] is None  # JSON has no inf
    assert sweep["summary"] == {"runs": 3, "failed": 1, "with_contact": 2, "with_footprint_outside": 0,
                                "footprint_checked": 2, "goal_reached": 0, "goal_s_min": None,
                                "goal_s_median": None, "goal_s_max": None}
    assert "3 runs (1 failed); 2 with a contact" in (out / "sweep.md").read_text()
    # the same rows as a tidy table: typed columns, null where a failed run has no figure
    import pandas as pd

    frame = pd.read_parquet(out / "sweep.parquet")
    assert list(frame["run"]) == [r["label"] for r in sweep["runs"]] and list(frame["seed"]) == [1, 2, 3]
    assert list(frame["status"]) == ["ok", "failed", "ok"]
    assert frame["contacts_agent_agent"].tolist()[::2] == [1, 1] and pd.isna(frame["contacts_agent_agent"][1])
    assert frame["footprint_worst_margin_m"].isna().all() and frame["goal_reached_s"].isna().all()
    assert frame["real_time_factor"].tolist()[::2] == [2.0, 2.0]
    csv_frame = pd.read_csv(out / "sweep.csv")
    assert list(csv_frame.columns) == list(frame.columns) and csv_frame["seed"].tolist() == [1, 2, 3]
