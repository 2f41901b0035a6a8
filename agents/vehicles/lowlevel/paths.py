"""Geometry of car paths: turn-then-straight legs, arcs, their sampled poses and their time cost."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.vehicles.lowlevel.state import LowLevelParams, Segment, _EPS
from commflock.agents.vehicles.models.bodies import DynamicCar, Vehicle
from commflock.agents.vehicles.models.poses import PoseState, arc_displacement, wrap_angle

__all__ = ["turn_then_straight", "sample_path"]


def _direct_arc(p: NDArray, target: tuple[float, float], direction: int) -> tuple[float, float, float]:
    """Curvature, length and half-turn of the one arc (tangent to the heading) to target."""
    dx, dy = target[0] - p[0], target[1] - p[1]
    c, s = math.cos(p[2]), math.sin(p[2])
    xt, yt = c * dx + s * dy, -s * dx + c * dy
    d2 = xt * xt + yt * yt
    kappa = 2.0 * yt / d2 if d2 > 0 else 0.0
    beta = math.atan2(yt, direction * xt)          # bearing from the direction of travel
    d = math.sqrt(d2)
    if abs(beta) < 1e-9:
        length = d
    elif abs(math.sin(beta)) > 1e-12:
        length = d * abs(beta) / abs(math.sin(beta))   # chord d subtends 2 beta
    else:
        length = math.inf                              # straight behind: no such arc
    return kappa, length, beta


def _arc_samples(p: NDArray, s_signed: float, kappa: float, spacing: float, s_from: float = 0.0) -> NDArray:
    """Poses along one arc from signed distance s_from to s_signed."""
    n = max(1, int(math.ceil(abs(s_signed - s_from) / spacing)))
    s = np.linspace(s_from, s_signed, n + 1)
    dth = kappa * s
    dx, dy = arc_displacement(p[2], s, dth)
    return np.stack([p[0] + dx, p[1] + dy, p[2] + dth], axis=1)


def turn_then_straight(pose: ArrayLike, target: ArrayLike, r: float, direction: int,
                       side: int) -> tuple[float, float] | None:
    """The minimum-radius turn then straight line from a pose to a point (heading free).

    Parameters
    ----------
    pose : (3,) array_like
        ``x, y, theta`` of the reference point, metres and radians.
    target : (2,) array_like
        Metres.
    r : float
        Turning radius, metres.
    direction : int
        +1 driving forward, -1 reversing.
    side : int
        +1 turning about a centre on the car's left, -1 on its right.

    Returns
    -------
    (arc, straight) or None
        Lengths driven on the arc and on the line, metres; None when the target is
        strictly inside that turning circle.

    Examples
    --------
    >>> turn_then_straight((0, 0, 0), (1, 1), 1.0, +1, +1)      # a quarter circle
    (1.5707963267948966, 0.0)
    >>> [round(v, 6) for v in turn_then_straight((0, 0, 0), (-3, 0), 1.0, -1, +1)]
    [0.0, 3.0]
    """
    x, y, th = float(pose[0]), float(pose[1]), float(pose[2])
    tx, ty = float(target[0]), float(target[1])
    c, s = math.cos(th), math.sin(th)
    dx, dy = tx - x, ty - y
    X = direction * (c * dx + s * dy)
    Y = side * (-s * dx + c * dy)
    px, py = X, Y - r
    rho2 = px * px + py * py
    if rho2 < r * r * (1.0 - 1e-12):
        return None
    line = math.sqrt(max(rho2 - r * r, 0.0))
    phi = (math.atan2(py, px) + math.atan2(r, line)) % (2.0 * math.pi)
    if phi > 2.0 * math.pi - 1e-9:
        phi = 0.0
    return r * phi, line


def _advance(p, seg: Segment, s: float | None = None) -> tuple[float, float, float]:
    """Pose after driving ``s`` (default all) of ``seg`` from ``p`` (scalar arc_displacement)."""
    return _advance_by(p, seg.direction, seg.curvature, seg.length if s is None else s)


def _advance_by(p, direction: int, curvature: float, length: float) -> tuple[float, float, float]:
    ss = direction * length
    half = 0.5 * curvature * ss
    chord = ss * (math.sin(half) / half if abs(half) > 1e-8 else 1.0 - half * half / 6.0)
    mid = p[2] + half
    return (p[0] + chord * math.cos(mid), p[1] + chord * math.sin(mid), p[2] + 2.0 * half)


def _with_ends(p, segs: list[Segment]) -> tuple[tuple[Segment, ...], tuple[float, float, float]]:
    """Segments to commit to, with their end poses; arcs are split into pieces of at most a
    quarter turn so that the remaining part can be read off the heading unambiguously."""
    out = []
    p = (float(p[0]), float(p[1]), float(p[2]))
    for seg in segs:
        turn = abs(seg.curvature) * seg.length
        pieces = max(1, math.ceil(turn / (math.pi / 2.0) - 1e-9))
        piece = Segment(seg.direction, seg.curvature, seg.length / pieces)
        for _ in range(pieces):
            p = _advance(p, piece)
            out.append(Segment(piece.direction, piece.curvature, piece.length, p))
    return tuple(out), p


def _leg(p: NDArray, target, r: float, direction: int, side: int) -> list[Segment] | None:
    cs = turn_then_straight(p, target, r, direction, side)
    return None if cs is None else _Leg(direction, side / r, *cs).segments()


class _Leg(NamedTuple):
    """A turn-then-straight leg by its lengths (its segments made only when needed)."""

    direction: int
    curvature: float
    arc: float
    line: float

    def segments(self) -> list[Segment]:
        segs = []
        if self.arc > _EPS:
            segs.append(Segment(self.direction, self.curvature, self.arc))
        if self.line > _EPS:
            segs.append(Segment(self.direction, 0.0, self.line))
        return segs

    def cost(self, veh: Vehicle, prm: LowLevelParams, gear: int) -> float:
        """``_cost(veh, prm, self.segments(), gear)``, the same sums."""
        t, owe = 0.0, gear != 0 and self.direction != gear
        for length, kappa in ((self.arc, self.curvature), (self.line, 0.0)):
            if length > _EPS:
                if owe:
                    t += prm.gear_penalty
                    owe = False
                frac = prm.turn_speed if abs(kappa) > _EPS else 1.0        # as _speed_cap
                if self.direction < 0:
                    frac = min(frac, prm.reverse_speed)
                t += length / (frac * veh.v_max)
        return t

    def end(self, p) -> tuple[float, float, float]:
        """The pose at its end from ``p``, as ``_advance`` over its segments."""
        if self.arc > _EPS:
            p = _advance_by(p, self.direction, self.curvature, self.arc)
        if self.line > _EPS:
            p = _advance_by(p, self.direction, 0.0, self.line)
        return p


def _final_segments(c) -> list[Segment]:
    """The segments after the prefix of a candidate of :func:`_candidates`."""
    return c[3].segments() if isinstance(c[3], _Leg) else c[3]


def sample_path(vehicle: Vehicle, pose: ArrayLike, segments, resolution: float):
    """Poses along a car path, spaced so that no footprint point moves more than 2·resolution.

    Parameters
    ----------
    vehicle : Vehicle
    pose : (3,) array_like
        Start pose, metres and radians.
    segments : sequence of Segment
    resolution : float
        Metres.

    Returns
    -------
    poses : (N, 3) ndarray
        Including the start pose.
    seg_index : (N,) ndarray of int
        Which segment each sample lies on (-1 for the start).
    seg_s : (N,) ndarray
        Distance driven along that segment, metres.
    """
    table = _PathTable(vehicle.reach, [pose], [segments], resolution)
    return table.rows(np.arange(table.bounds[-1]))


class _PathTable:
    """The samples of many car paths (each as :func:`sample_path` has it), computed for
    any chosen rows only. Path j has rows ``bounds[j]:bounds[j + 1]``, its start first."""

    def __init__(self, reach: float, starts, paths, resolution: float) -> None:
        flat = [(j, i, seg.direction, seg.curvature, seg.length)
                for j, segments in enumerate(paths) for i, seg in enumerate(segments)]
        table = np.array(flat, dtype=float).reshape(-1, 5)
        table = table[table[:, 4] > 0.0]
        self.owner = table[:, 0].astype(np.int64)
        self.index = table[:, 1].astype(np.int64)
        self.sign, self.kappa, self.length = table[:, 2], table[:, 3], table[:, 4]
        # samples per segment: as many as keep them 2 resolution apart for every point
        spacing = 2.0 * resolution / (1.0 + reach * np.abs(self.kappa))
        self.count = np.maximum(np.ceil(self.length / spacing), 1.0).astype(np.int64)
        self.step = self.length / self.count
        self.start = np.array([(q[0], q[1], q[2]) for q in starts], dtype=float).reshape(-1, 3)
        self.bounds = np.zeros(len(paths) + 1, dtype=np.int64)
        np.cumsum(np.bincount(self.owner, weights=self.count, minlength=len(paths)).astype(np.int64) + 1,
                  out=self.bounds[1:])
        # absolute row of each segment's first sample (its start is the row before), and
        # the rank of each segment on its path
        before = np.cumsum(self.count) - self.count
        at_path_start = np.searchsorted(self.owner, self.owner, side="left")
        self.first = self.bounds[self.owner] + 1 + before - before[at_path_start]
        rank = np.arange(self.owner.size) - at_path_start
        # distance driven on the path before each segment
        total = np.cumsum(self.length) - self.length
        self.offset = total - total[at_path_start]
        # the pose each segment starts from: the last sample of the one before
        self.seg_start = np.empty((self.owner.size, 3))
        here = self.start.copy()
        for r in range(int(rank.max()) + 1 if rank.size else 0):
            sel = np.flatnonzero(rank == r)
            self.seg_start[sel] = here[self.owner[sel]]
            here[self.owner[sel]] = self._along(sel, self.length[sel])

    def _along(self, seg: NDArray, s: NDArray) -> NDArray:
        """Poses at unsigned distances s along segments seg from their starts."""
        q = self.seg_start[seg]
        sd = self.sign[seg] * s
        dth = self.kappa[seg] * sd
        chord = sd * np.sinc(dth / (2.0 * np.pi))           # as arc_displacement
        mid = q[:, 2] + 0.5 * dth
        return np.stack([q[:, 0] + chord * np.cos(mid), q[:, 1] + chord * np.sin(mid), q[:, 2] + dth], axis=1)

    def locate(self, rows: NDArray):
        """Segment (-1 for a path start) and sample number k >= 1 on it of each row."""
        if self.owner.size == 0:
            return np.full(rows.shape, -1, dtype=np.int64), np.zeros(rows.shape, dtype=np.int64)
        seg = np.searchsorted(self.first, rows, side="right") - 1
        at = np.maximum(seg, 0)
        k = rows - self.first[at] + 1
        return np.where((seg < 0) | (k > self.count[at]), -1, seg), k

    def driven(self, rows: NDArray) -> NDArray:
        """Distance driven along its path to each of the given absolute rows, metres."""
        seg, k = self.locate(rows)
        on = seg >= 0
        out = np.zeros(rows.size)
        if on.any():
            sg, kk = seg[on], k[on]
            s = np.where(kk == self.count[sg], self.length[sg], kk.astype(float) * self.step[sg])
            out[on] = self.offset[sg] + s
        return out

    def rows(self, rows: NDArray):
        """``sample_path``'s ``(poses, seg_index, seg_s)`` at the given absolute rows."""
        seg, k = self.locate(rows)
        on = seg >= 0
        poses = np.empty((rows.size, 3))
        seg_index = np.full(rows.size, -1, dtype=np.int64)
        seg_s = np.zeros(rows.size)
        if not on.all():
            path = np.searchsorted(self.bounds, rows[~on], side="right") - 1
            poses[~on] = self.start[path]
        if on.any():
            sg, kk = seg[on], k[on]
            s = np.where(kk == self.count[sg], self.length[sg], kk.astype(float) * self.step[sg])
            poses[on] = self._along(sg, s)
            seg_index[on] = self.index[sg]
            seg_s[on] = s
        return poses, seg_index, seg_s


