"""Typed parameters: every behavior's, the two levels', the radio's and each vehicle kind's
record rejects a misspelt key, a wrong type and a value out of range, naming the field."""

from __future__ import annotations

import dataclasses
import math

import pytest

from commflock.bus.errors import ScenarioError
from commflock.bus.params import record_params
from commflock.bus.scenario import parse_scenario
from commflock.bus.settings import BEHAVIOR_SETTINGS, FormationSettings, TrackSettings, TwoLevelSettings
from commflock.bus.vehicles import VEHICLE_SETTINGS, VehicleKind, VehicleSpec
from commflock.orchestrator.scenarios import builtin_names, resolve_scenario

from common import param_case_table as case_table, param_table as table

#: (behavior, vehicle, where, key written, field named, what the one line says)
#: ``where`` is "group" (groups[0].params) or "radio" (radio.params)
CASES = [
    # hold and goto take no parameters: any key is unknown
    ("hold", "disc", "group", {"speed": 1.0}, "groups[0].params.speed", "unknown parameter"),
    ("goto", "disc", "group", {"v": 1.0}, "groups[0].params.v", "unknown parameter"),
    ("flocking", "disc", "group", {"k_phy": 1.0}, "groups[0].params.k_phy", "did you mean 'k_phi'?"),
    ("flocking", "disc", "group", {"d": "far"}, "groups[0].params.d", "expected a finite number"),
    ("flocking", "disc", "group", {"d": -1.0}, "groups[0].params.d", "must be > 0 m"),
    ("flocking", "disc", "group", {"yielding": 1}, "groups[0].params.yielding", "expected true or false"),
    ("flocking", "disc", "group", {"yield_ticks": 1.5}, "groups[0].params.yield_ticks", "expected an integer"),
    ("flocking", "disc", "group", {"yield_share": 1.5}, "groups[0].params.yield_share", "must be >= 0, <= 1"),
    ("formation", "disc", "group", {"wieght": "linear"}, "groups[0].params.wieght", "did you mean 'weight'?"),
    ("formation", "disc", "group", {"slope": "steep"}, "groups[0].params.slope", "expected a finite number"),
    ("formation", "disc", "group", {"margin_m": -0.1}, "groups[0].params.margin_m", "must be >= 0 m"),
    ("formation", "disc", "group", {"weight": "wavy"}, "groups[0].params.weight", "must be one of"),
    ("formation", "disc", "group", {"noise": [0.2, 0.1]}, "groups[0].params.noise", "low <= high"),
    ("formation", "disc", "group", {"heading_schedule": [[5.0, 0.0], [1.0, 1.0]]},
     "groups[0].params.heading_schedule", "must not decrease"),
    ("formation", "disc", "group", {"heading_legs": [{"hold": True}], "weight": "constant"},
     "groups[0].params.heading_legs", "steer the linear weight"),
    ("station", "disc", "group", {"allowed_deviaton_m": 1.0}, "groups[0].params.allowed_deviaton_m",
     "did you mean 'allowed_deviation_m'?"),
    ("station", "disc", "group", {"n_samples": 2.5}, "groups[0].params.n_samples", "expected an integer"),
    ("station", "disc", "group", {"probability": 1.5}, "groups[0].params.probability", "must be > 0, < 1"),
    ("station", "disc", "group", {"station": [1.0]}, "groups[0].params.station", "expected a pair"),
    ("track", "unicycle", "group", {"rate_bsp": 1.0}, "groups[0].params.rate_bsp", "did you mean 'rate_bps'?"),
    ("track", "unicycle", "group", {"policy": 3}, "groups[0].params.policy", "expected a string"),
    ("track", "unicycle", "group", {"v_ref": 0.0}, "groups[0].params.v_ref", "must be > 0 m/s"),
    ("track", "unicycle", "group", {"c_d_expected_bps": 12000.0}, "groups[0].params.rate_bps",
     "needs c_d_expected_bps < rate_bps < c_s_expected_bps"),
    ("hold", "disc", "radio", {"frame_byte": 50}, "radio.params.frame_byte", "did you mean 'frame_bytes'?"),
    ("hold", "disc", "radio", {"frame_bytes": "50"}, "radio.params.frame_bytes", "expected an integer"),
    ("hold", "disc", "radio", {"frame_bytes": 0}, "radio.params.frame_bytes", "must be >= 1 B"),
    ("hold", "disc", "group", {"drive_acel": 10.0}, "groups[0].params.drive_acel", "did you mean 'drive_accel'?"),
    ("hold", "disc", "group", {"drive_accel": [1.0]}, "groups[0].params.drive_accel", "expected a finite number"),
    ("hold", "disc", "group", {"drive_accel": 0.0}, "groups[0].params.drive_accel", "must be > 0 m/s^2"),
    ("hold", "unicycle", "group", {"omega_mx": 1.0}, "groups[0].params.omega_mx", "did you mean 'omega_max'?"),
    ("hold", "unicycle", "group", {"omega_max": "fast"}, "groups[0].params.omega_max", "expected a finite number"),
    ("hold", "unicycle", "group", {"omega_max": -1.0}, "groups[0].params.omega_max", "must be > 0 rad/s"),
    ("hold", "kinematic-car", "group", {"lenght_m": 1.0}, "groups[0].params.lenght_m",
     "did you mean 'length_m'?"),
    ("hold", "kinematic-car", "group", {"delta_max_rad": True}, "groups[0].params.delta_max_rad",
     "expected a finite number"),
    ("hold", "kinematic-car", "group", {"delta_max_rad": 2.0}, "groups[0].params.delta_max_rad",
     "must be > 0, < 1.5708 rad"),
    # a dynamic car's parameter on a kinematic car: says whose it is
    ("hold", "kinematic-car", "group", {"a_max": 1.0}, "groups[0].params.a_max", "it is one of: dynamic-car"),
    ("hold", "dynamic-car", "group", {"a_maks": 1.0}, "groups[0].params.a_maks", "did you mean 'a_max'?"),
    ("hold", "dynamic-car", "group", {"a_max": "hard"}, "groups[0].params.a_max", "expected a finite number"),
    ("hold", "dynamic-car", "group", {"a_max": 0.0}, "groups[0].params.a_max", "must be > 0 m/s^2"),
    ("flocking", "dynamic-car", "group", {"plan_period": 1.0}, "groups[0].params.plan_period",
     "did you mean 'plan_period_s'?"),
    ("flocking", "dynamic-car", "group", {"turn_speed": "slow"}, "groups[0].params.turn_speed",
     "expected a finite number"),
    ("flocking", "dynamic-car", "group", {"turn_speed": 1.5}, "groups[0].params.turn_speed", "must be > 0, <= 1"),
    ("flocking", "dynamic-car", "group", {"reverse_budget": math.nan}, "groups[0].params.reverse_budget",
     "expected a number"),
]


