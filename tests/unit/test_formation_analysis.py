"""Tests of the stability analysis of Voronoi formation control (commflock.agents.analysis.formation_stability)."""

from __future__ import annotations

import numpy as np
import pytest

from commflock.agents.formation.control import formation_map
from commflock.agents.analysis.formation_stability.closed_form import (
    CORRECTED_TRIPLES,
    PRINTED_TRIPLES,
    closed_form_map,
    thesis_vertex,
)
from commflock.agents.analysis.formation_stability.field import centre_agent_field, contraction_radius
from commflock.agents.analysis.formation_stability.formations import (
    hexagonal_patch,
    rows_formation,
    six_neighbours,
    thesis_x_star,
)
from commflock.agents.analysis.formation_stability.jacobians import (
    complex_step_jacobian,
    eigen_analysis,
    formation_jacobian,
    rigid_motion_basis,
)
from commflock.agents.analysis.formation_stability.perturbation import (
    largest_attenuated_perturbation,
    rigid_alignment,
    run_perturbation,
)
from commflock.agents.geometry.delaunay import circumcentres

SQRT3 = np.sqrt(3.0)


@pytest.fixture(scope="module")
def x_star() -> np.ndarray:
    return thesis_x_star()


@pytest.fixture(scope="module")
def jacobian(x_star) -> np.ndarray:
    return formation_jacobian(x_star, 1.0)


def test_x_star_matches_rows_formation(x_star):
    assert rigid_alignment(x_star, rows_formation((3, 4, 3)))[0] < 1e-12


def test_thesis_vertex_formula_is_the_circumcentre():
    rng = np.random.default_rng(3)
    k, i, j = rng.normal(size=(3, 20, 2))
    assert np.allclose(thesis_vertex(k, i, j), circumcentres(k, i, j))


def test_closed_form_4_12_agrees_with_formation_map_near_x_star(x_star):
    assert np.max(np.abs(closed_form_map(x_star.ravel()) - x_star.ravel())) < 1e-12
    rng = np.random.default_rng(0)
    for _ in range(5):
        x = x_star + rng.uniform(-0.02, 0.02, size=x_star.shape)
        assert np.allclose(closed_form_map(x.ravel()), formation_map(x, 1.0).ravel(), atol=1e-12)


def test_printed_4_12_has_three_misprints(x_star):
    moved = np.hypot(*(closed_form_map(x_star.ravel(), 1.0, PRINTED_TRIPLES) - x_star.ravel()).reshape(-1, 2).T)
    assert list(np.flatnonzero(moved > 1e-9) + 1) == [3, 4, 9]
    changed = [
        (a, b) for ra, rb in zip(PRINTED_TRIPLES, CORRECTED_TRIPLES) for a, b in zip(ra, rb) if a != b
    ]
    assert changed == [((1, 6, 7), (3, 6, 7)), ((4, -1, -8), (4, -1, 8)), ((9, 5, 10), (9, -5, 10))]


def test_finite_difference_jacobian_matches_complex_step_of_closed_form(x_star, jacobian):
    exact = complex_step_jacobian(closed_form_map, x_star.ravel())
    assert np.max(np.abs(jacobian - exact)) < 1e-7


def test_rigid_motions_are_fixed_directions(x_star, jacobian):
    basis = rigid_motion_basis(x_star)
    assert np.allclose(basis.T @ basis, np.eye(3))
    assert np.max(np.abs(jacobian @ basis - basis)) < 1e-7


def test_jacobian_spectrum_stable_apart_from_rigid_motions(x_star, jacobian):
    ea = eigen_analysis(jacobian, x_star)
    # Three unit eigenvalues (translation x, translation y, rotation), not the two of the
    # proof of Theorem 4.4.2; all others strictly inside the unit circle.
    assert len(ea.unit_eigenvalues) == 3
    assert np.allclose(ea.unit_eigenvalues, 1.0, atol=1e-6)
    assert ea.geometric_multiplicity_one == 3 and ea.unit_space_dim == 3
    assert ea.unit_residuals.max() < 1e-6  # unit eigenvectors are rigid motions
    assert ea.largest_other_modulus < 0.9
    assert ea.summary()["n_unit"] == 3


