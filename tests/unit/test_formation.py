"""Tests of the Voronoi geometry (commflock.agents.geometry.delaunay) and Algorithm 3 (commflock.agents.formation.control)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from shapely.geometry import Polygon, box

from commflock.agents.geometry.delaunay import circumcentres, voronoi_neighbourhood
from commflock.agents.formation.control import (
    THESIS_NOISE,
    constant_weight,
    formation_map,
    formation_step,
    hexagonal_lattice_defects,
    is_hexagonal_lattice_formation,
    linear_weight,
    mirror_rule,
    navigation_weight,
)
from commflock.agents.analysis.formation_stability.formations import (
    fig_4_11_formations,
    hexagonal_patch,
    rows_formation,
    six_neighbours,
    thesis_x_star,
)
from commflock.agents.geometry.voronoi import mirror

SQRT3 = np.sqrt(3.0)


def oracle_cell(q: np.ndarray, others: np.ndarray, half: float = 50.0) -> Polygon:
    """Voronoi cell of q by brute-force half-plane intersection (independent of qhull)."""
    cell = box(q[0] - half, q[1] - half, q[0] + half, q[1] + half)
    for p in others:
        normal = p - q
        mid = 0.5 * (p + q)
        tangent = np.array([-normal[1], normal[0]]) / np.hypot(*normal)
        back = -normal / np.hypot(*normal)
        big = 4 * half
        halfplane = Polygon(
            [mid + big * tangent, mid + big * tangent + big * back,
             mid - big * tangent + big * back, mid - big * tangent]
        )
        cell = cell.intersection(halfplane)
    return cell.simplify(0)


def oracle_vertices(q: np.ndarray, others: np.ndarray) -> np.ndarray:
    coords = np.asarray(oracle_cell(q, others).exterior.coords)[:-1]
    return coords


def same_points(a: np.ndarray, b: np.ndarray, atol: float = 1e-9) -> bool:
    if len(a) != len(b):
        return False
    dist = np.hypot(*(a[:, None, :] - b[None, :, :]).transpose(2, 0, 1))
    return bool(np.all(dist.min(axis=1) <= atol) and np.all(dist.min(axis=0) <= atol))


# ------------------------------------------------------------------ geometry


def test_circumcentre_is_equidistant():
    rng = np.random.default_rng(0)
    a, b, c = rng.normal(size=(3, 50, 2))
    v = circumcentres(a, b, c)
    ra, rb, rc = (np.hypot(*(v - p).T) for p in (a, b, c))
    assert np.allclose(ra, rb) and np.allclose(ra, rc)


@pytest.mark.parametrize("d", [1.0, 2.5])
def test_hexagon_neighbourhood_has_six_corners_at_d_over_sqrt3(d):
    q = np.array([0.3, -0.2])
    nb = voronoi_neighbourhood(q, q + six_neighbours(d))
    assert nb.bounded
    assert len(nb.vertices) == 6
    assert np.allclose(np.hypot(*(nb.vertices - q).T), d / SQRT3)
    # Corners at 30° + k·60°, counter-clockwise.
    ang = np.degrees(np.arctan2(*(nb.vertices - q)[:, ::-1].T)) % 360
    assert np.allclose(np.sort(ang), 30 + 60 * np.arange(6))
    assert list(nb.delaunay) == list(range(6)) and list(nb.voronoi) == list(range(6))
    # Each vertex is shared by exactly three agents: q_i and two neighbours.
    assert all(len(v) == 2 for v in nb.vertex_points)


def test_vertices_match_half_plane_oracle_on_random_sets():
    rng = np.random.default_rng(1)
    for _ in range(30):
        pts = rng.uniform(-3, 3, size=(12, 2))
        q = np.zeros(2)
        nb = voronoi_neighbourhood(q, pts)
        if nb.bounded:
            assert same_points(nb.vertices, oracle_vertices(q, pts), 1e-7)


def test_square_lattice_cocircular_degeneracy():
    # Four cocircular points: qhull splits the circle arbitrarily; the vertex must be
    # counted once and the diagonal agent must be a Delaunay (not a Voronoi) neighbour.
    q = np.zeros(2)
    grid = np.array([[i, j] for i in (-1, 0, 1) for j in (-1, 0, 1) if (i, j) != (0, 0)], float)
    nb = voronoi_neighbourhood(q, grid)
    assert len(nb.vertices) == 4
    assert np.allclose(np.abs(nb.vertices), 0.5)
    assert len(nb.delaunay) == 8  # all of them touch a corner of the square cell
    axis = [k for k, p in enumerate(grid) if 0 in p]
    assert sorted(nb.voronoi) == axis  # only the 4 edge-sharing ones share two vertices
    assert all(len(v) == 3 for v in nb.vertex_points)  # 4 agents on each circle
    assert same_points(nb.vertices, oracle_vertices(q, grid))


def test_mirrors_creating_four_cocircular_points():
    # Real neighbours at (-1,0), (0,-1), (1,1): |D| = 3, all mirrored (d = 1) to (1,0),
    # (0,1), (-1,-1)/sqrt2 — then q, (1,0), (0,1), (1,1) are four cocircular points.
    q = np.zeros(2)
    real = np.array([[-1.0, 0.0], [0.0, -1.0], [1.0, 1.0]])
    step = formation_step(q, real, 1.0)
    assert step.mirror_rule == "mirror_delaunay"
    assert np.allclose(np.sort(step.mirrored, axis=0), np.sort(mirror(q, real, 1.0), axis=0))
    cell_points = np.vstack([real, step.mirrored])
    assert same_points(step.vertices, oracle_vertices(q, cell_points))
    nb = voronoi_neighbourhood(q, cell_points)
    corner = [k for k, v in enumerate(nb.vertices) if np.allclose(v, [0.5, 0.5])]
    assert len(corner) == 1  # the square's centre appears once
    assert len(nb.vertex_points[corner[0]]) == 3  # shared by q and three others
    assert 2 in nb.delaunay  # (1, 1) touches it: a Delaunay neighbour


def test_hull_agent_has_only_finite_vertices_and_unbounded_flag():
    x = thesis_x_star()
    nb = voronoi_neighbourhood(x[0], x[1:])  # agent 1, a corner
    assert not nb.bounded
    assert len(nb.vertices) == 2  # v(1,2,5), v(1,4,5)
    assert sorted(nb.delaunay) == [0, 2, 3]  # agents 2, 4, 5
    assert list(nb.voronoi) == [3]  # only agent 5 shares two finite vertices


def test_collinear_neighbours_form_a_path():
    line = np.array([[1.0, 0.0], [2.0, 0.0], [-1.0, 0.0], [-3.0, 0.0]])
    nb = voronoi_neighbourhood([0.0, 0.0], line)
    assert len(nb.vertices) == 0 and not nb.bounded
    assert sorted(nb.delaunay) == [0, 2]


def test_coincident_and_duplicate_neighbours_are_ignored():
    q = np.zeros(2)
    pts = np.vstack([[0.0, 0.0], six_neighbours(), six_neighbours()[:1]])
    nb = voronoi_neighbourhood(q, pts)
    assert sorted(nb.ignored) == [0, 7]
    assert len(nb.vertices) == 6


def test_horizon_treats_far_vertices_as_infinite():
    # Three collinear boundary agents, the middle one dipping inwards by h: the outer two
    # become Delaunay neighbours through a vertex ~1/(2h) away, unless beyond the horizon.
    h = 1e-3
    q = np.array([-1.0, 0.0])
    others = np.array([[0.0, -h], [1.0, 0.0], [-0.5, -SQRT3 / 2], [0.5, -SQRT3 / 2]])
    assert 1 in voronoi_neighbourhood(q, others).delaunay
    assert 1 not in voronoi_neighbourhood(q, others, horizon=2.0).delaunay


# ---------------------------------------------------------------- Definition 5


def test_fig_4_11_classification():
    forms = fig_4_11_formations()
    assert is_hexagonal_lattice_formation(forms["a"], 1.0, 1e-9)
    assert is_hexagonal_lattice_formation(forms["b"], 1.0, 1e-9)
    defects = hexagonal_lattice_defects(forms["c"], 1.0, 1e-9)
    assert defects == [(0, "2 neighbours (needs 3, 4 or 6)")]  # only the top agent


def test_lattice_formation_needs_distance_d():
    x = thesis_x_star(1.0)
    assert not is_hexagonal_lattice_formation(x * 1.01, 1.0, 1e-3)
    assert is_hexagonal_lattice_formation(x * 1.01, 1.0, 0.02)
    assert is_hexagonal_lattice_formation(thesis_x_star(2.0), 2.0, 1e-9)


@pytest.mark.parametrize("counts", [(3, 4, 3), (5, 6, 7, 6, 5), (2, 3, 2)])
def test_rows_formations_are_lattice_formations(counts):
    assert is_hexagonal_lattice_formation(rows_formation(counts), 1.0, 1e-9)


# --------------------------------------------------------------- Algorithm 3


def test_x_star_is_a_fixed_point_with_the_thesis_mirror_pattern():
    x = thesis_x_star()
    assert np.max(np.abs(formation_map(x, 1.0) - x)) < 1e-12
    rules = [formation_step(x[i], np.delete(x, i, axis=0), 1.0).mirror_rule for i in range(10)]
    three, four, six = "mirror_delaunay", "mirror_voronoi", "none"
    assert rules == [three, four, three, three, six, six, three, three, four, three]
    # Agent 2 mirrors its Voronoi neighbours 5 and 6 (eq. 4.12, row 2).
    step2 = formation_step(x[1], np.delete(x, 1, axis=0), 1.0)
    expected = mirror(x[1], x[[4, 5]], 1.0)
    assert same_points(step2.mirrored, expected)


@pytest.mark.parametrize("make", [lambda: hexagonal_patch(2), lambda: rows_formation((5, 6, 7, 6, 5))])
def test_lattice_formations_are_fixed_points_with_six_vertices(make):
    x = make()
    for i in range(len(x)):
        step = formation_step(x[i], np.delete(x, i, axis=0), 1.0)
        assert len(step.vertices) == 6, step.mirror_rule
        assert np.allclose(np.hypot(*(step.vertices - x[i]).T), 1 / SQRT3)
        assert np.allclose(step.waypoint, x[i], atol=1e-12)


def test_mirror_rule_makes_every_boundary_cell_bounded():
    x = hexagonal_patch(2)
    for i in range(len(x)):
        step = formation_step(x[i], np.delete(x, i, axis=0), 1.0)
        cell_points = np.vstack([np.delete(x, i, axis=0)[step.delaunay], step.mirrored, step.virtual])
        nb = voronoi_neighbourhood(x[i], cell_points)
        assert nb.bounded
        assert oracle_cell(x[i], cell_points).area < 2.0  # not the 100 x 100 clip box


def test_mirror_rule_table():
    assert [mirror_rule(n) for n in range(9)] == [
        "complete", "mirror_delaunay+complete", "mirror_delaunay+complete", "mirror_delaunay",
        "mirror_voronoi", "mirror_unopposed", "none", "none", "none",
    ]
    with pytest.raises(ValueError, match="n_delaunay"):
        mirror_rule(-1)


def test_five_neighbours_mirror_the_unopposed_one_and_keep_six_vertices():
    q = np.zeros(2)
    five = six_neighbours()[[0, 1, 2, 3, 4]]  # gap at 300°
    step = formation_step(q, five, 1.0)
    assert step.mirror_rule == "mirror_unopposed"
    assert len(step.mirrored) == 1
    assert np.allclose(step.mirrored[0], six_neighbours()[5])  # fills the gap
    assert len(step.vertices) == 6
    assert np.allclose(step.waypoint, q, atol=1e-12)


def test_literal_rules_leave_agents_with_undefined_counts_in_place():
    q = np.array([0.1, 0.05])
    five = six_neighbours()[:5]
    step = formation_step(q, five, 1.0, rules="literal")
    assert step.mirror_rule == "undefined"
    assert np.allclose(step.waypoint, q)
    with pytest.raises(ValueError, match="rules"):
        formation_step(q, five, 1.0, rules="other")


@pytest.mark.parametrize("n", [0, 1, 2])
def test_few_neighbours_are_completed_to_a_hexagon(n):
    q = np.array([1.0, 2.0])
    nbrs = q + six_neighbours()[:n]  # at distance d, 60° apart
    step = formation_step(q, nbrs, 1.0)
    assert step.mirror_rule.endswith("complete")
    assert len(step.vertices) == 6
    assert np.allclose(np.hypot(*(step.vertices - q).T), 1 / SQRT3)
    assert np.allclose(step.waypoint, q, atol=1e-12)


def test_two_and_three_agents_converge_to_distance_d():
    pair = np.array([[0.0, 0.0], [1.6, 0.3]])
    triangle = np.array([[0.0, 0.0], [1.4, 0.0], [0.5, 0.6]])
    for x in (pair, triangle):
        for _ in range(150):
            x = formation_map(x, 1.0)
        dist = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1))[np.triu_indices(len(x), 1)]
        assert np.allclose(dist, 1.0, atol=1e-6)


def test_centroid_normalisation_and_weights():
    q = np.zeros(2)
    nbrs = six_neighbours()
    plain = formation_step(q, nbrs, 1.0)
    assert np.allclose(plain.weights, 1 / 6)  # the 1/6 of (4.11)/(4.12) is the normalisation
    assert np.allclose(formation_step(q, nbrs, 1.0, weight=constant_weight()).waypoint, q)
    nav = navigation_weight(lambda p: p[:, 0] ** 2, k_phi=0.0)
    assert np.allclose(formation_step(q, nbrs, 1.0, weight=nav).waypoint, q)
    # exp(-k NF) with NF = x: pulled towards -x.
    toward = formation_step(q, nbrs, 1.0, weight=navigation_weight(lambda p: p[:, 0], 2.0))
    assert toward.control[0] < 0 and abs(toward.control[1]) < 1e-12
    # A plain callable (no log method) works too.
    raw = formation_step(q, nbrs, 1.0, weight=lambda p: np.exp(-2.0 * p[:, 0]))
    assert np.allclose(raw.waypoint, toward.waypoint)
    manual = (toward.weights[:, None] * toward.vertices).sum(axis=0)
    assert np.allclose(manual, toward.centroid)


@pytest.mark.parametrize("alpha", [0.0, 0.7, np.pi / 2, -2.0])
def test_linear_weight_moves_a_formation_rigidly_towards_alpha(alpha):
    x = rows_formation((3, 4, 3))
    nxt = formation_map(x, 1.0, weight=linear_weight(alpha))
    steps = nxt - x
    assert np.allclose(steps, steps[0], atol=1e-12)  # rigid translation
    e = np.array([np.cos(alpha), np.sin(alpha)])
    assert steps[0] @ e > 0.1  # about 0.16 d per step, roughly along alpha
    assert steps[0] @ e > 0.9 * np.hypot(*steps[0])


def test_linear_weight_does_not_overflow_far_from_origin():
    q = np.array([2.0e4, -1.0e4])
    step = formation_step(q, q + six_neighbours(), 1.0, weight=linear_weight(0.0))
    assert np.all(np.isfinite(step.waypoint)) and step.control[0] > 0.1


def test_noise_is_uniform_in_range_and_reproducible():
    q = np.zeros(2)
    draws = np.array([
        formation_step(q, six_neighbours(), 1.0, noise=THESIS_NOISE, rng=np.random.default_rng(k)).noise
        for k in range(200)
    ])
    assert draws.min() >= 0.0 and draws.max() <= 0.15
    assert draws.max() > 0.12 and draws.min() < 0.03
    a = formation_map(thesis_x_star(), 1.0, noise=(-0.1, 0.1), rng=np.random.default_rng(5))
    b = formation_map(thesis_x_star(), 1.0, noise=(-0.1, 0.1), rng=np.random.default_rng(5))
    assert np.array_equal(a, b)
    with pytest.raises(ValueError, match="rng"):
        formation_step(q, six_neighbours(), 1.0, noise=THESIS_NOISE)
    with pytest.raises(ValueError, match="noise"):
        formation_step(q, six_neighbours(), 1.0, noise=(0.2, 0.1), rng=np.random.default_rng())


def test_u_max_clips_the_step():
    q = np.zeros(2)
    step = formation_step(q, six_neighbours(), 1.0, weight=linear_weight(0.0, slope=5.0), u_max=0.05)
    assert step.clipped and np.isclose(np.hypot(*step.control), 0.05)


def test_r_max_limits_sensing():
    x = rows_formation((5, 6, 7, 6, 5))
    assert np.allclose(formation_map(x, 1.0, r_max=1.5), x, atol=1e-12)
    with pytest.raises(ValueError, match="r_max"):
        formation_map(x, 1.0, r_max=0.0)


@pytest.mark.parametrize(
    "kwargs, name",
    [({"d": 0.0}, "d"), ({"d": 1.0, "u_max": -1.0}, "u_max"), ({"d": 1.0, "horizon": 0.0}, "horizon")],
)
def test_parameter_errors_name_the_parameter(kwargs, name):
    d = kwargs.pop("d")
    with pytest.raises(ValueError, match=name):
        formation_step(np.zeros(2), six_neighbours(), d, **kwargs)
    with pytest.raises(ValueError, match="neighbors"):
        voronoi_neighbourhood(np.zeros(2), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="positions"):
        formation_map(np.zeros(4), 1.0)


# ------------------------------------------------------------- equivariance


def _near_lattice(seed: int, amplitude: float) -> np.ndarray:
    rng = np.random.default_rng(seed)
    base = hexagonal_patch(2)
    return base + rng.uniform(-amplitude, amplitude, size=base.shape)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_translation_rotation_permutation_equivariance(seed):
    x = _near_lattice(seed, 0.15)
    fx = formation_map(x, 1.0)
    b = np.array([3.7, -1.2])
    assert np.allclose(formation_map(x + b, 1.0), fx + b, atol=1e-9)
    phi = 0.83
    R = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    assert np.allclose(formation_map(x @ R.T, 1.0), fx @ R.T, atol=1e-9)
    perm = np.random.default_rng(seed).permutation(len(x))
    assert np.allclose(formation_map(x[perm], 1.0), fx[perm], atol=1e-12)


# ------------------------------------------------------- Theorem 4.4.1 (safety)


@settings(max_examples=25, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    amplitude=st.floats(0.0, 0.3),
    alpha=st.one_of(st.none(), st.floats(-np.pi, np.pi)),
)
def test_next_position_lies_in_own_voronoi_cell(seed, amplitude, alpha):
    x = _near_lattice(seed, amplitude)
    weight = None if alpha is None else linear_weight(alpha)
    nxt = formation_map(x, 1.0, weight=weight)
    for i in range(len(x)):
        # Theorem 4.4.1: ||c - q_i|| <= ||c - q_j|| for every other agent j (with margin).
        to_self = np.hypot(*(nxt[i] - x[i]))
        to_others = np.hypot(*(nxt[i] - np.delete(x, i, axis=0)).T)
        assert to_self < to_others.min() - 1e-9
    gap = np.hypot(*(nxt[:, None] - nxt[None]).transpose(2, 0, 1))
    np.fill_diagonal(gap, np.inf)
    # Distinct by the theorem; in these near-lattice configurations well apart.
    assert gap.min() > 0.3
