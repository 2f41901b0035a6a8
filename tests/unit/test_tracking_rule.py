"""The tracking controller's choice, the discount's placement and the exact stopping criterion (3.10)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from commflock.agents.tracking.choice import (
    CANDIDATE_COUNTS,
    candidate_table,
    choose,
    chosen_or_load,
    closed_loop_cost,
)
from commflock.agents.tracking.model import (
    THESIS_PARAMS,
    TrackingParams,
    default_cache_dir,
    rdp_iterates_or_load,
    rdp_or_load,
)
from commflock.agents.tracking.rdp.criterion import check_criterion, run_until_criterion
from commflock.agents.tracking.rdp.iteration import relaxed_value_iterates, relaxed_value_iteration
from commflock.agents.tracking.rdp.riccati import riccati_step

THESIS_PERIOD = 5.6  # s, Fig. 3.12
DOUBLE_INTEGRATOR = (np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]]))


def _args(p: TrackingParams) -> dict:
    return dict(alpha_low=1.0 / p.alpha, alpha_high=p.alpha, discount=p.discount)


# --- one run serves every iteration count -------------------------------------------------


def test_each_iterate_is_the_result_of_a_run_of_that_many_iterations():
    p = THESIS_PARAMS
    iterates = list(relaxed_value_iterates(p.modes(), p.Q, p.R, iterations=14, **_args(p)))
    assert len(iterates) == 14
    for k in (9, 14):
        alone = relaxed_value_iteration(p.modes(), p.Q, p.R, iterations=k, **_args(p))
        assert np.array_equal(iterates[k - 1].matrices, alone.matrices)
        assert np.array_equal(iterates[k - 1].n_k, alone.n_k)
        assert np.array_equal(iterates[k - 1].criterion_ratio, alone.criterion_ratio)
        assert iterates[k - 1].stats == alone.stats


def test_iterates_are_cached_as_runs_of_their_count(tmp_path):
    base = TrackingParams(iterations=1)
    results = rdp_iterates_or_load(base, (6, 10), tmp_path)
    assert sorted(results) == [6, 10]
    served = rdp_or_load(replace(base, iterations=6), tmp_path)  # a file written by the one run
    assert np.array_equal(served.matrices, results[6].matrices)
    with pytest.raises(ValueError, match="counts"):
        rdp_iterates_or_load(base, (0,), tmp_path)


# --- where the discount enters: the printed (3.8) on the discounted problem (3.6) -----------


def _cost_of_3_6(modes, sequence, q, lam, x0, r_weight_on_u):
    """min over u of sum_{n<k} lam^n (x^T Q x + r_weight_on_u u^2) for a fixed mode sequence,
    by least squares over the stacked inputs (terminal cost zero; ``q`` diagonal)."""
    n, k = x0.size, len(sequence)
    f, g = np.eye(n), np.zeros((n, k))  # x_j = f x0 + g u
    rows, rhs = [], []
    for j, s in enumerate(sequence):
        w = np.sqrt(lam**j)
        qs = np.sqrt(np.diag(q))
        rows.append(w * qs[:, None] * g)
        rhs.append(-w * qs * (f @ x0))
        e = np.zeros((1, k))
        e[0, j] = w * np.sqrt(r_weight_on_u)
        rows.append(e)
        rhs.append(np.zeros(1))
        phi, gamma = modes[s]
        f, g = phi @ f, phi @ g
        g[:, j] += gamma[:, 0]
    a, b = np.vstack(rows), np.concatenate(rhs)
    u, *_ = np.linalg.lstsq(a, b, rcond=None)
    res = a @ u - b
    return float(res @ res)


def _backward(modes, sequence, q, r, lam):
    p = np.zeros_like(q)
    for s in reversed(sequence):
        p = riccati_step(p, *modes[s], q, r, lam)
    return p


def test_the_discount_placement_is_that_of_3_6_and_r_eff_is_not():
    p = THESIS_PARAMS
    modes, q, lam = p.modes(), p.Q, p.discount
    x0 = np.array([-1.5, 0.3, 0.4, 2.0, 1.0])
    sequence = [1, 1, 0, 0, 1, 0, 1, 1]
    # the iteration's step: V_{k+1} = min l + lambda V_k(f), i.e. (3.8) on lambda P
    placed = float(x0 @ _backward(modes, sequence, q, 1.0, lam) @ x0)
    r_eff = float(x0 @ _backward(modes, sequence, q, lam * 1.0, lam) @ x0)
    exact = _cost_of_3_6(modes, sequence, q, lam, x0, 1.0)
    assert placed == pytest.approx(exact, rel=1e-9)
    assert abs(r_eff - exact) > 1e-6 * exact  # R_eff = lambda R solves another problem (1e-5 off)...
    assert r_eff == pytest.approx(_cost_of_3_6(modes, sequence, q, lam, x0, lam), rel=1e-9)  # ...this one
    # and the printed, undiscounted (3.8) on the scaled system sqrt(lambda) (Phi, Gamma) is the same step
    scaled = [(np.sqrt(lam) * phi, np.sqrt(lam) * gamma) for phi, gamma in modes]
    assert float(x0 @ _backward(scaled, sequence, q, 1.0, 1.0) @ x0) == pytest.approx(placed, rel=1e-12)


# --- the stopping criterion (3.10), decided exactly ---------------------------------------


def _fixed_point(phi, gamma, q, lam, steps=600):
    p = np.zeros_like(q)
    for _ in range(steps):
        p = riccati_step(p, phi, gamma, q, 1.0, lam)
    return p


def test_criterion_holds_with_a_certificate_at_a_single_modes_fixed_point():
    phi, gamma = DOUBLE_INTEGRATOR
    q = np.eye(2)
    for alpha in (1.05, 2.0):
        p = (1.0 / alpha) * _fixed_point(phi, gamma, q, 0.9)  # Algorithm 1 keeps alpha_low times the cost
        check = check_criterion([p], [(phi, gamma)], q, 1.0, alpha_low=1.0 / alpha, alpha_high=alpha, discount=0.9)
        assert check.holds is True and check.certified == 2  # P (lower side) and its one propagation P_up (upper)
        assert check.lower_ratio <= 1.0 + 1e-8 and check.upper_ratio < 1.0


def test_criterion_fails_with_a_witness_before_the_value_settles():
    phi, gamma = DOUBLE_INTEGRATOR
    q = np.eye(2)
    p = 0.5 * _fixed_point(phi, gamma, q, 0.9, steps=3)  # V_3: still growing
    check = check_criterion([p], [(phi, gamma)], q, 1.0, alpha_low=0.5, alpha_high=2.0, discount=0.9)
    assert check.holds is False and check.side == "lower"
    x = check.witness  # verify the witness independently: lower side above V at x
    low = riccati_step(p, phi, gamma, 0.5 * q, 0.5, 0.9)
    assert x @ low @ x > (1.0 + 1e-6) * (x @ p @ x)


def test_literal_loop_stops_when_the_criterion_holds_and_not_before():
    phi, gamma = DOUBLE_INTEGRATOR
    until = run_until_criterion([(phi, gamma)], np.eye(2), 1.0, alpha_low=0.5, alpha_high=2.0, discount=0.9,
                                cap=400)
    assert until.held_at is not None and until.held_at == until.iterations
    assert until.checks[-1].holds is True
    assert all(c.holds is False for c in until.checks[:-1])


def test_criterion_never_holds_for_the_tracking_problem_early_on():
    p = THESIS_PARAMS
    until = run_until_criterion(p.modes(), p.Q, p.R, cap=12, **_args(p))
    assert until.held_at is None and until.outcomes == {"failed": 12, "held": 0, "undecided": 0}


# --- the rule -----------------------------------------------------------------------------


def test_the_rule_does_not_depend_on_the_iteration_count_and_picks_the_least_cost(tmp_path):
    counts = (6, 9, 12)
    a = chosen_or_load(TrackingParams(iterations=80), tmp_path, counts=counts)
    b = chosen_or_load(TrackingParams(iterations=150), tmp_path, counts=counts)
    assert np.array_equal(a.matrices, b.matrices) and a.meta["chosen"] == b.meta["chosen"]
    results = rdp_iterates_or_load(THESIS_PARAMS, counts, tmp_path)
    pick = choose(results, THESIS_PARAMS)
    assert (pick.iterations, pick.policy) == (a.meta["chosen"]["iterations"], a.meta["chosen"]["policy"])
    for k in counts:  # nothing cheaper among the candidates
        for policy in ("thesis", "sequence", "lookahead"):
            cost = closed_loop_cost(candidate_table(results[k], THESIS_PARAMS, policy), THESIS_PARAMS)["cost"]
            assert cost >= pick.cost


def test_the_rules_controller_drives_like_the_thesiss_whichever_count_is_configured():
    """The thesis's window 80-150 (synthesised once into the user's cache, then loaded)."""
    picks = {k: chosen_or_load(replace(THESIS_PARAMS, iterations=k), default_cache_dir()) for k in (80, 150)}
    assert np.array_equal(picks[80].matrices, picks[150].matrices)
    m = closed_loop_cost(picks[80], THESIS_PARAMS)
    assert abs(m["period_s"] - THESIS_PERIOD) <= 0.2 * THESIS_PERIOD
    assert 0.4 <= m["drive_share"] <= 0.6
    assert picks[80].meta["chosen"]["counts"] == list(CANDIDATE_COUNTS)
