"""Cars under two-level control (§4.2.4, §4.5): footprints stay in their safe regions."""

import pytest

from commflock.bus.scenario import parse_scenario
from common import run
from commflock.orchestrator.logs.checks import footprint_violations
from commflock.orchestrator.logs.replay import check_log

pytestmark = pytest.mark.integration


def _cars(vehicle: str, behavior: str, params: dict):
    return parse_scenario({
        "name": f"cars-{vehicle}", "seed": 2, "duration_s": 25.0, "dt_s": 0.1,
        "world": {"bounds": [0.0, 0.0, 60.0, 60.0]},
        "goal": {"position": [50.0, 50.0], "radius_m": 6.0},
        "groups": [{"count": 5, "behavior": behavior, "vehicle": vehicle, "radius_m": 1.0, "v_max": 1.0,
                    "r_max_m": 15.0, "start": {"kind": "hex", "origin": [12.0, 12.0], "spacing_m": 5.0},
                    "params": {"d": 5.0, "plan_period_s": 3.0, "length_m": 2.5, "width_m": 1.2,
                               "wheelbase_m": 1.6, "delta_max_rad": 0.6,
                               **({"a_max": 0.5} if vehicle == "dynamic-car" else {}), **params}}],
    }, source=f"test:cars-{vehicle}")


@pytest.mark.parametrize("vehicle,behavior,params", [
    ("kinematic-car", "flocking", {"k_phi": 0.2, "xi": 1.0}),
    ("dynamic-car", "formation", {"weight": "linear", "slope": 0.2, "heading_schedule": [[0.0, 0.785]]}),
])
def test_cars_stay_in_their_regions(tmp_path, vehicle, behavior, params):
    result = run(_cars(vehicle, behavior, params), tmp_path)
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    assert result.summary["min_separation_m"] > 0.0
    checks, bad = footprint_violations(tmp_path / "log.mcap")
    assert checks > 1000 and bad == []
    moved = result.summary["min_separation_m"]
    assert moved is not None
    assert check_log(tmp_path / "log.mcap").ok


def _bridge(yielding: bool, seed: int):
    """Three HMMWV-sized dynamic cars from a line over a 16 m bridge to a goal 100 m away (all in it by tick 270)."""
    params = {"d": 25.0, "k_phi": 0.2, "xi": 5.0, "epsilon": 0.1, "yielding": yielding, "plan_period_s": 2.0,
              "length_m": 4.6, "width_m": 2.2, "wheelbase_m": 3.3, "delta_max_rad": 0.6, "a_max": 2.0}
    return parse_scenario({
        "name": "cars-bridge", "seed": seed, "duration_s": 40.0, "dt_s": 0.1,
        "world": {"bounds": [0.0, 0.0, 160.0, 200.0], "obstacles": [
            {"name": "ditch west", "polygon": [[0.0, 80.0], [70.0, 80.0], [70.0, 92.0], [0.0, 92.0]]},
            {"name": "ditch east", "polygon": [[86.0, 80.0], [160.0, 80.0], [160.0, 92.0], [86.0, 92.0]]}]},
        "goal": {"position": [78.0, 140.0], "radius_m": 22.0},
        "groups": [{"count": 3, "behavior": "flocking", "vehicle": "dynamic-car", "radius_m": 2.5, "v_max": 8.0,
                    "r_max_m": 60.0, "params": params,
                    "start": {"kind": "line", "origin": [62.0, 35.0], "spacing_m": 10.0,
                              "heading_rad": 1.5707963267948966}}],
    }, source="test:cars-bridge")


@pytest.mark.parametrize("yielding,seed", [(True, 1), (False, 2)])
def test_dynamic_cars_cross_a_bridge_safely(tmp_path, yielding, seed):
    from commflock.orchestrator.logs.checks import footprint_report
    from commflock.orchestrator.logs.flock_metrics import convergence_tick, load_trajectories

    scenario = _bridge(yielding, seed)
    result = run(scenario, tmp_path)
    assert result.summary["collisions"] == {"agent_agent": 0, "agent_obstacle": 0}
    report = footprint_report(tmp_path / "log.mcap")
    # every tick, replanning ticks included, every footprint inside its last region
    assert report.checks > 1000 and report.violations == 0, report.first
    tr = load_trajectories(tmp_path / "log.mcap")
    assert convergence_tick(tr, scenario.goal.radius_m, scenario.goal.position) is not None
    if yielding:     # brake claims estimated from sensed history: still replayable bit for bit
        assert check_log(tmp_path / "log.mcap").ok
