"""How many RSS samples to take, and where, to gain G dB over the nominal level (thesis §3.2).

Problem A (§3.2.1): the number N of independent samples that reach a gain of G dB with
probability P, in closed form for Rayleigh fading (Proposition 3.2.1) and estimated from
measured samples of an environment (§3.2.3). Problem B: where to put N samples spaced at
least Δ apart inside a disc — on a circle (Proposition 3.2.2) or on a hexagonal lattice
(Proposition 3.2.3, eq. 3.2).

The reference level
-------------------
Proposition 3.2.1 measures the gain against the *nominal* power P_r, the mean of the
linear (exponentially distributed) power. The empirical estimator of §3.2.3 measures it
against the *local average*; here that is the arithmetic mean of the dB readings (the
thesis averages dBm readings, §2.4.3), which for Rayleigh fading lies
``RAYLEIGH_DB_MEAN_OFFSET_DB`` ≈ −2.51 dB below P_r. This choice is what makes the
thesis's own figures consistent: with it, 9 independent Rayleigh samples beat the local
average by 3 dB with probability ≈ 0.97 and reach at least the local average with
probability ≈ 0.9995 (the thesis: 95 % and "greater than 99.9 %"), whereas against the
linear mean the same 9 samples give 0.73 and 0.984. Pass ``local_average_db`` (e.g.
``local_average(samples, scale="linear")``) to use another reference.
"""

from __future__ import annotations

import math
import operator
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "RAYLEIGH_DB_MEAN_OFFSET_DB",
    "probability_of_gain",
    "samples_needed",
    "circle_radius",
    "circle_points",
    "hex_lattice_radius",
    "hex_lattice_min_radius",
    "hex_lattice_points",
    "local_average",
    "GainCdf",
    "empirical_gain_cdf",
    "empirical_samples_needed",
]

#: Mean of 10·log10 of a unit-mean exponential power, dB: −10·γ/ln 10 (γ: Euler's constant).
#: The dB-averaged local level of Rayleigh fading sits this far from the nominal power.
RAYLEIGH_DB_MEAN_OFFSET_DB: float = -10.0 * float(np.euler_gamma) / math.log(10.0)


# --------------------------------------------------------------------------- validation


def _count(name: str, value: object, *, minimum: int = 1) -> int:
    if isinstance(value, bool):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    try:
        n = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ValueError(f"{name} must be an integer, got {value!r}") from None
    if n < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {n}")
    return n


