"""Receiver model of the CC2420 radio used in the thesis's measurements (§2.4.3).

The CC2420 (2.4 GHz, IEEE 802.15.4) has a software-readable received signal strength
indicator (RSSI) in whole dB and a maximal output power of 0 dBm. In the thesis's static
environments the readings varied with a standard deviation below 1 dB over 20 packets,
and each measurement sample averaged the readings of four packets. This module turns
the *true* received power into such readings:

``reading = clip(round(P + e), noise_floor, saturation)``,  ``e ~ N(0, noise_std^2)``

A reading at the noise floor means "nothing above the floor": the packet was not
received. All randomness comes from the caller's :class:`numpy.random.Generator`.

Examples
--------
>>> import numpy as np
>>> rx = Receiver(noise_std_db=0.0)
>>> rx.measure([-60.4, -120.0, 3.0], np.random.default_rng(0))
array([-60, -95,   0])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["CC2420_MAX_TX_POWER_DBM", "CC2420_NOISE_FLOOR_DBM", "Receiver"]

CC2420_MAX_TX_POWER_DBM = 0.0
"""Maximal output power of the CC2420, dBm."""

CC2420_NOISE_FLOOR_DBM = -95.0
"""Default receiver noise floor (and lowest RSSI reading), dBm."""


@dataclass(frozen=True)
class Receiver:
    """RSSI measurements of a CC2420 receiver.

    Parameters
    ----------
    noise_floor_dbm : float, default -95.0
        Lowest reading, dBm; weaker signals read as the floor (the packet is lost).
    noise_std_db : float, default 0.5
        Standard deviation of the per-packet measurement noise, dB (thesis: < 1 dB).
    saturation_dbm : float, default 0.0
        Highest reading, dBm.
    offset_db : float, default 0.0
        A fixed calibration error added to every reading, dB (the data sheet allows
        +-6 dB absolute accuracy; it does not affect relative measurements).
    """

    noise_floor_dbm: float = CC2420_NOISE_FLOOR_DBM
    noise_std_db: float = 0.5
    saturation_dbm: float = 0.0
    offset_db: float = 0.0

    def __post_init__(self) -> None:
        for name in ("noise_floor_dbm", "saturation_dbm", "offset_db"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name} must be finite, got {getattr(self, name)!r}")
        if not (self.noise_std_db >= 0.0 and math.isfinite(self.noise_std_db)):
            raise ValueError(f"noise_std_db must be non-negative and finite, got {self.noise_std_db!r}")
        if self.saturation_dbm <= self.noise_floor_dbm:
            raise ValueError(
                f"saturation_dbm ({self.saturation_dbm}) must exceed noise_floor_dbm "
                f"({self.noise_floor_dbm})"
            )

    def measure(self, power_dbm: ArrayLike, rng: np.random.Generator) -> NDArray[np.int64]:
        """One RSSI reading per value of the true received power.

        Parameters
        ----------
        power_dbm : array_like
            True received power, dBm (any shape; ``-inf`` means no signal).
        rng : numpy.random.Generator
            Source of the measurement noise.

        Returns
        -------
        ndarray of int64
            Readings in whole dBm, clipped to ``[noise_floor_dbm, saturation_dbm]``,
            with the shape of ``power_dbm``.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy Generator, got {type(rng).__name__}")
        p = np.asarray(power_dbm, dtype=float)
        if np.any(np.isnan(p)) or np.any(p == np.inf):
            raise ValueError("power_dbm must not be NaN or +inf")
        noisy = p + self.offset_db
        if self.noise_std_db > 0.0:
            noisy = noisy + self.noise_std_db * rng.standard_normal(p.shape)
        lo = math.ceil(self.noise_floor_dbm)
        hi = math.floor(self.saturation_dbm)
        noisy = np.clip(noisy, lo, hi)  # also maps -inf to the floor
        return np.rint(noisy).astype(np.int64)

    def measure_average(
        self, power_dbm: ArrayLike, rng: np.random.Generator, *, packets: int = 4
    ) -> NDArray[np.float64]:
        """Mean of the readings of ``packets`` packets at each point (thesis: four).

        Parameters
        ----------
        power_dbm : array_like
            True received power, dBm.
        rng : numpy.random.Generator
            Source of the measurement noise.
        packets : int, default 4
            Number of packets averaged per sample (>= 1).

        Returns
        -------
        ndarray of float
            Averaged readings, dBm (multiples of ``1/packets`` dB).
        """
        if not isinstance(packets, (int, np.integer)) or packets < 1:
            raise ValueError(f"packets must be a positive int, got {packets!r}")
        p = np.asarray(power_dbm, dtype=float)
        readings = self.measure(np.broadcast_to(p, (int(packets),) + p.shape), rng)
        return readings.mean(axis=0)

    def received(self, power_dbm: ArrayLike) -> NDArray[np.bool_]:
        """Whether the true power is above the noise floor (a packet can be decoded).

        Parameters
        ----------
        power_dbm : array_like
            True received power, dBm.
        """
        return np.asarray(power_dbm, dtype=float) > self.noise_floor_dbm
