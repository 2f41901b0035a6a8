"""Selection diversity over a group of antennas: outage closed forms and their correlated versions.

A group in which the best-connected of ``N`` members carries the traffic is in outage when
every member's power is below the threshold (thesis §2.4.2: antenna diversity; §3.2.4: a
lattice of robots as one antenna array). For Rayleigh fading the power of a branch is
exponential with mean ``gamma_bar`` (eq. 2.1), so ``N`` independent branches are all
below ``gamma_th`` with probability

``P_out = (1 - exp(-gamma_th / gamma_bar))^N``   (the proof of Proposition 3.2.1).

Branches closer than the decorrelation distance are not independent: the complex
amplitudes of a Rayleigh field have correlation ``J0(2 pi d / lambda)`` at distance ``d``
(its square is the power correlation of §2.4.2), and :func:`correlated_selection_outage`
draws correlated circular complex Gaussians with that covariance. Log-normal shadowing
(:class:`commflock.radio.channel.ShadowingField`) is Gaussian in dB with covariance
``sigma^2 exp(-d / d_c)``; :func:`shadowing_selection_outage` draws it the same way, and
:func:`composite_selection_outage` adds independent Rayleigh branches on top (a field of
both parts, the branches past the multipath's decorrelation distance).

Examples
--------
>>> round(float(selection_outage(1.0, 1)), 4)   # at the mean power: 1 - 1/e
0.6321
>>> round(float(selection_outage(1.0, 7)), 4)
0.0403
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import special
from scipy.spatial.distance import cdist

__all__ = ["composite_selection_outage", "correlated_selection_outage", "selection_outage",
           "shadowing_selection_outage"]


def selection_outage(threshold: ArrayLike, n: int) -> NDArray[np.float64]:
    """Outage ``(1 - exp(-threshold))^n`` of the best of ``n`` independent Rayleigh branches.

    Parameters
    ----------
    threshold : array_like
        ``gamma_th / gamma_bar``: the threshold over the branches' mean power, linear (>= 0).
    n : int
        Number of branches (>= 1).

    Returns
    -------
    ndarray
        Probability that every branch is below the threshold.
    """
    if n < 1:
        raise ValueError(f"n must be at least 1, got {n!r}")
    x = np.asarray(threshold, dtype=float)
    if np.any(x < 0) or not np.all(np.isfinite(x)):
        raise ValueError("threshold must be finite and non-negative")
    return (-np.expm1(-x)) ** n


def _factor(cov: NDArray[np.float64]) -> NDArray[np.float64]:
    """``L`` with ``L L^T = cov`` for a positive semi-definite ``cov`` (eigenvalues below 0 clipped)."""
    w, v = np.linalg.eigh(cov)
    return v * np.sqrt(np.clip(w, 0.0, None))


def _offsets(offsets_m: ArrayLike) -> NDArray[np.float64]:
    pts = np.asarray(offsets_m, dtype=float).reshape(-1, 2)
    if len(pts) < 1 or not np.all(np.isfinite(pts)):
        raise ValueError("offsets_m must be finite (M, 2) positions, M >= 1")
    return pts


def correlated_selection_outage(threshold: ArrayLike, offsets_m: ArrayLike, wavelength_m: float, *,
                                draws: int = 200_000, seed: int = 0) -> NDArray[np.float64]:
    """Outage of the best of branches at ``offsets_m`` in one Rayleigh field (Monte Carlo).

    The branches' complex amplitudes are circular complex Gaussian with unit variance and
    covariance ``J0(2 pi |p_i - p_j| / lambda)`` (isotropic scattering, §2.4.2); the
    outage is the share of ``draws`` draws in which every ``|h_i|^2`` is below the threshold.
    Its standard error is ``sqrt(P (1 - P) / draws)``.

    Parameters
    ----------
    threshold : array_like
        ``gamma_th / gamma_bar``, linear.
    offsets_m : (M, 2) array_like
        The branches' positions, metres.
    wavelength_m : float
        Carrier wavelength, metres.
    draws : int, default 200000
        Monte Carlo draws.
    seed : int, default 0
        Seed of the draws.

    Returns
    -------
    ndarray
        Outage probability, with the shape of ``threshold``.

    Examples
    --------
    >>> far = [[0.0, 0.0], [100.0, 0.0], [0.0, 100.0]]
    >>> p = correlated_selection_outage(1.0, far, 0.125, draws=100_000, seed=1)
    >>> abs(float(p) - float(selection_outage(1.0, 3))) < 0.005
    True
    """
    pts = _offsets(offsets_m)
    if not wavelength_m > 0:
        raise ValueError(f"wavelength_m must be positive, got {wavelength_m!r}")
    cov = special.j0(2.0 * np.pi * cdist(pts, pts) / wavelength_m)
    lower = _factor(cov)
    rng = np.random.default_rng(seed)
    z = (rng.standard_normal((draws, len(pts))) + 1j * rng.standard_normal((draws, len(pts)))) / np.sqrt(2.0)
    best = np.max(np.abs(z @ lower.T) ** 2, axis=1)
    x = np.asarray(threshold, dtype=float)
    return np.mean(best[:, None] < x.reshape(1, -1), axis=0).reshape(x.shape)


def shadowing_selection_outage(threshold_db: ArrayLike, offsets_m: ArrayLike, std_db: float, decorrelation_m: float,
                               *, draws: int = 200_000, seed: int = 0) -> NDArray[np.float64]:
    """Outage of the best of branches at ``offsets_m`` under log-normal shadowing (Monte Carlo).

    Each branch's shadowing [dB] is Gaussian, mean 0, std ``std_db``, with covariance
    ``std_db^2 exp(-|p_i - p_j| / d_c)`` (Gudmundson's model, as
    :class:`~commflock.radio.channel.ShadowingField` draws it).

    Parameters
    ----------
    threshold_db : array_like
        Threshold over the path-loss mean, dB.
    offsets_m : (M, 2) array_like
        The branches' positions, metres.
    std_db, decorrelation_m : float
        The shadowing's standard deviation [dB] and decorrelation distance [m].
    draws, seed : int
        Monte Carlo draws and their seed.

    Returns
    -------
    ndarray
        Probability that every branch's shadowing is below the threshold.

    Examples
    --------
    >>> p = shadowing_selection_outage(0.0, [[0.0, 0.0], [0.0, 0.0]], 6.0, 2.0, draws=100_000)
    >>> abs(float(p) - 0.5) < 0.01   # two branches in one place are one branch
    True
    """
    best = np.max(_shadowing_db(offsets_m, std_db, decorrelation_m, draws, np.random.default_rng(seed)), axis=1)
    x = np.asarray(threshold_db, dtype=float)
    return np.mean(best[:, None] < x.reshape(1, -1), axis=0).reshape(x.shape)


def _shadowing_db(offsets_m: ArrayLike, std_db: float, decorrelation_m: float, draws: int,
                  rng: np.random.Generator) -> NDArray[np.float64]:
    """``(draws, M)`` shadowing draws [dB] at the branches, covariance ``std_db^2 exp(-d / d_c)``."""
    pts = _offsets(offsets_m)
    if not (std_db > 0 and decorrelation_m > 0):
        raise ValueError("std_db and decorrelation_m must be positive")
    lower = _factor(std_db**2 * np.exp(-cdist(pts, pts) / decorrelation_m))
    return rng.standard_normal((draws, len(pts))) @ lower.T


def composite_selection_outage(threshold_db: ArrayLike, offsets_m: ArrayLike, std_db: float, decorrelation_m: float,
                               *, draws: int = 200_000, seed: int = 0) -> NDArray[np.float64]:
    """Outage of the best of branches under shadowing and Rayleigh fading together (Monte Carlo).

    Each branch's gain [dB] over the path-loss mean is its shadowing, drawn as in
    :func:`shadowing_selection_outage`, plus ``10 log10 |h|^2`` of its own Rayleigh fading
    (``|h|^2`` exponential with unit mean, independent between branches: they stand past
    the multipath's decorrelation distance, and the fast part is independent of the slow).

    The parameters are those of :func:`shadowing_selection_outage`; the result is the
    probability that every branch's gain (both parts) is below the threshold, with the
    shape of ``threshold_db``.

    Examples
    --------
    >>> one = float(composite_selection_outage(0.0, [[0.0, 0.0]], 1e-6, 2.0, draws=200_000, seed=1))
    >>> abs(one - float(selection_outage(1.0, 1))) < 0.005   # no shadowing: one Rayleigh branch
    True
    """
    rng = np.random.default_rng(seed)
    slow = _shadowing_db(offsets_m, std_db, decorrelation_m, draws, rng)
    best = np.max(slow + 10.0 * np.log10(rng.exponential(size=slow.shape)), axis=1)
    x = np.asarray(threshold_db, dtype=float)
    return np.mean(best[:, None] < x.reshape(1, -1), axis=0).reshape(x.shape)