@pytest.mark.parametrize("behavior,vehicle,where,params,field,says", CASES,
                         ids=[f"{c[0]}-{c[1]}-{next(iter(c[3]))}" for c in CASES])
def test_a_bad_parameter_fails_naming_its_field(behavior, vehicle, where, params, field, says):
    with pytest.raises(ScenarioError) as err:
        parse_scenario(case_table(behavior, vehicle, where, params), source="case.toml")
    assert err.value.field == field
    assert says in err.value.problem
    assert str(err.value).startswith(f"case.toml: field '{field}': ")
    assert "\n" not in str(err.value)


@pytest.mark.parametrize("behavior", sorted(BEHAVIOR_SETTINGS))
def test_every_behavior_accepts_its_own_table(behavior):
    vehicle = "unicycle" if behavior == "track" else "disc"
    scenario = parse_scenario(table(behavior, vehicle), source="ok.toml")
    assert isinstance(scenario.groups[0].settings.behavior, BEHAVIOR_SETTINGS[behavior])


def test_an_unknown_behavior_names_the_nearest():
    data = table()
    data["groups"][0]["behavior"] = "flokcing"
    with pytest.raises(ScenarioError) as err:
        parse_scenario(data, source="b.toml")
    assert err.value.field == "groups[0].behavior" and "did you mean 'flocking'?" in err.value.problem


@pytest.mark.parametrize("name", builtin_names())
def test_every_shipped_scenario_validates(name):
    resolve_scenario(name)


# -- defaults: what the behaviors read before they had records -----------------------------

