"""Propagation models of the wireless channel (thesis §2.4.1–§2.4.2).

The received power at a point is the transmit power, minus the distance-dependent
*path loss*, plus two position-dependent random gains:

``P_r(q) = P_t - PL_0 - 10 n log10(d) + S(q) + F(q)``  [dBm]

* :func:`path_loss_db` / :func:`received_power_dbm` -- the nominal power (§2.4.1).
* :class:`ShadowingField` -- ``S``: a spatially correlated log-normal field with an
  exponential autocorrelation ``sigma^2 exp(-delta / d_c)`` (Gudmundson's model), built
  as a sum of random Fourier features drawn from the matching spectrum.
* :class:`MultipathField` -- ``F``: static multipath fading, a complex Gaussian field
  made of many plane waves with random directions and phases. Its power is exponential
  (eq. 2.1), its dB value has the pdf (2.2) and its power autocorrelation is
  ``J0^2(2 pi delta / lambda)``. Optional: a Ricean line-of-sight wave (K factor),
  clustered arrival directions (a few strong reflectors), slow temporal variation
  (moving people) and a directional antenna (dependence on heading).
* :class:`CompositeField` and :class:`NoFading` -- sums of the above, and none;
  :func:`split_multipath` parts a field into its fast (multipath) and slow components.

Every field is *static*: it is a deterministic function of position (and of ``t`` and
``heading`` when those options are on), drawn once from a seeded
:class:`numpy.random.Generator`; evaluating the same points twice gives the same values.
All fields share the :class:`GainField` interface ``power_gain_db(points, t=0.0,
heading=None)``: ``(M, 2)`` positions in metres in, ``M`` gains in dB out. The plane-wave
sums are vectorised over points and waves; phases are formed in float64 and reduced to
``[-pi, pi]`` before float32 trigonometry, so values are accurate to about 1e-5 dB
(except in the deepest nulls) at any distance from the origin, and a point's value does
not depend on the batch it is evaluated in.

Closed forms used as references by the tests and reproductions live here too:
:func:`rayleigh_db_pdf` (eq. 2.2), :func:`rayleigh_db_cdf`, :func:`j0_squared`
(§2.4.2) and :func:`rayleigh_db_autocorrelation` (the same correlation seen in dB).

Examples
--------
>>> import numpy as np
>>> field = MultipathField(0.125, seed=1)
>>> pts = np.array([[0.0, 0.0], [0.3, 0.1]])
>>> bool(np.array_equal(field.power_gain_db(pts), field.power_gain_db(pts)))
True
>>> float(path_loss_db(10.0, pl0_db=40.0, exponent=2.0))
60.0
"""

from __future__ import annotations

import math
from typing import Callable, NamedTuple, Protocol, Sequence, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special

__all__ = [
    "PlaneWaves",
    "SPEED_OF_LIGHT_M_S",
    "CompositeField",
    "GainField",
    "MultipathField",
    "NoFading",
    "ShadowingField",
    "j0_squared",
    "path_loss_db",
    "rayleigh_db_autocorrelation",
    "rayleigh_db_cdf",
    "rayleigh_db_pdf",
    "received_power_dbm",
    "split_multipath",
    "wavelength_m",
]

SPEED_OF_LIGHT_M_S = 299_792_458.0
"""Speed of light in vacuum, m/s."""

_LN10_10 = math.log(10.0) / 10.0
_CHUNK_ELEMENTS = 1 << 16  # points x waves evaluated per block (stays in cache)
_TWO_PI = 2.0 * math.pi
_MIN_POWER = 1e-30  # floor on linear power before taking dB (a perfect null)


# --------------------------------------------------------------------------- helpers


def wavelength_m(frequency_hz: float) -> float:
    """Carrier wavelength ``c / f``.

    Parameters
    ----------
    frequency_hz : float
        Carrier frequency, Hz (> 0).

    Returns
    -------
    float
        Wavelength, metres.

    Examples
    --------
    >>> round(wavelength_m(2.4e9), 4)
    0.1249
    """
    if not (frequency_hz > 0.0 and math.isfinite(frequency_hz)):
        raise ValueError(f"frequency_hz must be positive and finite, got {frequency_hz!r}")
    return SPEED_OF_LIGHT_M_S / frequency_hz