def _speed_cap(veh: Vehicle, prm: LowLevelParams, seg: Segment) -> float:
    frac = 1.0
    if abs(seg.curvature) > _EPS:
        frac = prm.turn_speed
    if seg.direction < 0:
        frac = min(frac, prm.reverse_speed)
    return frac * veh.v_max


def _cost(veh: Vehicle, prm: LowLevelParams, segs, gear: int) -> float:
    """Time to drive ``segs`` starting in gear ``gear`` (0: standing), seconds."""
    t = 0.0
    turn, back, v_max = prm.turn_speed, prm.reverse_speed, veh.v_max
    for seg in segs:
        length = seg.length
        if length <= 0.0:
            continue
        direction = seg.direction
        if gear != 0 and direction != gear:
            t += prm.gear_penalty
        gear = direction
        frac = turn if abs(seg.curvature) > _EPS else 1.0        # as _speed_cap
        if direction < 0:
            frac = min(frac, back)
        t += length / (frac * v_max)
    return t


def _remaining(seg: Segment, p: NDArray) -> float:
    ex, ey, eth = seg.end
    if abs(seg.curvature) > _EPS:
        return wrap_angle(eth - p[2]) / (seg.curvature * seg.direction)
    return seg.direction * ((ex - p[0]) * math.cos(p[2]) + (ey - p[1]) * math.sin(p[2]))


def _gear(veh: Vehicle, pose: PoseState) -> int:
    if isinstance(veh, DynamicCar) and abs(pose.speed) > 1e-6:
        return 1 if pose.speed > 0 else -1
    return 0
