"""Tests of commflock.agents.tracking.rdp: the discounted Riccati step and relaxed value iteration (§3.3.3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are, solve_discrete_lyapunov

from commflock.agents.analysis.rdp_checks import brute_force_value, criterion_ratios, effective_alphas
from commflock.agents.tracking.rdp.iteration import relaxed_value_iteration
from commflock.agents.tracking.rdp.result import RDPResult
from commflock.agents.tracking.rdp.riccati import propagate, riccati_gain, riccati_step, value
from commflock.agents.tracking.model import THESIS_PARAMS, hybrid_model

LAM = 0.9


@pytest.fixture(scope="module")
def modes():
    return THESIS_PARAMS.modes()


@pytest.fixture(scope="module")
def weights():
    return THESIS_PARAMS.Q, THESIS_PARAMS.R


def _iterate(p, phi, gamma, q, r, lam, steps):
    for _ in range(steps):
        p = riccati_step(p, phi, gamma, q, r, lam)
    return p


def test_riccati_drive_converges_to_discounted_are(modes, weights):
    phi, gamma = modes[1]
    q, r = weights
    p = _iterate(np.zeros((5, 5)), phi, gamma, q, r, LAM, 1500)
    s = np.sqrt(LAM)
    expected = solve_discrete_are(s * phi, s * gamma, q, r)
    np.testing.assert_allclose(p, expected, rtol=1e-7, atol=1e-7 * np.abs(expected).max())
    # a fixed point of the step itself
    np.testing.assert_allclose(riccati_step(p, phi, gamma, q, r, LAM), p, rtol=1e-9, atol=1e-8)


def test_riccati_stop_is_a_discounted_lyapunov_step(modes, weights):
    phi, gamma = modes[0]  # Gamma_0 = 0: P = Q + lambda Phi^T P Phi
    q, r = weights
    p = _iterate(np.zeros((5, 5)), phi, gamma, q, r, LAM, 1500)
    expected = solve_discrete_lyapunov(np.sqrt(LAM) * phi.T, q)
    np.testing.assert_allclose(p, expected, rtol=1e-7, atol=1e-7 * np.abs(expected).max())


def test_riccati_random_system_matches_are():
    rng = np.random.default_rng(1)
    a = rng.normal(size=(3, 3))
    b = rng.normal(size=(3, 2))
    q = np.diag([1.0, 2.0, 0.5])
    r = np.diag([1.0, 3.0])
    lam = 0.8
    s = np.sqrt(lam)
    expected = solve_discrete_are(s * a, s * b, q, r)
    p = _iterate(np.zeros((3, 3)), a, b, q, r, lam, 3000)
    np.testing.assert_allclose(p, expected, rtol=1e-6, atol=1e-8)


def test_gain_minimises_the_one_step_cost(modes, weights):
    phi, gamma = modes[1]
    q, r = weights
    rng = np.random.default_rng(2)
    m = rng.normal(size=(5, 5))
    p = m @ m.T
    gain = riccati_gain(p, phi, gamma, r, LAM)
    p_new = riccati_step(p, phi, gamma, q, r, LAM)
    for x in rng.normal(size=(5, 5)):
        def cost(u: float) -> float:
            f = phi @ x + gamma[:, 0] * u
            return float(x @ q @ x + r[0, 0] * u * u + LAM * f @ p @ f)

        u_star = float(-(gain @ x)[0])
        assert cost(u_star) <= min(cost(u_star + 1e-3), cost(u_star - 1e-3))
        assert cost(u_star) == pytest.approx(float(x @ p_new @ x), rel=1e-10)


def test_riccati_rejects_bad_input(modes, weights):
    phi, gamma = modes[1]
    q, r = weights
    with pytest.raises(ValueError, match="P"):
        riccati_step(np.zeros((4, 4)), phi, gamma, q, r, LAM)
    with pytest.raises(ValueError, match="discount"):
        riccati_step(np.zeros((5, 5)), phi, gamma, q, r, 1.5)
    with pytest.raises(ValueError, match="R"):
        riccati_gain(np.zeros((5, 5)), phi, gamma, -1.0, LAM)
    with pytest.raises(ValueError, match="Gamma"):
        riccati_gain(np.zeros((5, 5)), phi, np.zeros((4, 1)), r, LAM)


def _states(rng: np.random.Generator, count: int) -> np.ndarray:
    """States with x_5 = 1 in a box around the limit cycle, plus general directions."""
    box = np.column_stack(
        [
            rng.uniform(-3, 3, count),
            rng.uniform(-2, 2, count),
            rng.uniform(-4, 4, count),
            rng.uniform(0, 4, count),
            np.ones(count),
        ]
    )
    return np.concatenate([box, rng.normal(size=(count, 5))])


@pytest.mark.parametrize("horizon", [1, 3, 6])
def test_relaxed_value_within_bounds_of_brute_force(modes, weights, horizon):
    q, r = weights
    res = relaxed_value_iteration(
        modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=horizon
    )
    exact = brute_force_value(modes, q, r, LAM, horizon)
    assert exact.shape[0] == 2**horizon
    x = _states(np.random.default_rng(horizon), 1500)
    v_rdp = value(res.matrices, x)
    v_star = value(exact, x)
    slack = 1e-5 * v_star
    assert np.all(v_rdp >= 0.5 * v_star - slack)
    assert np.all(v_rdp <= 2.0 * v_star + slack)
    assert res.n_k[-1] <= 2**horizon
    assert res.sequences.shape == (res.n_k[-1], horizon)


def test_no_relaxation_reproduces_exact_value_iteration(modes, weights):
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=1.0, alpha_high=1.0, discount=LAM, iterations=5)
    exact = brute_force_value(modes, q, r, LAM, 5)
    x = _states(np.random.default_rng(7), 1000)
    np.testing.assert_allclose(value(res.matrices, x), value(exact, x), rtol=1e-5)


def test_kept_matrices_are_costs_of_their_sequences(modes, weights):
    """Replaying a kept switching sequence with (3.8) gives alpha_low times its matrix."""
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=8)
    for seq, mat in zip(res.sequences[:5], res.matrices[:5]):
        p = np.zeros((5, 5))
        for s in seq[::-1]:
            p = riccati_step(p, *modes[int(s)], q, r, LAM)
        np.testing.assert_allclose(0.5 * p, mat, rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(res.first_modes, res.sequences[:, 0])


def test_statistics_add_up(modes, weights):
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=20)
    st = res.stats
    settled = (
        st.kept_first + st.sample_acceptances + st.pairwise_rejections + st.warm_rejections
        + st.sdp_rejections
    )
    kept_by_sdp = int(res.n_k.sum()) - st.kept_first - st.sample_acceptances
    assert st.candidates == settled + kept_by_sdp
    assert st.candidates == 2 * (1 + int(res.n_k[:-1].sum()))  # every kept matrix, both modes
    assert st.sdp_solved >= st.sdp_rejections + kept_by_sdp


def test_shortcuts_do_not_change_decisions(modes, weights):
    q, r = weights
    kw = dict(alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=18)
    fast = relaxed_value_iteration(modes, q, r, **kw)
    plain = relaxed_value_iteration(modes, q, r, pairwise=False, warm=False, n_samples=1, **kw)
    np.testing.assert_array_equal(fast.n_k, plain.n_k)
    np.testing.assert_array_equal(fast.sequences, plain.sequences)
    assert plain.stats.pairwise_rejections == 0 and plain.stats.warm_rejections == 0
    assert plain.stats.sdp_solved > fast.stats.sdp_solved


def test_cvxpy_and_direct_clarabel_agree(modes, weights):
    q, r = weights
    kw = dict(alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=12)
    direct = relaxed_value_iteration(modes, q, r, **kw)
    via_cvxpy = relaxed_value_iteration(modes, q, r, sdp_backend="cvxpy", **kw)
    np.testing.assert_array_equal(direct.n_k, via_cvxpy.n_k)
    np.testing.assert_array_equal(direct.sequences, via_cvxpy.sequences)


def test_n_k_grows_far_slower_than_2_to_the_k(modes, weights):
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=25)
    assert res.n_k.shape == (25,)
    assert np.all(res.n_k >= 1)
    assert res.n_k[-1] < 200 < 2**25


def test_stopping_criterion_holds_for_a_converging_problem():
    """Two stable modes with a positive definite Q: (3.10) holds after some k and stays."""
    phi0 = np.array([[0.9, 0.2], [0.0, 0.7]])
    phi1 = np.array([[0.6, -0.3], [0.1, 0.8]])
    gamma = np.array([[0.0], [0.5]])
    modes = [(phi0, gamma), (phi1, gamma)]
    q, r = np.eye(2), np.array([[1.0]])
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.8, alpha_high=1.25, discount=0.95, iterations=60)
    k_star = res.first_criterion_k
    assert k_star is not None and k_star < 60
    assert res.criterion[k_star - 1 :].all()
    assert np.all(res.criterion_ratio[-1] <= 1.0 + 1e-9)
    x = np.random.default_rng(0).normal(size=(300, 2))
    lo, hi = criterion_ratios(
        res.matrices, modes, q, r, alpha_low=0.8, alpha_high=1.25, discount=0.95, states=x
    )
    assert lo <= 1.0 + 1e-9 and hi <= 1.0 + 1e-9
    a_lo, a_hi = effective_alphas(res.matrices, modes, q, r, discount=0.95, states=x)
    assert 0.8 <= a_lo <= 1.0 <= a_hi <= 1.25


def test_result_round_trips_through_npz(tmp_path, modes, weights):
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=10)
    back = RDPResult.load(res.save(tmp_path / "r.npz"))
    np.testing.assert_array_equal(back.matrices, res.matrices)
    np.testing.assert_array_equal(back.sequences, res.sequences)
    np.testing.assert_array_equal(back.n_k, res.n_k)
    np.testing.assert_array_equal(back.bracket_ratio, res.bracket_ratio)
    np.testing.assert_array_equal(back.value_change, res.value_change)
    assert back.stats == res.stats and back.tol == res.tol and back.discount == res.discount


def test_propagate_matches_riccati_step(modes, weights):
    q, r = weights
    rng = np.random.default_rng(4)
    m = rng.normal(size=(3, 5, 5))
    stack = m @ np.swapaxes(m, 1, 2)
    out, gains = propagate(stack, modes, q, r, LAM, scale=2.0)
    assert out.shape == (2, 3, 5, 5) and gains.shape == (2, 3, 1, 5)
    for s, (phi, gamma) in enumerate(modes):
        for j in range(3):
            np.testing.assert_allclose(out[s, j], riccati_step(stack[j], phi, gamma, 2 * q, 2 * r, LAM))
            np.testing.assert_allclose(gains[s, j], riccati_gain(stack[j], phi, gamma, 2 * r, LAM))


def test_relaxed_value_iteration_rejects_bad_input(modes, weights):
    q, r = weights
    kw = dict(alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=3)
    with pytest.raises(ValueError, match="alpha_low"):
        relaxed_value_iteration(modes, q, r, **{**kw, "alpha_low": 1.5})
    with pytest.raises(ValueError, match="alpha_high"):
        relaxed_value_iteration(modes, q, r, **{**kw, "alpha_high": 0.5})
    with pytest.raises(ValueError, match="iterations"):
        relaxed_value_iteration(modes, q, r, **{**kw, "iterations": 0})
    with pytest.raises(ValueError, match="sdp_backend"):
        relaxed_value_iteration(modes, q, r, sdp_backend="mosek", **kw)
    with pytest.raises(ValueError, match="modes"):
        relaxed_value_iteration([], q, r, **kw)
    with pytest.raises(ValueError, match="Q"):
        relaxed_value_iteration(modes, np.eye(4), r, **kw)


def test_hybrid_model_used_here_is_the_thesis_one():
    (phi0, _), (phi1, _) = hybrid_model(0.1, 100.0, 1.0, -1.0, 1.0)
    for phi, _ in THESIS_PARAMS.modes():
        assert phi.shape == (5, 5)
    assert phi1[3, 4] == pytest.approx(0.1)
    assert phi0[3, 4] == pytest.approx(-0.1)


def test_every_iteration_brackets_v_k_between_the_propagations(modes, weights):
    """What Algorithm 1 guarantees (and (3.10) would extend): V_k between the alpha_low and
    alpha_high propagations of V_{k-1}, up to the relative tolerance."""
    q, r = weights
    res = relaxed_value_iteration(modes, q, r, alpha_low=0.5, alpha_high=2.0, discount=LAM, iterations=20)
    assert res.bracket_ratio.shape == (20, 2) and res.value_change.shape == (20,)
    assert np.all(res.bracket_ratio <= 1.0 + 1e-5)
    assert np.isnan(res.value_change[0]) and np.all(res.value_change[1:] >= 1.0)
    # with no relaxation the bracket is equality: V_k is exact value iteration
    exact = relaxed_value_iteration(modes, q, r, alpha_low=1.0, alpha_high=1.0, discount=LAM, iterations=5)
    np.testing.assert_allclose(exact.bracket_ratio, 1.0, rtol=1e-5)