def _positive(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return x


def _probability(name: str, value: float) -> float:
    p = float(value)
    if not 0.0 < p < 1.0:
        raise ValueError(f"{name} must lie strictly between 0 and 1, got {value!r}")
    return p


def _finite(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return x


def _smallest_n(miss: float, probability: float, what: str) -> int:
    """Smallest integer N >= 1 with 1 - miss**N >= probability, for 0 <= miss < 1."""
    if miss <= 0.0:
        return 1
    if miss >= 1.0:
        raise ValueError(f"{what}: no number of samples reaches it")
    estimate = math.log1p(-probability) / math.log(miss)
    if not math.isfinite(estimate) or estimate > 2**62:
        raise ValueError(f"{what}: needs more than 2**62 samples")
    n = max(1, math.ceil(estimate))
    # ceil() of a float quotient can overshoot by one; settle on the exact criterion.
    while n > 1 and 1.0 - miss ** (n - 1) >= probability:
        n -= 1
    while 1.0 - miss**n < probability:
        n += 1
    return n


# --------------------------------------------------------------------------- Problem A


def _rayleigh_miss(gain_db: ArrayLike) -> NDArray[np.float64]:
    """Prob(one exponential sample < 10**(G/10) · P_r) = 1 - exp(-10**(G/10))."""
    return -np.expm1(-np.power(10.0, np.asarray(gain_db, dtype=float) / 10.0))


def probability_of_gain(gain_db: ArrayLike, n: ArrayLike) -> NDArray[np.float64] | float:
    """Probability that the best of N independent Rayleigh samples beats P_r by G dB.

    The closed form in the proof of Proposition 3.2.1:
    ``Prob(G) = 1 - [1 - exp(-10**(G/10))]**N``, the gain measured against the nominal
    (linear mean) power P_r. Broadcasts over ``gain_db`` and ``n``.

    Parameters
    ----------
    gain_db : array_like
        Gain G over the nominal power, dB (any real value).
    n : array_like
        Number of independent samples N, >= 0 (real values allowed, for plotting).

    Returns
    -------
    float or ndarray
        The probability, in [0, 1]; a float when both inputs are scalars.

    Examples
    --------
    >>> round(probability_of_gain(3.0, 21), 4)
    0.9535
    """
    n_arr = np.asarray(n, dtype=float)
    if np.any(~np.isfinite(n_arr)) or np.any(n_arr < 0):
        raise ValueError(f"n must be finite and >= 0, got {n!r}")
    g = np.asarray(gain_db, dtype=float)
    if np.any(np.isnan(g)):
        raise ValueError(f"gain_db must not be NaN, got {gain_db!r}")
    out = -np.expm1(n_arr * np.log(_rayleigh_miss(g)))
    return float(out) if out.ndim == 0 else out


def samples_needed(gain_db: float, probability: float) -> int:
    """Independent Rayleigh samples needed to gain G dB with probability P (Prop. 3.2.1).

    ``N = ln(1 - P) / ln(1 - exp(-10**(G/10)))``, rounded up to the smallest whole N whose
    ``probability_of_gain(G, N)`` reaches P. The gain is measured against the nominal
    (linear mean) power; see the module notes for the dB-averaged local level.

    Parameters
    ----------
    gain_db : float
        Required gain G over the nominal power, dB.
    probability : float
        Required probability P, strictly between 0 and 1.

    Returns
    -------
    int
        N >= 1.

    Examples
    --------
    >>> samples_needed(3.0, 0.95)
    21
    >>> samples_needed(3.0 + RAYLEIGH_DB_MEAN_OFFSET_DB, 0.95)  # against the dB mean
    8
    """
    g = _finite("gain_db", gain_db)
    p = _probability("probability", probability)
    miss = float(_rayleigh_miss(g))
    return _smallest_n(miss, p, f"gain_db={g}")


# --------------------------------------------------------------------------- Problem B


def circle_radius(n: int, spacing: float) -> float:
    """Smallest radius of a circle holding N samples spaced at least Δ (Prop. 3.2.2).

    ``r = Δ / (√2 · √(1 - cos(2π/N)))``, evaluated as the equal ``Δ / (2 sin(π/N))``:
    the chord between neighbouring samples is exactly Δ. One sample needs no circle.

    Parameters
    ----------
    n : int
        Number of samples N >= 1.
    spacing : float
        Minimum distance Δ between samples, metres.

    Returns
    -------
    float
        Radius, metres (0 for N = 1).

    Examples
    --------
    >>> round(circle_radius(9, 0.05), 4)
    0.0731
    """
    n = _count("n", n)
    d = _positive("spacing", spacing)
    if n == 1:
        return 0.0
    return d / (2.0 * math.sin(math.pi / n))


def circle_points(
    n: int,
    radius: float,
    *,
    center: ArrayLike = (0.0, 0.0),
    start_angle: float = 0.0,
    clockwise: bool = False,
) -> NDArray[np.float64]:
    """N points evenly spaced on a circle, in order around it.

    Parameters
    ----------
    n : int
        Number of points N >= 1.
    radius : float
        Circle radius, metres (>= 0).
    center : (2,) array_like, optional
        Circle centre, metres.
    start_angle : float, optional
        Angle of the first point from the x axis, radians.
    clockwise : bool, optional
        Go around clockwise instead of counter-clockwise.

    Returns
    -------
    (N, 2) ndarray
        The points, metres.

    Examples
    --------
    >>> circle_points(4, 1.0).round(12) + 0.0
    array([[ 1.,  0.],
           [ 0.,  1.],
           [-1.,  0.],
           [ 0., -1.]])
    """
    n = _count("n", n)
    r = float(radius)
    if not math.isfinite(r) or r < 0.0:
        raise ValueError(f"radius must be finite and >= 0, got {radius!r}")
    c = np.asarray(center, dtype=float).reshape(2)
    step = -2.0 * math.pi / n if clockwise else 2.0 * math.pi / n
    angles = float(start_angle) + step * np.arange(n)
    return c + r * np.column_stack([np.cos(angles), np.sin(angles)])


def hex_lattice_radius(n: int, spacing: float) -> float:
    """Radius within which a hexagonal lattice has at least N vertices (Prop. 3.2.3).

    Eq. (3.2): ``r = [√(√3 (N + 1) / (2π)) + 1/√3] · Δ``. A sufficient radius, valid for
    any placement of the lattice; :func:`hex_lattice_min_radius` gives the exact one for
    the lattice centred on the origin.

    Parameters
    ----------
    n : int
        Number of vertices N >= 1.
    spacing : float
        Vertex distance Δ, metres.

    Returns
    -------
    float
        Radius, metres.

    Examples
    --------
    >>> round(hex_lattice_radius(9, 0.0475), 4)
    0.1063
    """
    n = _count("n", n)
    d = _positive("spacing", spacing)
    return (math.sqrt(math.sqrt(3.0) * (n + 1) / (2.0 * math.pi)) + 1.0 / math.sqrt(3.0)) * d


def hex_lattice_points(radius: float, spacing: float) -> NDArray[np.float64]:
    """Vertices of the hexagonal lattice of §3.2.2 within a disc centred on the origin.

    The lattice ``{Δ (k + a, ℓ √3/2) : a = ½ mod(ℓ, 2); k, ℓ ∈ ℤ}``, which has a vertex at
    the origin and lines parallel to the x axis. Points on the circle are included (with a
    relative tolerance of 1e-12).

    Parameters
    ----------
    radius : float
        Disc radius, metres (>= 0).
    spacing : float
        Vertex distance Δ, metres.

    Returns
    -------
    (M, 2) ndarray
        The vertices, metres, line by line (increasing y), each line by increasing x.

    Examples
    --------
    >>> len(hex_lattice_points(1.0, 1.0))
    7
    """
    r = float(radius)
    if not math.isfinite(r) or r < 0.0:
        raise ValueError(f"radius must be finite and >= 0, got {radius!r}")
    d = _positive("spacing", spacing)
    reach = r * (1.0 + 1e-12) + 1e-15 * d
    h = d * math.sqrt(3.0) / 2.0
    rows = []
    l_max = int(math.floor(reach / h))
    for ell in range(-l_max, l_max + 1):
        y = ell * h
        half = math.sqrt(max(reach * reach - y * y, 0.0))
        a = 0.5 if ell % 2 else 0.0
        k = np.arange(math.floor(-half / d - a) - 1, math.ceil(half / d - a) + 2)
        x = d * (k + a)
        x = x[np.hypot(x, y) <= reach]
        rows.append(np.column_stack([x, np.full(x.shape, y)]))
    return np.concatenate(rows) if rows else np.empty((0, 2))


def hex_lattice_min_radius(n: int, spacing: float) -> float:
    """Smallest radius of an origin-centred disc holding at least N lattice vertices.

    The exact counterpart of :func:`hex_lattice_radius` for the lattice of
    :func:`hex_lattice_points` (whose vertex sits on the origin); never larger than eq. (3.2).

    Parameters
    ----------
    n : int
        Number of vertices N >= 1.
    spacing : float
        Vertex distance Δ, metres.

    Returns
    -------
    float
        Radius, metres: the distance of the N-th nearest vertex from the origin.

    Examples
    --------
    >>> hex_lattice_min_radius(7, 1.0)
    1.0
    """
    n = _count("n", n)
    d = _positive("spacing", spacing)
    pts = hex_lattice_points(hex_lattice_radius(n, d), d)
    return float(np.sort(np.hypot(pts[:, 0], pts[:, 1]))[n - 1])


# --------------------------------------------------------------------------- §3.2.3


def _samples_db(samples_db: ArrayLike) -> NDArray[np.float64]:
    s = np.asarray(samples_db, dtype=float).ravel()
    if s.size == 0:
        raise ValueError("samples_db must hold at least one sample")
    if not np.all(np.isfinite(s)):
        raise ValueError("samples_db must be finite (leave out readings without a link)")
    return s


def local_average(samples_db: ArrayLike, *, scale: Literal["db", "linear"] = "db") -> float:
    """The local average of RSS samples, dB.

    Parameters
    ----------
    samples_db : array_like
        RSS samples, dB or dBm.
    scale : {"db", "linear"}, optional
        ``"db"`` (default, the thesis's local average): the mean of the dB values.
        ``"linear"``: the mean of the linear power, back in dB.

    Returns
    -------
    float
        The local average, in the unit of the samples.

    Examples
    --------
    >>> local_average([-60.0, -70.0])
    -65.0
    >>> round(local_average([-60.0, -70.0], scale="linear"), 2)
    -62.6
    """
    s = _samples_db(samples_db)
    if scale == "db":
        return float(np.mean(s))
    if scale == "linear":
        top = float(np.max(s))
        return top + 10.0 * math.log10(float(np.mean(np.power(10.0, (s - top) / 10.0))))
    raise ValueError(f"scale must be 'db' or 'linear', got {scale!r}")


@dataclass(frozen=True, eq=False)
class GainCdf:
    """The empirical cdf Ĉ of the gain of one sample over the local average (§3.2.3).

    Attributes
    ----------
    gains_db : ndarray
        The samples' gains over the local average, dB, sorted ascending (read-only).
    local_average_db : float
        The reference level the gains are measured against, in the unit of the samples.
    """

    gains_db: NDArray[np.float64]
    local_average_db: float

    def __call__(self, gain_db: ArrayLike) -> NDArray[np.float64] | float:
        """Ĉ(G): the fraction of samples whose gain is below G dB. Broadcasts over G."""
        g = np.asarray(gain_db, dtype=float)
        out = np.searchsorted(self.gains_db, g, side="left") / self.gains_db.size
        return float(out) if out.ndim == 0 else out

    def probability(self, gain_db: ArrayLike, n: ArrayLike) -> NDArray[np.float64] | float:
        """``Prob(G, N) = 1 - Ĉ(G)**N``: at least one of N samples gains G dB (§3.2.3)."""
        n_arr = np.asarray(n, dtype=float)
        if np.any(~np.isfinite(n_arr)) or np.any(n_arr < 0):
            raise ValueError(f"n must be finite and >= 0, got {n!r}")
        out = 1.0 - np.power(np.asarray(self(gain_db), dtype=float), n_arr)
        return float(out) if out.ndim == 0 else out

    def samples_needed(self, gain_db: float, probability: float) -> int:
        """Smallest N with ``Prob(G, N) >= P``; ValueError when no sample reaches G."""
        g = _finite("gain_db", gain_db)
        p = _probability("probability", probability)
        return _smallest_n(float(self(g)), p, f"gain_db={g} (no sample in samples_db reaches it)")


def empirical_gain_cdf(samples_db: ArrayLike, *, local_average_db: float | None = None) -> GainCdf:
    """Estimate the cdf of the gain over the local average from RSS samples (§3.2.3).

    The samples should be independent: taken farther apart than the environment's
    decorrelation distance (10 cm in the thesis's lab, 15 cm in its corridor).

    Parameters
    ----------
    samples_db : array_like
        RSS samples of one environment, dB or dBm (readings without a link left out).
    local_average_db : float, optional
        The reference level, in the unit of the samples. Default: the mean of the dB
        samples, the thesis's local average (see the module notes).

    Returns
    -------
    GainCdf
        Ĉ, callable on gains in dB, with ``probability(G, N)`` and ``samples_needed(G, P)``.

    Examples
    --------
    >>> cdf = empirical_gain_cdf([-62.0, -60.0, -58.0])
    >>> cdf(0.0), cdf(2.0), cdf(2.5)
    (0.3333333333333333, 0.6666666666666666, 1.0)
    """
    s = _samples_db(samples_db)
    ref = local_average(s) if local_average_db is None else _finite("local_average_db", local_average_db)
    gains = np.sort(s - ref)
    gains.setflags(write=False)
    return GainCdf(gains, ref)


def empirical_samples_needed(
    samples_db: ArrayLike,
    gain_db: float,
    probability: float,
    *,
    local_average_db: float | None = None,
) -> int:
    """Samples needed to gain G dB over the local average with probability P (§3.2.3).

    The smallest N with ``1 - Ĉ(G)**N >= P``, Ĉ estimated by :func:`empirical_gain_cdf`.

    Parameters
    ----------
    samples_db : array_like
        Independent RSS samples of the environment, dB or dBm.
    gain_db : float
        Required gain G over the local average, dB.
    probability : float
        Required probability P, strictly between 0 and 1.
    local_average_db : float, optional
        The reference level; default the mean of the dB samples.

    Returns
    -------
    int
        N >= 1. ValueError when no sample reaches the gain (the estimate has no answer).

    Examples
    --------
    >>> empirical_samples_needed([-62.0, -60.0, -58.0], 1.0, 0.95)
    8
    """
    return empirical_gain_cdf(samples_db, local_average_db=local_average_db).samples_needed(
        gain_db, probability
    )
