"""The ``station`` behavior: communication-aware positioning around a fixed point (§3.2, §3.4).

A robot that is to stand at a station point, and may deviate from it by at most R,
samples the RSS at N points spaced at least Δ (a circle or a swept hexagonal lattice,
:mod:`commflock.agents.station.sampling_paths`) and then either

- ``best``: samples all of them and returns to the best one (the §3.4 experiment), or
- ``first-above``: estimates the local average from the first few samples and stops at
  the first later point that beats it by G dB (§3.2, the alternative that needs no
  accurate navigation back); when none does, it returns to the best point after all.

N is given, or follows from (G, P) by Proposition 3.2.1 (:func:`commflock.agents.station.sampling.samples_needed`).

This module is the pure logic: :func:`station_step` maps ``(state, inputs, params)`` to
``(state, output)`` deterministically, so a replay can re-run it from recorded inputs.

Conventions
-----------
- A sample is taken at a path point when the robot is within ``tolerance`` of it and
  stopped (speed at most ``stop_speed``); it is the mean, in dB, of the RSSI readings of
  ``readings_per_sample`` consecutive such ticks. A tick with no link (``None``) counts
  as a reading without a value; a sample whose readings all lack a value has no value
  and ranks below every other. Leaving the point restarts its readings.
- The local average (``first-above``) is the mean, in dB, of the valued samples among the
  first ``n_baseline`` (default ``max(3, ceil(N/3))``, kept below N); when none of them
  has a value, the strategy falls back to ``best``.
- ``best`` returns to the station point itself when no sample has a value.
- The speed is the displacement since the previous tick over the elapsed time, unless the
  inputs carry a measured speed; on the first tick it is unknown (not stopped).
- With ``point_timeout`` set, a leg that has not ended in a sample that long after it
  began (the previous sample, or the first tick) is given up: the point is *skipped*
  (no sample; it is listed in ``skipped``) and the robot goes on to the next one, or
  back to the best point after the last. A way back that takes that long ends the run
  (``done``) where the robot is, its target unchanged. A car whose turning radius, or
  whose neighbours, keep it from a point then moves on instead of waiting there for
  good. Without it (the default) the robot waits at a point until it samples it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Literal

from commflock.agents.station.sampling import samples_needed
from commflock.agents.station.sampling_paths import PATTERNS, Obstacle, plan_sampling_path, sampling_radius

__all__ = [
    "WAVELENGTH_2G4_M",
    "DEFAULT_SPACING_M",
    "STRATEGIES",
    "RETURN_TO",
    "MODES",
    "StationParams",
    "StationInputs",
    "Sample",
    "StationState",
    "StationOutput",
    "station_step",
]

#: Carrier wavelength at 2.4 GHz, metres (thesis §2.4).
WAVELENGTH_2G4_M: float = 0.125
#: Decorrelation distance 0.38 λ at 2.4 GHz, metres (thesis §2.4.2: 4.75 cm).
DEFAULT_SPACING_M: float = 0.38 * WAVELENGTH_2G4_M

STRATEGIES = ("best", "first-above")
#: where ``best`` goes back to: the best sample's path point, or where it was taken
RETURN_TO = ("point", "position")
#: Modes of the output; ``start`` is only the state before the first tick.
MODES = ("sampling", "returning", "done")


def _finite(name: str, value: float) -> float:
    x = float(value)
    if not math.isfinite(x):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return x


def _positive(name: str, value: float) -> float:
    x = _finite(name, value)
    if x <= 0.0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    return x


def _whole(name: str, value: object, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}")
    return value


@dataclass(frozen=True)
class StationParams:
    """Parameters of the station behavior.

    Attributes
    ----------
    station : (x, y)
        The station point, metres.
    allowed_deviation : float
        R: how far from the station point the robot may go, metres.
    n_samples : int, optional
        N, the number of sample points. When None, N = samples_needed(gain_db, probability).
    gain_db : float, optional
        G, dB: the gain sought (over the nominal power for Prop. 3.2.1; over the local
        average for ``first-above``). Required by ``first-above`` and when N is not given.
    probability : float, optional
        P, in (0, 1): the probability of reaching G; required when N is not given.
    spacing : float
        Δ, minimum distance between sample points, metres (default 0.38 λ at 2.4 GHz).
    pattern : {"circle", "hex"}
        Sampling trajectory.
    strategy : {"best", "first-above"}
        Return to the best point, or stop at the first later point beating the local
        average by G.
    n_baseline : int, optional
        Samples that estimate the local average (``first-above``); default max(3, ⌈N/3⌉),
        at most N - 1.
    tolerance : float
        How close to a point the robot must be to sample it or to have arrived, metres
        (below Δ/2).
    stop_speed : float
        Highest speed that counts as stopped, m/s.
    readings_per_sample : int
        RSSI readings (consecutive stopped ticks) averaged into one sample.
    obstacle : shapely geometry or predicate, optional
        Where the robot cannot go while sampling (see :func:`commflock.agents.station.sampling_paths.hex_sweep_path`).
    clearance : float
        Minimum distance to a geometric obstacle, metres.
    point_timeout : float, optional
        Seconds a leg may take before its point is skipped (see the module's
        conventions); None: never skip.
    return_to : {"point", "position"}
        Go back to the best sample's path point, or to where the robot stood when it
        took it (``Sample.position``: up to ``tolerance`` from the point, which at 2.4 GHz
        is a good share of the fading's 6 cm correlation; for a robot that stops less
        precisely than it samples, e.g. a car under two levels).

    Derived (read-only): ``n`` (resolved N), ``baseline`` (resolved n_baseline) and
    ``radius`` (the pattern's radius for N samples, at most R).
    """

    station: tuple[float, float]
    allowed_deviation: float
    n_samples: int | None = None
    gain_db: float | None = None
    probability: float | None = None
    spacing: float = DEFAULT_SPACING_M
    pattern: Literal["circle", "hex"] = "circle"
    strategy: Literal["best", "first-above"] = "best"
    n_baseline: int | None = None
    tolerance: float = 0.01
    stop_speed: float = 0.01
    readings_per_sample: int = 1
    obstacle: Obstacle = None
    clearance: float = 0.0
    point_timeout: float | None = None
    return_to: Literal["point", "position"] = "point"
    n: int = field(init=False, repr=False)
    baseline: int = field(init=False, repr=False)
    radius: float = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if len(tuple(self.station)) != 2:
            raise ValueError(f"station must be a point (x, y), got {self.station!r}")
        station = tuple(_finite("station", v) for v in self.station)
        object.__setattr__(self, "station", station)
        deviation = _finite("allowed_deviation", self.allowed_deviation)
        if deviation < 0.0:
            raise ValueError(f"allowed_deviation must be >= 0, got {self.allowed_deviation!r}")
        spacing = _positive("spacing", self.spacing)
        if self.pattern not in PATTERNS:
            raise ValueError(f"pattern must be one of {PATTERNS}, got {self.pattern!r}")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if self.gain_db is not None:
            _finite("gain_db", self.gain_db)
        if self.strategy == "first-above" and self.gain_db is None:
            raise ValueError("gain_db is required by strategy 'first-above'")
        if self.n_samples is not None:
            n = _whole("n_samples", self.n_samples, 1)
        elif self.gain_db is None or self.probability is None:
            raise ValueError("give n_samples, or both gain_db and probability (Proposition 3.2.1)")
        else:
            n = samples_needed(self.gain_db, self.probability)
        if self.strategy == "first-above" and n < 2:
            raise ValueError(
                f"strategy 'first-above' needs n_samples >= 2 (a baseline and a later sample), got {n}"
            )
        tolerance = _positive("tolerance", self.tolerance)
        if tolerance >= spacing / 2.0:
            raise ValueError(f"tolerance must be below spacing/2 = {spacing / 2.0:.4g} m, got {tolerance!r}")
        _positive("stop_speed", self.stop_speed)
        _whole("readings_per_sample", self.readings_per_sample, 1)
        if self.point_timeout is not None:
            _positive("point_timeout", self.point_timeout)
        if self.return_to not in RETURN_TO:
            raise ValueError(f"return_to must be one of {RETURN_TO}, got {self.return_to!r}")
        if self.n_baseline is None:
            baseline = min(max(3, math.ceil(n / 3)), n - 1)
        else:
            baseline = _whole("n_baseline", self.n_baseline, 1)
            if baseline >= n:
                raise ValueError(f"n_baseline must be below N = {n}, got {baseline}")
        radius = sampling_radius(self.pattern, n, spacing)
        if radius > deviation + 1e-12:
            raise ValueError(
                f"allowed_deviation {deviation:.4g} m is too small for {n} samples spaced "
                f"{spacing:.4g} m on a {self.pattern}: it needs {radius:.4g} m "
                "(allow more deviation, a smaller spacing or fewer samples)"
            )
        object.__setattr__(self, "n", n)
        object.__setattr__(self, "baseline", baseline)
        object.__setattr__(self, "radius", radius)


@dataclass(frozen=True)
class StationInputs:
    """What the behavior reads at one tick.

    Attributes
    ----------
    pose : (x, y, theta)
        Own pose, metres and radians.
    rssi_dbm : int or None
        Latest RSSI reading, dBm; None when there is no link.
    time : float
        Clock time, seconds (increasing from tick to tick).
    speed : float, optional
        Measured speed, m/s; when None it is estimated from the previous tick's pose.
    """

    pose: tuple[float, float, float]
    rssi_dbm: int | None
    time: float
    speed: float | None = None


@dataclass(frozen=True)
class Sample:
    """One RSS sample.

    Attributes
    ----------
    point : (x, y)
        The path point sampled, metres.
    position : (x, y)
        Where the robot stood when the sample completed, metres.
    rssi_dbm : float or None
        Mean of the readings, dBm; None when none of them had a link.
    time : float
        When the sample completed, seconds.
    """

    point: tuple[float, float]
    position: tuple[float, float]
    rssi_dbm: float | None
    time: float


@dataclass(frozen=True)
class StationState:
    """The behavior's whole memory; ``StationState()`` is the state before the first tick.

    Attributes
    ----------
    mode : str
        ``"start"``, then ``"sampling"``, ``"returning"`` or ``"done"``.
    path : tuple of (x, y)
        The sampling path, planned on the first tick from the robot's pose.
    path_reverse : tuple of bool
        Per leg of the path: driven in reverse.
    index : int
        The next path point to sample.
    readings : tuple
        Readings collected so far at ``path[index]``.
    samples : tuple of Sample
        Samples taken so far, in order.
    local_average_db : float or None
        The local average once estimated (``first-above``), dBm.
    target : (x, y) or None
        The current waypoint.
    reverse : bool
        Whether the leg to the target is driven in reverse.
    last_position : (x, y) or None
        Position at the previous tick, metres.
    last_time : float or None
        Time of the previous tick, seconds.
    leg_start : float or None
        When the leg to the current target began, seconds.
    skipped : tuple of (x, y)
        Path points given up (``point_timeout``), in order.
    """

    mode: str = "start"
    path: tuple[tuple[float, float], ...] = ()
    path_reverse: tuple[bool, ...] = ()
    index: int = 0
    readings: tuple[int | None, ...] = ()
    samples: tuple[Sample, ...] = ()
    local_average_db: float | None = None
    target: tuple[float, float] | None = None
    reverse: bool = False
    last_position: tuple[float, float] | None = None
    last_time: float | None = None
    leg_start: float | None = None
    skipped: tuple[tuple[float, float], ...] = ()


@dataclass(frozen=True)
class StationOutput:
    """What the behavior says at one tick.

    Attributes
    ----------
    target : (x, y)
        The waypoint to go to (or stay at), metres.
    mode : str
        ``"sampling"``, ``"returning"`` or ``"done"``.
    samples : tuple of Sample
        Samples taken so far.
    reverse : bool
        Drive the leg to the target in reverse.
    local_average_db : float or None
        The estimated local average (``first-above``), dBm.
    skipped : tuple of (x, y)
        Path points given up so far (``point_timeout``).
    """

    target: tuple[float, float]
    mode: str
    samples: tuple[Sample, ...]
    reverse: bool
    local_average_db: float | None
    skipped: tuple[tuple[float, float], ...] = ()


def _check_inputs(inputs: StationInputs) -> tuple[tuple[float, float], float, float, int | None]:
    pose = tuple(inputs.pose)
    if len(pose) != 3:
        raise ValueError(f"inputs.pose must be (x, y, theta), got {inputs.pose!r}")
    x, y, theta = (_finite("inputs.pose", v) for v in pose)
    t = _finite("inputs.time", inputs.time)
    rssi = inputs.rssi_dbm
    if rssi is not None and (isinstance(rssi, bool) or not isinstance(rssi, int)):
        raise ValueError(f"inputs.rssi_dbm must be an int (dBm) or None, got {rssi!r}")
    return (x, y), theta, t, rssi


def _speed(state: StationState, position: tuple[float, float], t: float, inputs: StationInputs) -> float:
    if inputs.speed is not None:
        return abs(_finite("inputs.speed", inputs.speed))
    if state.last_position is None or state.last_time is None:
        return math.inf
    dt = t - state.last_time
    if dt <= 0.0:
        raise ValueError(f"inputs.time must increase from tick to tick: {state.last_time!r} then {t!r}")
    return math.dist(position, state.last_position) / dt


def _best_point(samples: tuple[Sample, ...], params: StationParams) -> tuple[float, float]:
    valued = [s for s in samples if s.rssi_dbm is not None]
    if not valued:
        return params.station
    best = max(valued, key=lambda s: s.rssi_dbm)  # first of equals wins
    return best.position if params.return_to == "position" else best.point


def _mean(values: list[float]) -> float:
    return math.fsum(values) / len(values)


def station_step(
    state: StationState, inputs: StationInputs, params: StationParams
) -> tuple[StationState, StationOutput]:
    """Advance the station behavior by one tick (pure and deterministic).

    Parameters
    ----------
    state : StationState
        The state after the previous tick (``StationState()`` before the first).
    inputs : StationInputs
        Own pose, latest RSSI (int dBm or None), time.
    params : StationParams
        The behavior's parameters.

    Returns
    -------
    (StationState, StationOutput)
        The next state, and the waypoint, mode and samples of this tick.

    Examples
    --------
    >>> params = StationParams(station=(0.0, 0.0), allowed_deviation=0.1, n_samples=4)
    >>> state, out = station_step(StationState(), StationInputs((0.0, 0.0, 0.0), -70, 0.0), params)
    >>> out.mode, tuple(round(v, 4) for v in out.target)
    ('sampling', (0.0336, 0.0))
    """
    position, theta, t, rssi = _check_inputs(inputs)
    speed = _speed(state, position, t, inputs)

    if state.mode == "start":
        path = plan_sampling_path(
            params.pattern,
            (position[0], position[1], theta),
            params.station,
            params.n,
            params.spacing,
            obstacle=params.obstacle,
            clearance=params.clearance,
        )
        if len(path):
            state = replace(
                state,
                mode="sampling",
                path=path.points,
                path_reverse=path.reverse,
                target=path.points[0],
                reverse=path.reverse[0],
                leg_start=t,
            )
        else:  # every point blocked: nothing to sample, stay at the station point
            state = replace(state, mode="returning", target=params.station, reverse=False, leg_start=t)

    settled = speed <= params.stop_speed
    if state.mode == "sampling":
        point = state.path[state.index]
        if settled and math.dist(position, point) <= params.tolerance:
            readings = state.readings + (rssi,)
            if len(readings) < params.readings_per_sample:
                state = replace(state, readings=readings)
            else:
                state = _record(state, readings, position, theta, t, params)
        elif _overdue(state, t, params):
            state = _skip(state, position, theta, t, params)
        elif state.readings:
            state = replace(state, readings=())

    if state.mode == "returning":
        if settled and math.dist(position, state.target) <= params.tolerance:
            state = replace(state, mode="done")
        elif _overdue(state, t, params):
            state = replace(state, mode="done")

    state = replace(state, last_position=position, last_time=t)
    output = StationOutput(
        target=state.target,
        mode=state.mode,
        samples=state.samples,
        reverse=state.reverse,
        local_average_db=state.local_average_db,
        skipped=state.skipped,
    )
    return state, output


def _overdue(state: StationState, t: float, params: StationParams) -> bool:
    """Whether the leg to the current target has taken longer than ``point_timeout``."""
    return (params.point_timeout is not None and state.leg_start is not None
            and t - state.leg_start > params.point_timeout)


def _skip(state: StationState, position: tuple[float, float], theta: float, t: float,
          params: StationParams) -> StationState:
    """Give up ``path[index]`` (no sample) and go on to the next point, or back to the best."""
    skipped = state.skipped + (state.path[state.index],)
    index = state.index + 1
    if index < len(state.path):
        return replace(state, index=index, readings=(), skipped=skipped, target=state.path[index],
                       reverse=state.path_reverse[index], leg_start=t)
    return replace(_way_back(state, position, theta, params), index=index, readings=(), skipped=skipped,
                   leg_start=t)


def _way_back(state: StationState, position: tuple[float, float], theta: float,
              params: StationParams) -> StationState:
    """Head back to the best sample taken so far (``returning``)."""
    best = _best_point(state.samples, params)
    # The hex sweep keeps the heading throughout, so its way back is reversed when the best
    # point lies behind the robot; the circle is driven forward, and so is its way back.
    behind = (best[0] - position[0]) * math.cos(theta) + (best[1] - position[1]) * math.sin(theta) < 0.0
    return replace(state, mode="returning", target=best, reverse=params.pattern == "hex" and behind)


def _record(
    state: StationState,
    readings: tuple[int | None, ...],
    position: tuple[float, float],
    theta: float,
    t: float,
    params: StationParams,
) -> StationState:
    """Complete the sample at ``path[index]`` and decide where to go next."""
    values = [float(r) for r in readings if r is not None]
    sample = Sample(state.path[state.index], position, _mean(values) if values else None, t)
    samples = state.samples + (sample,)
    index = state.index + 1
    average = state.local_average_db
    if params.strategy == "first-above":
        if len(samples) == params.baseline:
            baseline = [s.rssi_dbm for s in samples if s.rssi_dbm is not None]
            average = _mean(baseline) if baseline else None
        elif (
            len(samples) > params.baseline
            and average is not None
            and sample.rssi_dbm is not None
            and sample.rssi_dbm >= average + params.gain_db
        ):
            return replace(
                state, mode="done", index=index, readings=(), samples=samples,
                local_average_db=average, target=sample.point, reverse=False, leg_start=t,
            )
    if index < len(state.path):
        return replace(
            state, index=index, readings=(), samples=samples, local_average_db=average,
            target=state.path[index], reverse=state.path_reverse[index], leg_start=t,
        )
    state = replace(state, index=index, readings=(), samples=samples, local_average_db=average, leg_start=t)
    return _way_back(state, position, theta, params)
