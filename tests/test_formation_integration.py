"""Formation control over real processes: Theorem 4.4.1 and the Fig. 4.13 perturbation."""

import numpy as np
import pytest

from orchestrator.replay import check_log
from orchestrator.reproductions.formation_runs import run_formation

pytestmark = pytest.mark.integration


def test_fig4_13_perturbation_is_attenuated_without_contacts(tmp_path):
    m = run_formation("fig4.13", tmp_path)
    assert (m["contacts_agent_agent"], m["contacts_agent_obstacle"]) == (0, 0)
    assert m["final_lattice_defects"] == 0
    p = m["positions"]
    # The displaced middle agent returns to the centre of its six neighbours.
    centre = p[-1][1:7].mean(axis=0)
    assert np.linalg.norm(p[-1][0] - centre) < 0.05
    assert np.linalg.norm(p[0][0] - p[0][1:7].mean(axis=0)) > 0.45
    assert check_log(tmp_path / "log.mcap").ok


def test_fig4_14_steers_around_obstacles_without_contacts(tmp_path):
    m = run_formation("fig4.14", tmp_path, duration_s=60.0)
    assert (m["contacts_agent_agent"], m["contacts_agent_obstacle"]) == (0, 0)
    assert m["min_center_distance_m"] > 0.2
    assert m["travel_m"] > 15.0