def test_bigger_patch_is_stable_too():
    patch = hexagonal_patch(2)
    ea = eigen_analysis(formation_jacobian(patch, 1.0), patch)
    assert len(ea.unit_eigenvalues) == 3 and ea.unit_residuals.max() < 1e-6
    assert ea.largest_other_modulus < 0.95


def test_rigid_alignment_finds_rotation_and_relabelling():
    x = hexagonal_patch(1)
    phi = 0.4
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    moved = x @ R.T + [2.0, -1.0]
    assert rigid_alignment(moved, x)[0] < 1e-12
    shuffled = moved[np.random.default_rng(1).permutation(len(x))]
    assert rigid_alignment(shuffled, x)[0] > 0.1
    assert rigid_alignment(shuffled, x, relabel=True)[0] < 1e-12


# ------------------------------------------------------------ Fig. 4.12 field


def test_six_neighbour_field_is_inward_inside_the_1_over_sqrt3_circle():
    g = np.linspace(-1, 1, 41)
    pts = np.array([[a, b] for a in g for b in g])
    r = np.hypot(*pts.T)
    inside = pts[(r > 1e-9) & (r < 1 / SQRT3)]
    u = centre_agent_field(inside)
    assert np.all(np.einsum("ij,ij->i", u, inside) < 0)  # points towards the site
    assert np.all(np.hypot(*(inside + u).T) < np.hypot(*inside.T))  # and contracts


def test_contraction_radius_exceeds_1_over_sqrt3_in_every_direction():
    radii = [contraction_radius(np.radians(t), samples=120) for t in (0, 10, 20, 30)]
    assert min(radii) > 1 / SQRT3
    # In the full lattice the second ring starts to matter beyond 1/sqrt3.
    full = contraction_radius(np.radians(30), neighbours=hexagonal_patch(3)[1:], samples=60)
    assert full > 1 / SQRT3


# ----------------------------------------------------- Fig. 4.13 perturbations


def test_small_perturbation_is_attenuated_back_to_the_site():
    out = run_perturbation(hexagonal_patch(2), 0, 0.3, np.radians(30))
    assert out.attenuated and out.returned_to_site and out.outcome in ("restored", "converged")
    assert out.min_separation > 0.5


def test_large_perturbation_leaves_a_travelling_defect():
    # 1.1 d towards a Voronoi vertex: the displaced agent leaves the circle through its
    # six former neighbours and the formation never recovers. It settles into a distorted
    # shape that keeps drifting as a rigid body although phi = 1 (no net motion intended).
    out = run_perturbation(hexagonal_patch(2), 0, 1.1, np.radians(30), n_steps=300)
    assert not out.attenuated and not out.lattice
    assert out.outcome == "settled"
    assert out.shape_residual > 0.3
    assert out.final_speed > 1e-4  # about 5e-4 d per iteration
    assert any("neighbours" in reason for _, reason in out.defects)


def test_literal_algorithm_fails_beyond_1_over_sqrt3():
    base = hexagonal_patch(2)
    theta = np.radians(30)
    assert run_perturbation(base, 0, 0.5, theta, rules="literal").attenuated
    failed = run_perturbation(base, 0, 0.62, theta, rules="literal", n_steps=120)
    assert not failed.attenuated
    assert any("7 neighbours" in reason for _, reason in failed.defects)


def test_bisection_brackets_the_boundary():
    lo, hi = largest_attenuated_perturbation(
        hexagonal_patch(2), 0, np.radians(30), r_lo=0.5, r_hi=0.7, scan_step=0.1,
        iterations=2, rules="literal", n_steps=100, settle=1e-3,
    )
    assert 0.55 <= lo < hi <= 0.6 and hi - lo <= 0.026
    with pytest.raises(ValueError, match="r_lo"):
        largest_attenuated_perturbation(hexagonal_patch(1), 0, 0.0, r_lo=0.8, r_hi=0.5)


def test_errors_name_parameters():
    with pytest.raises(ValueError, match="index"):
        run_perturbation(hexagonal_patch(1), 9, 0.1, 0.0)
    with pytest.raises(ValueError, match="rings"):
        hexagonal_patch(-1)
    with pytest.raises(ValueError, match="counts"):
        rows_formation((2, 0))
    with pytest.raises(ValueError, match="jacobian"):
        eigen_analysis(np.eye(3), six_neighbours())
