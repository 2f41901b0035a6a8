"""Stability analysis of Voronoi formation control (thesis §4.4.3–§4.4.4).

* The formations studied: ``x*`` of Theorem 4.4.2 (Fig. 4.11b), hexagonal patches
  (Fig. 4.13), the 29-agent formation of Fig. 4.14.
* The closed-loop map (4.12) written out with the vertex formula (4.13), as the thesis
  prints it and with its three misprints corrected — an independent closed form of
  :func:`commflock.agents.formation.control.formation_map` at ``x*``, differentiable by complex step.
* The Jacobian of the map at a formation, its eigenvalues, and how the unit-modulus
  eigenvectors relate to rigid motions (translations, rotation about the centroid).
* The one-step field of a perturbed centre agent (Fig. 4.12) and the single-agent
  perturbation a formation attenuates (Fig. 4.13), by simulation and bisection.

Positions are ``(N, 2)`` arrays in metres; the stacked state of §4.4.1 is
``x = [x_1, y_1, ..., x_N, y_N]``.

Findings (d = 1; see ``orchestrator/experiments/reproductions/formation.py``)
----------------------------------------------------------------
* ``x*`` is a fixed point of :func:`~commflock.agents.formation.control.formation_map`; near it the map
  equals (4.12) with three vertex triples corrected (as printed, agents 3, 4 and 9 would
  move at ``x*``).
* The Jacobian at ``x*`` has *three* unit eigenvalues, spanning exactly the translations
  in x and y and the rotation about the centroid (the thesis reports two, "rotations");
  every other eigenvalue has modulus at most 0.891.
* A displaced middle agent of the 19-agent patch is attenuated up to about ``d/√3``
  (0.575–0.5875 d, towards a Voronoi vertex) under the literal Algorithm 3, as in the
  thesis (0.57 d), and up to about ``d`` under the extended rule table; beyond that the
  patch settles into a distorted shape that keeps drifting although ``φ ≡ 1``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from commflock.agents.formation.control import formation_map, formation_step, hexagonal_lattice_defects

__all__ = [
    "CORRECTED_TRIPLES",
    "PRINTED_TRIPLES",
    "EigenAnalysis",
    "PerturbationOutcome",
    "centre_agent_field",
    "central_difference_jacobian",
    "closed_form_map",
    "complex_step_jacobian",
    "contraction_radius",
    "eigen_analysis",
    "fig_4_11_formations",
    "formation_jacobian",
    "hexagonal_patch",
    "largest_attenuated_perturbation",
    "rigid_alignment",
    "rigid_motion_basis",
    "rows_formation",
    "run_perturbation",
    "six_neighbours",
    "thesis_vertex",
    "thesis_x_star",
]

SQRT3 = float(np.sqrt(3.0))


# --------------------------------------------------------------------------- formations


def thesis_x_star(d: float = 1.0) -> NDArray[np.float64]:
    """The 10-agent formation ``x*`` of Theorem 4.4.2 (Fig. 4.11b), agents 1..10 as rows.

    ``x* = ½ (1, √3, 3, √3, 5, √3, 0, 0, 2, 0, 4, 0, 6, 0, 1, -√3, 3, -√3, 5, -√3)``, in
    units of ``d`` (the proof uses ``d = 1``).
    """
    flat = 0.5 * np.array(
        [1, SQRT3, 3, SQRT3, 5, SQRT3, 0, 0, 2, 0, 4, 0, 6, 0, 1, -SQRT3, 3, -SQRT3, 5, -SQRT3]
    )
    return d * flat.reshape(10, 2)


def rows_formation(counts: Sequence[int], d: float = 1.0) -> NDArray[np.float64]:
    """A hexagonal-lattice formation given by the number of agents in each row.

    Rows are ``d·√3/2`` apart, top row first, each centred on ``x = 0`` (so rows whose
    counts differ by one interlock). ``(3, 4, 3)`` is ``x*`` up to translation, ``(5, 6,
    7, 6, 5)`` the 29 agents of Fig. 4.14.

    Raises
    ------
    ValueError
        If a count is below 1 or ``d`` is not positive.
    """
    if not d > 0:
        raise ValueError(f"d must be > 0, got {d}")
    if any(c < 1 for c in counts):
        raise ValueError(f"counts must be >= 1, got {list(counts)}")
    rows = []
    for r, c in enumerate(counts):
        xs = (np.arange(c) - (c - 1) / 2.0) * d
        rows.append(np.column_stack([xs, np.full(c, -r * d * SQRT3 / 2.0)]))
    return np.vstack(rows)


def hexagonal_patch(rings: int, d: float = 1.0) -> NDArray[np.float64]:
    """A hexagon of the lattice: the centre agent (row 0) and ``rings`` rings around it.

    ``1 + 3 rings (rings + 1)`` agents (7, 19, 37, ...); agent 0 is the centre at the
    origin. For ``rings >= 1`` it is a hexagonal lattice formation (Definition 5).

    Raises
    ------
    ValueError
        If ``rings`` is negative or ``d`` not positive.
    """
    if rings < 0:
        raise ValueError(f"rings must be >= 0, got {rings}")
    if not d > 0:
        raise ValueError(f"d must be > 0, got {d}")
    a = np.array([1.0, 0.0])
    b = np.array([0.5, SQRT3 / 2.0])
    pts = []
    for i in range(-rings, rings + 1):
        for j in range(-rings, rings + 1):
            if max(abs(i), abs(j), abs(i + j)) <= rings:
                pts.append(i * a + j * b)
    pts_arr = np.array(pts) * d
    order = np.lexsort((np.arctan2(pts_arr[:, 1], pts_arr[:, 0]), np.round(np.hypot(*pts_arr.T), 9)))
    return pts_arr[order]


def fig_4_11_formations(d: float = 1.0) -> dict[str, NDArray[np.float64]]:
    """Our reconstruction of the three formations of Fig. 4.11 (the picture is not in the text).

    ``"a"``: the hexagon of seven agents, rows ``(2, 3, 2)``; ``"b"``: ``x*`` of Theorem 4.4.2
    (rows ``(3, 4, 3)``); ``"c"``: rows ``(1, 2, 3, 2)`` — formation ``a`` with one agent on
    top, which has only two neighbours, the reason the caption gives for ``c`` failing
    Definition 5 (every other agent of ``c`` has 3, 4 or 6 neighbours at ``d``).
    """
    return {
        "a": rows_formation((2, 3, 2), d),
        "b": thesis_x_star(d),
        "c": rows_formation((1, 2, 3, 2), d),
    }


def six_neighbours(d: float = 1.0) -> NDArray[np.float64]:
    """The six neighbours ``q_1..q_6`` of the perturbed centre agent of Fig. 4.12.

    ``q1 = -q4 = (1, 0)``, ``q2 = -q5 = ½(1, √3)``, ``q3 = -q6 = ½(-1, √3)``, times ``d``.
    """
    q = np.array([[1.0, 0.0], [0.5, SQRT3 / 2.0], [-0.5, SQRT3 / 2.0]])
    return d * np.vstack([q, -q])


# ------------------------------------------------------------- closed form (4.12)-(4.13)

# Vertex triples (k, i, j) of eq. (4.12), 1-based; a negative index is a mirror agent
# (the bar of the thesis): -i is M_d(i, k), agent i mirrored in agent k.
PRINTED_TRIPLES: tuple[tuple[tuple[int, int, int], ...], ...] = (
    ((1, 2, 5), (1, 4, 5), (1, 2, -4), (1, 4, -2), (1, -2, -5), (1, -5, -4)),
    ((2, 1, 5), (2, 5, 6), (2, 3, 6), (2, 1, -6), (2, 3, -5), (2, -5, -6)),
    ((3, 2, 6), (1, 6, 7), (3, 2, -7), (3, -2, 7), (3, -6, -7), (3, -2, -6)),
    ((4, 1, 5), (4, 5, 8), (4, 1, -8), (4, -1, -8), (4, -1, -5), (4, -5, -8)),
    ((5, 1, 2), (5, 2, 6), (5, 6, 9), (5, 8, 9), (5, 4, 8), (5, 1, 4)),
    ((6, 2, 3), (6, 3, 7), (6, 7, 10), (6, 9, 10), (6, 5, 9), (6, 2, 5)),
    ((7, 3, 6), (7, 6, 10), (7, 3, -10), (7, -3, 10), (7, -3, -6), (7, -6, -10)),
    ((8, 4, 5), (8, 5, 9), (8, 4, -9), (8, -4, 9), (8, -4, -5), (8, -5, -9)),
    ((9, 5, 8), (9, 5, 6), (9, 6, 10), (9, 5, 10), (9, -6, 8), (9, -5, -6)),
    ((10, 6, 9), (10, 6, 7), (10, 7, -9), (10, -7, 9), (10, -6, -9), (10, -6, -7)),
)

#: :data:`PRINTED_TRIPLES` with the three misprints corrected: agent 3's ``v(1, 6, 7)`` is
#: ``v(3, 6, 7)``, agent 4's ``v(4, 1̄, 8̄)`` is ``v(4, 1̄, 8)`` and agent 9's ``v(9, 5, 10)``
#: is ``v(9, 5̄, 10)`` (each agent's six vertices must be the corners between angularly
#: consecutive members of its mirrored hexagon).
CORRECTED_TRIPLES: tuple[tuple[tuple[int, int, int], ...], ...] = tuple(
    tuple(
        {(1, 6, 7): (3, 6, 7), (4, -1, -8): (4, -1, 8), (9, 5, 10): (9, -5, 10)}.get(t, t)
        for t in row
    )
    for row in PRINTED_TRIPLES
)


def thesis_vertex(qk: NDArray, qi: NDArray, qj: NDArray) -> NDArray:
    """The shared vertex ``v(k, i, j)`` of eq. (4.13), written as printed.

    Works on real or complex arrays of shape ``(..., 2)`` (complex for complex-step
    differentiation).
    """
    xk, yk = qk[..., 0], qk[..., 1]
    xi, yi = qi[..., 0], qi[..., 1]
    xj, yj = qj[..., 0], qj[..., 1]
    si = xi**2 + yi**2 - (xk**2 + yk**2)
    sj = xj**2 + yj**2 - (xk**2 + yk**2)
    den = (xi - xk) * (yj - yk) - (yi - yk) * (xj - xk)
    vx = 0.5 * ((yj - yk) * si + (yk - yi) * sj) / den
    vy = 0.5 * ((xk - xj) * si + (xi - xk) * sj) / den
    return np.stack([vx, vy], axis=-1)


def _mirror_analytic(qi: NDArray, qk: NDArray, d: float) -> NDArray:
    """``M_d(i, k)`` of eq. (4.2) with an analytic norm (valid for complex steps)."""
    diff = qk - qi
    return qk + d * diff / np.sqrt(diff[0] ** 2 + diff[1] ** 2)


def closed_form_map(
    x: ArrayLike,
    d: float = 1.0,
    triples: Sequence[Sequence[tuple[int, int, int]]] = CORRECTED_TRIPLES,
) -> NDArray:
    """The closed-loop map (4.12): each agent to the mean of its six listed vertices.

    Parameters
    ----------
    x : (20,) array_like
        Stacked state ``[x_1, y_1, ..., x_10, y_10]``, metres; may be complex.
    d : float
        Mirror distance, metres.
    triples : sequence
        Vertex triples per agent (:data:`CORRECTED_TRIPLES` or :data:`PRINTED_TRIPLES`).

    Returns
    -------
    (20,) ndarray
        ``f(x)``, metres.

    Raises
    ------
    ValueError
        If ``x`` does not have ``2 * len(triples)`` entries.
    """
    xa = np.asarray(x)
    if xa.size != 2 * len(triples):
        raise ValueError(f"x must have {2 * len(triples)} entries, got {xa.size}")
    q = xa.reshape(-1, 2)
    out = []
    for row in triples:
        acc = 0
        for k, i, j in row:
            qk = q[k - 1]
            qi = q[abs(i) - 1] if i > 0 else _mirror_analytic(q[-i - 1], qk, d)
            qj = q[abs(j) - 1] if j > 0 else _mirror_analytic(q[-j - 1], qk, d)
            acc = acc + thesis_vertex(qk, qi, qj)
        out.append(acc / len(row))
    return np.concatenate(out)


# ------------------------------------------------------------------------- Jacobians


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


# ----------------------------------------------------------------- Fig. 4.12 field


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


# --------------------------------------------------------- Fig. 4.13 perturbations


def rigid_alignment(moving: ArrayLike, target: ArrayLike, *, relabel: bool = False) -> tuple[float, NDArray[np.float64]]:
    """Best rotation + translation of ``moving`` onto ``target`` (Kabsch), and its residual.

    Parameters
    ----------
    moving, target : (N, 2) array_like
        Positions, metres.
    relabel : bool
        Also search the agent correspondence (agents are anonymous, §4.1): a few rounds
        of optimal assignment and re-alignment starting from the given labels.

    Returns
    -------
    residual : float
        Largest distance between an aligned agent and its target, metres.
    aligned : (N, 2) ndarray
        ``moving`` after the rigid motion (rows in the order of ``target`` when relabelled).

    Raises
    ------
    ValueError
        If ``moving`` and ``target`` differ in shape.
    """
    a = np.asarray(moving, dtype=float)
    b = np.asarray(target, dtype=float)
    if a.shape != b.shape:
        raise ValueError(f"moving and target must have the same shape, got {a.shape} and {b.shape}")
    order = np.arange(len(a))
    best = (np.inf, a)
    for _ in range(5 if relabel else 1):
        aligned = _kabsch(a[order], b)
        resid = float(np.max(np.hypot(*(aligned - b).T)))
        if resid < best[0] - 1e-15:
            best = (resid, aligned)
        if not relabel:
            break
        cost = np.hypot(*(_kabsch(a[order], b)[:, None, :] - b[None, :, :]).transpose(2, 0, 1))
        rows, cols = linear_sum_assignment(cost)
        new = np.empty_like(order)
        new[cols] = order[rows]
        if np.array_equal(new, order):
            break
        order = new
    return best


def _kabsch(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """``a`` rotated and translated (no reflection) to best fit ``b`` in least squares."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    h = (a - ca).T @ (b - cb)
    u, _, vt = np.linalg.svd(h)
    s = np.diag([1.0, np.sign(np.linalg.det(vt.T @ u.T)) or 1.0])
    rot = vt.T @ s @ u.T
    return (a - ca) @ rot.T + cb