def _as_points(points: ArrayLike) -> NDArray[np.float64]:
    """``(M, 2)`` float array from ``(M, 2)`` or a single ``(2,)`` point."""
    arr = np.asarray(points, dtype=float)
    if arr.ndim == 1 and arr.shape[0] == 2:
        arr = arr.reshape(1, 2)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(f"points must have shape (M, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("points must be finite")
    return arr


def _as_per_point(value: ArrayLike, m: int, name: str) -> NDArray[np.float64]:
    """Broadcast a scalar or ``(M,)`` array to ``(M,)`` floats."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        return np.full(m, float(arr))
    if arr.shape != (m,):
        raise ValueError(f"{name} must be a scalar or have shape ({m},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _check_positive(value: float, name: str) -> float:
    value = float(value)
    if not (value > 0.0 and math.isfinite(value)):
        raise ValueError(f"{name} must be positive and finite, got {value!r}")
    return value


def _check_seed(seed: int | np.random.Generator) -> np.random.Generator:
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, (bool, float)) or not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an int or a numpy Generator, got {seed!r}")
    return np.random.default_rng(int(seed))


def _plane_wave_sums(
    pts: NDArray[np.float64],
    kx: NDArray[np.float64],
    ky: NDArray[np.float64],
    phase: NDArray[np.float64],
    *,
    want_sin: bool = True,
    weights: Callable[[slice], NDArray[np.float32]] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """``sum_i w_mi cos(kx_i x_m + ky_i y_m + phase_i)`` and the same with ``sin``.

    The phases are formed in float64 and reduced to ``[-pi, pi]`` (in whole turns), and
    only then rounded to float32 for the trigonometry and the sums: the error is about
    1e-7 per wave whatever the distance from the origin, and float32 ``cos``/``sin`` are
    an order of magnitude faster than float64 ones. Work is done in blocks of
    ``_CHUNK_ELEMENTS`` points x waves, each point's value independent of the block.
    ``weights(rows)`` may return the ``(len(rows), N)`` float32 amplitude weights.
    """
    m, n = pts.shape[0], kx.size
    tx, ty, tp = kx / _TWO_PI, ky / _TWO_PI, phase / _TWO_PI  # in turns
    re = np.empty(m)
    im = np.empty(m) if want_sin else None
    rows = max(1, min(m, _CHUNK_ELEMENTS // n))
    turns = np.empty((rows, n))
    tmp = np.empty((rows, n))
    ang = np.empty((rows, n), dtype=np.float32)
    trig = np.empty((rows, n), dtype=np.float32)
    for s in range(0, m, rows):
        e = min(m, s + rows)
        k = e - s
        b, t, a, c = turns[:k], tmp[:k], ang[:k], trig[:k]
        np.multiply.outer(pts[s:e, 0], tx, out=b)
        np.multiply.outer(pts[s:e, 1], ty, out=t)
        b += t
        b += tp
        np.rint(b, out=t)
        b -= t  # fractional turns, in [-1/2, 1/2]
        np.multiply(b, _TWO_PI, out=a, casting="same_kind")
        w = None if weights is None else weights(slice(s, e))
        np.cos(a, out=c)
        if w is not None:
            c *= w
        re[s:e] = c.sum(axis=1)
        if im is not None:
            np.sin(a, out=c)
            if w is not None:
                c *= w
            im[s:e] = c.sum(axis=1)
    return re, im


# ------------------------------------------------------------------------ path loss


def path_loss_db(
    distance_m: ArrayLike, *, pl0_db: float = 40.0, exponent: float = 2.5
) -> NDArray[np.float64]:
    """Log-distance path loss ``PL_0 + 10 n log10(d)`` (thesis §2.4.1).

    Parameters
    ----------
    distance_m : array_like
        Transmitter-receiver distance(s) d, metres (> 0).
    pl0_db : float, default 40.0
        Path loss at the 1 m reference distance, dB (about 40 dB at 2.4 GHz).
    exponent : float, default 2.5
        Path loss exponent n (2 in free space, about 2.5 in offices, up to about 4).

    Returns
    -------
    ndarray
        Path loss, dB, with the shape of ``distance_m``.

    Examples
    --------
    >>> path_loss_db([1.0, 10.0, 100.0], pl0_db=40.0, exponent=2.5)
    array([40., 65., 90.])
    """
    d = np.asarray(distance_m, dtype=float)
    if not np.all(np.isfinite(d)) or np.any(d <= 0.0):
        raise ValueError("distance_m must be positive and finite")
    if not math.isfinite(pl0_db):
        raise ValueError(f"pl0_db must be finite, got {pl0_db!r}")
    _check_positive(exponent, "exponent")
    return pl0_db + 10.0 * exponent * np.log10(d)


def received_power_dbm(
    distance_m: ArrayLike,
    *,
    tx_power_dbm: float = 0.0,
    pl0_db: float = 40.0,
    exponent: float = 2.5,
) -> NDArray[np.float64]:
    """Nominal received power ``P_r(d) = P_t - PL_0 - 10 n log10(d)`` (thesis §2.4.1).

    Parameters
    ----------
    distance_m : array_like
        Distance(s), metres (> 0).
    tx_power_dbm : float, default 0.0
        Transmit power P_t, dBm (0 dBm is the CC2420's maximum).
    pl0_db, exponent : float
        As in :func:`path_loss_db`.

    Returns
    -------
    ndarray
        Nominal received power, dBm (no shadowing, no fading).

    Examples
    --------
    >>> round(float(received_power_dbm(4.0, tx_power_dbm=0.0, pl0_db=40.0, exponent=2.0)), 2)
    -52.04
    """
    if not math.isfinite(tx_power_dbm):
        raise ValueError(f"tx_power_dbm must be finite, got {tx_power_dbm!r}")
    return tx_power_dbm - path_loss_db(distance_m, pl0_db=pl0_db, exponent=exponent)


# ----------------------------------------------------------------- closed forms


def rayleigh_db_pdf(y_db: ArrayLike, *, mean_power: float = 1.0) -> NDArray[np.float64]:
    """pdf of the received power in dB under Rayleigh fading (thesis eq. 2.2).

    ``f(y) = ln10 / (10 P_r) exp(y ln10/10 - 10^(y/10) / P_r)``.

    Parameters
    ----------
    y_db : array_like
        Power, dB (relative to the unit of ``mean_power``).
    mean_power : float, default 1.0
        Nominal (mean) linear power P_r, in the same unit.

    Returns
    -------
    ndarray
        Density, 1/dB.

    Examples
    --------
    >>> round(float(rayleigh_db_pdf(0.0)), 4)  # peak at the mean power
    0.0847
    """
    _check_positive(mean_power, "mean_power")
    y = np.asarray(y_db, dtype=float)
    x = np.exp(_LN10_10 * y)
    return _LN10_10 / mean_power * x * np.exp(-x / mean_power)


def rayleigh_db_cdf(y_db: ArrayLike, *, mean_power: float = 1.0) -> NDArray[np.float64]:
    """cdf ``Prob(P < 10^(y/10)) = 1 - exp(-10^(y/10) / P_r)`` (thesis §2.4.2).

    Parameters
    ----------
    y_db : array_like
        Power, dB.
    mean_power : float, default 1.0
        Nominal linear power P_r.

    Returns
    -------
    ndarray
        Probability.
    """
    _check_positive(mean_power, "mean_power")
    y = np.asarray(y_db, dtype=float)
    return -np.expm1(-np.exp(_LN10_10 * y) / mean_power)


def j0_squared(delta_m: ArrayLike, wavelength: float) -> NDArray[np.float64]:
    """Normalised spatial power autocorrelation ``J0^2(2 pi delta / lambda)`` (§2.4.2).

    Its first zero is at ``delta = 0.3827 lambda`` (4.78 cm at 2.4 GHz).

    Parameters
    ----------
    delta_m : array_like
        Separation(s), metres.
    wavelength : float
        Carrier wavelength, metres.

    Returns
    -------
    ndarray
        Correlation coefficient of the linear power, in [0, 1].
    """
    _check_positive(wavelength, "wavelength")
    return special.j0(2.0 * np.pi * np.asarray(delta_m, dtype=float) / wavelength) ** 2


def rayleigh_db_autocorrelation(delta_m: ArrayLike, wavelength: float) -> NDArray[np.float64]:
    """Correlation coefficient of the *dB* power under Rayleigh fading.

    For two unit-mean complex Gaussian amplitudes whose powers have correlation
    coefficient ``r`` (``r = J0^2(2 pi delta / lambda)``), the logarithms of the powers
    have covariance ``Li2(r)`` (the dilogarithm) and variance ``Li2(1) = pi^2 / 6``, so
    the dB series the thesis measures has correlation ``Li2(r) / Li2(1)``: a little
    below ``J0^2`` away from the origin, with the same zeros.

    Parameters
    ----------
    delta_m : array_like
        Separation(s), metres.
    wavelength : float
        Carrier wavelength, metres.

    Returns
    -------
    ndarray
        Correlation coefficient of the power in dB, in [0, 1].
    """
    r = j0_squared(delta_m, wavelength)
    return special.spence(1.0 - r) / (np.pi**2 / 6.0)


# ----------------------------------------------------------------- field interface


@runtime_checkable
class GainField(Protocol):
    """A static random gain over the plane, in dB relative to the nominal power."""

    def power_gain_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Gain at ``(M, 2)`` positions (metres), time ``t`` (s), antenna heading (rad)."""
        ...


class NoFading:
    """The zero field: free-space propagation, no shadowing and no fading.

    Examples
    --------
    >>> NoFading().power_gain_db([[0.0, 0.0], [1.0, 2.0]])
    array([0., 0.])
    """

    def power_gain_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Zeros, dB, one per point."""
        return np.zeros(_as_points(points).shape[0])

    def __repr__(self) -> str:
        return "NoFading()"


class CompositeField:
    """The sum in dB of several fields, e.g. shadowing plus multipath fading.

    Parameters
    ----------
    components : sequence of GainField
        The fields to add; each is evaluated with the same ``points``, ``t`` and
        ``heading``.
    """

    def __init__(self, components: Sequence[GainField]) -> None:
        comps = tuple(components)
        for c in comps:
            if not hasattr(c, "power_gain_db"):
                raise ValueError(f"components must have power_gain_db, got {type(c).__name__}")
        self.components: tuple[GainField, ...] = comps

    def power_gain_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Sum of the components' gains, dB, one per point."""
        pts = _as_points(points)
        total = np.zeros(pts.shape[0])
        for c in self.components:
            # pass heading only when given, so fields without that option also compose
            gain = c.power_gain_db(pts, t=t) if heading is None else c.power_gain_db(pts, t=t, heading=heading)
            total += gain
        return total

    def __repr__(self) -> str:
        return f"CompositeField({list(self.components)!r})"


# ------------------------------------------------------------------------ shadowing


class ShadowingField:
    """Static log-normal shadowing with exponential spatial autocorrelation.

    The dB field is ``S(q) = sigma sqrt(2/N) sum_i cos(k_i . q + phi_i)`` with phases
    ``phi_i`` uniform and wave vectors ``k_i`` drawn i.i.d. from the normalised 2-D
    spectrum of the covariance ``sigma^2 exp(-|delta| / d_c)`` (Gudmundson's exponential
    model, isotropic): uniform directions and magnitudes with cdf
    ``1 - (1 + (d_c |k|)^2)^(-1/2)``, i.e. ``|k| = sqrt((1 - u)^-2 - 1) / d_c``. Then
    ``E[S(q) S(q + delta)] = sigma^2 E[cos(k . delta)] = sigma^2 exp(-|delta| / d_c)``;
    the spatial variance of one realisation is exactly ``sigma^2`` and its marginal is
    close to Gaussian (central limit over ``N`` features). ``d_c`` is the distance at
    which the correlation is ``1/e``.

    Parameters
    ----------
    std_db : float
        Standard deviation sigma of the shadowing, dB (>= 0; 0 gives zeros).
    decorrelation_m : float
        Decorrelation distance d_c, metres (> 0).
    seed : int or numpy.random.Generator
        Source of the random features.
    n_features : int, default 512
        Number N of Fourier features (more: closer to Gaussian and to the exact
        correlation; the error of one realisation's correlation is about 0.7/sqrt(N)).

    Examples
    --------
    >>> s = ShadowingField(4.0, 2.0, seed=3)
    >>> v = s.power_gain_db([[0.0, 0.0], [0.0, 0.0]])
    >>> bool(v[0] == v[1])
    True
    """

    def __init__(
        self,
        std_db: float,
        decorrelation_m: float,
        *,
        seed: int | np.random.Generator,
        n_features: int = 512,
    ) -> None:
        if not (std_db >= 0.0 and math.isfinite(std_db)):
            raise ValueError(f"std_db must be non-negative and finite, got {std_db!r}")
        self.std_db = float(std_db)
        self.decorrelation_m = _check_positive(decorrelation_m, "decorrelation_m")
        if not isinstance(n_features, (int, np.integer)) or n_features < 1:
            raise ValueError(f"n_features must be a positive int, got {n_features!r}")
        self.n_features = int(n_features)
        rng = _check_seed(seed)
        u = rng.random(self.n_features)
        k = np.sqrt((1.0 - u) ** -2 - 1.0) / self.decorrelation_m
        theta = rng.uniform(0.0, 2.0 * np.pi, self.n_features)
        self._kx = k * np.cos(theta)
        self._ky = k * np.sin(theta)
        self._phase = rng.uniform(0.0, 2.0 * np.pi, self.n_features)
        self._scale = self.std_db * math.sqrt(2.0 / self.n_features)

    def correlation(self, delta_m: ArrayLike) -> NDArray[np.float64]:
        """The model's correlation coefficient ``exp(-delta / d_c)``.

        Parameters
        ----------
        delta_m : array_like
            Separation(s), metres (>= 0).
        """
        return np.exp(-np.abs(np.asarray(delta_m, dtype=float)) / self.decorrelation_m)

    def power_gain_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Shadowing gain, dB, at ``(M, 2)`` positions in metres.

        ``t`` and ``heading`` are accepted for interface compatibility; shadowing is
        static and isotropic.
        """
        pts = _as_points(points)
        if self.std_db == 0.0:
            return np.zeros(pts.shape[0])
        out, _ = _plane_wave_sums(pts, self._kx, self._ky, self._phase, want_sin=False)
        out *= self._scale
        return out

    def __repr__(self) -> str:
        return (
            f"ShadowingField(std_db={self.std_db}, decorrelation_m={self.decorrelation_m}, "
            f"n_features={self.n_features})"
        )


# ------------------------------------------------------------------------ multipath


class PlaneWaves(NamedTuple):
    """The scattered plane waves of a multipath field (read-only arrays, one entry a wave)."""

    kx: NDArray[np.float64]
    """wave vector, x component [rad/m]"""
    ky: NDArray[np.float64]
    """wave vector, y component [rad/m]"""
    phase: NDArray[np.float64]
    """phase at the origin and t = 0 [rad]"""
    amplitude: float
    """amplitude of every scattered wave (unit mean power with the line of sight)"""


class MultipathField:
    """Static multipath fading: a complex Gaussian field built from plane waves.

    The complex amplitude at position ``q`` is

    ``h(q) = sqrt(K/(K+1)) e^{j(k u_0 . q + phi_0)}
    + sqrt(1/(K+1)) sqrt(1/N) sum_i a_i e^{j(k u_i . q + phi_i + 2 pi f_i t)}``

    with ``k = 2 pi / lambda``, unit directions ``u_i`` at angles ``theta_i`` and phases
    ``phi_i`` uniform. With ``K = 0`` (Rayleigh) and many waves, ``h`` is close to
    circular complex Gaussian with unit mean power, so the power ``|h|^2`` is exponential
    (eq. 2.1), its dB value has the pdf (2.2), and the complex correlation along any
    direction is ``(1/N) sum_i e^{j k cos(theta_i - psi) delta} ~ J0(k delta)``, giving the
    power autocorrelation ``J0^2(2 pi delta / lambda)`` (§2.4.2). The angles are drawn
    *stratified* (one uniformly in each of ``N`` equal sectors), which keeps the
    marginal uniform but makes one realisation's correlation follow ``J0`` closely.
    Every wave has the same amplitude, so the spatial mean of ``|h|^2`` over a large area
    is exactly 1. With ``K > 0`` a line-of-sight wave of power ``K/(K+1)`` is added and
    the power is Ricean (``2 (K+1) |h|^2`` is noncentral chi-square, 2 degrees of freedom,
    noncentrality ``2K``).

    Parameters
    ----------
    wavelength_m : float
        Carrier wavelength lambda, metres (0.125 m at 2.4 GHz).
    seed : int or numpy.random.Generator
        Source of all random draws (directions, phases, Doppler shifts, cluster
        centres). The same seed gives the same field.
    n_waves : int, default 128
        Number N of scattered plane waves.
    k_factor : float, default 0.0
        Ricean K factor, linear: line-of-sight power over scattered power (0: Rayleigh).
    los_angle_rad : float, optional
        Propagation direction of the line-of-sight wave, radians from the x axis
        (random when omitted).
    n_clusters : int, optional
        If given, the scattered waves arrive in this many clusters (a few strong
        reflectors) instead of uniformly from all directions: each wave's angle is its
        cluster's centre plus a Gaussian deviation of ``cluster_spread_rad``. The
        marginal is still close to Rayleigh, but the field also varies over longer
        distances (each cluster's envelope is slow), so the autocorrelation decays
        more slowly and depends on the direction of travel.
    cluster_spread_rad : float, default 0.2
        Angular standard deviation within a cluster, radians.
    cluster_angles_rad : sequence of float, optional
        Cluster centres, radians from the x axis (random when omitted; the length
        overrides ``n_clusters``).
    doppler_hz : float, default 0.0
        Slow temporal variation (people moving): a fraction ``moving_fraction`` of the
        scattered waves get Doppler shifts ``f_i = doppler_hz cos(beta_i)`` with random
        ``beta_i``. 0 makes the field static in time.
    moving_fraction : float, default 0.25
        Fraction of the scattered waves reflected by moving objects, in [0, 1].
    orientation_depth : float, default 0.0
        Directional antenna: each wave's amplitude is scaled by
        ``(1 + d cos(theta_i + pi - heading)) / sqrt(1 + d^2/2)`` (a cardioid-like
        pattern facing ``heading``; the normalisation keeps the mean power at 1),
        ``d`` in [0, 1). 0 is an omnidirectional antenna and ignores ``heading``.

    Examples
    --------
    >>> import numpy as np
    >>> f = MultipathField(0.125, seed=7)
    >>> g = f.power_gain_db(np.zeros((2, 2)))
    >>> g.shape, bool(g[0] == g[1])
    ((2,), True)
    """

    def __init__(
        self,
        wavelength_m: float,
        *,
        seed: int | np.random.Generator,
        n_waves: int = 128,
        k_factor: float = 0.0,
        los_angle_rad: float | None = None,
        n_clusters: int | None = None,
        cluster_spread_rad: float = 0.2,
        cluster_angles_rad: Sequence[float] | None = None,
        doppler_hz: float = 0.0,
        moving_fraction: float = 0.25,
        orientation_depth: float = 0.0,
    ) -> None:
        self.wavelength_m = _check_positive(wavelength_m, "wavelength_m")
        if not isinstance(n_waves, (int, np.integer)) or n_waves < 1:
            raise ValueError(f"n_waves must be a positive int, got {n_waves!r}")
        self.n_waves = int(n_waves)
        if not (k_factor >= 0.0 and math.isfinite(k_factor)):
            raise ValueError(f"k_factor must be non-negative and finite, got {k_factor!r}")
        self.k_factor = float(k_factor)
        if not (cluster_spread_rad >= 0.0 and math.isfinite(cluster_spread_rad)):
            raise ValueError(
                f"cluster_spread_rad must be non-negative and finite, got {cluster_spread_rad!r}"
            )
        if not (doppler_hz >= 0.0 and math.isfinite(doppler_hz)):
            raise ValueError(f"doppler_hz must be non-negative and finite, got {doppler_hz!r}")
        if not (0.0 <= moving_fraction <= 1.0):
            raise ValueError(f"moving_fraction must be in [0, 1], got {moving_fraction!r}")
        if not (0.0 <= orientation_depth < 1.0):
            raise ValueError(f"orientation_depth must be in [0, 1), got {orientation_depth!r}")
        self.doppler_hz = float(doppler_hz)
        self.moving_fraction = float(moving_fraction)
        self.orientation_depth = float(orientation_depth)
        self.cluster_spread_rad = float(cluster_spread_rad)

        rng = _check_seed(seed)
        n = self.n_waves
        if cluster_angles_rad is not None:
            centres = np.asarray(cluster_angles_rad, dtype=float).reshape(-1)
            if centres.size < 1 or not np.all(np.isfinite(centres)):
                raise ValueError("cluster_angles_rad must be a non-empty sequence of finite angles")
        elif n_clusters is not None:
            if not isinstance(n_clusters, (int, np.integer)) or n_clusters < 1:
                raise ValueError(f"n_clusters must be a positive int, got {n_clusters!r}")
            centres = rng.uniform(0.0, 2.0 * np.pi, int(n_clusters))
        else:
            centres = None
        if centres is None:
            theta = 2.0 * np.pi * (np.arange(n) + rng.random(n)) / n
        else:
            which = np.arange(n) % centres.size
            theta = centres[which] + self.cluster_spread_rad * rng.standard_normal(n)
        self.cluster_angles_rad = None if centres is None else tuple(float(c) for c in centres)
        self._theta = theta
        k = 2.0 * np.pi / self.wavelength_m
        self._kx = k * np.cos(theta)
        self._ky = k * np.sin(theta)
        self._phase = rng.uniform(0.0, 2.0 * np.pi, n)
        moving = rng.random(n) < self.moving_fraction
        self._omega = np.where(
            moving, 2.0 * np.pi * self.doppler_hz * np.cos(rng.uniform(0.0, 2.0 * np.pi, n)), 0.0
        )
        self.los_angle_rad = float(
            rng.uniform(0.0, 2.0 * np.pi) if los_angle_rad is None else los_angle_rad
        )
        if not math.isfinite(self.los_angle_rad):
            raise ValueError(f"los_angle_rad must be finite, got {los_angle_rad!r}")
        self._los_phase = float(rng.uniform(0.0, 2.0 * np.pi))
        self._scatter_amp = math.sqrt(1.0 / ((self.k_factor + 1.0) * n))
        self._los_amp = math.sqrt(self.k_factor / (self.k_factor + 1.0))

    # ------------------------------------------------------------------ evaluation

    @property
    def waves(self) -> PlaneWaves:
        """The scattered waves the field sums, e.g. for an independent float64 evaluation."""
        def frozen(a: NDArray[np.float64]) -> NDArray[np.float64]:
            view = a.view()
            view.flags.writeable = False
            return view

        return PlaneWaves(frozen(self._kx), frozen(self._ky), frozen(self._phase), self._scatter_amp)

    def amplitude(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.complex128]:
        """Complex amplitude ``h`` at ``(M, 2)`` positions (unit mean power).

        Parameters
        ----------
        points : (M, 2) array_like
            Positions, metres.
        t : float, default 0.0
            Time, seconds (matters only when ``doppler_hz > 0``).
        heading : float or (M,) array_like, optional
            Antenna heading, radians (matters only when ``orientation_depth > 0``;
            omitted means 0).

        Returns
        -------
        (M,) complex ndarray
        """
        pts = _as_points(points)
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        m = pts.shape[0]
        directional = self.orientation_depth > 0.0
        head = _as_per_point(0.0 if heading is None else heading, m, "heading") if directional else None
        phase0 = self._phase + self._omega * t if self.doppler_hz > 0.0 else self._phase
        d = self.orientation_depth
        norm = 1.0 / math.sqrt(1.0 + 0.5 * d * d)
        weights = None
        if directional:
            theta32 = (self._theta + np.pi).astype(np.float32)
            head32 = head.astype(np.float32)

            def weights(rows: slice) -> NDArray[np.float32]:
                w = np.cos(theta32[None, :] - head32[rows, None])
                w *= np.float32(d)
                w += np.float32(1.0)
                w *= np.float32(norm)
                return w

        re, im = _plane_wave_sums(pts, self._kx, self._ky, phase0, weights=weights)
        out = re + 1j * im
        out *= self._scatter_amp
        if self.k_factor > 0.0:
            c, sn = math.cos(self.los_angle_rad), math.sin(self.los_angle_rad)
            los_arg = (2.0 * np.pi / self.wavelength_m) * (pts[:, 0] * c + pts[:, 1] * sn)
            los = self._los_amp * np.exp(1j * (los_arg + self._los_phase))
            if directional:
                los = los * (1.0 + d * np.cos(self.los_angle_rad + np.pi - head)) * norm
            out += los
        return out

    def power_gain(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Linear power gain ``|h|^2`` relative to the mean power (mean 1).

        Parameters are as in :meth:`amplitude`.
        """
        h = self.amplitude(points, t=t, heading=heading)
        return h.real**2 + h.imag**2

    def power_gain_db(
        self, points: ArrayLike, t: float = 0.0, heading: ArrayLike | None = None
    ) -> NDArray[np.float64]:
        """Power gain in dB relative to the mean power, ``10 log10 |h|^2``.

        Parameters
        ----------
        points : (M, 2) array_like
            Positions, metres.
        t : float, default 0.0
            Time, seconds (static unless ``doppler_hz > 0``).
        heading : float or (M,) array_like, optional
            Antenna heading, radians (ignored unless ``orientation_depth > 0``).

        Returns
        -------
        (M,) ndarray
            Gain, dB; its pdf is (2.2) with ``P_r = 1`` for Rayleigh fading.
        """
        return 10.0 * np.log10(np.maximum(self.power_gain(points, t=t, heading=heading), _MIN_POWER))

    def __repr__(self) -> str:
        return (
            f"MultipathField(wavelength_m={self.wavelength_m}, n_waves={self.n_waves}, "
            f"k_factor={self.k_factor}, cluster_angles_rad={self.cluster_angles_rad}, "
            f"doppler_hz={self.doppler_hz}, orientation_depth={self.orientation_depth})"
        )


# ------------------------------------------------------------------ fast and slow parts


def split_multipath(field: GainField) -> tuple[list[GainField], list[GainField]]:
    """A field's fast part and slow part: its :class:`MultipathField` components and the others.

    A :class:`CompositeField` is split by component; any other field is one component.
    The slow part is what varies over metres (shadowing); the fast part fades over a
    fraction of a wavelength (§2.4.2).

    Parameters
    ----------
    field : GainField
        The field to split.

    Returns
    -------
    multipath, others : list of GainField
        The multipath components and the remaining ones, each in the field's order (either
        may be empty).

    Examples
    --------
    >>> fast, slow = split_multipath(CompositeField([MultipathField(0.125, seed=1), ShadowingField(6.0, 2.0, seed=2)]))
    >>> [type(p).__name__ for p in fast], [type(p).__name__ for p in slow]
    (['MultipathField'], ['ShadowingField'])
    """
    parts = list(field.components) if isinstance(field, CompositeField) else [field]
    multipath = [p for p in parts if isinstance(p, MultipathField)]
    return multipath, [p for p in parts if not isinstance(p, MultipathField)]
