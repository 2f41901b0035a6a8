"""The link between two robots: the §2.4 budget evaluated at both ends, reciprocal.

A base station's link (:class:`commflock.radio.link.LinkBudget`) reads the environment's
gain field at the robot alone: the station's own surroundings are folded into its
constant. Between two moving robots both ends sit in the field, so the received power of
the link between positions a and b is

``P_ab = P_t - PL_0 - 10 n log10(max(|a - b|, d_min)) + M(a) + M(b) + (S(a) + S(b)) / 2`` dBm,

with ``M`` the static multipath gain and ``S`` the shadowing of the scenario's
environment (dB). Multipath adds at both ends: each robot's local scatterers fade the
link independently, so the power gain is the product of two unit-mean gains (the
cascaded, "double Rayleigh" model of mobile-to-mobile links). Shadowing is the
attenuation of obstructions along the path, correlated over metres, so the path takes the
mean of its two ends. Both are symmetric in a and b (reciprocity, §2.4.2). SNR, PRR and
rate then follow the MICA2 link model of §2.4.1 (:mod:`commflock.radio.link`).

Obstruction (opt-in, ``[radio.params] wall_loss_db``): the wall term of the multi-wall
model, ``- L_w · n_w(a, b)`` dB, with ``n_w`` the number of obstacle walls (boundary
crossings of the map's obstacles) the segment from a to b passes: a path through one
solid obstacle crosses two. The shadowing field models obstructions statistically; this
term puts the map's own obstacles on the path, so a link that loses line of sight loses
``2 L_w`` or more. With ``L_w = 0`` (the default) it is not computed.

Examples
--------
>>> from commflock.radio.channel import NoFading
>>> links = RobotLinks(NoFading(), tx_power_dbm=0.0, pl0_db=40.0, exponent=2.0, noise_floor_dbm=-95.0)
>>> float(links.power_dbm([[0.0, 0.0]], [[10.0, 0.0]])[0])
-60.0
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.bus.walls import walls_crossed
from commflock.radio.channel import GainField, _as_points, path_loss_db, split_multipath
from commflock.radio.link import packet_reception_ratio

__all__ = ["RobotLinks"]


def _gain_db(parts: list[GainField], pts: NDArray[np.float64]) -> NDArray[np.float64]:
    total = np.zeros(len(pts))
    for part in parts:
        total += np.asarray(part.power_gain_db(pts), dtype=float)
    return total


@dataclass(frozen=True, eq=False)
class RobotLinks:
    """Received power and PRR between pairs of robots (see the module's formula).

    Parameters
    ----------
    field : GainField
        The environment's static gain field (dB).
    tx_power_dbm : float
        Each robot's transmit power, dBm.
    pl0_db, exponent : float
        Path loss at 1 m [dB] and its exponent.
    noise_floor_dbm : float
        Receiver noise power, dBm.
    frame_bytes : int, default 50
        Frame length, bytes (the PRR is that of whole frames).
    min_distance_m : float, default 0.1
        Distances below this are clamped (far-field law).
    walls : tuple of polygons, default ()
        The map's obstacles, each a tuple of (x, y) vertices [m], for the wall term.
    wall_loss_db : float, default 0
        L_w, the loss per wall crossed [dB]; 0 leaves the budget without a wall term.
    """

    field: GainField
    tx_power_dbm: float
    pl0_db: float
    exponent: float
    noise_floor_dbm: float
    frame_bytes: int = 50
    min_distance_m: float = 0.1
    walls: tuple[tuple[tuple[float, float], ...], ...] = ()
    wall_loss_db: float = 0.0

    def walls_crossed(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.int64]:
        """n_w: obstacle walls the segment a[i]–b[i] [m] crosses, row by row (symmetric in a and b)."""
        return walls_crossed(_as_points(a), _as_points(b), self.walls)

    def power_dbm(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """True received power [dBm] of the links between ``(M, 2)`` positions a and b [m], row by row."""
        pa, pb = _as_points(a), _as_points(b)
        multipath, shadowing = split_multipath(self.field)
        d = np.maximum(np.hypot(*(pa - pb).T), self.min_distance_m)
        nominal = self.tx_power_dbm - path_loss_db(d, pl0_db=self.pl0_db, exponent=self.exponent)
        # each pair of ends summed first: a + b == b + a exactly, so the link is reciprocal bit for bit
        power = (nominal + (_gain_db(multipath, pa) + _gain_db(multipath, pb))
                 + 0.5 * (_gain_db(shadowing, pa) + _gain_db(shadowing, pb)))
        if self.wall_loss_db > 0.0:
            power = power - self.wall_loss_db * self.walls_crossed(pa, pb)
        return power

    def prr(self, a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
        """Packet reception ratio of a frame on each link (a[i], b[i]) (§2.4.1)."""
        return self.prr_at(self.power_dbm(a, b))

    def prr_at(self, power_dbm: ArrayLike) -> NDArray[np.float64]:
        """Packet reception ratio of a frame received at ``power_dbm`` [dBm] (§2.4.1)."""
        return packet_reception_ratio(np.asarray(power_dbm, dtype=float) - self.noise_floor_dbm, self.frame_bytes)
