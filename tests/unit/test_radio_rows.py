"""The reference level, the §3.4 model and the sampling rows (no processes)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from commflock.agents.station.sampling import RAYLEIGH_DB_MEAN_OFFSET_DB
from commflock.orchestrator.experiments.reproduce import registry, run_reproduction
from commflock.orchestrator.experiments.reproductions.radio import fitted_rayleigh_ks, local_average_normalise
from commflock.orchestrator.experiments.reproductions.sampling_rows import nearest_level_distance
from commflock.orchestrator.experiments.reproductions.station_measured import experiment

NEW_IDS = ("prop3.2.1", "prop3.2.2", "prop3.2.3", "sec3.2.3", "fig3.7", "sec2.4.3", "fig4.19", "sec3.4")


def test_new_rows_registered_as_library():
    reg = registry()
    for rid in NEW_IDS:
        assert rid in reg and reg[rid].ran_as == "library" and reg[rid].thesis


def test_local_average_is_the_db_mean():
    z = np.array([-60.0, -70.0, -65.0, -55.0])
    rel = local_average_normalise(z, half_window=10)  # the window covers the whole series
    np.testing.assert_allclose(rel, z - z.mean())


def test_fitted_ks_recovers_the_rayleigh_offset():
    g = 10.0 * np.log10(np.random.default_rng(5).exponential(size=20000))
    offset, stat, p = fitted_rayleigh_ks(g - g.mean())
    assert offset == pytest.approx(-RAYLEIGH_DB_MEAN_OFFSET_DB, abs=0.1)
    assert p > 0.01 and stat < 0.02
    # a much narrower distribution is rejected
    assert fitted_rayleigh_ks(np.random.default_rng(6).normal(0.0, 1.0, 2000))[2] < 1e-6


def test_nearest_level_distance():
    z = np.array([0.0, 0.0, 9.0, 0.0, 0.0, 0.0, 9.0])
    np.testing.assert_allclose(nearest_level_distance(z, 4.0, 0.01), [0.02, 0.01, 0, 0.01, 0.02, 0.01, 0])
    assert np.all(np.isinf(nearest_level_distance(np.zeros(3), 1.0, 0.01)))


def test_both_causes_cost_gain_and_none_reproduces_the_prediction():
    off = experiment(trials=300, position_error_m=0.0, orientation_depth=0.0, seed=3)
    on = experiment(trials=300, position_error_m=0.005, orientation_depth=0.7, seed=3)
    share_off = float(np.mean(off.series1_db >= 3.0))
    share_on = float(np.mean(on.series1_db >= 3.0))
    assert share_off >= 0.9  # Prop. 3.2.1 against the dB mean: about 0.95
    assert share_on < share_off - 0.05
    # staying put does not sample, so only the directivity's normalisation changes it
    assert abs(float(np.mean(off.series2_db < 0)) - float(np.mean(on.series2_db < 0))) < 0.1
    with pytest.raises(ValueError, match="trials"):
        experiment(trials=0, position_error_m=0.0, orientation_depth=0.0)


@pytest.mark.parametrize("rid", ["prop3.2.2", "prop3.2.3", "fig4.19"])
def test_fast_rows_write_their_parts(rid, tmp_path):
    result = run_reproduction(registry()[rid], tmp_path)
    payload = json.loads((tmp_path / f"{rid}.json").read_text())
    assert payload["verdict"] == registry()[rid].verdict(result).kind
    assert (tmp_path / f"{rid}.png").stat().st_size > 0
    expected = "differs" if rid == "fig4.19" else "reproduced"
    assert payload["verdict"] == expected
