"""Footprint checks of planned motion against W: the margins a plan keeps and the batched swept checks."""

from __future__ import annotations

from typing import Iterable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from commflock.agents.vehicles.lowlevel.paths import _PathTable
from commflock.agents.vehicles.lowlevel.state import ControllerState
from commflock.agents.vehicles.lowlevel.stopping import stop_run_on, tracking_clearance
from commflock.agents.vehicles.models.bodies import DynamicCar, Holonomic, KinematicCar, Unicycle
from commflock.agents.vehicles.models.footprint import swept_violation

__all__ = ["plan_inside", "PathSweeps", "settle_sweeps"]


def _inside(st: ControllerState, poses: NDArray, margin: float = 0.0) -> int | None:
    return swept_violation(st.vehicle, poses, st.region, margin=margin, check=st._ready)


def plan_inside(st: ControllerState, poses: NDArray, driven: NDArray | float = 0.0) -> int | None:
    """Check of a planned path: one ``resolution`` more clearance than the per-tick guard
    needs, so that a guard (sampled differently) always accepts driving the plan (and the
    :func:`_plan_margin` of each sample's distance ``driven`` along it)."""
    return _inside(st, poses, _plan_margin(st, driven))


def _noise_margin(st: ControllerState, driven: ArrayLike) -> NDArray | float:
    """Clearance for the ground drift after driving ``driven`` metres open loop (0 on flat ground)."""
    prm = st.params
    if not prm.ground.enabled:
        return 0.0
    return prm.ground_sigmas * prm.ground.footprint_std(driven, st.vehicle.reach)


#: the planner's ground margin counts a tick of up to this long before the brake, seconds
_PLAN_TICK_S = 0.2


def _plan_margin(st: ControllerState, driven: NDArray | float = 0.0) -> NDArray | float:
    """Clearance of planned paths at distances ``driven`` (metres) along them, metres.

    ``resolution``, plus what the guard will want there, up to that of a tick and a full
    brake at the turning speed: the tracking lag's (:func:`_plan_lag`) and on uneven
    ground the drift bound over the distance driven. The guard of a dynamic car wants
    that much beside its manoeuvres a little ahead of it (on straights it slows the car
    where W is tighter), and nothing at the measured pose, where a plan starts. (A margin
    that was the full one from the start left a car that the ground had put closer to a
    ditch blocked on the bridge for 335 s.)
    """
    prm, veh = st.params, st.vehicle
    v = prm.turn_speed * veh.v_max
    cap = v * _PLAN_TICK_S + (veh.braking_distance(v) if isinstance(veh, DynamicCar) else 0.0)
    margin = prm.resolution + _plan_lag(st, driven, v, cap)
    if prm.ground.enabled:
        margin = margin + _noise_margin(st, np.minimum(driven, cap))
    return margin


def _plan_lag(st: ControllerState, driven: NDArray | float, v: float, cap: float) -> NDArray | float:
    """The clearance the guard keeps for a stop from up to speed ``v`` (m/s) at full lock,
    ``driven`` metres (at most ``cap``) from the measured pose, metres.

    A dynamic car there is at most as fast as ``sqrt(2 a_max driven)`` faster than it was
    (so nothing is kept where the plan starts), and its brake's :func:`tracking_clearance`
    counts; a kinematic car changes speed at once, from ``v`` and to rest after the tick
    (twice the speed lost), over its first tick, and the whole run-on of its stop counts
    (:func:`stop_run_on`: the lag's and the joint's ``fast^2 / (2 drive_accel)``).
    """
    veh, lag = st.vehicle, st.params.tracking_lag_s
    if lag <= 0.0 or not isinstance(veh, (KinematicCar, DynamicCar)):
        return 0.0
    d = np.asarray(driven, dtype=float)
    if isinstance(veh, DynamicCar):
        fast = np.minimum(v, np.sqrt(2.0 * veh.a_max * d))
        return tracking_clearance(veh, lag, fast, 0.0, veh.kappa_max, fast * veh.kappa_max, np.minimum(d, cap))
    fast = v * np.minimum(1.0, d / (v * _PLAN_TICK_S))
    return stop_run_on(veh, lag, fast, veh.kappa_max, st.params.drive_accel, speed_lost=2.0 * fast,
                       turn_rate=fast * veh.kappa_max, distance=np.minimum(d, cap))


