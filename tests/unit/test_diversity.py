"""Selection diversity: the carrier rule, the lattice's motion, the outage closed forms and the snr frames."""

import math

import numpy as np
import pytest

from commflock.agents.diversity.behavior import lattice_reference
from commflock.agents.diversity.selection import carrier, reports_of_tick
from commflock.bus.messages import R2RFrame, Status
from commflock.orchestrator.experiments.verdict import sampled
from commflock.radio.channel import rayleigh_db_cdf
from commflock.radio.diversity import correlated_selection_outage, selection_outage, shadowing_selection_outage
from commflock.world.step import r2r_frames


def test_the_carrier_is_the_highest_report_and_the_lowest_id_among_equals():
    assert carrier({4: 3.0, 2: 9.0, 7: 9.0, 1: -2.0}) == 2
    assert carrier({5: float("nan"), 6: 1.0}) == 6
    assert carrier({}) is None and carrier({3: float("nan")}) is None


def test_members_hearing_the_same_reports_name_the_same_carrier_whatever_the_order():
    rng = np.random.default_rng(0)
    for _ in range(50):
        snr = dict(enumerate(np.round(rng.normal(10, 5, 7), 0)))  # rounded: ties happen
        shuffled = dict(sorted(snr.items(), key=lambda kv: rng.random()))
        assert carrier(snr) == carrier(shuffled) == min(i for i, v in snr.items() if v == max(snr.values()))


def test_only_the_groups_reports_of_the_asked_tick_count():
    heard = {0: (9.0, 4), 1: (11.0, 3), 2: (7.5, 4), 9: (30.0, 4)}
    assert reports_of_tick(heard, range(0, 3), 4) == {0: 9.0, 2: 7.5}
    assert reports_of_tick(heard, range(0, 3), 5) == {}


def test_the_lattice_hops_along_its_circle_and_dwells():
    origin, centre = (10.0, 0.0), (0.0, 0.0)
    hop = 0.5
    points = [lattice_reference(origin, centre, hop, 2, k) for k in range(7)]
    assert points[0] == points[1] == points[2] and points[3] == points[4] == points[5]
    assert math.dist(points[0], points[3]) == pytest.approx(2 * 10.0 * math.sin(hop / 20.0))
    assert all(math.dist(p, centre) == pytest.approx(10.0) for p in points)


def test_one_branch_is_the_rayleigh_cdf_and_n_branches_its_power():
    x_db = np.array([-10.0, -3.0, 0.0, 3.0])
    single = rayleigh_db_cdf(x_db)
    assert np.allclose(selection_outage(10 ** (x_db / 10), 1), single)
    assert np.allclose(selection_outage(10 ** (x_db / 10), 7), single**7)
    with pytest.raises(ValueError):
        selection_outage(1.0, 0)


def test_correlated_branches_span_one_branch_to_independent_ones():
    x = np.array([0.5, 1.0, 2.0])
    same = correlated_selection_outage(x, np.zeros((3, 2)), 0.125, draws=200_000, seed=3)
    far = correlated_selection_outage(x, [[0, 0], [50, 0], [0, 50]], 0.125, draws=200_000, seed=3)
    se = np.sqrt(0.25 / 200_000) * 4
    assert np.allclose(same, selection_outage(x, 1), atol=se)
    assert np.allclose(far, selection_outage(x, 3), atol=se)
    # at J0's first zero the amplitudes are uncorrelated: two branches are independent
    zero = 2.404825557695773 / (2 * np.pi) * 0.125
    assert np.allclose(correlated_selection_outage(x, [[0, 0], [zero, 0]], 0.125, draws=200_000, seed=4),
                       selection_outage(x, 2), atol=se)


def test_shadowing_branches_one_place_and_far_apart():
    from scipy.stats import norm

    x = np.array([-6.0, 0.0, 6.0])
    one = norm.cdf(x / 6.0)
    assert np.allclose(shadowing_selection_outage(x, np.zeros((4, 2)), 6.0, 2.0, draws=200_000, seed=1), one, atol=0.005)
    far = [[0, 0], [100, 0], [0, 100]]
    assert np.allclose(shadowing_selection_outage(x, far, 6.0, 2.0, draws=200_000, seed=1), one**3, atol=0.005)


def test_the_sampled_band_is_the_binomial_one_at_our_count():
    p = sampled("outage", 0.04, 0.05, n=400, formula="(1 - 1/e)^7")
    half = 1.96 * math.sqrt(0.04 * 0.96 / 400)
    assert (p.lo, p.hi, p.holds) == (pytest.approx(0.04 - half), pytest.approx(0.04 + half), True)
    assert not sampled("outage", 0.04, 0.07, n=400, formula="f").holds
    assert sampled("edge", 0.001, 0.0, n=10, formula="f").lo == 0.0
    with pytest.raises(ValueError):
        sampled("bad", 1.5, 0.1, n=10, formula="f")


def _status(agent, **told):
    return Status(seq=0, k=5, t=1.0, id=agent, cmd_kind="velocity", u=(0.0, 0.0), yield_until=-1, offered_bytes=0,
                  behavior="diversity", mode="", waypoint=None, safe_region=(), buffer_bytes=0, lag_m=0.0, **told)


def test_a_report_goes_on_the_air_before_the_relayed_data():
    frames = r2r_frames([_status(1, relay=(0, 120), snr_out=(12.5, 5)), _status(0, snr_out=(8.0, 5))], 3)
    assert [(f.sender, f.family) for f in frames] == [(0, "snr"), (1, "snr"), (1, "relay")]
    assert frames[1] == R2RFrame(family="snr", sender=1, to=-1, value=12.5, stamp=5)


def test_composite_outage_is_rayleigh_without_shadowing_and_one_branch_when_the_shadowing_is_shared():
    from commflock.radio.diversity import composite_selection_outage

    x = np.array([-6.0, 0.0, 3.0])
    far = [[0.0, 0.0], [1e3, 0.0], [0.0, 1e3]]
    # (nearly) no shadowing: independent Rayleigh branches, the closed form
    p = composite_selection_outage(x, far, 1e-6, 2.0, draws=200_000, seed=3)
    np.testing.assert_allclose(p, selection_outage(10 ** (x / 10), 3), atol=0.005)
    # all branches in one place share one shadowing draw, and their fast parts stay independent:
    # the mean over that draw of the closed form at the threshold it leaves
    s = np.random.default_rng(4).normal(0.0, 6.0, 200_000)
    shared = [selection_outage(10 ** ((xi - s) / 10), 3).mean() for xi in x]
    p = composite_selection_outage(x, [[0.0, 0.0]] * 3, 6.0, 2.0, draws=200_000, seed=5)
    np.testing.assert_allclose(p, shared, atol=0.005)


def test_the_combined_field_shares_its_shadowing_with_the_shadowed_preset():
    from commflock.radio.environments import make_field

    pts = np.random.default_rng(0).uniform(-50, 50, (20, 2))
    both = make_field("shadowed-multipath", seed=7)
    slow = [c for c in both.components if c.__class__.__name__ == "ShadowingField"]
    np.testing.assert_array_equal(slow[0].power_gain_db(pts), make_field("shadowed", seed=7).power_gain_db(pts))
    assert not np.allclose(both.power_gain_db(pts), make_field("shadowed", seed=7).power_gain_db(pts))
