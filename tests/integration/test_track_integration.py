"""The track behavior over the real radio process: data flow, accounting, determinism."""

import pytest

from commflock.orchestrator.logs.replay import check_log
from commflock.orchestrator.experiments.reproductions.track_runs import run_policy

pytestmark = pytest.mark.integration


def test_track_over_the_radio(tmp_path):
    rdp = run_policy("rdp", tmp_path / "rdp", duration_s=30.0)
    never = run_policy("never-stop", tmp_path / "never", duration_s=30.0)
    # Data really flow: the base station received what the agent's buffer lost.
    assert rdp["received_bytes"] > 0
    generated = 11500 / 8 * 30.0
    assert rdp["received_bytes"] + rdp["buffer_final_bytes"] == pytest.approx(generated, rel=0.02)
    # The controller measured both capacities from the link, and stopping pays: c_s > c_d;
    # it runs on the table synthesised nearest the rates it measured.
    assert rdp["c_s_bps"] > rdp["c_d_bps"] > 0
    assert rdp["rates_in_model"] and rdp["rho_measured"] is not None
    # (or, with the measured rho beyond the synthesised grid, on its edge table, saying so)
    assert abs(rdp["table_rho_final"] - rdp["rho_measured"]) <= 0.1 or rdp["table_far_final"]
    assert 0.05 < rdp["stop_share"] < 0.95
    assert rdp["buffer_final_bytes"] < never["buffer_final_bytes"]
    # Never stopping tracks the reference (the naive baseline of the comparison).
    assert never["lag_rms_m"] < 0.5 and never["stop_share"] == 0.0
    assert check_log(tmp_path / "rdp" / "log.mcap").ok