#: the swept check of a planned path looks at every COARSE-th sample first (of the first
#: EARLY of them, where violations mostly are, then of the rest): a violation there
#: settles the path at a fraction of the cost of all samples
_COARSE = 16
_EARLY = 8


def _ranges(lo: NDArray, hi: NDArray, step: int = 1) -> tuple[NDArray, NDArray]:
    """``np.arange(lo[i], hi[i], step)`` of all i, concatenated, and the i of each."""
    counts = np.maximum(-((lo - hi) // step), 0)
    group = np.repeat(np.arange(lo.size), counts)
    first = np.cumsum(counts) - counts
    return lo[group] + step * (np.arange(group.size) - first[group]), group


class PathSweeps:
    """Paths from given poses, checked as :func:`plan_inside` checks their samples, lazily.

    First every ``_COARSE``-th sample of all paths (of their first ``_EARLY`` such
    samples in one query, then of the rest of the paths still clear), each footprint
    inflated by less than the swept check does (by the least travel over one sample
    interval on the path, in closed form, less far more than rounding): a violation
    there is one of the swept check too. Then, as asked (:meth:`settle`, :func:`settle_sweeps`:
    many paths in one query), the samples exactly as ``plan_inside(st,
    sample_path(...)[0])`` has them, up to the first coarse violation: ``feasible(j)`` is
    that check passing for path j and ``first_bad(j)`` its result.
    """

    def __init__(self, st: ControllerState, starts, paths) -> None:
        veh, prm = st.vehicle, st.params
        self.check, self.reach, self.st = st._ready, veh.reach, st
        self.margin = prm.resolution
        # with a tracking lag or on uneven ground each sample's clearance grows with the
        # distance driven to it
        self.noisy = prm.ground.enabled or (prm.tracking_lag_s > 0.0 and not isinstance(veh, (Holonomic, Unicycle)))
        self.table = t = _PathTable(veh.reach, starts, paths, prm.resolution)
        n = len(paths)
        self.bad = np.full(n, -2, dtype=np.int64)       # -2 unknown, -1 feasible, else index
        self.samples: dict[int, tuple] = {}             # j -> sample_path's arrays (a prefix)
        # each sample's footprint grows by margin plus half the travel to a neighbour; the
        # travel over one sample interval of a segment is step (1 + reach |kappa|), so the
        # least of these on the path (less far more than rounding) bounds it from below
        self.grow = np.full(n, self.margin)
        if t.owner.size:
            travel = t.step * (1.0 + veh.reach * np.abs(t.kappa))
            travel = np.maximum(travel * (1.0 - 1e-7) - 1e-9, 0.0)
            firsts = np.flatnonzero(np.diff(t.owner, prepend=-1))
            self.grow[t.owner[firsts]] += 0.5 * np.minimum.reduceat(travel, firsts)
        # first coarse violation (absolute row) per path, -1 if none
        self.coarse_bad = np.full(n, -1, dtype=np.int64)
        lo, hi = t.bounds[:-1], t.bounds[1:]
        early = lo + _EARLY * _COARSE
        short = early >= hi
        self._coarse(lo, np.where(short, hi + _COARSE - 1, early), np.arange(n))
        later = np.flatnonzero((self.coarse_bad < 0) & ~short)
        self._coarse(early[later], hi[later] + _COARSE - 1, later)

    def _coarse(self, lo: NDArray, hi: NDArray, paths: NDArray) -> None:
        """Check every ``_COARSE``-th row of ``lo[i]:hi[i]`` of paths ``paths`` (a row at or
        past the end of its path made its last) and note the first violation of each."""
        if paths.size == 0:
            return
        rows, group = _ranges(lo, hi, _COARSE)
        path = paths[group]
        rows = np.minimum(rows, self.table.bounds[path + 1] - 1)
        grow = self.grow[path]
        if self.noisy:
            grow = grow + (_plan_margin(self.st, self.table.driven(rows)) - self.margin)
        fail = ~self.check.inside(self.table.rows(rows)[0], grow)
        owners, at_first = np.unique(path[fail], return_index=True)
        self.coarse_bad[owners] = rows[fail][at_first]

    def settle(self, js) -> None:
        """Find the first violation of each path of ``js``, in one query."""
        settle_sweeps([(self, js)])

    def _to_settle(self, js):
        """The poses and inflations that settle the paths ``js`` not settled yet, and the
        function taking their check's result; None if there are none."""
        js = np.array([j for j in js if self.bad[j] == -2], dtype=np.int64)
        if js.size == 0:
            return None
        lo, hi = self.table.bounds[js], self.table.bounds[js + 1]
        cb = self.coarse_bad[js]
        stop = np.where(cb >= 0, cb, hi)                  # check rows lo:stop
        end = np.minimum(hi, stop + 1)                    # sample one more: the travel after
        rows, group = _ranges(lo, end)
        poses, seg_index, seg_s = self.table.rows(rows)
        bounds = np.zeros(js.size + 1, dtype=np.int64)
        np.cumsum(end - lo, out=bounds[1:])
        margin = _plan_margin(self.st, self.table.driven(rows)) if self.noisy else self.margin
        half = _inflation(self.reach, poses, bounds, margin)
        look = np.flatnonzero(rows < stop[group])

        def settled(ok: NDArray) -> None:
            bad = look[~ok]
            first = np.full(js.size, -1, dtype=np.int64)
            owners, at = np.unique(group[bad], return_index=True)
            first[owners] = rows[bad[at]] - lo[owners]
            for i, j in enumerate(js.tolist()):
                if first[i] >= 0:
                    self.bad[j] = first[i]
                else:                                     # the coarse violation, or none
                    self.bad[j] = cb[i] - lo[i] if cb[i] >= 0 else -1
                sl = slice(bounds[i], bounds[i + 1])
                self.samples[j] = (poses[sl], seg_index[sl], seg_s[sl])

        return poses[look], half[look], settled

    def prefix(self, j: int, n: int):
        """``sample_path``'s ``(poses, seg_index, seg_s)`` of path ``j``, first n samples."""
        have = self.samples.get(j)
        if have is None or have[0].shape[0] < n:
            a = int(self.table.bounds[j])
            have = self.table.rows(np.arange(a, a + n))
        return tuple(x[:n] for x in have)

    def first_bad(self, j: int) -> int | None:
        """Index (into path j's samples) of the first violation, or None."""
        self.settle([j])
        return None if self.bad[j] == -1 else int(self.bad[j])

    def feasible(self, j: int) -> bool:
        """Whether path j keeps the swept footprint in W."""
        if self.coarse_bad[j] >= 0:
            return False
        return self.first_bad(j) is None

    def first_feasible(self, js) -> int | None:
        """The first path of ``js`` (in that order) that is feasible, or None; the paths
        that pass the coarse check are settled together."""
        survivors = [j for j in js if self.coarse_bad[j] < 0]
        self.settle(survivors)
        return next((j for j in survivors if self.bad[j] == -1), None)


def settle_sweeps(pairs: Iterable[tuple[PathSweeps, Iterable[int]]]) -> None:
    """:meth:`PathSweeps.settle` of several sweeps (of one controller state), in one query."""
    works = [w for w in (sw._to_settle(js) for sw, js in pairs) if w is not None]
    if not works:
        return
    ok = pairs[0][0].check.inside(np.concatenate([w[0] for w in works]),
                                  np.concatenate([w[1] for w in works]))
    at = 0
    for poses, _, settled in works:
        settled(ok[at:at + poses.shape[0]])
        at += poses.shape[0]


def _inflation(reach: float, poses: NDArray, bounds: NDArray, margin: NDArray | float) -> NDArray:
    """:func:`commflock.agents.vehicles.models.footprint.swept_inflation` of each path ``bounds[j]:bounds[j + 1]`` of
    ``poses`` (the same sums), ``margin`` one value or one per pose."""
    total = poses.shape[0]
    m = np.broadcast_to(np.asarray(margin, dtype=float), (total,))
    left = m.copy()
    right = m.copy()
    if total >= 2:
        chord = np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))
        dth = np.abs(np.diff(poses[:, 2]))
        arc = chord / np.sinc(np.minimum(dth, 1.9 * np.pi) / (2.0 * np.pi))
        grow = np.maximum(m[:-1], m[1:]) + 0.5 * (arc + reach * dth)
        left[:-1] = grow
        right[1:] = grow
        left[bounds[1:] - 1] = m[bounds[1:] - 1]              # no interval across two paths
        right[bounds[:-1]] = m[bounds[:-1]]
    return np.maximum(left, right)
