"""Reproductions of Voronoi formation control, thesis §4.4 (Algorithm 3).

* ``thm4.4.2``: the Jacobian of the closed-loop map (4.12) at the 10-agent formation
  ``x*`` of Fig. 4.11b — central differences of :func:`commflock.agents.formation.control.formation_map`,
  checked against the complex-step derivative of the closed form (4.12)-(4.13) — its
  eigenvalues and how the unit ones relate to rigid motions.
* ``fig4.12``: the one-step field ``u_7(q_7)`` of a perturbed centre agent among six fixed
  neighbours, and the same in the full lattice.
* ``fig4.13``: a 19-agent hexagonal patch whose middle agent is displaced; the largest
  displacement attenuated in every direction, by scan and bisection, for Algorithm 3 as
  printed (``rules="literal"``: agents with ``|D_i|`` not 3, 4 or 6 have no branch and
  stay) and for our extended rule table (the library default).
* ``fig4.14-lib``: the 29-agent formation steered by the linear weight (4.14) with noise
  (4.15) for 160 iterations, in the library only (no obstacles, no processes).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from commflock.agents.geometry.delaunay import voronoi_neighbourhood  # noqa: E402
from commflock.agents.formation.control import (  # noqa: E402
    HORIZON,
    LATTICE_COUNTS,
    THESIS_NOISE,
    formation_map,
    is_hexagonal_lattice_formation,
    linear_weight,
)
from commflock.agents.analysis.formation_stability.closed_form import PRINTED_TRIPLES, closed_form_map  # noqa: E402
from commflock.agents.analysis.formation_stability.field import centre_agent_field, contraction_radius  # noqa: E402
from commflock.agents.analysis.formation_stability.formations import (  # noqa: E402
    hexagonal_patch,
    rows_formation,
    six_neighbours,
    thesis_x_star,
)
from commflock.agents.analysis.formation_stability.jacobians import (  # noqa: E402
    complex_step_jacobian,
    eigen_analysis,
    formation_jacobian,
)
from commflock.agents.analysis.formation_stability.perturbation import (  # noqa: E402
    largest_attenuated_perturbation,
    rigid_alignment,
    run_perturbation,
)
from commflock.orchestrator.experiments.verdict import bound, printed, qualitative  # noqa: E402
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402

__all__ = ["lattice_state", "steering_schedule"]

SQRT3 = float(np.sqrt(3.0))
_THESIS_MAX_PERTURBATION = 0.57  # d, §4.4.4


# ------------------------------------------------------------------- thm4.4.2


@register(
    "thm4.4.2",
    title="Local asymptotic stability of the 10-agent formation (Jacobian eigenvalues)",
    thesis="Thm. 4.4.2, §4.4.3: the Jacobian of (4.12) at x* has two unit eigenvalues, whose eigenvectors are "
    "rotations of the whole formation; all others lie inside the unit circle.",
)
def thm_4_4_2(out_dir: Path) -> ReproductionResult:
    x = thesis_x_star()
    fixed = float(np.max(np.abs(formation_map(x, 1.0) - x)))
    J = formation_jacobian(x, 1.0, h=1e-6)
    J_exact = complex_step_jacobian(closed_form_map, x.ravel())
    ea = eigen_analysis(J, x)
    printed_moves = np.hypot(
        *(closed_form_map(x.ravel(), 1.0, PRINTED_TRIPLES) - x.ravel()).reshape(-1, 2).T
    )
    unit = np.abs(np.abs(ea.eigenvalues) - 1.0) <= 1e-6
    summary = ea.summary()
    figures = {
        "fixed_point_residual_m": fixed,
        "jacobian_fd_vs_complex_step_max_abs": float(np.max(np.abs(J - J_exact))),
        **{k: v for k, v in summary.items() if k != "moduli"},
        "eigenvalues": [[float(z.real), float(z.imag)] for z in ea.eigenvalues],
        "unit_eigenspace": "span{translation x, translation y, rotation about the centroid}",
        "printed_4_12_not_fixed_agents": [int(k) + 1 for k in np.flatnonzero(printed_moves > 1e-9)],
        "printed_4_12_step_at_x_star_m": printed_moves.round(6).tolist(),
    }

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4.6))
    t = np.linspace(0, 2 * np.pi, 400)
    ax.plot(np.cos(t), np.sin(t), "k-", lw=0.8, label="unit circle")
    lam = ea.eigenvalues
    ax.plot(lam[~unit].real, lam[~unit].imag, "o", color="C0", label="relative motion")
    ax.plot(lam[unit].real, lam[unit].imag, "s", color="C3", ms=9, mfc="none",
            label="rigid motion (3: tx, ty, rot)")
    ax.set_aspect("equal")
    ax.set_xlabel("Re λ")
    ax.set_ylabel("Im λ")
    ax.set_title("Eigenvalues of J = df/dx at x* (Fig. 4.11b)")
    ax.legend(loc="lower left", fontsize=8)
    mod = np.abs(lam)
    bx.bar(np.arange(len(mod)), mod, color=["C3" if u else "C0" for u in unit])
    bx.axhline(1.0, color="k", lw=0.8)
    bx.set_xlabel("eigenvalue index (by modulus)")
    bx.set_ylabel("|λ|")
    bx.set_title(f"largest non-rigid |λ| = {ea.largest_other_modulus:.4f}")
    save_figure(fig, out_dir, "thm4.4.2")

    # An exact statement: checked to round-off.
    parts = [
        bound("x* is a fixed point (residual)", fixed, at_most=1e-12, unit="m"),
        printed("unit eigenvalues", "2", len(ea.unit_eigenvalues)),
        bound("all others inside the unit circle (largest |lambda|)", ea.largest_other_modulus, at_most=1.0 - 1e-9),
    ]
    note = (
        f"x* is a fixed point (residual {fixed:.1e} m); all {len(lam) - len(ea.unit_eigenvalues)} "
        f"non-rigid eigenvalues have |λ| <= {ea.largest_other_modulus:.4f} < 1, so the theorem's "
        "conclusion holds. But there are three unit eigenvalues, not two: their eigenspace is "
        "exactly translations in x and y plus the rotation about the centroid (residual "
        f"{ea.unit_residuals.max(initial=0.0):.1e}), as translation and rotation equivariance of the map "
        "with phi = 1 require; rotation is one direction, not two. The FD Jacobian of our "
        f"formation_map equals the complex-step Jacobian of (4.12)-(4.13) to "
        f"{figures['jacobian_fd_vs_complex_step_max_abs']:.1e} after correcting three misprinted "
        "vertex triples of (4.12) (agents 3, 4, 9), which as printed do not keep x* fixed."
    )
    rows = [
        [k, float(z.real), float(z.imag), float(abs(z)), bool(u)]
        for k, (z, u) in enumerate(zip(lam, unit))
    ]
    return ReproductionResult(
        figures=figures,
        parts=parts,
        note=note,
        csv_header=("index", "re", "im", "modulus", "rigid_motion"),
        csv_rows=rows,
    )


# --------------------------------------------------------------------- fig4.12


@register(
    "fig4.12",
    title="One-step vector field of a perturbed centre agent",
    thesis="Fig. 4.12, §4.4.3: within the circle of radius 1/sqrt(3) (where only the six nearest neighbours "
    "shape the cell) the field u_7(q_7) points towards the lattice site: convergent.",
)
def fig_4_12(out_dir: Path) -> ReproductionResult:
    g = np.linspace(-1.0, 1.0, 25)
    gx, gy = np.meshgrid(g, g)
    pts = np.column_stack([gx.ravel(), gy.ravel()])
    r = np.hypot(*pts.T)
    ring = six_neighbours()
    keep = np.min(np.hypot(*(pts[:, None, :] - ring[None]).transpose(2, 0, 1)), axis=1) > 0.05
    pts, r = pts[keep], r[keep]
    lattice = hexagonal_patch(3)[1:]
    u_six = centre_agent_field(pts, 1.0)
    u_full = centre_agent_field(pts, 1.0, lattice)
    inside = (r > 1e-9) & (r < 1 / SQRT3)

    def inward(u: NDArray[np.float64]) -> float:
        return float(np.mean(np.einsum("ij,ij->i", u[inside], pts[inside]) < 0))

    thetas = np.arange(0, 31, 5)
    rad_six = [contraction_radius(np.radians(t), samples=200) for t in thetas]
    rad_full = [contraction_radius(np.radians(t), neighbours=lattice, r_max=1.2, samples=120) for t in thetas]
    figures = {
        "grid_points": int(len(pts)),
        "inward_fraction_inside_circle_six": inward(u_six),
        "inward_fraction_inside_circle_full_lattice": inward(u_full),
        "contraction_directions_deg": thetas.tolist(),
        "contraction_radius_six_d": [round(v, 4) for v in rad_six],
        "contraction_radius_full_lattice_d": [round(v, 4) for v in rad_full],
        "min_contraction_radius_six_d": float(min(rad_six)),
        "min_contraction_radius_full_lattice_d": float(min(rad_full)),
        "circle_radius_d": 1 / SQRT3,
    }

    fig, axes = plt.subplots(1, 2, figsize=(11, 5.2))
    t = np.linspace(0, 2 * np.pi, 300)
    for ax, u, title in (
        (axes[0], u_six, "six neighbours (thesis simplification)"),
        (axes[1], u_full, "full lattice (36 fixed agents)"),
    ):
        n = np.hypot(*u.T)
        n[n == 0] = 1.0
        ax.quiver(pts[:, 0], pts[:, 1], u[:, 0] / n, u[:, 1] / n, angles="xy", scale=30, width=0.003)
        ax.plot(np.cos(t) / SQRT3, np.sin(t) / SQRT3, "r-", lw=1.2, label="radius 1/√3")
        closed = np.vstack([ring, ring[:1]])
        ax.plot(closed[:, 0], closed[:, 1], "o-", color="C0", mfc="white", ms=9)
        ax.set_aspect("equal")
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("x_7 / d")
    axes[0].set_ylabel("y_7 / d")
    axes[0].legend(loc="lower right", fontsize=8)
    fig.suptitle("Direction of u_7 = q_7' - q_7 (normalised), φ ≡ 1")
    save_figure(fig, out_dir, "fig4.12")

    parts = [
        bound("inside the circle the field points to the site (share of samples)",
              figures["inward_fraction_inside_circle_six"], at_least=1.0),
        bound("the circle is conservative (smallest one-step contraction radius)", min(rad_six),
              at_least=1 / SQRT3, unit="d"),
    ]
    note = (
        "Inside the 1/sqrt(3) circle every sampled step points towards the site "
        f"({figures['inward_fraction_inside_circle_six']:.0%} with six neighbours, "
        f"{figures['inward_fraction_inside_circle_full_lattice']:.0%} in the full lattice). One step "
        f"contracts |q_7| out to {min(rad_six):.3f} d (six neighbours, worst direction 30°, "
        f"towards a Voronoi vertex) and {min(rad_full):.3f} d in the full lattice, so 1/sqrt(3) is "
        "indeed conservative."
    )
    return ReproductionResult(figures=figures, parts=parts, note=note)


# --------------------------------------------------------------------- fig4.13

_SEARCH_DEG = (0, 15, 30)  # the patch and its centre site have D6 symmetry: 0..30° suffices
_SEARCH = dict(r_lo=0.5, r_hi=1.3, scan_step=0.1, n_steps=120, settle=1e-3)


@register(
    "fig4.13",
    title="Attenuation of a displaced middle agent; largest attenuated displacement",
    thesis="Fig. 4.13, §4.4.4: a 0.5 d displacement in the most sensitive direction is attenuated in a few "
    "steps; the largest displacement attenuated in every direction is 0.57 d ≈ 1/sqrt(3).",
)
def fig_4_13(out_dir: Path) -> ReproductionResult:
    base = hexagonal_patch(2)
    brackets: dict[str, list[list[float]]] = {}
    for rules, iterations in (("literal", 3), ("extended", 2)):
        brackets[rules] = [
            list(largest_attenuated_perturbation(
                base, 0, np.radians(t), 1.0, rules=rules, iterations=iterations, **_SEARCH
            ))
            for t in _SEARCH_DEG
        ]
    worst = {k: int(np.argmin([b[0] for b in v])) for k, v in brackets.items()}
    r_star = {k: brackets[k][worst[k]][0] for k in brackets}
    theta = np.radians(_SEARCH_DEG[worst["literal"]])

    demo = run_perturbation(base, 0, 0.5, theta, 1.0, n_steps=25, record=True, full_run=True)
    # Distance of the displaced agent from its site once the rigid motion is factored out.
    err = np.array([np.hypot(*(rigid_alignment(xk, base)[1][0] - base[0])) for xk in demo.trajectory])
    fail_r = round(brackets["literal"][worst["literal"]][1] + 0.05, 2)
    failed = run_perturbation(base, 0, fail_r, theta, 1.0, n_steps=60, record=True, full_run=True, rules="literal")
    big = run_perturbation(base, 0, 1.1, theta, 1.0, n_steps=300)

    figures = {
        "formation_agents": int(len(base)),
        "search_directions_deg": list(_SEARCH_DEG),
        "literal_brackets_d": brackets["literal"],
        "extended_brackets_d": brackets["extended"],
        "largest_attenuated_literal_d": r_star["literal"],
        "largest_attenuated_extended_d": r_star["extended"],
        "most_sensitive_direction_literal_deg": _SEARCH_DEG[worst["literal"]],
        "most_sensitive_direction_extended_deg": _SEARCH_DEG[worst["extended"]],
        "thesis_largest_attenuated_d": _THESIS_MAX_PERTURBATION,
        "demo_0.5d_site_error_after_steps_d": {str(k): float(err[k]) for k in (0, 1, 2, 3, 5, 10, 25)},
        "demo_0.5d_steps_to_0.05d": int(np.argmax(err < 0.05)),
        "literal_failure_r_d": fail_r,
        "extended_1.1d_outcome": big.outcome,
        "extended_1.1d_shape_residual_d": big.shape_residual,
        "extended_1.1d_drift_d_per_step": big.final_speed,
    }

    fig, axes = plt.subplots(1, 3, figsize=(15, 5))
    t = np.linspace(0, 2 * np.pi, 100)
    for ax, run, title in (
        (axes[0], demo, f"0.5 d at {np.degrees(theta):.0f}°: attenuated"),
        (axes[1], failed, f"{fail_r} d at {np.degrees(theta):.0f}°, literal Alg. 3: not attenuated"),
    ):
        tr = run.trajectory
        for k in range(tr.shape[1]):
            ax.plot(tr[:, k, 0], tr[:, k, 1], "-", color="0.6", lw=0.8)
        ax.plot(tr[0, :, 0], tr[0, :, 1], "o", color="C1", ms=5, label="start")
        ax.plot(tr[-1, :, 0], tr[-1, :, 1], "o", color="C0", mfc="none", ms=9, label=f"after {len(tr) - 1} steps")
        ax.plot(0.2 * np.cos(t), 0.2 * np.sin(t), "k--", lw=1.0, label="original site")
        ax.set_aspect("equal")
        ax.set_title(title, fontsize=10)
        ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.06), ncol=3, fontsize=7)
    cx = axes[2]
    for rules, marker in (("literal", "o-"), ("extended", "s-")):
        cx.plot(_SEARCH_DEG, [b[0] for b in brackets[rules]], marker, label=f"{rules} rules")
    cx.axhline(_THESIS_MAX_PERTURBATION, color="k", ls="--", lw=1, label="thesis 0.57 d")
    cx.axhline(1 / SQRT3, color="r", ls=":", lw=1, label="1/√3")
    cx.set_xlabel("direction θ (deg)")
    cx.set_ylabel("largest attenuated displacement / d")
    cx.set_ylim(0.4, 1.2)
    cx.legend(fontsize=8)
    cx.set_title("scan + bisection, 19-agent patch", fontsize=10)
    save_figure(fig, out_dir, "fig4.13")

    parts = [
        printed("largest attenuated displacement, Algorithm 3 as printed", "0.57", round(r_star["literal"], 3),
                unit="d"),
        qualitative("0.5 d attenuated in a few steps", "steps until the agent is within 0.05 d of its site",
                    figures["demo_0.5d_steps_to_0.05d"], at_least=1, at_most=5, why="'a few': at most five"),
    ]
    lit = brackets["literal"][worst["literal"]]
    ext = brackets["extended"][worst["extended"]]
    note = (
        f"Algorithm 3 as printed (agents with |D_i| not 3, 4 or 6 have no branch and stay) attenuates "
        f"up to {lit[0]:.3f} d (fails at {lit[1]:.3f} d) in its most sensitive direction "
        f"({_SEARCH_DEG[worst['literal']]}°, towards a Voronoi vertex), matching the thesis's 0.57 d ≈ 1/sqrt(3): "
        "beyond it the displaced agent gains a seventh Delaunay neighbour and freezes. With our extended "
        f"rule table (the library default: more than six neighbours means no mirrors) the limit is "
        f"{ext[0]:.3f}-{ext[1]:.3f} d, where the agent leaves the circle through its six former neighbours; "
        f"at 1.1 d the patch settles into a distorted shape drifting at {big.final_speed:.1e} d per step. "
        f"The 0.5 d displacement falls below 0.05 d (up to the formation's rigid motion) after "
        f"{figures['demo_0.5d_steps_to_0.05d']} steps."
    )
    return ReproductionResult(figures=figures, parts=parts, note=note)


# ----------------------------------------------------------------- fig4.14-lib


def steering_schedule(k: int) -> float:
    """Direction α of the linear weight (4.14) at iteration ``k``: east, north, south-east, radians."""
    if k < 50:
        return 0.0
    if k < 100:
        return np.pi / 2
    return -np.pi / 4


def lattice_state(positions: NDArray[np.float64], d: float) -> tuple[int, float]:
    """Agents whose Delaunay-neighbour count is not 3, 4 or 6, and the largest ``|dist - d|`` to a neighbour."""
    bad, worst = 0, 0.0
    idx = np.arange(len(positions))
    for i in idx:
        others = positions[idx != i]
        nb = voronoi_neighbourhood(positions[i], others, horizon=HORIZON * d)
        if len(nb.delaunay) not in LATTICE_COUNTS:
            bad += 1
        if len(nb.delaunay):
            dist = np.hypot(*(others[nb.delaunay] - positions[i]).T)
            worst = max(worst, float(np.max(np.abs(dist - d))))
    return bad, worst


@register(
    "fig4.14-lib",
    title="29-agent formation steered by the linear weight with control noise (library only)",
    thesis="Fig. 4.14, §4.4.4: 29 agents moving with the weight exp(x cos α + y sin α), α changed over time, "
    "noise uniform in [0, 0.15] per axis; the formation is kept over 160 iterations.",
)
def fig_4_14_lib(out_dir: Path) -> ReproductionResult:
    d, n_iter = 1.0, 160
    rng = np.random.default_rng(2007)
    x = rows_formation((5, 6, 7, 6, 5), d)
    snaps = {0: x.copy()}
    rows = []
    min_sep = np.inf
    for k in range(n_iter):
        alpha = steering_schedule(k)
        x = formation_map(x, d, weight=linear_weight(alpha), noise=THESIS_NOISE, rng=rng)
        gap = np.hypot(*(x[:, None] - x[None]).transpose(2, 0, 1))
        np.fill_diagonal(gap, np.inf)
        min_sep = min(min_sep, float(gap.min()))
        if (k + 1) % 10 == 0:
            bad, worst = lattice_state(x, d)
            c = x.mean(axis=0)
            rows.append([k + 1, round(float(np.degrees(alpha)), 1), float(c[0]), float(c[1]), float(gap.min()), bad, worst])
        if (k + 1) % 40 == 0:
            snaps[k + 1] = x.copy()
    bad, worst = lattice_state(x, d)
    clean = rows_formation((5, 6, 7, 6, 5), d)
    for k in range(n_iter):
        clean = formation_map(clean, d, weight=linear_weight(steering_schedule(k)))
    clean_bad, clean_worst = lattice_state(clean, d)
    figures = {
        "agents": 29,
        "iterations": n_iter,
        "noise_range": list(THESIS_NOISE),
        "final_count_defects": bad,
        "final_max_neighbour_distance_error_d": worst,
        "final_is_hexagonal_tol_0.1d": is_hexagonal_lattice_formation(x, d, 0.1 * d),
        "final_is_hexagonal_tol_0.2d": is_hexagonal_lattice_formation(x, d, 0.2 * d),
        "min_separation_d": min_sep,
        "centroid_displacement_d": (x.mean(axis=0) - rows_formation((5, 6, 7, 6, 5), d).mean(axis=0)).tolist(),
        "noise_free_final_max_neighbour_distance_error_d": clean_worst,
        "noise_free_final_count_defects": clean_bad,
    }

    fig, ax = plt.subplots(figsize=(9, 6))
    for k, s in snaps.items():
        ax.plot(s[:, 0], s[:, 1], "o", ms=4, label=f"k = {k}")
    start = rows_formation((5, 6, 7, 6, 5), d).mean(axis=0)
    cen = np.vstack([start, [[r[2], r[3]] for r in rows]])
    ax.plot(cen[:, 0], cen[:, 1], "k-", lw=0.8, label="centroid (every 10)")
    ax.set_aspect("equal")
    ax.legend(fontsize=8)
    ax.set_title("29 agents, φ = exp(x cos α + y sin α), α: 0° → 90° → -45°, noise U[0, 0.15]")
    save_figure(fig, out_dir, "fig4.14-lib")

    parts = [
        qualitative("the formation is kept: neighbour counts", "agents without 3, 4 or 6 neighbours (Def. 5)", bad,
                    at_most=0, why="Def. 5's counts"),
        qualitative("the formation is kept: distances", "largest |neighbour distance - d|", worst, at_most=0.2,
                    unit="d", why="Def. 5 up to the noise: (4.15) moves an agent by up to 0.15 d per axis"),
        bound("no collisions, Thm. 4.4.1 (smallest separation)", min_sep, at_least=1e-9, unit="d"),
    ]
    note = (
        f"After {n_iter} noisy iterations the 29 agents still have 3, 4 or 6 neighbours each "
        f"({bad} count defects), neighbour distances within {worst:.3f} d of d (hexagonal lattice at "
        f"tol 0.2 d: {figures['final_is_hexagonal_tol_0.2d']}), minimum separation {min_sep:.3f} d. "
        "Without noise the formation translates rigidly (exp weights rescale uniformly). No obstacles "
        "here; the noise (4.15) as printed is not zero-mean, adding a drift of (0.075, 0.075) d per step."
    )
    return ReproductionResult(
        figures=figures,
        parts=parts,
        note=note,
        csv_header=("iteration", "alpha_deg", "centroid_x", "centroid_y", "min_separation", "count_defects", "max_dist_error"),
        csv_rows=rows,
    )
