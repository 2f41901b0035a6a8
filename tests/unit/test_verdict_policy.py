"""The verdict policy: bands from the thesis's own precision, the verdict from the parts."""

import math

import pytest

from commflock.orchestrator.experiments.verdict import (
    ABOUT_RELATIVE,
    Source,
    about,
    about_ratio,
    bound,
    judge,
    plot,
    printed,
    qualitative,
    trials,
)


def test_about_gives_the_stated_band():
    p = about("iterations", 500, 400)
    assert (p.lo, p.hi) == (500 * (1 - ABOUT_RELATIVE), 500 * (1 + ABOUT_RELATIVE))
    assert p.holds and p.source is Source.ABOUT


def test_about_ratio_spans_the_ratios_of_the_band_ends():
    # ~500 -> ~200: the slowest pair in the bands (400 / 240) to the fastest (600 / 160)
    p = about_ratio("without / with", 500, 200, 2.5)
    assert p.lo == pytest.approx(400 / 240) and p.hi == pytest.approx(600 / 160)
    assert p.thesis == 2.5 and p.source is Source.ABOUT and p.holds
    assert not about_ratio("without / with", 500, 200, 400 / 240 - 1e-9).holds
    assert not about_ratio("without / with", 500, 200, None).holds


def test_a_value_just_outside_the_band_differs():
    p = about("iterations", 500, 399.999)
    assert not p.holds
    assert judge([p]).kind == "differs"


def test_printed_band_is_half_the_last_digit():
    assert (printed("x", "17.7", 0).lo, printed("x", "17.7", 0).hi) == (17.65, 17.75)
    assert (printed("x", "350", 0).lo, printed("x", "350", 0).hi) == (349.5, 350.5)
    assert printed("x", "1.8", 1.849).holds and not printed("x", "1.8", 1.851).holds


def test_plot_band_is_the_resolution():
    p = plot("period", 5.6, 5.0, resolution=0.5, unit="s", where="Fig. 3.12")
    assert not p.holds and math.isclose(p.lo, 5.1)
    with pytest.raises(ValueError):
        plot("period", 5.6, 5.0, resolution=0.0)


def test_trials_band_is_the_binomial_interval_of_the_thesis_n():
    p = trials("share", 0.80, 0.95, n=20)
    assert 0.57 < p.lo < 0.58 and 0.92 < p.hi < 0.93 and not p.holds
    none = trials("none below", 0.0, 0.0, n=20)
    assert none.lo == 0.0 and none.holds and trials("none below", 0.0, 0.2, n=20).holds is False


def test_bound_and_qualitative_are_checked_as_stated():
    assert bound("contacts", 0, at_most=0).holds
    assert not bound("contacts", 1, at_most=0).holds
    assert bound("p", 0.9995, at_least=0.999).holds
    q = qualitative("lattice", "psi6", 0.7, at_least=0.9, why="almost perfect")
    assert not q.holds and q.thesis is None and q.metric == "psi6"
    with pytest.raises(ValueError):
        qualitative("lattice", "psi6", 0.7, at_least=0.9, why="")
    with pytest.raises(ValueError):
        bound("nothing", 1.0)


def test_missing_value_does_not_hold():
    assert not about("iterations", 500, None).holds
    assert not about("iterations", 500, float("nan")).holds


def test_verdict_from_parts():
    ok, bad = about("a", 10, 10), about("b", 10, 20)
    assert judge([ok, ok]).kind == "reproduced"
    assert judge([bad]).kind == "differs"
    v = judge([ok, bad])
    assert v.kind == "partly" and v.held == ("a",) and v.failed == ("b",)
    assert str(v) == "partly (holds: a; differs: b)"
    assert judge([ok, bad], extension=True).kind == "extension"
    with pytest.raises(ValueError):
        judge([])
