"""Voronoi formation control, Algorithm 3 of the thesis (§4.4.2).

Each agent computes the vertices of its Voronoi cell from its Delaunay neighbours and
some *mirror* agents (Definition 4, eq. 4.2), then moves to the weighted centroid of
those vertices (eq. 4.11). :func:`formation_step` is the per-agent law — the function
an agent process calls with what it senses — and :func:`formation_map` applies it
synchronously to a whole group: the map ``f`` of eq. (4.12).

Mirror rule
-----------
Algorithm 3 chooses what to mirror from ``|D_i|``, the number of Delaunay neighbours:

====== ======================= ==============================================================
|D_i|  rule                    source
====== ======================= ==============================================================
6      ``none``                Algorithm 3 line 6: ``X_i(D_i)``
4      ``mirror_voronoi``      line 8: ``X_i(D_i ∪ M_d(C_i, i))``
3      ``mirror_delaunay``     line 10: ``X_i(D_i ∪ M_d(D_i, i))``
5      ``mirror_unopposed``    ours: mirror each Delaunay neighbour with no other Delaunay
                               neighbour within ``opposite_tol`` (30°) of its opposite
>6     ``none``                ours: already surrounded; mirrors could only add vertices
1, 2   ``mirror_delaunay``     ours: as for 3, then *completed*
       ``+complete``
0      ``complete``            ours: six virtual agents at distance ``d``
====== ======================= ==============================================================

*Completing* adds virtual agents at distance ``d`` in the directions ``θ0 + k·60°`` (``θ0``
the direction of the nearest point, 0 when there is none) that have no point within 30°,
also whenever the chosen set leaves the cell unbounded. Mirror agents within ``tol`` of
a real Delaunay neighbour are dropped. ``rules="literal"`` gives Algorithm 3 as printed:
an agent with another count gets no target and stays. Why these rules, and why the 1/6
of the printed (4.11) is read as the normalisation: docs/behaviors.md, Readings of the
thesis.

Degeneracies
------------
``D_i`` and ``C_i`` are classified from the real sensed neighbours with the tolerances of
:func:`commflock.agents.geometry.delaunay.voronoi_neighbourhood`; vertices beyond a horizon
of ``2 d`` count as at infinity (``horizon`` in :func:`formation_step`), so the rule does
not switch with rounding at an exact lattice formation.

Weights
-------
``φ`` is evaluated at the vertices. ``None`` means ``φ ≡ 1`` (``k_φ = 0``, no net motion
of a formation). :func:`navigation_weight` is ``φ = exp(-k_φ NF(x))`` (§4.3.2/§4.4.2),
:func:`linear_weight` the steerable ``φ = exp(x cos α + y sin α)`` of eq. (4.14). Any
callable mapping ``(M, 2)`` points to ``(M,)`` positive weights is accepted; objects
with a ``log`` method (as returned here) are normalised in the log domain so large
coordinates cannot overflow ``exp``. The centroid is ``c(X_i) = Σ φ(v) v / Σ φ(v)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.geometry.delaunay import voronoi_neighbourhood
from commflock.agents.geometry.voronoi import mirror

__all__ = [
    "HORIZON",
    "LATTICE_COUNTS",
    "RULE_SETS",
    "THESIS_NOISE",
    "FormationStepResult",
    "LogWeight",
    "Weight",
    "constant_weight",
    "formation_map",
    "formation_step",
    "hexagonal_lattice_defects",
    "is_hexagonal_lattice_formation",
    "linear_weight",
    "mirror_rule",
    "navigation_weight",
]

#: Range of the uniform control noise ξ_x, ξ_y of eq. (4.15), metres per step.
THESIS_NOISE: tuple[float, float] = (0.0, 0.15)

#: Default classification horizon, in units of ``d`` (see :func:`formation_step`).
HORIZON = 2.0

#: Rule sets of :func:`formation_step`.
RULE_SETS = ("extended", "literal")

#: Delaunay-neighbour counts accepted by Definition 5 (hexagonal lattice formation).
LATTICE_COUNTS = (3, 4, 6)

Weight = Callable[[NDArray[np.float64]], NDArray[np.float64]]


class LogWeight(Protocol):
    """A weight ``φ`` that can also give ``log φ`` (for overflow-free normalisation)."""

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]: ...

    def log(self, points: NDArray[np.float64]) -> NDArray[np.float64]: ...


@dataclass(frozen=True)
class _ExpWeight:
    """``φ(x) = exp(g(x))`` for a log-weight ``g``; callable on ``(M, 2)`` arrays."""

    log_phi: Callable[[NDArray[np.float64]], NDArray[np.float64]]
    description: str

    def __call__(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.exp(self.log(points))

    def log(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        pts = np.asarray(points, dtype=float).reshape(-1, 2)
        return np.broadcast_to(np.asarray(self.log_phi(pts), dtype=float), (len(pts),))

    def __repr__(self) -> str:
        return f"Weight({self.description})"


def constant_weight() -> _ExpWeight:
    """``φ ≡ 1``: the case ``k_φ = 0`` of §4.4.3, in which a formation does not move."""
    return _ExpWeight(lambda p: np.zeros(len(p)), "phi = 1")


def navigation_weight(nf: Callable[[NDArray[np.float64]], ArrayLike], k_phi: float) -> _ExpWeight:
    """``φ(x) = exp(-k_φ NF(x))`` (§4.3.2, used in eq. 4.11).

    Parameters
    ----------
    nf : callable
        Navigation function: ``(M, 2)`` points, metres, to ``(M,)`` values, metres.
    k_phi : float
        Gain ``k_φ >= 0``, 1/metre. ``0`` gives ``φ ≡ 1``.

    Returns
    -------
    callable
        The weight, with a ``log`` method.

    Raises
    ------
    ValueError
        If ``k_phi`` is negative or not finite, or ``nf`` is not callable.
    """
    if not callable(nf):
        raise ValueError("nf must be callable on (M, 2) arrays")
    if not np.isfinite(k_phi) or k_phi < 0:
        raise ValueError(f"k_phi must be finite and >= 0, got {k_phi}")
    k = float(k_phi)
    return _ExpWeight(lambda p: -k * np.asarray(nf(p), dtype=float), f"exp(-{k} NF(x))")


def linear_weight(alpha: float, slope: float = 1.0) -> _ExpWeight:
    """The steerable weight ``φ(x, y) = exp(slope (x cos α + y sin α))`` of eq. (4.14).

    With ``slope = 1`` (the thesis) and ``d = 1`` an agent in a six-neighbour hexagon
    steps about ``0.16 d`` per iteration in direction ``α``.

    Parameters
    ----------
    alpha : float
        Direction of travel, radians.
    slope : float, optional
        Gain, 1/metre (1 in the thesis, where positions are in units of ``d = 1``).

    Raises
    ------
    ValueError
        If ``alpha`` or ``slope`` is not finite.
    """
    if not (np.isfinite(alpha) and np.isfinite(slope)):
        raise ValueError(f"alpha and slope must be finite, got alpha={alpha}, slope={slope}")
    e = float(slope) * np.array([np.cos(alpha), np.sin(alpha)])
    return _ExpWeight(lambda p: p @ e, f"exp({slope} (x cos {alpha:.4g} + y sin {alpha:.4g}))")


@dataclass(frozen=True)
class FormationStepResult:
    """One agent's step of Algorithm 3.

    Attributes
    ----------
    position : (2,) ndarray
        The agent's position ``q_i``, metres.
    waypoint : (2,) ndarray
        Where to go: ``q_i + u_i``, metres.
    control : (2,) ndarray
        ``u_i = c(X_i) - q_i + ξ`` (eq. 4.15), clipped to ``u_max``, metres.
    centroid : (2,) ndarray
        ``c(X_i)`` of eq. (4.11), metres (``q_i`` when there are no vertices).
    vertices : (K, 2) ndarray
        The vertices ``X_i`` used, counter-clockwise, metres.
    weights : (K,) ndarray
        Normalised weights ``φ(v) / Σ φ`` of the vertices.
    mirror_rule : str
        The rule applied (see module docstring), ``"+complete"`` appended when the cell
        had to be completed with virtual agents.
    n_delaunay : int
        ``|D_i|`` among the real sensed neighbours.
    delaunay : ndarray of int
        Indices of ``D_i`` in the ``neighbors`` argument.
    voronoi : ndarray of int
        Indices of ``C_i`` in the ``neighbors`` argument.
    mirrored : (P, 2) ndarray
        Positions of the mirror agents used, metres.
    virtual : (V, 2) ndarray
        Positions of the completion agents used, metres.
    noise : (2,) ndarray
        The noise ``ξ`` added, metres (zeros without noise).
    clipped : bool
        Whether ``u`` was shortened to ``u_max``.
    """

    position: NDArray[np.float64]
    waypoint: NDArray[np.float64]
    control: NDArray[np.float64]
    centroid: NDArray[np.float64]
    vertices: NDArray[np.float64]
    weights: NDArray[np.float64]
    mirror_rule: str
    n_delaunay: int
    delaunay: NDArray[np.intp]
    voronoi: NDArray[np.intp]
    mirrored: NDArray[np.float64]
    virtual: NDArray[np.float64]
    noise: NDArray[np.float64]
    clipped: bool

    @property
    def mode(self) -> str:
        """Alias of :attr:`mirror_rule`."""
        return self.mirror_rule


def mirror_rule(n_delaunay: int) -> str:
    """The mirror rule of Algorithm 3 (extended) for ``|D_i| = n_delaunay``.

    Returns one of ``"none"``, ``"mirror_voronoi"``, ``"mirror_delaunay"``,
    ``"mirror_unopposed"``, ``"mirror_delaunay+complete"``, ``"complete"`` (see the module
    docstring).

    Raises
    ------
    ValueError
        If ``n_delaunay`` is negative.
    """
    if n_delaunay < 0:
        raise ValueError(f"n_delaunay must be >= 0, got {n_delaunay}")
    if n_delaunay >= 6:
        return "none"
    return {5: "mirror_unopposed", 4: "mirror_voronoi", 3: "mirror_delaunay", 0: "complete"}.get(
        n_delaunay, "mirror_delaunay+complete"
    )


def formation_step(
    position: ArrayLike,
    neighbors: ArrayLike,
    d: float,
    *,
    weight: Weight | None = None,
    noise: tuple[float, float] | None = None,
    rng: np.random.Generator | None = None,
    u_max: float | None = None,
    tol: float | None = None,
    horizon: float | None = None,
    opposite_tol: float = np.pi / 6,
    rules: str = "extended",
) -> FormationStepResult:
    """One step of Algorithm 3 for one agent, from what it senses.

    Parameters
    ----------
    position : (2,) array_like
        The agent's position ``q_i``, metres.
    neighbors : (M, 2) array_like
        Sensed neighbour positions ``N_i``, metres (``M`` may be 0).
    d : float
        Inter-agent distance, metres: the mirror distance of eq. (4.2).
    weight : callable, optional
        ``φ`` on ``(K, 2)`` vertex arrays (see :func:`linear_weight`,
        :func:`navigation_weight`). ``None``: ``φ ≡ 1``.
    noise : (float, float), optional
        Range ``(low, high)`` of the uniform control noise ξ_x, ξ_y of eq. (4.15),
        metres; the thesis uses :data:`THESIS_NOISE` ``(0, 0.15)`` (note: not zero-mean).
    rng : numpy.random.Generator, optional
        Source of the noise; required when ``noise`` is given.
    u_max : float, optional
        Bound ``||u_i|| <= u_max`` of §4.1, metres (Remark 1: ``R_max / 2`` keeps agents
        that have not sensed each other apart).
    tol : float, optional
        Geometric tolerance, metres (see :func:`commflock.agents.geometry.delaunay.voronoi_neighbourhood`).
    horizon : float, optional
        Vertices of the real-neighbour cell farther than this, metres, count as lying at
        infinity when ``D_i`` and ``C_i`` are classified (default :data:`HORIZON` ``· d``).
        This is the tolerance for collinear agents on a formation's boundary, the
        degenerate limit of cocircularity: without it the middle one of three collinear
        boundary agents dipping inwards by any ``h > 0`` makes the outer two Delaunay
        neighbours through a vertex ``~ d²/2h`` away, switching their mirror rule — at
        every boundary row of an exact lattice, decided by rounding. ``np.inf`` disables it.
    opposite_tol : float, optional
        Angle, radians, within which a neighbour counts as opposite another (rule for
        ``|D_i| = 5`` and the completion directions).
    rules : {"extended", "literal"}
        ``"extended"`` (default): the rule table of the module docstring. ``"literal"``:
        Algorithm 3 exactly as printed — its ``if/elif`` has no branch for ``|D_i|`` other
        than 3, 4 and 6, so such an agent gets no new target and stays put (``u = ξ``);
        ``mirror_rule`` is then ``"undefined"``.

    Returns
    -------
    FormationStepResult

    Raises
    ------
    ValueError
        On a non-positive ``d`` or ``u_max``, an empty or reversed ``noise`` range,
        ``noise`` without ``rng``, or a weight giving non-finite or non-positive totals.

    Notes
    -----
    Without noise the centroid is a convex combination of vertices of a cell contained
    in the agent's Voronoi region of its real neighbours (mirrors and completion agents
    only cut the region), so the step stays in that region (Theorem 4.4.1). Noise can
    break this.
    """
    if not (np.isfinite(d) and d > 0):
        raise ValueError(f"d must be a positive distance, got {d}")
    if u_max is not None and not u_max > 0:
        raise ValueError(f"u_max must be > 0, got {u_max}")
    if rules not in RULE_SETS:
        raise ValueError(f"rules must be one of {RULE_SETS}, got {rules!r}")
    if not 0 < opposite_tol < np.pi / 2:
        raise ValueError(f"opposite_tol must be in (0, pi/2) radians, got {opposite_tol}")
    if noise is not None:
        low, high = (float(v) for v in noise)
        if not (np.isfinite(low) and np.isfinite(high) and low <= high):
            raise ValueError(f"noise must be a finite range (low, high) with low <= high, got {noise}")
        if rng is None:
            raise ValueError("rng (a numpy Generator) is required when noise is given")

    if horizon is not None and not horizon > 0:
        raise ValueError(f"horizon must be > 0, got {horizon}")
    real = voronoi_neighbourhood(
        position, neighbors, tol=tol, horizon=HORIZON * d if horizon is None else horizon
    )
    q = real.position
    atol = real.tol
    dpts = real.points[real.delaunay]
    n_d = len(real.delaunay)
    rule = mirror_rule(n_d)
    if rules == "literal" and n_d not in LATTICE_COUNTS:
        rule = "undefined"

    if rule == "mirror_voronoi":
        to_mirror = real.points[real.voronoi]
    elif rule.startswith("mirror_delaunay"):
        to_mirror = dpts
    elif rule == "mirror_unopposed":
        to_mirror = dpts[_unopposed(dpts - q, opposite_tol)]
    else:
        to_mirror = np.zeros((0, 2))
    mirrored = _drop_near(mirror(q, to_mirror, d), dpts, max(atol, 1e-9 * d))
    cell_points = np.vstack([dpts, mirrored])

    if len(mirrored) == 0 and real.bounded:
        cell = real  # X_i(D_i): the same cell (its vertices all lie within the horizon)
    else:
        cell = voronoi_neighbourhood(q, cell_points, tol=tol)
    virtual = np.zeros((0, 2))
    if rule != "undefined" and (rule.endswith("complete") or not cell.bounded):
        virtual = _completion(q, cell_points, d, opposite_tol)
        cell = voronoi_neighbourhood(q, np.vstack([cell_points, virtual]), tol=tol)
        if not rule.endswith("complete"):
            rule += "+complete"

    vertices = cell.vertices
    if rule == "undefined":
        weights = np.zeros(len(vertices))
        centroid = q.copy()
    elif len(vertices):
        weights = _normalised_weights(weight, vertices)
        centroid = weights @ vertices
    else:  # only when every sensed point coincides with the agent
        weights = np.zeros(0)
        centroid = q.copy()

    xi = np.zeros(2) if noise is None else rng.uniform(low, high, size=2)  # type: ignore[union-attr]
    u = centroid - q + xi
    clipped = False
    if u_max is not None:
        norm = float(np.hypot(*u))
        if norm > u_max:
            u = u * (u_max / norm)
            clipped = True
    return FormationStepResult(
        position=q,
        waypoint=q + u,
        control=u,
        centroid=centroid,
        vertices=vertices,
        weights=weights,
        mirror_rule=rule,
        n_delaunay=n_d,
        delaunay=real.delaunay,
        voronoi=real.voronoi,
        mirrored=mirrored,
        virtual=virtual,
        noise=xi,
        clipped=clipped,
    )


def formation_map(
    positions: ArrayLike,
    d: float,
    *,
    weight: Weight | None = None,
    r_max: float | None = None,
    noise: tuple[float, float] | None = None,
    rng: np.random.Generator | None = None,
    u_max: float | None = None,
    tol: float | None = None,
    horizon: float | None = None,
    rules: str = "extended",
) -> NDArray[np.float64]:
    """One synchronous iteration of Algorithm 3 for all agents: the map ``f`` of (4.12).

    Every agent calls :func:`formation_step` with all other agents (within ``r_max``)
    as sensed neighbours, on the same snapshot of positions.

    Parameters
    ----------
    positions : (N, 2) array_like
        Agent positions, metres.
    d : float
        Inter-agent distance, metres.
    weight : callable, optional
        ``φ``; ``None`` is ``φ ≡ 1`` (``k_φ = 0``: a lattice formation is stationary).
    r_max : float, optional
        Sensing radius ``R_max``, metres; ``None`` senses everybody.
    noise, rng, u_max, tol, horizon, rules
        As in :func:`formation_step`; noise is drawn agent by agent in index order.

    Returns
    -------
    (N, 2) ndarray
        Next positions ``q_i + u_i``, metres.

    Raises
    ------
    ValueError
        If ``positions`` is not ``(N, 2)`` or ``r_max`` is not positive (and as
        :func:`formation_step`).
    """
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {x.shape}")
    if r_max is not None and not r_max > 0:
        raise ValueError(f"r_max must be > 0, got {r_max}")
    out = np.empty_like(x)
    everyone = np.arange(len(x))
    for i in everyone:
        others = x[everyone != i]
        if r_max is not None:
            others = others[np.hypot(*(others - x[i]).T) <= r_max]
        out[i] = formation_step(
            x[i], others, d, weight=weight, noise=noise, rng=rng, u_max=u_max, tol=tol,
            horizon=horizon, rules=rules,
        ).waypoint
    return out


def hexagonal_lattice_defects(
    positions: ArrayLike, d: float, tol: float, *, horizon: float | None = None
) -> list[tuple[int, str]]:
    """Why a set of positions is not a hexagonal lattice formation (Definition 5).

    Definition 5 asks that every agent has 3, 4 or 6 neighbours, all at distance ``d``.
    The neighbours are counted as Delaunay neighbours, i.e. agents whose Voronoi regions
    touch (the thesis's own figures count them so: the corner agents of Fig. 4.11b have
    three neighbours, two of which share only an unbounded edge and thus a single finite
    vertex, so the literal "two shared vertices" of Definition 3 would give them one).

    Parameters
    ----------
    positions : (N, 2) array_like
        Agent positions, metres.
    d : float
        Inter-agent distance, metres.
    tol : float
        Accepted ``| ||q_i - q_j|| - d |``, metres.
    horizon : float, optional
        Classification horizon, metres, as in :func:`formation_step` (default
        :data:`HORIZON` ``· d``), so that collinear boundary rows perturbed within ``tol``
        do not gain far-away neighbours.

    Returns
    -------
    list of (int, str)
        ``(agent index, reason)``; empty when the formation is a hexagonal lattice
        formation.

    Raises
    ------
    ValueError
        If ``positions`` is not ``(N, 2)``, or ``d``/``tol`` are not positive/non-negative.
    """
    x = np.asarray(positions, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"positions must have shape (N, 2), got {x.shape}")
    if not d > 0:
        raise ValueError(f"d must be > 0, got {d}")
    if not tol >= 0:
        raise ValueError(f"tol must be >= 0, got {tol}")
    defects: list[tuple[int, str]] = []
    everyone = np.arange(len(x))
    for i in everyone:
        others = x[everyone != i]
        nb = voronoi_neighbourhood(x[i], others, horizon=HORIZON * d if horizon is None else horizon)
        n = len(nb.delaunay)
        if n not in LATTICE_COUNTS:
            defects.append((int(i), f"{n} neighbours (needs 3, 4 or 6)"))
            continue
        dist = np.hypot(*(others[nb.delaunay] - x[i]).T)
        worst = float(np.max(np.abs(dist - d)))
        if worst > tol:
            defects.append((int(i), f"neighbour distance off d by {worst:.3g} > tol {tol:.3g}"))
    return defects


def is_hexagonal_lattice_formation(
    positions: ArrayLike, d: float, tol: float, *, horizon: float | None = None
) -> bool:
    """Whether ``positions`` is a hexagonal lattice formation (Definition 5).

    See :func:`hexagonal_lattice_defects` for the parameters and the neighbour count used.
    """
    return not hexagonal_lattice_defects(positions, d, tol, horizon=horizon)


def _unopposed(rel: NDArray[np.float64], opposite_tol: float) -> NDArray[np.bool_]:
    """Which directions have no other direction within ``opposite_tol`` of their opposite."""
    unit = rel / np.hypot(rel[:, 0], rel[:, 1])[:, None]
    cos = unit @ unit.T
    np.fill_diagonal(cos, 1.0)
    return ~np.any(cos <= -np.cos(opposite_tol), axis=1)


def _drop_near(points: NDArray[np.float64], others: NDArray[np.float64], atol: float) -> NDArray[np.float64]:
    """``points`` without those within ``atol`` of any of ``others``."""
    if len(points) == 0 or len(others) == 0:
        return points
    dist = np.hypot(*(points[:, None, :] - others[None, :, :]).transpose(2, 0, 1))
    return points[np.all(dist > atol, axis=1)]


def _completion(
    q: NDArray[np.float64], points: NDArray[np.float64], d: float, opposite_tol: float
) -> NDArray[np.float64]:
    """Virtual agents at distance ``d`` in the free directions of a six-fold star."""
    rel = points - q
    if len(rel):
        near = rel[np.argmin(np.hypot(rel[:, 0], rel[:, 1]))]
        theta0 = float(np.arctan2(near[1], near[0]))
        angles = np.arctan2(rel[:, 1], rel[:, 0])
    else:
        theta0, angles = 0.0, np.zeros(0)
    star = theta0 + np.arange(6) * np.pi / 3
    free = [
        t for t in star
        if not np.any(np.abs(np.angle(np.exp(1j * (angles - t)))) < opposite_tol - 1e-12)
    ]
    free_arr = np.asarray(free)
    return q + d * np.column_stack([np.cos(free_arr), np.sin(free_arr)]).reshape(-1, 2)


def _normalised_weights(weight: Weight | None, vertices: NDArray[np.float64]) -> NDArray[np.float64]:
    """``φ(v) / Σ φ`` at the vertices, in the log domain when the weight allows it."""
    k = len(vertices)
    if weight is None:
        return np.full(k, 1.0 / k)
    log = getattr(weight, "log", None)
    if callable(log):
        g = np.asarray(log(vertices), dtype=float).reshape(k)
        if not np.all(np.isfinite(g)):
            raise ValueError("weight.log returned non-finite values at the vertices")
        w = np.exp(g - g.max())
    else:
        w = np.asarray(weight(vertices), dtype=float).reshape(k)
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("weight must return finite, non-negative values at the vertices")
    total = w.sum()
    if not total > 0:
        raise ValueError("weight must be positive at some vertex")
    return w / total
