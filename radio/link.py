"""Link model: from signal-to-noise ratio to packet reception and capacity (§2.4.1).

The thesis quotes Zuniga and Krishnamachari (2004) for the MICA2 mote (nominal rate
19.2 kbit/s, noise bandwidth 30 kHz):

* bit error rate ``BER = 1/2 exp(-SNR / 1.28)``, SNR linear;
* packet reception ratio ``PRR = (1 - BER)^(8 f)`` for ``f``-byte frames (50 bytes), a
  frame being lost unless every bit is right;
* effective rate ``nominal x PRR``.

At SNR 7 dB this gives PRR 1.8 % (350 bit/s), at 10 dB 17.7 kbit/s, and gaining 4 dB at
7 dB multiplies the rate by about 54 (Figure 2.7, §3.4).

:class:`LinkBudget` composes the whole chain for a base station and agents at ``(M, 2)``
positions: transmit power, log-distance path loss, an environment's gain field
(shadowing and multipath, :mod:`commflock.radio.channel` / :mod:`commflock.radio.environments`), the
receiver's noise floor, SNR, PRR and capacity.

Examples
--------
>>> round(float(effective_rate_bps(7.0)))
350
>>> round(float(packet_reception_ratio(10.0)), 3)
0.922
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from dataclasses import field as dc_field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.radio.channel import GainField, NoFading, _as_points, path_loss_db
from commflock.radio.receiver import CC2420_MAX_TX_POWER_DBM, CC2420_NOISE_FLOOR_DBM

__all__ = [
    "LinkBudget",
    "LinkState",
    "bit_error_rate",
    "effective_rate_bps",
    "packet_reception_ratio",
    "required_snr_db",
]

_BER_SCALE = 1.28  # Zuniga & Krishnamachari's constant for the MICA2 (non-coherent FSK)


def _check_frame_bytes(frame_bytes: int) -> int:
    if isinstance(frame_bytes, bool) or not isinstance(frame_bytes, (int, np.integer)) or frame_bytes < 1:
        raise ValueError(f"frame_bytes must be a positive int, got {frame_bytes!r}")
    return int(frame_bytes)


def bit_error_rate(snr_db: ArrayLike) -> NDArray[np.float64]:
    """Bit error rate ``1/2 exp(-SNR / 1.28)`` of the MICA2 radio (thesis §2.4.1).

    Parameters
    ----------
    snr_db : array_like
        Signal-to-noise ratio, dB (converted to linear ``10^(SNR/10)``).

    Returns
    -------
    ndarray
        Bit error probability, in (0, 1/2].

    Examples
    --------
    >>> round(float(bit_error_rate(7.0)), 5)
    0.00997
    """
    snr = np.asarray(snr_db, dtype=float)
    if np.any(np.isnan(snr)):
        raise ValueError("snr_db must not be NaN")
    return 0.5 * np.exp(-np.power(10.0, snr / 10.0) / _BER_SCALE)


def packet_reception_ratio(snr_db: ArrayLike, frame_bytes: int = 50) -> NDArray[np.float64]:
    """Packet reception ratio ``(1 - BER)^(8 f)`` (thesis §2.4.1, Figure 2.7).

    Parameters
    ----------
    snr_db : array_like
        Signal-to-noise ratio, dB.
    frame_bytes : int, default 50
        Frame length f, bytes.

    Returns
    -------
    ndarray
        Probability that a frame is received without error, in [0, 1].

    Examples
    --------
    >>> round(float(packet_reception_ratio(7.0)), 4)
    0.0182
    """
    f = _check_frame_bytes(frame_bytes)
    ber = bit_error_rate(snr_db)
    return np.exp(8.0 * f * np.log1p(-ber))


def effective_rate_bps(
    snr_db: ArrayLike, *, nominal_bps: float = 19200.0, frame_bytes: int = 50
) -> NDArray[np.float64]:
    """Effective data rate ``nominal x PRR`` (thesis Figure 2.7, right scale).

    Parameters
    ----------
    snr_db : array_like
        Signal-to-noise ratio, dB.
    nominal_bps : float, default 19200.0
        Nominal data rate, bit/s (MICA2: 19.2 kbit/s).
    frame_bytes : int, default 50
        Frame length, bytes.

    Returns
    -------
    ndarray
        Effective rate, bit/s.

    Examples
    --------
    >>> ratio = effective_rate_bps(11.0) / effective_rate_bps(7.0)
    >>> round(float(ratio))
    54
    """
    if not (nominal_bps > 0.0 and math.isfinite(nominal_bps)):
        raise ValueError(f"nominal_bps must be positive and finite, got {nominal_bps!r}")
    return nominal_bps * packet_reception_ratio(snr_db, frame_bytes)


def required_snr_db(prr: ArrayLike, frame_bytes: int = 50) -> NDArray[np.float64]:
    """The SNR at which the packet reception ratio equals ``prr`` (inverse of PRR).

    ``SNR = -1.28 ln(2 (1 - PRR^(1/(8 f))))``, in dB.

    Parameters
    ----------
    prr : array_like
        Target packet reception ratio, in ``(2^-(8 f), 1)`` (the PRR tends to
        ``2^-(8 f)`` as the SNR vanishes, BER = 1/2).
    frame_bytes : int, default 50
        Frame length, bytes.

    Returns
    -------
    ndarray
        SNR, dB.

    Examples
    --------
    >>> round(float(required_snr_db(0.5)), 1)
    8.6
    """
    f = _check_frame_bytes(frame_bytes)
    p = np.asarray(prr, dtype=float)
    floor = 0.5 ** (8 * f)  # the PRR as SNR -> 0 (BER -> 1/2)
    if np.any(~(p > floor)) or np.any(~(p < 1.0)):
        raise ValueError(f"prr must be in the open interval (2^-(8 f), 1) = ({floor:.3g}, 1)")
    ber = -np.expm1(np.log(p) / (8.0 * f))
    snr_lin = -_BER_SCALE * np.log(2.0 * ber)
    return 10.0 * np.log10(snr_lin)


@dataclass(frozen=True)
class LinkState:
    """The link from the base station to each of ``M`` agents.

    Attributes
    ----------
    distance_m : (M,) ndarray
        Distance to the base station, metres.
    nominal_power_dbm : (M,) ndarray
        Power after path loss only, dBm.
    power_dbm : (M,) ndarray
        True received power (path loss, shadowing, fading), dBm.
    snr_db : (M,) ndarray
        ``power_dbm - noise_floor_dbm``, dB.
    prr : (M,) ndarray
        Packet reception ratio.
    capacity_bps : (M,) ndarray
        Effective data rate, bit/s.
    """

    distance_m: NDArray[np.float64]
    nominal_power_dbm: NDArray[np.float64]
    power_dbm: NDArray[np.float64]
    snr_db: NDArray[np.float64]
    prr: NDArray[np.float64]
    capacity_bps: NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class LinkBudget:
    """Received power, SNR and capacity between a base station and agents.

    ``P_r(q) = P_t - PL_0 - 10 n log10(max(|q - b|, d_min)) + G(q)`` dBm, where ``G`` is
    the environment's gain field (dB), and ``SNR = P_r - N`` with ``N`` the noise floor
    (interference neglected, §2.4.1). Reciprocity (§2.4.2) makes the same numbers hold
    for either direction of the link.

    Parameters
    ----------
    base_station_m : (2,) sequence of float
        Base station position b, metres.
    field : GainField, default NoFading()
        Environment gain at the agent positions, dB (e.g.
        ``commflock.radio.environments.make_field("lab", seed=0)``).
    tx_power_dbm : float, default 0.0
        Transmit power, dBm (at most 0 dBm, the CC2420's maximum).
    pl0_db : float, default 40.0
        Path loss at 1 m, dB.
    exponent : float, default 2.5
        Path loss exponent.
    noise_floor_dbm : float, default -95.0
        Noise power at the receiver, dBm.
    nominal_bps : float, default 19200.0
        Nominal data rate, bit/s.
    frame_bytes : int, default 50
        Frame length, bytes.
    min_distance_m : float, default 0.1
        Distances below this are clamped (the log-distance law is a far-field model).

    Examples
    --------
    >>> lb = LinkBudget((0.0, 0.0), exponent=2.0)
    >>> s = lb.evaluate([[10.0, 0.0]])
    >>> float(s.power_dbm[0]), float(s.snr_db[0])
    (-60.0, 35.0)
    """

    base_station_m: tuple[float, float]
    field: GainField = dc_field(default_factory=NoFading)
    tx_power_dbm: float = 0.0
    pl0_db: float = 40.0
    exponent: float = 2.5
    noise_floor_dbm: float = CC2420_NOISE_FLOOR_DBM
    nominal_bps: float = 19200.0
    frame_bytes: int = 50
    min_distance_m: float = 0.1

    def __post_init__(self) -> None:
        b = np.asarray(self.base_station_m, dtype=float)
        if b.shape != (2,) or not np.all(np.isfinite(b)):
            raise ValueError(f"base_station_m must be two finite coordinates, got {self.base_station_m!r}")
        object.__setattr__(self, "base_station_m", (float(b[0]), float(b[1])))
        if not hasattr(self.field, "power_gain_db"):
            raise ValueError(f"field must have power_gain_db, got {type(self.field).__name__}")
        if not math.isfinite(self.tx_power_dbm) or self.tx_power_dbm > CC2420_MAX_TX_POWER_DBM:
            raise ValueError(
                f"tx_power_dbm must be finite and at most {CC2420_MAX_TX_POWER_DBM} dBm, "
                f"got {self.tx_power_dbm!r}"
            )
        for name in ("pl0_db", "noise_floor_dbm"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        for name in ("exponent", "nominal_bps", "min_distance_m"):
            v = getattr(self, name)
            if not (v > 0.0 and math.isfinite(v)):
                raise ValueError(f"{name} must be positive and finite, got {v!r}")
        _check_frame_bytes(self.frame_bytes)

    def distance_m(self, points: ArrayLike) -> NDArray[np.float64]:
        """Distance from the base station to each of ``(M, 2)`` points, metres."""
        pts = _as_points(points)
        return np.hypot(pts[:, 0] - self.base_station_m[0], pts[:, 1] - self.base_station_m[1])

    def nominal_power_dbm(self, points: ArrayLike) -> NDArray[np.float64]:
        """Received power from path loss alone, dBm, at ``(M, 2)`` points (metres)."""
        d = np.maximum(self.distance_m(points), self.min_distance_m)
        return self.tx_power_dbm - path_loss_db(d, pl0_db=self.pl0_db, exponent=self.exponent)

    def received_power_dbm(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """True received power, dBm: path loss plus the environment's gain.

        Parameters
        ----------
        points : (M, 2) array_like
            Agent positions, metres.
        t : float, default 0.0
            Time, seconds (for time-varying fields).
        heading : float or (M,) array_like, optional
            Agent antenna headings, radians (for direction-dependent fields).
        """
        pts = _as_points(points)
        return self.nominal_power_dbm(pts) + self._gain_db(pts, t, heading)

    def snr_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Signal-to-noise ratio, dB, at ``(M, 2)`` points (see :meth:`received_power_dbm`)."""
        return self.received_power_dbm(points, t, heading) - self.noise_floor_dbm

    def capacity_bps(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Effective data rate, bit/s, at ``(M, 2)`` points (see :func:`effective_rate_bps`)."""
        return effective_rate_bps(
            self.snr_db(points, t, heading), nominal_bps=self.nominal_bps, frame_bytes=self.frame_bytes
        )

    def evaluate(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> LinkState:
        """All link quantities at once for ``(M, 2)`` agent positions (metres).

        Returns
        -------
        LinkState
            Distance, nominal and true power, SNR, PRR and capacity, each ``(M,)``.
        """
        pts = _as_points(points)
        dist = self.distance_m(pts)
        nominal = self.tx_power_dbm - path_loss_db(
            np.maximum(dist, self.min_distance_m), pl0_db=self.pl0_db, exponent=self.exponent
        )
        power = nominal + self._gain_db(pts, t, heading)
        snr = power - self.noise_floor_dbm
        prr = packet_reception_ratio(snr, self.frame_bytes)
        return LinkState(dist, nominal, power, snr, prr, self.nominal_bps * prr)

    def _gain_db(self, pts: NDArray[np.float64], t: float, heading: ArrayLike | None) -> NDArray[np.float64]:
        if heading is None:
            return np.asarray(self.field.power_gain_db(pts, t=t), dtype=float)
        return np.asarray(self.field.power_gain_db(pts, t=t, heading=heading), dtype=float)
