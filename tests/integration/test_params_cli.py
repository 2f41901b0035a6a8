"""``commflock validate`` and ``commflock sweep`` reject a bad parameter of every behavior,
the radio and each vehicle kind with one line naming the file and the field, exit status 2."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from commflock.bus.errors import ScenarioError
from commflock.orchestrator.experiments.sweep import parse_setting, plan_sweep
from common import param_case_table as case_table, param_table as table

ROOT = Path(__file__).resolve().parents[2]


def toml_value(value) -> str:
    """A TOML literal of a value of the tables these tests write (inline tables and arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def write_toml(path: Path, data: dict) -> Path:
    path.write_text("".join(f"{k} = {toml_value(v)}\n" for k, v in data.items()))
    return path


def commflock(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "commflock", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=120, env={**os.environ, "PYTHONPATH": str(ROOT / "tests")})


#: one per behavior, the radio and each vehicle kind: (behavior, vehicle, where, params, field)
VALIDATE = [
    ("hold", "disc", "group", {"speed": 1.0}, "groups[0].params.speed"),
    ("goto", "disc", "group", {"v_max": 1.0}, "groups[0].params.v_max"),
    ("flocking", "disc", "group", {"k_phy": 1.0}, "groups[0].params.k_phy"),
    ("formation", "disc", "group", {"weight": "wavy"}, "groups[0].params.weight"),
    ("station", "disc", "group", {"probability": 1.5}, "groups[0].params.probability"),
    ("track", "unicycle", "group", {"policy": 3}, "groups[0].params.policy"),
    ("hold", "disc", "radio", {"frame_bytes": 0}, "radio.params.frame_bytes"),
    ("hold", "disc", "group", {"drive_accel": "hard"}, "groups[0].params.drive_accel"),
    ("hold", "unicycle", "group", {"omega_mx": 1.0}, "groups[0].params.omega_mx"),
    ("hold", "kinematic-car", "group", {"delta_max_rad": 2.0}, "groups[0].params.delta_max_rad"),
    ("hold", "dynamic-car", "group", {"a_max": "x"}, "groups[0].params.a_max"),
]


@pytest.mark.parametrize("behavior,vehicle,where,params,field", VALIDATE,
                         ids=[f"{c[0]}-{c[1]}-{c[2]}" for c in VALIDATE])
def test_validate_fails_with_one_line_naming_the_field(tmp_path, behavior, vehicle, where, params, field):
    path = write_toml(tmp_path / "bad.toml", case_table(behavior, vehicle, where, params))
    out = commflock("validate", str(path), cwd=tmp_path)
    assert out.returncode == 2, out
    assert out.stdout == ""
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1, out.stderr
    assert lines[0].startswith(f"commflock: error: {path}: field '{field}': ")


def test_validate_passes_the_same_table_without_the_bad_key(tmp_path):
    path = write_toml(tmp_path / "good.toml", table("flocking", params={"k_phi": 1.0}))
    out = commflock("validate", str(path), cwd=tmp_path)
    assert out.returncode == 0 and ": ok" in out.stdout, out


def test_a_swept_misspelt_key_fails_before_any_run(tmp_path):
    path = write_toml(tmp_path / "flock.toml", table("flocking", params={"k_phi": 1.0}))
    out = commflock("sweep", str(path), "--set", "groups.params.k_phy=0.5,1", "--seeds", "1",
                    "--out", str(tmp_path / "sweep"), cwd=tmp_path)
    assert out.returncode == 2, out
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"field 'groups[0].params.k_phy'" in lines[0] and "did you mean 'k_phi'?" in lines[0]
    assert not (tmp_path / "sweep").exists()


@pytest.mark.parametrize("setting,field,says", [
    ("groups.params.k_phy=0.5,1", "groups[0].params.k_phy", "did you mean 'k_phi'?"),
    ("k_phy=0.5,1", "k_phy", "did you mean 'k_phi'?"),
    ("k_phi=0.5,-1", "groups[0].params.k_phi", "must be >= 0"),
    ("groups.params.yield_ticks=1,2.5", "groups[0].params.yield_ticks", "expected an integer"),
])
def test_sweep_plans_check_every_value(setting, field, says):
    data = table("flocking", params={"k_phi": 1.0})
    with pytest.raises(ScenarioError) as err:
        plan_sweep(data, "flock.toml", [1], [parse_setting(setting)])
    assert err.value.field == field and says in err.value.problem
