"""The Fig. 4.11 row: Definition 5 decided for the thesis's formations and for lattice subsets."""

from __future__ import annotations

import json

import numpy as np

from commflock.agents.analysis.formation_stability.formations import fig_4_11_formations, hexagonal_patch
from commflock.agents.formation.control import hexagonal_lattice_defects
from commflock.orchestrator.experiments.reproduce import registry, run_reproduction
from commflock.orchestrator.experiments.reproductions.formation_lattice import neighbour_counts


def test_neighbour_counts_of_the_thesis_formations():
    f = fig_4_11_formations()
    assert sorted(neighbour_counts(f["b"]).tolist()) == [3] * 6 + [4] * 2 + [6] * 2
    c = neighbour_counts(f["c"])
    assert c[np.argmax(f["c"][:, 1])] == 2 and sorted(set(c.tolist())) == [2, 3, 4, 6]
    assert sorted(neighbour_counts(hexagonal_patch(2)).tolist()) == [3] * 6 + [4] * 6 + [6] * 7


def test_a_displaced_agent_breaks_definition_5():
    a = fig_4_11_formations()["a"].copy()
    assert not hexagonal_lattice_defects(a, 1.0, 0.01)
    a[0] += (0.05, 0.0)  # five times the row's distance tolerance
    assert [i for i, _ in hexagonal_lattice_defects(a, 1.0, 0.01)] != []


def test_fig_4_11_row_is_reproduced(tmp_path):
    row = registry()["fig4.11"]
    result = run_reproduction(row, tmp_path)
    assert row.verdict(result).kind == "reproduced" and row.ran_as == "library"
    payload = json.loads((tmp_path / "fig4.11.json").read_text())
    assert payload["figures"]["c_top_agent_neighbours"] == 2
    judged = payload["figures"]["formations"]
    assert [judged[k]["agents_breaking_definition_5"] for k in "abc"] == [0, 0, 1]
    assert (tmp_path / "fig4.11.png").stat().st_size > 0
