"""Tests of commflock.agents.tracking.model (model, controller table) and commflock.agents.analysis.tracking_sim (§3.3)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid
from scipy.linalg import expm

import commflock.agents.tracking.model as tracking
from commflock.agents.tracking.model import (
    DRIVE,
    STOP,
    THESIS_PARAMS,
    TrackingController,
    TrackingParams,
    continuous_model,
    discretise,
    hybrid_model,
    rdp_or_load,
    synthesise_or_load,
)
from commflock.agents.analysis.tracking_sim import (
    Disturbances,
    drive_lqr_gain,
    limit_cycle,
    never_stop_policy,
    simulate,
    stop_when_buffered_policy,
    summarise,
    unicycle_path,
)

FAST = TrackingParams(iterations=25)  # few iterations: fast enough for a test session


@pytest.fixture(scope="session")
def rdp_cache(tmp_path_factory):
    return tmp_path_factory.mktemp("tracking-cache")


@pytest.fixture(scope="session")
def controller(rdp_cache) -> TrackingController:
    """A controller synthesised once per session (few iterations, so the tests stay fast)."""
    return synthesise_or_load(FAST, rdp_cache, policy="thesis")


# --- model -------------------------------------------------------------------------------


def _rk4(a, b, x, u, tau, steps):
    h = tau / steps
    f = lambda y: a @ y + b[:, 0] * u  # noqa: E731
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


def test_hybrid_model_matches_fine_integration():
    p = THESIS_PARAMS
    modes = hybrid_model(p.tau, p.k_v, p.v_ref, p.r_minus_cs, p.r_minus_cd)
    rng = np.random.default_rng(0)
    for (a, b), (phi, gamma) in zip(continuous_model(p.k_v, p.v_ref, p.r_minus_cs, p.r_minus_cd), modes):
        for _ in range(5):
            x = np.append(rng.normal(size=4), 1.0)
            u = float(rng.normal())
            np.testing.assert_allclose(phi @ x + gamma[:, 0] * u, _rk4(a, b, x, u, p.tau, 2000), atol=1e-10)
        np.testing.assert_allclose(phi, expm(a * p.tau), atol=1e-14)


def test_stop_mode_means_standing_still_and_draining():
    (phi0, g0), (phi1, g1) = hybrid_model(0.1, 100.0, 1.0, -1.0, 1.0)
    assert np.all(g0 == 0.0)
    standing = np.array([0.0, -1.0, 0.0, 2.0, 1.0])  # phi = -v_ref: not moving
    after = phi0 @ standing
    assert after[1] == pytest.approx(-1.0)  # stays standing
    assert after[0] == pytest.approx(-0.1)  # the reference moves away at v_ref
    assert after[2] == pytest.approx(-0.005)  # Delta_I integrates Delta
    assert after[3] == pytest.approx(1.9)  # buffer drains at c_s - r = 1
    moving = phi0 @ np.array([0.0, 1.0, 0.0, 0.0, 1.0])
    assert moving[1] == pytest.approx(-1.0 + 2.0 * np.exp(-10.0))  # settles to -v_ref fast
    driving = phi1 @ np.array([0.0, 0.0, 0.0, 0.0, 1.0]) + g1[:, 0] * 2.0
    assert driving[1] == pytest.approx(0.2) and driving[0] == pytest.approx(0.01)
    assert driving[3] == pytest.approx(0.1)  # buffer fills at r - c_d = 1


def test_discretise_and_params_validate():
    a, b = continuous_model(100.0, 1.0, -1.0, 1.0)[1]
    with pytest.raises(ValueError, match="tau"):
        discretise(a, b, 0.0)
    with pytest.raises(ValueError, match="k_v"):
        hybrid_model(0.1, -1.0, 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="alpha"):
        TrackingParams(alpha=1.0)
    with pytest.raises(ValueError, match="q_diag"):
        TrackingParams(q_diag=(1.0, 1.0))


# --- controller table --------------------------------------------------------------------


def test_controller_round_trips_through_npz(tmp_path, controller):
    path = controller.save(tmp_path / "ctl.npz")
    back = TrackingController.load(path)
    assert len(back) == len(controller) and back.meta == controller.meta
    x = np.column_stack([np.random.default_rng(1).normal(size=(200, 4)) * [2, 1, 3, 1], np.ones(200)])
    for xi in x:
        assert back.act(xi) == controller.act(xi)
    s1, u1 = controller.act_many(x)
    one_by_one = [controller.act(xi) for xi in x]
    np.testing.assert_array_equal(s1, [s for s, _ in one_by_one])
    np.testing.assert_allclose(u1, [u for _, u in one_by_one], rtol=1e-12, atol=1e-12)


def test_controller_stops_to_empty_a_full_buffer_and_chases_when_behind(controller):
    for x in ([0.0, -1.0, 0.0, 4.0, 1.0], [0.0, 0.0, 0.0, 3.0, 1.0]):  # data waiting
        assert controller.act(x) == (STOP, 0.0)
    for x in ([-6.0, -1.0, 0.0, 0.0, 1.0], [-2.0, 0.0, 0.0, 0.0, 1.0]):  # behind, empty buffer
        sigma, u = controller.act(x)
        assert sigma == DRIVE and u > 0.0
    sigma, u = controller.act([3.0, 1.0, 0.0, 0.0, 1.0])  # ahead and moving faster
    assert sigma == STOP or u < 0.0


def test_policies_build_tables(rdp_cache):
    result = rdp_or_load(FAST, rdp_cache)
    for policy in tracking.POLICIES:
        table = tracking.controller_from_result(result, FAST, policy=policy)
        expected = 2 * len(result.matrices) if policy == "lookahead" else len(result.matrices)
        assert len(table) == expected
        assert np.all(table.gains[table.modes == STOP] == 0.0)
    with pytest.raises(ValueError, match="policy"):
        tracking.controller_from_result(result, FAST, policy="greedy")


def test_synthesise_or_load_uses_the_cache(rdp_cache, monkeypatch, controller):
    def boom(*args, **kwargs):
        raise AssertionError("synthesised again instead of loading")

    monkeypatch.setattr(tracking, "relaxed_value_iteration", boom)
    again = synthesise_or_load(FAST, rdp_cache, policy="thesis")
    np.testing.assert_array_equal(again.matrices, controller.matrices)
    assert tracking.cache_key(FAST) != tracking.cache_key(TrackingParams(iterations=31))


# --- simulator ---------------------------------------------------------------------------


def test_simulator_is_exact_between_samples_and_clamps_the_buffer():
    p = THESIS_PARAMS
    stop = lambda x: (STOP, 0.0)  # noqa: E731
    sim = simulate(stop, p, 3.0, x0=[0.0, -1.0, 0.0, 1.0, 1.0])
    assert sim.x[-1, 0] == pytest.approx(-3.0)  # the reference runs away at v_ref
    assert sim.z.min() == 0.0 and sim.x[10, 3] == pytest.approx(0.0, abs=1e-12)
    coarse = simulate(stop, p, 3.0, x0=[0.5, 1.0, 0.0, 5.0, 1.0], substeps=1)
    fine = simulate(stop, p, 3.0, x0=[0.5, 1.0, 0.0, 5.0, 1.0], substeps=100)
    np.testing.assert_allclose(coarse.x, fine.x, atol=1e-12)  # exact discretisation
    dropped = simulate(stop, p, 3.0, x0=[0.0, -1.0, 0.0, 0.0, 1.0], disturbances=Disturbances(((1.0, 1.5),)))
    assert dropped.z.max() == pytest.approx(1.5)
    with pytest.raises(ValueError, match="x0"):
        simulate(stop, p, 1.0, x0=[0, 0, 0, 0, 2.0])


def test_naive_policies():
    p = THESIS_PARAMS
    never = simulate(never_stop_policy(p), p, 20.0)
    assert summarise(never)["z_final"] == pytest.approx(20.0)  # fills at r - c_d
    assert summarise(never)["delta_max_abs"] == pytest.approx(0.0, abs=1e-9)
    eager = summarise(simulate(stop_when_buffered_policy(p), p, 40.0))
    assert eager["z_max"] <= 0.1 + 1e-9
    assert eager["delta_rms"] > 1.0  # it cannot keep up with the reference
    assert drive_lqr_gain(p)[3:] == pytest.approx([0.0, 0.0], abs=1e-9)


def test_closed_loop_limit_cycle_and_disturbance_rejection(controller):
    p = FAST
    sim = simulate(controller.act, p, 90.0, disturbances=Disturbances(extra_data=((40.0, 3.0),)))
    before = limit_cycle(sim, 20.0, 40.0)
    assert before["cycles"] >= 2 and 2.0 < before["period_s"] < 12.0
    assert 0.25 < before["drive_share"] < 0.75
    assert before["delta_min"] < 0.0 < before["delta_max"]  # oscillates around the reference
    assert abs(before["delta_mean"]) < 0.5
    assert before["z_max"] < 6.0
    i40 = np.searchsorted(sim.t_fine, 40.0)
    assert sim.z[i40 + 1] - sim.z[i40 - 1] == pytest.approx(3.0, abs=0.01)  # the extra data
    after = limit_cycle(sim, 65.0, 90.0)  # ... is worked off again
    assert after["z_max"] < before["z_max"] + 1.0
    assert abs(after["delta_mean"]) < 0.5
    assert after["period_s"] == pytest.approx(before["period_s"], rel=0.2)


def test_closed_loop_with_noisy_capacity_keeps_a_bounded_buffer(controller):
    p = FAST
    sim = simulate(controller.act, p, 80.0, disturbances=Disturbances(cs_noise_std=2.0, seed=3))
    s = summarise(sim)
    assert s["z_max"] < 10.0 and s["delta_max_abs"] < 8.0
    assert 0.2 < s["stop_share"] < 0.8


def test_unicycle_follows_its_reference_path(controller):
    p = FAST
    sim = simulate(controller.act, p, 20.0)
    path = unicycle_path(sim)
    # the robot is on the reference path, at the path parameter s = t + Delta / v_ref
    gamma = 1.0 + sim.x_fine[:, 1] / p.v_ref  # (3.5); ds/dt = gamma (3.4)
    np.testing.assert_allclose(path.s, cumulative_trapezoid(gamma, path.t, initial=0.0), atol=1e-3)
    q_at_s = np.column_stack([np.interp(path.s, path.t, path.q_ref[:, i]) for i in range(2)])
    ok = (path.s >= 0.0) & (path.s <= path.t[-1])
    np.testing.assert_allclose(path.q[ok], q_at_s[ok], atol=1e-3)
    still = simulate(lambda x: (DRIVE, 0.0), p, 5.0)
    np.testing.assert_allclose(unicycle_path(still).q, unicycle_path(still).q_ref, atol=1e-12)


def test_limit_cycle_of_a_square_wave():
    p = THESIS_PARAMS

    def square(x, state={"n": 0}):  # noqa: B006 - a counter across calls
        state["n"] += 1
        return (DRIVE, 0.0) if (state["n"] - 1) % 40 < 30 else (STOP, 0.0)

    sim = simulate(square, p, 40.0)
    lc = limit_cycle(sim, 0.0, 40.0)
    assert lc["period_s"] == pytest.approx(4.0)
    assert lc["drive_share"] == pytest.approx(0.75)


# --- measured rates: data unit, rate-keyed cache, table selection -------------------------


def test_link_rates_unit_and_rho():
    thesis = tracking.LinkRates(r_bps=2.0, c_s_bps=3.0, c_d_bps=1.0)  # §3.3.4's c_s = 3, c_d = 1, r = 2
    assert thesis.unit_bits == pytest.approx(1.0) and thesis.rho == pytest.approx(1.0)
    radio = tracking.LinkRates(r_bps=11500.0, c_s_bps=15000.0, c_d_bps=5000.0)
    assert radio.unit_bits == pytest.approx(5000.0) and radio.rho == pytest.approx(1.3) and radio.in_model
    scaled = tracking.LinkRates(r_bps=23000.0, c_s_bps=30000.0, c_d_bps=10000.0)
    assert scaled.rho == pytest.approx(radio.rho)  # only the ratio matters
    p = tracking.params_for_rho(radio.rho)
    assert (p.r_minus_cd, p.r_minus_cs) == (1.3, -0.7) and p.q_diag == THESIS_PARAMS.q_diag
    assert not tracking.LinkRates(11500.0, 11000.0, 5000.0).in_model  # stopping cannot drain
    with pytest.raises(ValueError, match="c_s"):
        tracking.LinkRates(11500.0, 5000.0, 5000.0).unit_bits
    with pytest.raises(ValueError, match="rho"):
        tracking.params_for_rho(2.0)
    assert tracking.rho_grid(1.07) == (0.9, 1.0, 1.1, 1.2, 1.3)
    assert tracking.rho_grid(0.1, half_width=2) == (0.1, 0.2, 0.3)


def test_cache_does_not_serve_a_table_made_for_other_rates(tmp_path, monkeypatch):
    base = TrackingParams(iterations=6)
    a, b = tracking.params_for_rho(0.8, base), tracking.params_for_rho(1.2, base)
    assert tracking.cache_key(a) != tracking.cache_key(b)
    result_a = rdp_or_load(a, tmp_path)
    assert result_a.meta["params"] == a.as_dict()
    # A's file under B's name (a stale or mis-keyed cache entry) must not be served for B.
    (tmp_path / f"rdp-{tracking.cache_key(b)}.npz").write_bytes(
        (tmp_path / f"rdp-{tracking.cache_key(a)}.npz").read_bytes())
    calls = []
    real = tracking.relaxed_value_iteration

    def counting(modes, *args, **kwargs):
        calls.append(float(modes[1][0][3, 4]))  # the drive-mode buffer inflow per sample
        return real(modes, *args, **kwargs)

    monkeypatch.setattr(tracking, "relaxed_value_iteration", counting)
    result_b = rdp_or_load(b, tmp_path)
    assert calls == [pytest.approx(1.2 * base.tau)]  # synthesised for B's rates
    assert result_b.meta["params"] == b.as_dict()
    assert rdp_or_load(b, tmp_path).meta == result_b.meta and len(calls) == 1  # now cached
    assert rdp_or_load(a, tmp_path).meta == result_a.meta and len(calls) == 1


def test_table_selection_follows_the_measured_rates():
    from commflock.agents.tracking.behavior import select_table

    rhos = (0.8, 1.0, 1.2)
    r = 11500.0
    # measured rates -> rho -> table; a little hysteresis around the midpoints
    for c_s, c_d, start, expected in ((16000.0, 7000.0, 0, 1), (15000.0, 5000.0, 1, 2),
                                       (16600.0, 7500.0, 1, 1), (17700.0, 8000.0, 1, 0)):
        rho = tracking.LinkRates(r, c_s, c_d).rho
        assert select_table(rhos, start, rho, step=0.2) == (expected, False), (c_s, c_d, rho)
    assert select_table(rhos, 1, 1.9, step=0.2) == (2, True)  # beyond the grid: best table, flagged


@pytest.fixture(scope="module")
def bank(tmp_path_factory):
    return tracking.ControllerBank.build((0.7, 1.0, 1.3), TrackingParams(iterations=30),
                                         tmp_path_factory.mktemp("bank"))


@pytest.mark.parametrize("c_s, c_d", [(15000.0, 5000.0), (18000.0, 8000.0)])  # rho 1.3 and 0.7
def test_closed_loop_with_asymmetric_measured_rates(bank, c_s, c_d):
    from commflock.agents.tracking.behavior import select_table

    rates = tracking.LinkRates(11500.0, c_s, c_d)
    index, far = select_table(bank.rhos, bank.nearest(1.0), rates.rho, step=0.1)
    assert not far and bank.rhos[index] == pytest.approx(rates.rho)
    truth = tracking.params_for_rho(rates.rho, TrackingParams(iterations=30))
    sim = simulate(bank.tables[index].act, truth, 80.0)
    lc = limit_cycle(sim, 20.0, 80.0)
    assert lc["z_max"] < 6.0 and sim.z[-1] < 6.0  # the buffer stays bounded
    assert abs(lc["delta_mean"]) < 0.5 and lc["delta_min"] < 0.0 < lc["delta_max"]  # lag around 0
    assert 0.2 < lc["stop_share"] < 0.8
