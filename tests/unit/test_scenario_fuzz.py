"""Generated scenario files give either a valid scenario or one clear error, never a traceback."""

import tomllib

from hypothesis import HealthCheck, given, settings, strategies as st

from commflock.bus.errors import ScenarioError
from commflock.bus.scenario import parse_scenario, start_positions

values = st.recursive(
    st.none() | st.booleans() | st.integers(-5, 50) | st.floats(-100, 100) | st.just(float("nan"))
    | st.text(max_size=8) | st.sampled_from(["goto", "flocking", "disc", "kinematic-car", "grid", "hex"]),
    lambda c: st.lists(c, max_size=5) | st.dictionaries(st.sampled_from(
        ["count", "behavior", "vehicle", "start", "kind", "origin", "spacing_m", "params", "polygon", "bounds",
         "position", "radius_m", "at_tick", "action", "target", "d", "x"]), c, max_size=5),
    max_leaves=12)

scenario_tables = st.fixed_dictionaries(
    # mostly names that are folder names, so the rest of the table gets checked too
    {"name": st.from_regex(r"[a-z0-9][a-z0-9._-]{0,7}", fullmatch=True) | st.text(max_size=8)},
    optional={
        "duration_s": values, "dt_s": values, "seed": values, "mode": values,
        "world": st.fixed_dictionaries({}, optional={"bounds": values, "obstacles": values, "substeps": values}),
        "goal": st.fixed_dictionaries({}, optional={"position": values, "radius_m": values}),
        "groups": st.lists(st.fixed_dictionaries({"count": values}, optional={
            "behavior": values, "vehicle": values, "start": values, "params": values, "radius_m": values}),
            max_size=3),
        "faults": values, "radio": values, "supervision": values, "extra": values,
    })


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario_tables)
def test_generated_tables_validate_or_fail_clearly(table):
    try:
        scenario = parse_scenario(table, source="generated.toml")
    except ScenarioError as exc:
        assert exc.field and exc.problem and "generated.toml" in str(exc)
        return
    assert len(start_positions(scenario)) == scenario.agent_count


@settings(max_examples=100, deadline=None)
@given(st.text(max_size=200))
def test_arbitrary_text_is_a_clear_error(text):
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError:
        return
    try:
        parse_scenario(data, source="text.toml")
    except ScenarioError:
        pass
