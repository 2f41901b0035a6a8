"""Jacobians of the formation map and their eigenvalues modulo rigid motions."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.formation.control import formation_map

__all__ = [
    "EigenAnalysis",
    "central_difference_jacobian",
    "complex_step_jacobian",
    "eigen_analysis",
    "formation_jacobian",
    "rigid_motion_basis",
]


def central_difference_jacobian(
    fun: Callable[[NDArray[np.float64]], NDArray[np.float64]], x: ArrayLike, h: float = 1e-6
) -> NDArray[np.float64]:
    """``∂f/∂x`` by central differences, ``(f(x + h e_k) - f(x - h e_k)) / 2h``.

    Raises
    ------
    ValueError
        If ``h`` is not positive.
    """
    if not h > 0:
        raise ValueError(f"h must be > 0, got {h}")
    x0 = np.asarray(x, dtype=float).ravel()
    cols = []
    for k in range(x0.size):
        e = np.zeros_like(x0)
        e[k] = h
        cols.append((np.asarray(fun(x0 + e)).ravel() - np.asarray(fun(x0 - e)).ravel()) / (2 * h))
    return np.column_stack(cols)


def complex_step_jacobian(fun: Callable[[NDArray], NDArray], x: ArrayLike, h: float = 1e-30) -> NDArray[np.float64]:
    """``∂f/∂x`` by complex step, ``Im f(x + i h e_k) / h`` (exact to rounding for analytic f).

    Raises
    ------
    ValueError
        If ``h`` is not positive.
    """
    if not h > 0:
        raise ValueError(f"h must be > 0, got {h}")
    x0 = np.asarray(x, dtype=float).ravel()
    cols = []
    for k in range(x0.size):
        xc = x0.astype(complex)
        xc[k] += 1j * h
        cols.append(np.imag(np.asarray(fun(xc)).ravel()) / h)
    return np.column_stack(cols)


def formation_jacobian(positions: ArrayLike, d: float = 1.0, *, h: float = 1e-6, **params) -> NDArray[np.float64]:
    """Jacobian of :func:`commflock.agents.formation.control.formation_map` at ``positions`` (central differences).

    Parameters
    ----------
    positions : (N, 2) array_like
        Where to linearise, metres.
    d : float
        Inter-agent distance, metres.
    h : float
        Difference step, metres.
    **params
        Passed to :func:`formation_map` (e.g. ``weight``, ``r_max``; not noise).

    Returns
    -------
    (2N, 2N) ndarray
        ``J = df/dx`` in the stacked ordering ``[x_1, y_1, ..., x_N, y_N]``.
    """
    x0 = np.asarray(positions, dtype=float)
    n = len(x0)

    def f(flat: NDArray[np.float64]) -> NDArray[np.float64]:
        return formation_map(flat.reshape(n, 2), d, **params).ravel()

    return central_difference_jacobian(f, x0.ravel(), h)


def rigid_motion_basis(positions: ArrayLike) -> NDArray[np.float64]:
    """Orthonormal infinitesimal rigid motions of a formation, as columns.

    Column 0: translation in x; 1: translation in y; 2: rotation about the centroid
    (counter-clockwise). The three are mutually orthogonal.
    """
    x = np.asarray(positions, dtype=float)
    n = len(x)
    tx = np.tile([1.0, 0.0], n)
    ty = np.tile([0.0, 1.0], n)
    rel = x - x.mean(axis=0)
    rot = np.column_stack([-rel[:, 1], rel[:, 0]]).ravel()
    basis = np.column_stack([tx, ty, rot])
    norms = np.linalg.norm(basis, axis=0)
    norms[norms == 0] = 1.0
    return basis / norms


@dataclass(frozen=True)
class EigenAnalysis:
    """Eigen-structure of a formation Jacobian relative to rigid motions.

    Attributes
    ----------
    eigenvalues : (2N,) complex ndarray
        All eigenvalues, by decreasing modulus.
    unit_eigenvalues : complex ndarray
        Those with ``| |λ| - 1 | <= tol``.
    unit_projections : (U, 3) ndarray
        For each unit eigenvector (normalised), the moduli of its components along
        translation x, translation y and rotation about the centroid. For a repeated
        eigenvalue the individual eigenvectors are arbitrary combinations within the
        eigenspace; :attr:`unit_residuals` and :attr:`rigid_fixed_residuals` are the
        basis-independent statements.
    unit_residuals : (U,) ndarray
        ``||v - P v|| / ||v||`` with ``P`` the projector onto the rigid motions: 0 means the
        eigenvector is a rigid motion.
    rigid_fixed_residuals : (3,) ndarray
        ``||J b - b||`` for the three rigid motions ``b`` (0: a fixed direction, eigenvalue 1).
    unit_space_dim : int
        Dimension of the span of the unit eigenvectors (numerical rank).
    geometric_multiplicity_one : int
        ``dim ker(J - I)`` (numerical, singular values below ``tol``).
    largest_other_modulus : float
        Largest ``|λ|`` among the non-unit eigenvalues: the asymptotic contraction
        factor of the relative positions per iteration.
    """

    eigenvalues: NDArray[np.complex128]
    unit_eigenvalues: NDArray[np.complex128]
    unit_projections: NDArray[np.float64]
    unit_residuals: NDArray[np.float64]
    rigid_fixed_residuals: NDArray[np.float64]
    unit_space_dim: int
    geometric_multiplicity_one: int
    largest_other_modulus: float

    def summary(self) -> dict[str, object]:
        """JSON-friendly summary."""
        mod = np.abs(self.eigenvalues)
        return {
            "n_eigenvalues": int(len(self.eigenvalues)),
            "n_unit": int(len(self.unit_eigenvalues)),
            "unit_eigenvalues": [[float(z.real), float(z.imag)] for z in self.unit_eigenvalues],
            "unit_space_dim": self.unit_space_dim,
            "geometric_multiplicity_of_1": self.geometric_multiplicity_one,
            "unit_projections_tx_ty_rot": self.unit_projections.round(6).tolist(),
            "unit_residual_max": float(self.unit_residuals.max(initial=0.0)),
            "rigid_fixed_residuals_tx_ty_rot": self.rigid_fixed_residuals.tolist(),
            "largest_other_modulus": self.largest_other_modulus,
            "max_modulus": float(mod.max()),
            "moduli": mod.round(10).tolist(),
        }


def eigen_analysis(jacobian: ArrayLike, positions: ArrayLike, tol: float = 1e-6) -> EigenAnalysis:
    """Eigenvalues of ``J`` and the relation of its unit-modulus eigenvectors to rigid motions.

    Parameters
    ----------
    jacobian : (2N, 2N) array_like
        ``df/dx`` at ``positions``.
    positions : (N, 2) array_like
        The formation, metres.
    tol : float
        Tolerance on ``| |λ| - 1 |`` and on singular values.

    Raises
    ------
    ValueError
        If the shapes do not match.
    """
    J = np.asarray(jacobian, dtype=float)
    x = np.asarray(positions, dtype=float)
    if J.shape != (2 * len(x), 2 * len(x)):
        raise ValueError(f"jacobian must be ({2 * len(x)}, {2 * len(x)}), got {J.shape}")
    lam, vec = np.linalg.eig(J)
    order = np.argsort(-np.abs(lam), kind="stable")
    lam, vec = lam[order], vec[:, order]
    unit = np.abs(np.abs(lam) - 1.0) <= tol
    basis = rigid_motion_basis(x)
    projector = basis @ basis.T
    uvec = vec[:, unit]
    uvec = uvec / np.linalg.norm(uvec, axis=0)
    proj = np.abs(basis.T @ uvec).T if uvec.size else np.zeros((0, 3))
    resid = np.linalg.norm(uvec - projector @ uvec, axis=0) if uvec.size else np.zeros(0)
    if uvec.size:
        sv_unit = np.linalg.svd(np.hstack([uvec.real, uvec.imag]), compute_uv=False)
        unit_dim = int(np.sum(sv_unit > 1e-6 * sv_unit[0]))
    else:
        unit_dim = 0
    sv = np.linalg.svd(J - np.eye(len(J)), compute_uv=False)
    geo = int(np.sum(sv <= tol))
    fixed = np.linalg.norm(J @ basis - basis, axis=0)
    other = np.abs(lam[~unit])
    return EigenAnalysis(
        eigenvalues=lam,
        unit_eigenvalues=lam[unit],
        unit_projections=proj,
        unit_residuals=resid,
        rigid_fixed_residuals=fixed,
        unit_space_dim=unit_dim,
        geometric_multiplicity_one=geo,
        largest_other_modulus=float(other.max()) if other.size else 0.0,
    )