#: every default that is a number, bool or string (derived defaults are None here)
DOCUMENTED = {
    "flocking": dict(d=1.0, k_phi=1.0, epsilon=None, u_max=None, margin_m=None, xi=None, yielding=False,
                     yield_share=0.95, yield_ticks=1, yield_on_stall=True, silent_as_obstacles=True, los_pairs=None),
    "formation": dict(d=1.0, weight="linear", k_phi=1.0, xi=None, heading_schedule=None, heading_legs=None,
                      slope=1.0, noise=None, u_max=None, margin_m=None, rules="extended", step_clip="segment"),
    "station": dict(station=None, allowed_deviation_m=0.1, n_samples=None, gain_db=3.0, probability=0.95,
                    spacing_m=0.0475, pattern="circle", strategy="best", readings_per_sample=1,
                    tolerance_m=None, point_timeout_s=None),
    "track": dict(rate_bps=2000.0, v_ref=1.0, omega_amp=1.0, omega_freq=0.8, policy="rdp",
                  c_s_expected_bps=None, c_d_expected_bps=None, rate_window_s=10.0, min_rate_samples=20,
                  rho_tables=2, controller_policy="chosen", k_heading=2.0, park_gain_db=3.0,
                  creep_speed=0.5, rssi_warmup_ticks=10, park_check_ticks=5, corridor_m=1.5,
                  corridor_behind_m=1.0, corridor_ahead_m=2.0, min_step_m=None, lookahead_m=1.0,
                  waypoint="controller"),
    "hold": {},
    "goto": {},
}


def _defaults(cls: type) -> dict:
    return {name: default for name, _, default, _ in record_params(cls)}


@pytest.mark.parametrize("behavior", sorted(DOCUMENTED))
def test_behavior_defaults_are_the_documented_ones(behavior):
    assert _defaults(BEHAVIOR_SETTINGS[behavior]) == DOCUMENTED[behavior]


def test_two_level_and_radio_defaults_match_the_code_they_feed():
    from commflock.agents.station.positioning import DEFAULT_SPACING_M, STRATEGIES
    from commflock.agents.tracking.model import POLICIES as TABLE_POLICIES
    from commflock.agents.tracking.behavior import POLICIES
    from commflock.agents.formation.control import RULE_SETS
    from commflock.agents.vehicles.lowlevel.state import DRIVE_ACCEL, LowLevelParams
    from commflock.bus.params import param_info
    from commflock.bus.settings import RadioSettings, StationSettings
    from commflock.world.physics import BodySpec

    two = TwoLevelSettings()
    assert two.goal_tol_m == LowLevelParams.goal_tol
    assert two.turn_speed == LowLevelParams.turn_speed
    assert two.reverse_speed == LowLevelParams.reverse_speed
    assert two.reverse_budget == LowLevelParams.reverse_budget == math.inf
    assert (two.footprint_margin_m, two.carry_speed, two.gentle_turns) == (0.05, True, True)
    assert (two.ground_position_std, two.ground_heading_std, two.ground_sigmas) == (0.0, 0.0, 3.0)
    assert two.plan_period_s is None and two.tracking_lag_s is None
    assert StationSettings().spacing_m == DEFAULT_SPACING_M
    assert param_info(StationSettings, "strategy").choices == STRATEGIES
    assert param_info(TrackSettings, "policy").choices == POLICIES
    assert param_info(TrackSettings, "controller_policy").choices == ("chosen", *TABLE_POLICIES)
    assert param_info(FormationSettings, "rules").choices == RULE_SETS
    assert dataclasses.asdict(RadioSettings()) == {"seed": None, "frame_bytes": 50, "nominal_bps": 19200.0,
                                                    "rssi_noise_db": 0.5, "wall_loss_db": 0.0}
    body = {f.name: f.default for f in dataclasses.fields(BodySpec)}
    spec = VehicleSpec(VehicleKind.DISC, 0.1, 1.0)
    assert spec.drive_accel == DRIVE_ACCEL == body["drive_accel"]
    assert (spec.delta_max_rad, spec.a_max, spec.omega_max) == (body["delta_max"], body["a_max"], body["omega_max"])


