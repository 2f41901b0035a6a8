"""Fig. 4.11: which configurations are hexagonal lattice formations (Definition 5), library calls.

The picture is not in the thesis's text; its caption and §4.4.1 say that formations a and b
fulfil Definition 5, that c does not because its top agent has two neighbours, and that not
every subset of an infinite hexagonal lattice qualifies. The formations are the project's
reconstruction (:func:`~commflock.agents.analysis.formation_stability.formations.fig_4_11_formations`),
judged by :func:`~commflock.agents.formation.control.hexagonal_lattice_defects`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from commflock.agents.analysis.formation_stability.formations import fig_4_11_formations, rows_formation  # noqa: E402
from commflock.agents.formation.control import HORIZON, hexagonal_lattice_defects  # noqa: E402
from commflock.agents.geometry.delaunay import voronoi_neighbourhood  # noqa: E402
from commflock.orchestrator.experiments.reproduce import ReproductionResult, register, save_figure  # noqa: E402
from commflock.orchestrator.experiments.verdict import bound, printed  # noqa: E402

__all__ = ["LATTICE_SUBSETS", "neighbour_counts"]

#: Definition 5's "at the inter-agent distance d" resolved to a hundredth of d: far above round-off,
#: far below a lattice step (a property of the metric, not a verdict band)
_AT_D = 0.01

#: subsets of the infinite lattice that are not compact (rows, top first), each with an agent of two neighbours
LATTICE_SUBSETS = {"triangle (1, 2, 3)": (1, 2, 3), "rhombus (1, 2, 1)": (1, 2, 1), "trapezoid (2, 3)": (2, 3)}


def neighbour_counts(positions: NDArray[np.float64], d: float = 1.0) -> NDArray[np.int_]:
    """Voronoi (Delaunay) neighbours of each agent, as Definition 5 counts them.

    Parameters
    ----------
    positions : (N, 2) ndarray
        Agent positions, metres.
    d : float
        Inter-agent distance, metres; the classification horizon is ``HORIZON · d``.

    Returns
    -------
    (N,) ndarray of int

    Examples
    --------
    >>> neighbour_counts(rows_formation((2, 3, 2))).tolist()
    [3, 3, 3, 6, 3, 3, 3]
    """
    idx = np.arange(len(positions))
    return np.array([len(voronoi_neighbourhood(positions[i], positions[idx != i], horizon=HORIZON * d).delaunay)
                     for i in idx], dtype=int)


def _judged(positions: NDArray[np.float64]) -> dict[str, Any]:
    defects = hexagonal_lattice_defects(positions, 1.0, _AT_D)
    counts = neighbour_counts(positions)
    return {"agents": int(len(positions)), "neighbour_counts": counts.tolist(),
            "agents_breaking_definition_5": len(defects), "defects": [f"agent {i + 1}: {why}" for i, why in defects]}


def _draw(ax: Any, name: str, x: NDArray[np.float64], judged: dict[str, Any]) -> None:
    from scipy.spatial import Delaunay

    for a, b in {tuple(sorted((int(s[i]), int(s[(i + 1) % 3])))) for s in Delaunay(x).simplices for i in range(3)}:
        ax.plot(*x[[a, b]].T, color="0.6", lw=1.2, zorder=1)
    bad = {int(t.split(":")[0].split()[1]) - 1 for t in judged["defects"]}
    for i, (p, n) in enumerate(zip(x, judged["neighbour_counts"])):
        ax.plot(*p, "o", color="C3" if i in bad else "C0", ms=9, zorder=2)
        ax.annotate(str(n), p, xytext=(0, 8), textcoords="offset points", ha="center", fontsize=8)
    ax.set_title(f"{name}: {'lattice formation' if not bad else f'{len(bad)} agent(s) break Def. 5'}", fontsize=9, pad=14)
    ax.set_aspect("equal")
    ax.axis("off")


@register("fig4.11", title="Which configurations are hexagonal lattice formations (Definition 5, library)",
          thesis="Fig. 4.11, §4.4.1: formations a and b fulfil Definition 5 (every agent has 3, 4 or 6 Voronoi "
                 "neighbours, all at the inter-agent distance d), formation c does not since its top agent has "
                 "only two neighbours; subsets of an infinite hexagonal lattice need not qualify (compactness).")
def fig_4_11(out_dir: Path) -> ReproductionResult:
    formations = fig_4_11_formations()
    subsets = {name: rows_formation(rows) for name, rows in LATTICE_SUBSETS.items()}
    judged = {name: _judged(x) for name, x in {**formations, **subsets}.items()}
    a, b, c = judged["a"], judged["b"], judged["c"]
    top = int(np.argmax(formations["c"][:, 1]))
    failing_subsets = sum(judged[n]["agents_breaking_definition_5"] > 0 for n in subsets)
    figures = {"tolerance_d": _AT_D, "formations": judged, "c_top_agent_neighbours": c["neighbour_counts"][top],
               "b_neighbour_cardinalities": sorted(set(b["neighbour_counts"]))}
    parts = [
        bound("a: agents breaking Definition 5", a["agents_breaking_definition_5"], at_most=0, thesis=0),
        bound("b: agents breaking Definition 5", b["agents_breaking_definition_5"], at_most=0, thesis=0),
        bound("b: neighbour counts 3, 4 and 6 all present (distinct counts)", len(set(b["neighbour_counts"])),
              at_least=3, thesis=3),
        bound("c: agents breaking Definition 5", c["agents_breaking_definition_5"], at_least=1),
        printed("c: neighbours of the top agent", "2", figures["c_top_agent_neighbours"]),
        bound(f"lattice subsets that are not compact fail ({len(subsets)} named)", failing_subsets,
              at_least=len(subsets)),
    ]
    fig, axes = plt.subplots(2, 3, figsize=(10, 7.5))
    for ax, (name, x) in zip(axes.ravel(), {**formations, **subsets}.items()):
        _draw(ax, name, x, judged[name])
    fig.suptitle(f"Definition 5 with d = 1, distances to ±{_AT_D} d; numbers: Voronoi neighbours, red: breaks it")
    save_figure(fig, out_dir, "fig4.11")
    note = (f"Neighbours counted as Delaunay neighbours (touching Voronoi regions), distances to ±{_AT_D} d. "
            f"a (rows 2, 3, 2): counts {a['neighbour_counts']}, a lattice formation; b (x* of Thm. 4.4.2, "
            f"rows 3, 4, 3): counts {b['neighbour_counts']}, one; c (rows 1, 2, 3, 2): "
            f"{c['agents_breaking_definition_5']} agent(s) break it ({'; '.join(c['defects'])}). Lattice subsets "
            + ", ".join(f"{n}: {judged[n]['agents_breaking_definition_5']} breaking" for n in subsets)
            + ". The formations are reconstructed from the caption (the picture is not in the text); b is x* itself.")
    return ReproductionResult(figures=figures, parts=parts, note=note)
