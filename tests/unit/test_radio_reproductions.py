"""Run a few of the radio reproductions (orchestrator/experiments/reproductions/radio.py) end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from commflock.orchestrator.experiments.reproduce import registry, run_reproduction
from commflock.orchestrator.experiments.reproductions.radio import (
    decorrelation_lag,
    local_average_normalise,
    unbiased_autocorrelation,
)

RADIO_IDS = (
    "fig2.7", "fig2.8", "fig2.9",
    "fig2.11", "fig2.12", "fig2.13",
    "fig2.14", "fig2.15", "fig2.16",
    "fig2.17",
)  # fmt: skip


def test_all_radio_reproductions_registered():
    reg = registry()
    for rid in RADIO_IDS:
        assert rid in reg and reg[rid].title and reg[rid].thesis


def _run(rid: str, tmp_path):
    result = run_reproduction(registry()[rid], tmp_path)
    assert (tmp_path / f"{rid}.png").stat().st_size > 0
    payload = json.loads((tmp_path / f"{rid}.json").read_text())
    assert payload["verdict"] == registry()[rid].verdict(result).kind
    assert payload["parts"] and all("holds" in part for part in payload["parts"])
    return payload


def test_fig2_7_link_numbers(tmp_path):
    p = _run("fig2.7", tmp_path)
    f = p["figures"]
    assert p["verdict"] == "reproduced"
    assert f["rate_bps_at_7db"] == pytest.approx(350, abs=5)
    assert f["rate_bps_at_10db"] == pytest.approx(17700, abs=50)
    assert f["rate_gain_7_to_11db"] == pytest.approx(54, abs=1)
    assert (tmp_path / "fig2.7.csv").exists()


def test_fig2_12_lab_decorrelation(tmp_path):
    p = _run("fig2.12", tmp_path)
    f = p["figures"]
    assert p["verdict"] == "reproduced"
    assert len(f["decorrelation_cm_per_series"]) == 5
    assert 3 <= f["decorrelation_cm"] <= 9  # thesis 6 cm, lambda/2 = 6.25 cm
    p25, p75 = f["ensemble_decorrelation_cm_percentiles_5_25_50_75_95"][1:4:2]
    assert p25 <= 6 <= p75


def test_fig2_17_static_fading(tmp_path):
    p = _run("fig2.17", tmp_path)
    f = p["figures"]
    # Position, not time, sets the signal (holds); the RMS deviation is not the printed 1.2 dB.
    assert p["verdict"] == "partly"
    assert [part["holds"] for part in p["parts"]] == [False, True]
    assert 0.5 <= f["rms_difference_db"] <= 2.0  # thesis 1.2 dB
    assert f["rms_difference_unrelated_line_db"] > 3 * f["rms_difference_db"]


def test_autocorrelation_estimator_helpers():
    z = np.array([1.0, -1.0, 1.0, -1.0])
    np.testing.assert_allclose(unbiased_autocorrelation(z, 2), [1.0, -1.0, 1.0])
    assert decorrelation_lag([1.0, 0.5, 0.1, 0.3], n_samples=100) == 2
    assert decorrelation_lag([1.0, 0.9], n_samples=100) == 2
    flat = local_average_normalise(np.full(30, -60.0), half_window=5)
    np.testing.assert_allclose(flat, 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="max_lag"):
        unbiased_autocorrelation(z, 4)
