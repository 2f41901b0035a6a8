"""The centre agent's step field around its lattice site and the radius it contracts within (Fig. 4.12)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.analysis.formation_stability.formations import six_neighbours
from commflock.agents.formation.control import formation_step

__all__ = ["centre_agent_field", "contraction_radius"]


def centre_agent_field(
    points: ArrayLike, d: float = 1.0, neighbours: ArrayLike | None = None
) -> NDArray[np.float64]:
    """One-step control ``u_7(q_7)`` of a perturbed centre agent, all others fixed (Fig. 4.12).

    Parameters
    ----------
    points : (G, 2) array_like
        Trial positions ``q_7`` of the centre agent, metres.
    d : float
        Inter-agent distance, metres.
    neighbours : (M, 2) array_like, optional
        The fixed agents; default :func:`six_neighbours` (the thesis's simplification,
        valid for ``|q_7| < d/√3``). Pass a larger patch minus its centre for the field in
        the full lattice.

    Returns
    -------
    (G, 2) ndarray
        ``u_7 = q_7' - q_7``, metres (``φ ≡ 1``).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    nbrs = six_neighbours(d) if neighbours is None else np.asarray(neighbours, dtype=float)
    return np.array([formation_step(p, nbrs, d).control for p in pts]).reshape(-1, 2)


def contraction_radius(
    theta: float,
    d: float = 1.0,
    neighbours: ArrayLike | None = None,
    *,
    r_max: float = 1.0,
    samples: int = 400,
) -> float:
    """Smallest ``r`` along direction ``theta`` where one step no longer contracts ``|q_7|``.

    Scans ``q_7 = r (cos θ, sin θ)`` for ``r`` in ``(0, r_max·d]`` and returns the first
    ``r`` (metres) with ``|q_7 + u_7| >= |q_7|``, or ``inf`` if every sample contracts.

    Raises
    ------
    ValueError
        If ``samples`` < 2 or ``r_max`` is not positive.
    """
    if samples < 2:
        raise ValueError(f"samples must be >= 2, got {samples}")
    if not r_max > 0:
        raise ValueError(f"r_max must be > 0, got {r_max}")
    rs = np.linspace(r_max * d / samples, r_max * d, samples)
    e = np.array([np.cos(theta), np.sin(theta)])
    q = rs[:, None] * e
    u = centre_agent_field(q, d, neighbours)
    after = np.hypot(*(q + u).T)
    bad = np.flatnonzero(after >= rs * (1 - 1e-12))
    return float(rs[bad[0]]) if bad.size else float("inf")
