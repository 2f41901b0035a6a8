"""Parameters of the flocking step, the safe region W it computes and what one step returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from shapely.geometry import Polygon

from commflock.agents.flocking.step.polygons import _polygons

__all__ = ["FlockingParams", "FlockingStep", "SafeRegion"]


@dataclass(frozen=True)
class FlockingParams:
    """Parameters of Algorithm 2 (lengths in metres).

    Parameters
    ----------
    d : float
        Mirror distance, the preferred inter-agent distance (Definition 4).
    r_max : float
        Sensing radius R_max; the sensing disc S_i has radius ``r_max / 2``.
    k_phi : float
        Weight exponent k_φ of ``φ = exp(-k_φ NF)``, 1/m; 0 gives the plain centroid.
    epsilon : float
        Minimum NF decrease ε of constraint (4.5), metres.
    u_max : float
        Step bound of constraint (4.9), metres.
    body_radius : float
        Agent body radius, metres.
    margin : float
        Extra clearance kept around the body, metres.
    yielding : bool
        Use the deadlock-yielding variant of §4.3.3, which drops constraint (4.5).
    yield_share : float
        Share of the distance taken towards a yielding neighbour (0.95 in the thesis).
    yield_on_stall : bool
        Also yield when blocked — a step shorter than ``u_max / 10`` that fails to lower
        NF by ε — not only after a step that raises NF (see
        :func:`commflock.agents.flocking.yielding.should_yield`); the blocked agent steps back first
        (:func:`retreat_step`).
    disc_segments : int
        Vertices of the polygons standing for the discs S_i and ``||q' - q|| < u_max``.
    quad_max_edge : float or None
        Centroid quadrature panel size; None means ``0.2 d``.
    search_resolution : float or None
        Coarse sample spacing of the waypoint search; None means ``u_max / 10``. The
        search refines to an eighth of it.
    compiled : bool
        Run the step's polygon arithmetic, centroid quadrature and (without obstacles
        in view) waypoint search with the compiled kernels of
        :mod:`commflock.agents.flocking.kernels`; False runs the numpy reference they are tested
        against. Both give the same step to round-off.
    """

    d: float
    r_max: float
    k_phi: float
    epsilon: float
    u_max: float
    body_radius: float
    margin: float
    yielding: bool = False
    yield_share: float = 0.95
    yield_on_stall: bool = True
    disc_segments: int = 64
    quad_max_edge: float | None = None
    search_resolution: float | None = None
    compiled: bool = True

    def __post_init__(self) -> None:
        for name in ("d", "r_max", "u_max"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive and finite, got {v!r}")
        for name in ("k_phi", "epsilon", "body_radius", "margin"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be non-negative and finite, got {v!r}")
        if not self.r_max / 2 > self.clearance:
            raise ValueError(
                f"r_max: r_max/2 = {self.r_max / 2} must exceed body_radius + margin = {self.clearance}"
            )
        if not 0.5 <= self.yield_share < 1.0:
            raise ValueError(f"yield_share: must be in [0.5, 1), got {self.yield_share!r}")
        if int(self.disc_segments) != self.disc_segments or self.disc_segments < 8:
            raise ValueError(f"disc_segments: must be an integer >= 8, got {self.disc_segments!r}")
        for name in ("quad_max_edge", "search_resolution"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be positive or None, got {v!r}")

    def yield_stall(self, position: ArrayLike, waypoint: ArrayLike) -> float:
        """The ``stall`` of :func:`commflock.agents.flocking.yielding.should_yield` for a step, metres.

        ε when ``yield_on_stall`` and the step is shorter than a tenth of ``u_max`` (the
        agent is blocked, not merely slowed by the flock ahead), else 0: the thesis's
        trigger alone.
        """
        step = np.asarray(waypoint, dtype=float) - np.asarray(position, dtype=float)
        blocked = float(np.hypot(step[0], step[1])) < 0.1 * self.u_max
        return float(self.epsilon) if self.yield_on_stall and blocked else 0.0

    @property
    def clearance(self) -> float:
        """δ = body_radius + margin, metres: the erosion of the safe region."""
        return float(self.body_radius + self.margin)

    @property
    def panel(self) -> float:
        """Centroid quadrature panel size, metres."""
        return float(self.quad_max_edge) if self.quad_max_edge is not None else 0.2 * self.d

    @property
    def search_step(self) -> float:
        """Coarse waypoint-search spacing, metres."""
        return float(self.search_resolution) if self.search_resolution is not None else self.u_max / 10.0


@dataclass(frozen=True)
class SafeRegion:
    """Safe region of Algorithm 2, line 11, with and without the body erosion.

    Attributes
    ----------
    convex : bool
        True when no obstacle is in view, so both are convex polygons.
    region_xy, shrunk_xy : (K, 2) ndarray
        Counter-clockwise vertices (unclosed) when ``convex``; else empty.
    mirrored : bool
        Whether mirror neighbours were used.
    polygons : (Polygon, Polygon) or None
        ``(region, shrunk)`` when not ``convex``; for a convex region they are built
        from the vertices when first asked for (the open-field step never needs them).
    region : Polygon
        ``W = V_i ∩ L_i ∩ S_i`` for a point agent, metres.
    shrunk : Polygon
        ``W_δ``: eroded half-planes and disc, configuration-space line of sight.
    """

    convex: bool
    region_xy: NDArray[np.float64] = field(repr=False)
    shrunk_xy: NDArray[np.float64] = field(repr=False)
    mirrored: bool
    polygons: tuple[Polygon, Polygon] | None = field(default=None, repr=False)

    @cached_property
    def _pair(self) -> tuple[Polygon, Polygon]:
        return self.polygons if self.polygons is not None else _polygons(self.region_xy, self.shrunk_xy)

    @property
    def region(self) -> Polygon:
        return self._pair[0]

    @property
    def shrunk(self) -> Polygon:
        return self._pair[1]

    @property
    def shrunk_empty(self) -> bool:
        """Whether ``W_δ`` is empty (without building it when convex)."""
        return self.shrunk_xy.shape[0] < 3 if self.convex else self.shrunk.is_empty


@dataclass(frozen=True)
class FlockingStep:
    """Result of :func:`flocking_step`.

    Attributes
    ----------
    waypoint : (2,) ndarray
        q', metres.
    regions : SafeRegion
        The safe region the step was computed in.
    safe_region : Polygon
        Shrunk safe region ``W_δ`` that contains the waypoint (``regions.shrunk``).
    region : Polygon
        Unshrunk ``W``, over which the centroid is taken (``regions.region``).
    centroid : (2,) ndarray
        c(W), metres (NaN when W is empty).
    stayed : bool
        No feasible point: ``q' = q``.
    mirrored : bool
        Mirror neighbours were used.
    nf_increased : bool
        ``NF(q') > NF(q)`` (possible only in the yielding variant).
    nf_before, nf_after : float
        NF(q) and NF(q'), metres.
    method : str
        ``"centroid"`` (the projection of c onto the feasible disc part satisfied all
        constraints, exact optimum), ``"search"`` (sampled, see :func:`flocking_step`),
        ``"retreat"`` (a blocked agent's step back, :func:`retreat_step`) or ``"none"``
        (stayed).
    """

    waypoint: NDArray[np.float64]
    regions: SafeRegion
    centroid: NDArray[np.float64]
    stayed: bool
    mirrored: bool
    nf_increased: bool
    nf_before: float
    nf_after: float
    method: str

    @property
    def safe_region(self) -> Polygon:
        return self.regions.shrunk

    @property
    def region(self) -> Polygon:
        return self.regions.region