@dataclass(frozen=True)
class PerturbationOutcome:
    """What became of a formation with one agent displaced (Fig. 4.13).

    Attributes
    ----------
    r, theta : float
        Displacement, metres, and its direction, radians.
    attenuated : bool
        The formation ended as a hexagonal lattice formation (Definition 5, within
        ``tol``) congruent to the original up to a rigid motion and relabelling (agents are
        anonymous, §4.1).
    returned_to_site : bool
        Congruent without relabelling: the displaced agent came back to its own site.
    lattice : bool
        The final positions satisfy Definition 5 within ``tol``.
    outcome : str
        ``"restored"`` (near the original shape), ``"converged"`` (stopped moving),
        ``"settled"`` (the shape stopped changing while the group still moves as a rigid
        body — a travelling defect) or ``"unsettled"`` (``n_steps`` ran out).
    steps : int
        Iterations run.
    shape_residual : float
        Largest deviation from the original after the best rigid motion (relabelled), m.
    final_speed : float
        Displacement of the centroid in the last step, metres per iteration (non-zero
        for a travelling defect although ``φ ≡ 1``).
    min_separation : float
        Smallest inter-agent distance seen over the run, metres.
    defects : list of (int, str)
        Definition-5 defects of the final positions.
    trajectory : (T + 1, N, 2) ndarray or None
        Positions per iteration when recorded.
    """

    r: float
    theta: float
    attenuated: bool
    returned_to_site: bool
    lattice: bool
    outcome: str
    steps: int
    shape_residual: float
    final_speed: float
    min_separation: float
    defects: list[tuple[int, str]] = field(default_factory=list)
    trajectory: NDArray[np.float64] | None = None


