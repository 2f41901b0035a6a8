"""Tests of commflock.radio.link (BER, PRR, rate, link budget) and commflock.radio.receiver (CC2420 RSSI)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from commflock.radio.channel import MultipathField, NoFading, path_loss_db
from commflock.radio.link import (
    LinkBudget,
    LinkState,
    bit_error_rate,
    effective_rate_bps,
    packet_reception_ratio,
    required_snr_db,
)
from commflock.radio.receiver import CC2420_MAX_TX_POWER_DBM, Receiver

# ---------------------------------------------------------------------- link model


def test_ber_closed_form():
    for snr_db in (0.0, 5.0, 7.0, 12.0):
        assert float(bit_error_rate(snr_db)) == pytest.approx(0.5 * math.exp(-(10 ** (snr_db / 10)) / 1.28))
    assert float(bit_error_rate(-100.0)) == pytest.approx(0.5)


def test_thesis_numbers_at_7_and_10_db():
    # §3.4: SNR 7 dB -> 1.8 % of the packets, 350 bit/s; 10 dB -> 17.7 kbit/s
    assert float(packet_reception_ratio(7.0)) == pytest.approx(0.018, abs=0.0005)
    assert float(effective_rate_bps(7.0)) == pytest.approx(350.0, abs=5.0)
    assert float(effective_rate_bps(10.0)) == pytest.approx(17700.0, abs=50.0)


def test_four_db_gain_factors():
    # §2.4.1: +4 dB at 7 dB multiplies the rate by 54; at 11 dB it gives only 1 %
    assert float(effective_rate_bps(11.0) / effective_rate_bps(7.0)) == pytest.approx(54.0, abs=1.0)
    assert float(effective_rate_bps(15.0) / effective_rate_bps(11.0)) == pytest.approx(1.01, abs=0.003)


def test_prr_is_ber_to_the_frame_bits():
    snr = np.array([6.0, 8.0, 9.0])
    ber = bit_error_rate(snr)
    np.testing.assert_allclose(packet_reception_ratio(snr, frame_bytes=50), (1 - ber) ** 400)
    np.testing.assert_allclose(packet_reception_ratio(snr, frame_bytes=10), (1 - ber) ** 80)
    np.testing.assert_allclose(
        effective_rate_bps(snr, nominal_bps=1000.0, frame_bytes=10), 1000.0 * (1 - ber) ** 80
    )


@settings(max_examples=60, deadline=None)
@given(st.floats(-20.0, 30.0), st.floats(0.01, 5.0), st.integers(1, 200))
def test_prr_monotone_in_snr_and_frame_length(snr, step, frame):
    lo, hi = packet_reception_ratio(snr, frame), packet_reception_ratio(snr + step, frame)
    assert 0.0 <= lo <= hi <= 1.0
    assert packet_reception_ratio(snr, frame + 1) <= lo


@settings(max_examples=60, deadline=None)
@given(st.floats(1e-6, 1 - 1e-6), st.integers(1, 200))
def test_required_snr_inverts_prr(u, frame):
    lowest = 0.5 ** (8 * frame)  # PRR at zero signal
    prr = lowest + u * (1.0 - lowest)
    snr = required_snr_db(prr, frame)
    assert float(packet_reception_ratio(snr, frame)) == pytest.approx(prr, rel=1e-6, abs=1e-9)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda: packet_reception_ratio(5.0, frame_bytes=0), "frame_bytes"),
        (lambda: packet_reception_ratio(5.0, frame_bytes=2.5), "frame_bytes"),
        (lambda: effective_rate_bps(5.0, nominal_bps=0.0), "nominal_bps"),
        (lambda: bit_error_rate(float("nan")), "snr_db"),
        (lambda: required_snr_db(1.0), "prr"),
        (lambda: required_snr_db(0.5**8, frame_bytes=1), "prr"),
    ],
)
def test_link_validation(call, match):
    with pytest.raises(ValueError, match=match):
        call()


# ------------------------------------------------------------------------ receiver


def test_receiver_rounds_to_whole_db_and_clips():
    rx = Receiver(noise_std_db=0.0, noise_floor_dbm=-95.0, saturation_dbm=0.0)
    out = rx.measure([-60.4, -60.6, -94.6, -95.4, -120.0, -np.inf, 3.0], np.random.default_rng(0))
    assert out.dtype == np.int64
    np.testing.assert_array_equal(out, [-60, -61, -95, -95, -95, -95, 0])
    assert rx.measure(np.full((2, 3), -50.2), np.random.default_rng(0)).shape == (2, 3)


def test_receiver_noise_is_small_and_seeded():
    rx = Receiver()  # 0.5 dB per-packet noise
    readings = rx.measure(np.full(20000, -60.3), np.random.default_rng(1))
    assert readings.std() < 1.0  # thesis: std within 20 packets below 1 dB
    assert readings.std() == pytest.approx(math.sqrt(0.5**2 + 1 / 12), abs=0.05)
    assert readings.mean() == pytest.approx(-60.3, abs=0.03)
    again = rx.measure(np.full(20000, -60.3), np.random.default_rng(1))
    np.testing.assert_array_equal(readings, again)


def test_receiver_average_of_packets():
    rx = Receiver(noise_std_db=0.8)
    avg = rx.measure_average(np.full(5000, -70.0), np.random.default_rng(2), packets=4)
    assert avg.shape == (5000,)
    np.testing.assert_allclose(avg * 4, np.round(avg * 4))  # quarter-dB resolution
    one = rx.measure(np.full(5000, -70.0), np.random.default_rng(2))
    assert avg.std() < 0.7 * one.std()
    assert rx.received(np.array([-94.0, -96.0])).tolist() == [True, False]


def test_receiver_offset_and_validation():
    rx = Receiver(noise_std_db=0.0, offset_db=2.0)
    assert rx.measure([-60.0], np.random.default_rng(0)).tolist() == [-58]
    with pytest.raises(ValueError, match="noise_std_db"):
        Receiver(noise_std_db=-1.0)
    with pytest.raises(ValueError, match="saturation_dbm"):
        Receiver(noise_floor_dbm=-10.0, saturation_dbm=-20.0)
    with pytest.raises(ValueError, match="rng"):
        Receiver().measure([-60.0], 3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="packets"):
        Receiver().measure_average([-60.0], np.random.default_rng(0), packets=0)


# --------------------------------------------------------------------- link budget


def test_link_budget_free_space():
    lb = LinkBudget((1.0, 2.0), tx_power_dbm=-3.0, pl0_db=40.0, exponent=2.0, noise_floor_dbm=-95.0)
    pts = np.array([[2.0, 2.0], [11.0, 2.0], [1.0, 102.0]])
    np.testing.assert_allclose(lb.distance_m(pts), [1.0, 10.0, 100.0])
    np.testing.assert_allclose(lb.received_power_dbm(pts), [-43.0, -63.0, -83.0])
    np.testing.assert_allclose(lb.snr_db(pts), [52.0, 32.0, 12.0])
    np.testing.assert_allclose(lb.capacity_bps(pts), effective_rate_bps([52.0, 32.0, 12.0]))


def test_link_budget_with_field_and_evaluate():
    field = MultipathField(0.125, seed=3)
    lb = LinkBudget((0.0, 0.0), field=field)
    pts = np.random.default_rng(4).uniform(2.0, 6.0, (300, 2))
    nominal = -path_loss_db(np.hypot(pts[:, 0], pts[:, 1]))
    np.testing.assert_allclose(lb.received_power_dbm(pts), nominal + field.power_gain_db(pts))
    state = lb.evaluate(pts)
    assert isinstance(state, LinkState)
    np.testing.assert_allclose(state.power_dbm, lb.received_power_dbm(pts))
    np.testing.assert_allclose(state.nominal_power_dbm, nominal)
    np.testing.assert_allclose(state.snr_db, state.power_dbm + 95.0)
    np.testing.assert_allclose(state.prr, packet_reception_ratio(state.snr_db))
    np.testing.assert_allclose(state.capacity_bps, lb.capacity_bps(pts))


def test_link_budget_passes_heading_and_clamps_distance():
    field = MultipathField(0.125, seed=5, orientation_depth=0.7)
    lb = LinkBudget((0.0, 0.0), field=field)
    pts = np.array([[3.0, 1.0], [4.0, -1.0]])
    np.testing.assert_allclose(
        lb.received_power_dbm(pts, heading=1.0) - lb.nominal_power_dbm(pts),
        field.power_gain_db(pts, heading=1.0),
    )
    near = LinkBudget((0.0, 0.0), min_distance_m=0.1)
    np.testing.assert_allclose(near.received_power_dbm([[0.0, 0.0], [0.05, 0.0]]), -40.0 + 25.0)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(base_station_m=(0.0,)), "base_station_m"),
        (dict(base_station_m=(0.0, 0.0), tx_power_dbm=CC2420_MAX_TX_POWER_DBM + 1.0), "tx_power_dbm"),
        (dict(base_station_m=(0.0, 0.0), exponent=-1.0), "exponent"),
        (dict(base_station_m=(0.0, 0.0), field=object()), "field"),
        (dict(base_station_m=(0.0, 0.0), frame_bytes=0), "frame_bytes"),
    ],
)
def test_link_budget_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        LinkBudget(**kwargs)


def test_link_budget_default_field_is_no_fading():
    assert isinstance(LinkBudget((0.0, 0.0)).field, NoFading)
