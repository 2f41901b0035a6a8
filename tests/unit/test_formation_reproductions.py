"""Run the Theorem 4.4.2 reproduction (orchestrator/experiments/reproductions/formation.py) end to end."""

from __future__ import annotations

import json

from commflock.orchestrator.experiments.reproduce import registry, run_reproduction

FORMATION_IDS = ("thm4.4.2", "fig4.12", "fig4.13", "fig4.14-lib")


def test_formation_reproductions_registered():
    reg = registry()
    for rid in FORMATION_IDS:
        assert rid in reg and reg[rid].title and reg[rid].thesis


def test_thm_4_4_2_eigenvalues(tmp_path):
    result = run_reproduction(registry()["thm4.4.2"], tmp_path)
    assert (tmp_path / "thm4.4.2.png").stat().st_size > 0
    payload = json.loads((tmp_path / "thm4.4.2.json").read_text())
    # Stable (every other |lambda| < 1) but with three unit eigenvalues, not the thesis's two.
    assert payload["verdict"] == registry()["thm4.4.2"].verdict(result).kind == "partly"
    assert {part["name"]: part["holds"] for part in payload["parts"]}["unit eigenvalues"] is False
    fig = payload["figures"]
    assert fig["fixed_point_residual_m"] < 1e-12
    assert fig["n_unit"] == 3 and fig["unit_residual_max"] < 1e-6
    assert fig["largest_other_modulus"] < 1.0
    assert fig["jacobian_fd_vs_complex_step_max_abs"] < 1e-7
    assert fig["printed_4_12_not_fixed_agents"] == [3, 4, 9]
    assert len(fig["eigenvalues"]) == 20
    rows = (tmp_path / "thm4.4.2.csv").read_text().strip().splitlines()
    assert rows[0] == "index,re,im,modulus,rigid_motion" and len(rows) == 21
