"""Sampling trajectories a differential-drive or car-like robot can follow (thesis §3.2.2).

Problem B: visit N sampling points spaced at least Δ without leaving a disc of radius R
around the station point. Two patterns (Figure 3.2):

- the circle of Proposition 3.2.2, driven forward, starting at the point of the circle
  nearest the robot and going round in the sense its heading already points;
- the hexagonal lattice of Proposition 3.2.3, swept line by line (boustrophedon). The
  lattice lines are laid along the robot's heading and the robot keeps that heading the
  whole time (so a camera can stay pointed at the task): it drives forward along one line
  and in reverse along the next. An obstacle ahead makes it turn onto the next line early.

A path is an ordered tuple of sample points with one flag per leg: leg ``i`` ends at
``points[i]`` (leg 0 starts from the robot's position) and ``reverse[i]`` says whether the
robot drives it backwards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Literal, Union

import numpy as np
import shapely
from numpy.typing import ArrayLike, NDArray
from shapely.geometry.base import BaseGeometry

from commflock.agents.station.sampling import circle_points, circle_radius, hex_lattice_min_radius, hex_lattice_points

__all__ = [
    "PATTERNS",
    "Obstacle",
    "SamplingPath",
    "circle_path",
    "hex_sweep_path",
    "sampling_radius",
    "plan_sampling_path",
]

PATTERNS = ("circle", "hex")

#: An obstacle: a shapely geometry, or a predicate ``blocked((x, y)) -> bool`` on a point.
Obstacle = Union[BaseGeometry, Callable[[tuple[float, float]], bool], None]


@dataclass(frozen=True)
class SamplingPath:
    """An ordered sampling trajectory.

    Attributes
    ----------
    points : tuple of (x, y)
        Sample points in visiting order, metres (world frame).
    reverse : tuple of bool
        Per leg: True when the leg ending at ``points[i]`` is driven in reverse.
    lines : tuple of int
        Per point: the index of the lattice line it lies on, in sweep order (0 for a circle).
    """

    points: tuple[tuple[float, float], ...]
    reverse: tuple[bool, ...]
    lines: tuple[int, ...]

    def __post_init__(self) -> None:
        pts = tuple((float(x), float(y)) for x, y in self.points)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "reverse", tuple(bool(r) for r in self.reverse))
        object.__setattr__(self, "lines", tuple(int(i) for i in self.lines))
        if not len(self.reverse) == len(self.lines) == len(pts):
            raise ValueError("points, reverse and lines must have the same length")

    def __len__(self) -> int:
        return len(self.points)

    def as_array(self) -> NDArray[np.float64]:
        """The points as an (M, 2) array, metres."""
        return np.array(self.points, dtype=float).reshape(-1, 2)


def _pose(pose: ArrayLike) -> tuple[NDArray[np.float64], float]:
    p = np.asarray(pose, dtype=float).ravel()
    if p.size != 3 or not np.all(np.isfinite(p)):
        raise ValueError(f"pose must be three finite numbers (x [m], y [m], theta [rad]), got {pose!r}")
    return p[:2], float(p[2])


def _center(center: ArrayLike) -> NDArray[np.float64]:
    c = np.asarray(center, dtype=float).ravel()
    if c.size != 2 or not np.all(np.isfinite(c)):
        raise ValueError(f"center must be two finite numbers (x, y [m]), got {center!r}")
    return c


def _leg_blocker(obstacle: Obstacle, clearance: float) -> Callable[[NDArray, NDArray], bool]:
    """``blocked(a, b)``: does the leg from a to b run into the obstacle?"""
    if clearance < 0 or not math.isfinite(clearance):
        raise ValueError(f"clearance must be finite and >= 0, got {clearance!r}")
    if obstacle is None:
        return lambda a, b: False
    if isinstance(obstacle, BaseGeometry):
        shapely.prepare(obstacle)

        def blocked_geometry(a: NDArray, b: NDArray) -> bool:
            leg = shapely.points(b) if np.array_equal(a, b) else shapely.linestrings([a, b])
            return bool(shapely.distance(obstacle, leg) <= clearance)

        return blocked_geometry
    if callable(obstacle):
        return lambda a, b: bool(obstacle((float(b[0]), float(b[1]))))
    raise ValueError(
        f"obstacle must be a shapely geometry, a predicate or None, got {type(obstacle).__name__}"
    )


def circle_path(
    pose: ArrayLike,
    center: ArrayLike,
    n: int,
    radius: float,
    *,
    obstacle: Obstacle = None,
    clearance: float = 0.0,
) -> SamplingPath:
    """N samples around a circle, driven forward from the robot's pose (Fig. 3.2a).

    The first point is the point of the circle nearest the robot (straight ahead when the
    robot stands on the centre); the sense of rotation is the one the robot's heading
    points along there, so it need not turn round. Points that fall inside the obstacle
    (within ``clearance``) are left out.

    Parameters
    ----------
    pose : (3,) array_like
        Robot pose (x [m], y [m], theta [rad]).
    center : (2,) array_like
        Station point, the circle's centre, metres.
    n : int
        Number of samples N >= 1.
    radius : float
        Circle radius, metres; :func:`commflock.agents.station.sampling.circle_radius` for spacing Δ.
    obstacle : shapely geometry or predicate, optional
        Where the robot cannot go.
    clearance : float, optional
        Minimum distance to a geometric obstacle, metres.

    Returns
    -------
    SamplingPath
        All legs forward.

    Examples
    --------
    >>> path = circle_path((0.0, -1.0, 0.0), (0.0, 0.0), 4, 1.0)
    >>> [tuple(round(v, 9) + 0.0 for v in p) for p in path.points]
    [(0.0, -1.0), (1.0, 0.0), (0.0, 1.0), (-1.0, 0.0)]
    """
    p, theta = _pose(pose)
    c = _center(center)
    offset = p - c
    if math.hypot(*offset) <= 1e-12 * max(float(radius), 1e-3):
        start = theta
    else:
        start = math.atan2(offset[1], offset[0])
    heading = np.array([math.cos(theta), math.sin(theta)])
    tangent_ccw = np.array([-math.sin(start), math.cos(start)])
    clockwise = bool(heading @ tangent_ccw < 0.0)
    pts = circle_points(n, radius, center=c, start_angle=start, clockwise=clockwise)
    blocked = _leg_blocker(obstacle, clearance)
    kept = [q for q in pts if not blocked(q, q)]
    return SamplingPath(tuple(map(tuple, kept)), (False,) * len(kept), (0,) * len(kept))


def hex_sweep_path(
    pose: ArrayLike,
    center: ArrayLike,
    radius: float,
    spacing: float,
    *,
    obstacle: Obstacle = None,
    clearance: float = 0.0,
) -> SamplingPath:
    """Sweep the hexagonal lattice inside a disc line by line (Fig. 3.2b).

    The lattice of :func:`commflock.agents.station.sampling.hex_lattice_points` is turned so that its lines
    run along the robot's heading θ and put with a vertex on the station point. The sweep
    starts on the outermost line on the robot's side, drives it forward (along θ), the next
    one in reverse, and so on; the robot keeps heading θ, so a leg is driven in reverse when
    it points backwards (a sideways leg takes the direction of the line it enters).

    An obstacle ahead — a leg from the current point that would run into it — ends the line
    there: the robot turns onto the next line early, and on that line skips the points
    beyond the place where it turned (more than Δ/2 past it). Points of a line that cannot
    be entered are skipped.

    Parameters
    ----------
    pose : (3,) array_like
        Robot pose (x [m], y [m], theta [rad]).
    center : (2,) array_like
        Station point, metres.
    radius : float
        Disc radius, metres (e.g. :func:`commflock.agents.station.sampling.hex_lattice_min_radius`).
    spacing : float
        Lattice vertex distance Δ, metres.
    obstacle : shapely geometry or predicate, optional
        Where the robot cannot go: a geometry blocks a leg passing within ``clearance`` of
        it, a predicate blocks a leg whose end point it returns True for.
    clearance : float, optional
        Minimum distance to a geometric obstacle, metres.

    Returns
    -------
    SamplingPath
        Sample points in sweep order, reverse flags, line indices.

    Examples
    --------
    >>> path = hex_sweep_path((0.0, 0.0, 0.0), (0.0, 0.0), 1.0, 1.0)
    >>> len(path), path.lines, path.reverse
    (7, (0, 0, 1, 1, 1, 2, 2), (True, False, False, True, True, False, False))
    """
    p, theta = _pose(pose)
    c = _center(center)
    lattice = hex_lattice_points(radius, spacing)
    blocked = _leg_blocker(obstacle, clearance)
    cos_t, sin_t = math.cos(theta), math.sin(theta)
    to_world = np.array([[cos_t, -sin_t], [sin_t, cos_t]])
    robot = to_world.T @ (p - c)  # (along the heading, to its left)
    row_of = np.rint(lattice[:, 1] / (spacing * math.sqrt(3.0) / 2.0)).astype(int)
    rows = sorted(set(row_of.tolist()), reverse=bool(robot[1] > 0.0))
    eps = 1e-9 * float(spacing)

    points: list[NDArray] = []
    reverse: list[bool] = []
    lines: list[int] = []
    current = robot
    direction = 1.0
    line = 0
    turned_at: float | None = None  # u where the last line was cut short, else None
    for row in rows:
        v = float(lattice[row_of == row, 1][0])
        u = lattice[row_of == row, 0]
        u = u[np.argsort(direction * u)]
        if turned_at is not None:
            u = u[direction * u >= direction * turned_at - spacing / 2.0 - eps]
        visited = 0
        cut = False
        for ui in u:
            q = np.array([ui, v])
            if blocked(c + to_world @ current, c + to_world @ q):
                if visited:
                    cut = True
                    break
                continue
            along = q[0] - current[0]
            reverse.append(bool(along < -eps or (abs(along) <= eps and direction < 0)))
            points.append(c + to_world @ q)
            lines.append(line)
            current = q
            visited += 1
        if visited:
            turned_at = float(current[0]) if cut else None
            direction = -direction
            line += 1
    return SamplingPath(tuple(map(tuple, points)), tuple(reverse), tuple(lines))


def sampling_radius(pattern: Literal["circle", "hex"], n: int, spacing: float) -> float:
    """Radius a pattern needs for N samples spaced Δ, metres.

    ``"circle"``: Proposition 3.2.2. ``"hex"``: the smallest origin-centred disc holding
    N lattice vertices (never more than Proposition 3.2.3's eq. 3.2).

    Examples
    --------
    >>> round(sampling_radius("circle", 9, 0.0475), 4), round(sampling_radius("hex", 9, 0.0475), 4)
    (0.0694, 0.0823)
    """
    if pattern == "circle":
        return circle_radius(n, spacing)
    if pattern == "hex":
        return hex_lattice_min_radius(n, spacing)
    raise ValueError(f"pattern must be one of {PATTERNS}, got {pattern!r}")


def plan_sampling_path(
    pattern: Literal["circle", "hex"],
    pose: ArrayLike,
    center: ArrayLike,
    n: int,
    spacing: float,
    *,
    obstacle: Obstacle = None,
    clearance: float = 0.0,
) -> SamplingPath:
    """The sampling path of a pattern for N samples spaced at least Δ around a station point.

    Parameters
    ----------
    pattern : {"circle", "hex"}
        Circle (Prop. 3.2.2) or swept hexagonal lattice (Prop. 3.2.3).
    pose : (3,) array_like
        Robot pose (x [m], y [m], theta [rad]).
    center : (2,) array_like
        Station point, metres.
    n : int
        Number of samples N (the hex disc may hold a few more: ties in distance).
    spacing : float
        Minimum sample spacing Δ, metres.
    obstacle, clearance : optional
        As in :func:`hex_sweep_path`.

    Returns
    -------
    SamplingPath
    """
    radius = sampling_radius(pattern, n, spacing)
    if pattern == "circle":
        return circle_path(pose, center, n, radius, obstacle=obstacle, clearance=clearance)
    return hex_sweep_path(pose, center, radius, spacing, obstacle=obstacle, clearance=clearance)