def run_perturbation(
    base: ArrayLike,
    index: int,
    r: float,
    theta: float,
    d: float = 1.0,
    *,
    n_steps: int = 300,
    tol: float = 1e-3,
    settle: float = 1e-4,
    check_every: int = 5,
    record: bool = False,
    full_run: bool = False,
    rules: str = "extended",
) -> PerturbationOutcome:
    """Displace agent ``index`` of a stationary formation by ``r`` in direction ``theta`` and run.

    Iterates :func:`commflock.agents.formation.control.formation_map` with ``φ ≡ 1`` (``k_φ = 0``) and
    everybody sensing everybody. Stops when no agent moves more than ``1e-9 d``; or,
    every ``check_every`` steps, when the shape is within ``settle · d`` of the original
    (restored) or has changed less than ``1e-7 d`` since the last check (settled
    elsewhere); or after ``n_steps``.

    Parameters
    ----------
    base : (N, 2) array_like
        The unperturbed formation (a fixed point of the map), metres.
    index : int
        Agent to displace.
    r : float
        Displacement, metres.
    theta : float
        Direction, radians.
    d : float
        Inter-agent distance, metres.
    n_steps : int
        Iteration limit.
    tol : float
        Tolerance, metres, for Definition 5 and the congruence test of the verdict.
    settle : float
        Early-out shape tolerance, in units of ``d``.
    check_every : int
        Steps between early-out checks.
    record : bool
        Keep the trajectory.
    full_run : bool
        Run all ``n_steps`` (no early out), e.g. for plotting.
    rules : {"extended", "literal"}
        Rule set of :func:`commflock.agents.formation.control.formation_step`.

    Raises
    ------
    ValueError
        If ``index`` is out of range, ``r`` negative, ``n_steps`` or ``check_every`` < 1.
    """
    x0 = np.asarray(base, dtype=float)
    if not 0 <= index < len(x0):
        raise ValueError(f"index must be in [0, {len(x0)}), got {index}")
    if r < 0:
        raise ValueError(f"r must be >= 0, got {r}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    if check_every < 1:
        raise ValueError(f"check_every must be >= 1, got {check_every}")
    x = x0.copy()
    x[index] += r * np.array([np.cos(theta), np.sin(theta)])
    traj = [x.copy()] if record else None
    min_sep = _min_separation(x)
    outcome = "unsettled"
    last_check = x.copy()
    speed = 0.0
    steps = 0
    for steps in range(1, n_steps + 1):
        nxt = formation_map(x, d, rules=rules)
        move = float(np.max(np.hypot(*(nxt - x).T)))
        speed = float(np.hypot(*(nxt.mean(axis=0) - x.mean(axis=0))))
        x = nxt
        min_sep = min(min_sep, _min_separation(x))
        if traj is not None:
            traj.append(x.copy())
        if move <= 1e-9 * d and not full_run:
            outcome = "converged"
            break
        if full_run or steps % check_every:
            continue
        if move < settle * d and rigid_alignment(x, x0, relabel=True)[0] <= settle * d:
            outcome = "restored"
            break
        if rigid_alignment(x, last_check)[0] <= 1e-7 * d:
            outcome = "settled"
            break
        last_check = x.copy()
    defects = hexagonal_lattice_defects(x, d, tol)
    own, _ = rigid_alignment(x, x0)
    shape, _ = rigid_alignment(x, x0, relabel=True)
    lattice = not defects
    return PerturbationOutcome(
        r=float(r),
        theta=float(theta),
        attenuated=bool(lattice and shape <= tol),
        returned_to_site=bool(lattice and own <= tol),
        lattice=lattice,
        outcome=outcome,
        steps=steps,
        shape_residual=shape,
        final_speed=speed,
        min_separation=min_sep,
        defects=defects,
        trajectory=None if traj is None else np.array(traj),
    )


def largest_attenuated_perturbation(
    base: ArrayLike,
    index: int,
    theta: float,
    d: float = 1.0,
    *,
    r_lo: float = 0.3,
    r_hi: float = 1.5,
    scan_step: float = 0.1,
    iterations: int = 5,
    **run_params,
) -> tuple[float, float]:
    """Largest displacement in direction ``theta`` below which every displacement is attenuated.

    Scans ``r = r_lo, r_lo + scan_step, ...`` (in units of ``d``) up to ``r_hi`` for the first
    displacement that is not attenuated, then bisects between it and the last attenuated
    one. (A scan first, because attenuation need not be monotone in ``r``: beyond the first
    failure a larger displacement can be attenuated again, e.g. when the displaced agent
    swaps places with a neighbour.)

    Parameters
    ----------
    base, index, theta, d
        As in :func:`run_perturbation`.
    r_lo, r_hi, scan_step : float
        Scan range and step, units of ``d``.
    iterations : int
        Bisection steps after the scan (bracket width ``scan_step / 2**iterations``).
    **run_params
        Passed to :func:`run_perturbation`.

    Returns
    -------
    (float, float)
        ``(r_ok, r_fail)``, metres: attenuated at ``r_ok`` (and at all scanned ``r`` below),
        not at ``r_fail``. ``r_fail`` is ``inf`` when the whole scan is attenuated.

    Raises
    ------
    ValueError
        If ``r_lo·d`` is not attenuated, or the range or step is invalid.
    """
    if not 0 <= r_lo < r_hi:
        raise ValueError(f"need 0 <= r_lo < r_hi, got r_lo={r_lo}, r_hi={r_hi}")
    if not scan_step > 0:
        raise ValueError(f"scan_step must be > 0, got {scan_step}")
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")

    def ok(r: float) -> bool:
        return run_perturbation(base, index, r, theta, d, **run_params).attenuated

    if not ok(r_lo * d):
        raise ValueError(f"r_lo={r_lo} d is not attenuated in direction {theta}")
    lo, hi = r_lo * d, float("inf")
    for r in np.arange(r_lo + scan_step, r_hi + 1e-9, scan_step) * d:
        if ok(float(r)):
            lo = float(r)
        else:
            hi = float(r)
            break
    if not np.isfinite(hi):
        return lo, hi
    for _ in range(iterations):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo, hi


def _min_separation(x: NDArray[np.float64]) -> float:
    diff = x[:, None, :] - x[None, :, :]
    dist = np.hypot(diff[..., 0], diff[..., 1])
    np.fill_diagonal(dist, np.inf)
    return float(dist.min())
