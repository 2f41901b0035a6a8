"""The benchmarks' own scenarios pass the same checks as a user's (a bench that cannot run
measures nothing)."""

import importlib.util
from dataclasses import replace
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


def _bench(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCH / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("behavior", ["flocking", "hold"])
@pytest.mark.parametrize("radio", [False, True])
def test_scale_open_field_parses(behavior, radio):
    scenario = _bench("scale").open_field(9, behavior, 3.0, 1, radio=radio)
    assert scenario.agent_count == 9 and scenario.groups[0].behavior == behavior


@pytest.mark.parametrize("behavior", ["flocking", "hold"])
@pytest.mark.parametrize("radio", [False, True])
def test_scale_open_field_file_is_the_same_scenario(behavior, radio):
    """``--two-hosts`` gives both hosts a TOML file: it must read back as the in-process field."""
    import tomllib

    from commflock.bus.scenario import parse_scenario

    scale = _bench("scale")
    text = scale.scenario_toml(scale.open_field_table(9, behavior, 3.0, 1, radio=radio))
    from_file = parse_scenario(tomllib.loads(text), source="bench:scale")
    assert from_file == scale.open_field(9, behavior, 3.0, 1, radio=radio)


def test_the_under_load_bench_runs_the_fault_tests_scenario(monkeypatch):
    tests = Path(__file__).resolve().parents[1]
    monkeypatch.syspath_prepend(str(tests))
    path = tests / "integration" / "test_faults_integration.py"
    spec = importlib.util.spec_from_file_location("faults_integration", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    bench = _bench("under_load").fault_plan_scenario()
    assert replace(bench, source="") == replace(module._scenario(), source="")
