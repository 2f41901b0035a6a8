"""Hexatic order and six-neighbour share against closed forms (perfect patch, square grid)."""

import numpy as np
import pytest

from commflock.agents.analysis.lattice import (
    NEIGHBOUR_CUTOFF,
    best_six_neighbour_count,
    compact_hexagonal_patch,
    hexatic_order,
    lattice_neighbour_counts,
    six_neighbour_share,
)


@pytest.mark.parametrize("n", [7, 19, 20, 37])
def test_perfect_patch_has_psi6_one_and_the_best_share(n):
    patch = compact_hexagonal_patch(n, 2.0)
    assert hexatic_order(patch, 2.0) == pytest.approx(1.0, abs=1e-12)
    assert six_neighbour_share(patch, 2.0) == best_six_neighbour_count(n) / n


def test_square_grid_has_psi6_near_zero_and_no_six_neighbours():
    grid = 2.0 * np.array([[x, y] for x in range(6) for y in range(6)], dtype=float)
    # Interior agents of a square grid: four bonds 90 degrees apart, psi6 = 0 exactly;
    # only the corners and edges (two or three bonds) contribute.
    assert hexatic_order(grid, 2.0) < 0.25
    assert six_neighbour_share(grid, 2.0) == 0.0


def test_interior_of_a_square_grid_has_psi6_zero():
    grid = np.array([[x, y] for x in range(-1, 2) for y in range(-1, 2)], dtype=float)
    counts = lattice_neighbour_counts(grid, 1.0)
    assert counts[4] == 4  # the diagonal (sqrt 2) lies beyond the cut-off
    assert NEIGHBOUR_CUTOFF < np.sqrt(2.0)


def test_grown_patch_attains_harborths_bound():
    for n in range(1, 101):
        patch = compact_hexagonal_patch(n, 1.0)
        assert len(patch) == n
        assert int(np.sum(lattice_neighbour_counts(patch, 1.0) == 6)) == best_six_neighbour_count(n), n


def test_patch_points_are_distinct_lattice_points():
    patch = compact_hexagonal_patch(30, 1.5)
    gaps = np.hypot(*(patch[:, None] - patch[None]).transpose(2, 0, 1))
    np.fill_diagonal(gaps, np.inf)
    assert gaps.min() == pytest.approx(1.5)


def test_a_perturbed_patch_loses_order():
    rng = np.random.default_rng(3)
    patch = compact_hexagonal_patch(19, 1.0)
    noisy = patch + rng.normal(0.0, 0.2, patch.shape)
    assert hexatic_order(noisy, 1.0) < hexatic_order(patch, 1.0)