def test_car_geometry_defaults_follow_the_body_radius():
    group = parse_scenario(table("hold", "dynamic-car"), source="c.toml").groups[0]
    spec = group.vehicle_spec
    assert (spec.length_m, spec.width_m, spec.wheelbase_m) == (0.4, 0.2, 0.6 * 0.4)
    assert (spec.delta_max_rad, spec.a_max, spec.drive_accel) == (0.6, 1.0, 100.0)
    unicycle = parse_scenario(table("hold", "unicycle"), source="u.toml").groups[0].vehicle_spec
    assert unicycle.omega_max == 2.0 and unicycle.length_m == 0.0


def test_the_world_and_the_agents_build_the_same_car():
    from commflock.agents.vehicles.twolevel import model_of
    from commflock.world.physics import body_spec

    data = table("hold", "kinematic-car", {"length_m": 1.6, "width_m": 0.8, "wheelbase_m": 1.0})
    spec = parse_scenario(data, source="k.toml").groups[0].vehicle_spec
    body, model = body_spec(spec), model_of(spec)
    assert (body.length, body.width, body.wheelbase, body.delta_max) == (model.length, model.width,
                                                                        model.wheelbase, model.delta_max)


def test_records_of_a_group_share_no_key():
    for kind, vehicle in VEHICLE_SETTINGS.items():
        for behavior in BEHAVIOR_SETTINGS.values():
            owners = [vehicle, TwoLevelSettings, behavior]
            names = [n for cls in owners for n in cls.__dataclass_fields__]
            assert len(names) == len(set(names)), (kind, behavior)


def test_builtin_table_and_records_name_the_same_behaviors():
    from commflock.agents.builtin_behaviors import BUILTIN

    assert set(BUILTIN) == set(BEHAVIOR_SETTINGS)


def test_vehicle_kinds_compare_as_their_strings():
    group = parse_scenario(table("hold", "kinematic-car"), source="k.toml").groups[0]
    assert group.vehicle == "kinematic-car" and group.vehicle is VehicleKind.KINEMATIC_CAR
    assert f"{group.vehicle}" == "kinematic-car" and group.vehicle.is_car
    again = parse_scenario(table("hold", "kinematic-car"), source="k.toml")
    from commflock.bus.scenario import scenario_from_dict

    assert scenario_from_dict(again.to_dict()).groups[0].vehicle is VehicleKind.KINEMATIC_CAR


def test_derived_defaults_are_what_the_behaviors_computed():
    from commflock.agents.behavior import AgentContext
    from commflock.agents.flocking.behavior import Flocking

    data = table("flocking", params={"d": 2.0})
    scenario = parse_scenario(data, source="f.toml")
    agent = Flocking(AgentContext(0, scenario, scenario.groups[0]))
    assert (agent.params.epsilon, agent.params.margin, agent.xi) == (0.01 * 2.0, 0.05 * 2.0, 2.0 / 4)
    assert agent.params.u_max == scenario.groups[0].v_max * scenario.dt_s


# -- plug-ins ----------------------------------------------------------------------------

def test_a_plugin_with_settings_is_checked_and_reads_them():
    from commflock.agents.behavior import AgentContext, behavior_class

    data = table("plugin_behaviors:Paced", params={"speed": 0.4})
    scenario = parse_scenario(data, source="p.toml")
    ctx = AgentContext(0, scenario, scenario.groups[0])
    assert behavior_class("plugin_behaviors:Paced")(ctx).speed == 0.4
    bad = table("plugin_behaviors:Paced", params={"sped": 0.4})
    with pytest.raises(ScenarioError) as err:
        parse_scenario(bad, source="p.toml")
    assert err.value.field == "groups[0].params.sped" and "did you mean 'speed'?" in err.value.problem


def test_a_plugin_without_settings_gets_its_keys_unchecked_but_the_vehicles_checked():
    scenario = parse_scenario(table("plugin_behaviors:Boom", params={"anything": 1}), source="p.toml")
    assert scenario.groups[0].settings.behavior is None and scenario.groups[0].params == {"anything": 1}
    with pytest.raises(ScenarioError) as err:
        parse_scenario(table("plugin_behaviors:Boom", params={"drive_accel": -1.0}), source="p.toml")
    assert err.value.field == "groups[0].params.drive_accel"
