"""The parameter records of the built-in behaviors, the two levels and the radio.

A group's ``params`` table is read by three records at once: its behavior's
(:data:`BEHAVIOR_SETTINGS`), its vehicle kind's (:data:`commflock.bus.vehicles.VEHICLE_SETTINGS`)
and the two levels' (:class:`TwoLevelSettings`); a key none of them declares is an error
(:func:`parse_group_settings`). They live on the bus floor, beside the scenario types,
because the scenario check that ``commflock validate`` runs must know them without
importing the agents, and the world and the radio read theirs too.

A field whose default depends on other values (``epsilon``: 0.01 d) is None when not
given; its reader computes the default, as ``default_doc`` says.
"""

from __future__ import annotations

import importlib
import math
from dataclasses import dataclass
from typing import Any

from commflock.bus.errors import ScenarioError
from commflock.bus.params import (InvalidParam, Point, Points, Tables, is_record, param, parse_record, record_params,
                                  unknown_key)
from commflock.bus.vehicles import VEHICLE_SETTINGS, VehicleKind

__all__ = [
    "HoldSettings",
    "GoToSettings",
    "FlockingSettings",
    "FormationSettings",
    "StationSettings",
    "TrackSettings",
    "DiversitySettings",
    "SensorSettings",
    "RelaySettings",
    "TwoLevelSettings",
    "RadioSettings",
    "BEHAVIOR_SETTINGS",
    "GroupSettings",
    "behavior_settings_type",
    "group_param_names",
    "parse_group_settings",
    "resolve_records",
]


@dataclass(frozen=True)
class HoldSettings:
    """``hold`` takes no parameters."""


@dataclass(frozen=True)
class GoToSettings:
    """``goto`` takes no parameters (its speed is the group's ``v_max``)."""


@dataclass(frozen=True)
class FlockingSettings:
    """``flocking``: Voronoi flocking with obstacles towards a goal (Algorithm 2, §4.2–§4.3)."""

    d: float = param(1.0, unit="m", lo=0.0, lo_open=True, doc="preferred inter-agent distance, the mirror distance")
    k_phi: float = param(1.0, unit="1/m", lo=0.0, doc="weight exponent of φ = exp(−k_φ NF); 0: the plain centroid")
    epsilon: float | None = param(None, unit="m", lo=0.0, default_doc="0.01 d",
                                  doc="least NF decrease per step, constraint (4.5)")
    u_max: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="v_max · plan period",
                                doc="step bound (4.9)")
    margin_m: float | None = param(None, unit="m", lo=0.0, default_doc="0.05 d",
                                   doc="clearance kept beyond the body radius")
    xi: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="d / 4",
                             doc="navigation-function grid spacing ξ")
    yielding: bool = param(False, doc="the deadlock-yielding variant of §4.3.3 (drops (4.5))")
    yield_share: float = param(0.95, lo=0.0, hi=1.0, doc="share of the distance taken towards a yielding neighbour")
    yield_ticks: int = param(1, lo=1, doc="ticks a yielding agent stands still")
    yield_on_stall: bool = param(True, doc="a blocked agent yields too, stepping back first "
                                           "(false: only a step that raises NF)")
    silent_as_obstacles: bool = param(True, doc="bodies reported silent are obstacles, not flockmates")
    los_pairs: Points | None = param(None, unit="agent ids", default_doc="none",
                                     doc="pairs of agents of the group that keep line of sight: [[i, j], ...] "
                                         "(docs/behaviors.md, Line of sight between pairs)")

    def __post_init__(self) -> None:
        seen: set[tuple[int, int]] = set()
        for n, (i, j) in enumerate(self.los_pairs or ()):
            if not (i.is_integer() and j.is_integer() and i >= 0 and j >= 0):
                raise InvalidParam(f"los_pairs[{n}]", f"expected two agent ids (integers >= 0), got [{i:g}, {j:g}]")
            if i == j:
                raise InvalidParam(f"los_pairs[{n}]", f"pairs agent {i:g} with itself")
            key = (int(min(i, j)), int(max(i, j)))
            if key in seen:
                raise InvalidParam(f"los_pairs[{n}]", f"pair [{i:g}, {j:g}] listed twice")
            seen.add(key)

    @property
    def los_partners(self) -> dict[int, tuple[int, ...]]:
        """Each paired agent's partners (ascending ids), from ``los_pairs``."""
        out: dict[int, list[int]] = {}
        for i, j in self.los_pairs or ():
            out.setdefault(int(i), []).append(int(j))
            out.setdefault(int(j), []).append(int(i))
        return {k: tuple(sorted(v)) for k, v in sorted(out.items())}

    @property
    def xi_m(self) -> float:
        """ξ with its default: ``d / 4`` [m]."""
        return self.xi if self.xi is not None else self.d / 4


@dataclass(frozen=True)
class FormationSettings:
    """``formation``: Voronoi formation control (Algorithm 3, §4.4)."""

    d: float = param(1.0, unit="m", lo=0.0, lo_open=True, doc="preferred inter-agent distance")
    weight: str = param("linear", choices=("constant", "navigation", "linear"),
                        doc="φ: constant (k_φ = 0), navigation (exp(−k_φ NF)) or linear (4.14)")
    k_phi: float = param(1.0, unit="1/m", lo=0.0, doc="weight exponent of the navigation weight")
    xi: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="d / 4",
                             doc="navigation-function grid spacing ξ (navigation weight)")
    heading_schedule: Points | None = param(None, unit="s, rad", default_doc="[[0, 0]]",
                                            doc="linear weight's heading α, piecewise constant: [[t_s, alpha], ...]")
    heading_legs: Tables | None = param(None, default_doc="none", doc="a route of legs [{alpha, past = [x, y]}, ..., {hold = true}] "
                                                  "(not with heading_schedule)")
    slope: float = param(1.0, unit="1/m", doc="slope of the linear weight (4.14)")
    noise: Point | None = param(None, unit="m", default_doc="none",
                                doc="control noise (4.15), uniform in [low, high] per axis")
    u_max: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="v_max · plan period",
                                doc="step bound")
    margin_m: float | None = param(None, unit="m", lo=0.0, default_doc="0.05 d",
                                   doc="clearance kept beyond the body radius")
    rules: str = param("extended", choices=("extended", "literal"),
                       doc="Algorithm 3's mirror rules: extended, or literal as printed")
    step_clip: str = param("segment", choices=("segment", "nearest"),
                           doc="a step that leaves the safe region stops at its edge (segment) or slides (nearest)")

    def __post_init__(self) -> None:
        if self.heading_legs is not None:
            if self.heading_schedule is not None:
                raise InvalidParam("heading_legs", "give heading_schedule (by time) or heading_legs "
                                                   "(by position), not both")
            if self.weight != "linear":
                raise InvalidParam("heading_legs", f"heading_legs steer the linear weight; weight is {self.weight!r}")
        times = [t for t, _ in self.heading_schedule or ()]
        if self.heading_schedule == ():
            raise InvalidParam("heading_schedule", "expected a non-empty list [[t_s, alpha], ...]")
        if any(b < a for a, b in zip(times, times[1:])):
            raise InvalidParam("heading_schedule", f"times must not decrease, got {times}")
        if self.noise is not None and self.noise[0] > self.noise[1]:
            raise InvalidParam("noise", f"expected [low, high] with low <= high, got {list(self.noise)}")

    @property
    def xi_m(self) -> float:
        """ξ with its default: ``d / 4`` [m]."""
        return self.xi if self.xi is not None else self.d / 4


@dataclass(frozen=True)
class StationSettings:
    """``station``: communication-aware positioning (§3.2, §3.4). Needs ``[radio]``."""

    station: Point | None = param(None, unit="m", default_doc="the start position",
                                  doc="the station point [x, y]")
    allowed_deviation_m: float = param(0.1, unit="m", lo=0.0, lo_open=True,
                                       doc="R, how far from the station point the robot may go")
    n_samples: int | None = param(None, lo=1, default_doc="from gain_db and probability",
                                  doc="how many points to sample")
    gain_db: float = param(3.0, unit="dB", lo=0.0, lo_open=True,
                           doc="gain over the local mean to reach (without n_samples)")
    probability: float = param(0.95, lo=0.0, hi=1.0, lo_open=True, hi_open=True,
                               doc="probability of reaching gain_db (without n_samples)")
    spacing_m: float = param(0.38 * 0.125, unit="m", lo=0.0, lo_open=True,
                             doc="distance between sample points (0.38 λ at 2.4 GHz)")
    pattern: str = param("circle", choices=("circle", "hex"), doc="where the sample points lie")
    strategy: str = param("best", choices=("best", "first-above"),
                          doc="go back to the best sample, or stop at the first above the mean by gain_db")
    readings_per_sample: int = param(1, lo=1, doc="RSSI readings averaged per sample point")
    tolerance_m: float | None = param(None, unit="m", lo=0.0, lo_open=True,
                                      default_doc="0.01; two levels: goal_tol_m + 0.01",
                                      doc="how close to a sample point counts as there")
    point_timeout_s: float | None = param(None, unit="s", lo=0.0, lo_open=True,
                                          default_doc="never; two levels: twice the time to cross and turn",
                                          doc="give up a sample point after this long")


@dataclass(frozen=True)
class TrackSettings:
    """``track``: communication-aware trajectory tracking (§3.3). Needs ``[radio]``."""

    rate_bps: float = param(2000.0, unit="bit/s", lo=0.0, lo_open=True, doc="data generated into the buffer")
    v_ref: float = param(1.0, unit="m/s", lo=0.0, lo_open=True, doc="reference speed along the path")
    omega_amp: float = param(1.0, unit="rad/m", doc="a of the reference curvature ω_ref(s) = a sin(b s)")
    omega_freq: float = param(0.8, unit="1/m", doc="b of the reference curvature ω_ref(s) = a sin(b s)")
    policy: str = param("rdp", choices=("rdp", "never-stop", "stop-when-buffered"),
                        doc="the relaxed-DP controller, or one of the two naive policies")
    c_s_expected_bps: float | None = param(None, unit="bit/s", lo=0.0, lo_open=True, default_doc="1.5 rate_bps",
                                           doc="expected capacity when stopped")
    c_d_expected_bps: float | None = param(None, unit="bit/s", lo=0.0, default_doc="0.5 rate_bps",
                                           doc="expected capacity when driving")
    rate_window_s: float = param(10.0, unit="s", lo=0.0, lo_open=True,
                                 doc="how long the measured capacities are averaged per mode")
    min_rate_samples: int = param(20, lo=1, doc="measurements per mode before the measured rates are used")
    rho_tables: int = param(2, lo=0, doc="controller tables either side of the expected rho")
    controller_policy: str = param("chosen", choices=("chosen", "thesis", "sequence", "lookahead"),
                                   doc="the table of least simulated cost over 80-150 iterations and every "
                                       "policy, or one policy's table after 100 iterations")
    k_heading: float = param(2.0, unit="1/s", lo=0.0, doc="path-keeping gain")
    park_gain_db: float = param(3.0, unit="dB", doc="RSSI gain over the running mean at which a stopping robot parks")
    creep_speed: float = param(0.5, unit="m/s", lo=0.0, doc="speed of a stopping robot looking for a better point")
    rssi_warmup_ticks: int = param(10, lo=0, doc="RSSI samples in the running mean before parking")
    park_check_ticks: int = param(5, lo=0, doc="link-limited ticks after which a parked robot that drains "
                                               "nothing creeps on")
    corridor_m: float = param(1.5, unit="m", lo=0.0, lo_open=True, doc="car: half-width of the corridor W")
    corridor_behind_m: float = param(1.0, unit="m", lo=0.0, doc="car: corridor length behind the car")
    corridor_ahead_m: float = param(2.0, unit="m", lo=0.0, doc="car: corridor length beyond the waypoint")
    min_step_m: float | None = param(None, unit="m", lo=0.0, default_doc="0.5 v_ref · plan_period_s",
                                     doc="car: a nearer waypoint is not driven to (the car waits)")
    lookahead_m: float = param(1.0, unit="m", lo=0.0, lo_open=True, doc="car: look-ahead of the waypoint")
    waypoint: str = param("controller", choices=("controller", "reference"),
                          doc="car: waypoint at the controller's speed, or where the reference will be")

    def __post_init__(self) -> None:
        c_s, c_d = self.c_s_bps, self.c_d_bps
        if not c_d < self.rate_bps < c_s:
            raise InvalidParam("rate_bps", f"needs c_d_expected_bps < rate_bps < c_s_expected_bps, got "
                                           f"{c_d:g} < {self.rate_bps:g} < {c_s:g}")

    @property
    def c_s_bps(self) -> float:
        """Expected capacity stopped, with its default 1.5 ``rate_bps`` [bit/s]."""
        return self.c_s_expected_bps if self.c_s_expected_bps is not None else 1.5 * self.rate_bps

    @property
    def c_d_bps(self) -> float:
        """Expected capacity driving, with its default 0.5 ``rate_bps`` [bit/s]."""
        return self.c_d_expected_bps if self.c_d_expected_bps is not None else 0.5 * self.rate_bps


@dataclass(frozen=True)
class TwoLevelSettings:
    """The two levels (Fig. 4.4) that run a behavior on a car or unicycle, or on a disc
    that plans less often than every tick: the planning period and the low level's tuning."""

    plan_period_s: float | None = param(None, unit="s", lo=0.0, lo_open=True, default_doc="dt_s",
                                        doc="how often the high level replans")
    goal_tol_m: float = param(0.05, unit="m", lo=0.0, lo_open=True,
                              doc="how close to its waypoint the low level stops the reference point")
    footprint_margin_m: float = param(0.05, unit="m", lo=0.0, doc="how far a car's claim grows at least")
    tracking_lag_s: float | None = param(None, unit="s", lo=0.0, default_doc="dt_s / world.substeps",
                                         doc="how late the body may follow its wheels")
    reverse_budget: float = param(math.inf, unit="m", lo=0.0, inf_ok=True,
                                  doc="metres reversed towards waypoints behind before turning round (inf: never)")
    carry_speed: bool = param(True, doc="a dynamic car keeps its speed past a waypoint where W lets it brake")
    turn_speed: float = param(0.4, lo=0.0, hi=1.0, lo_open=True,
                              doc="speed of the minimum-radius turns, a fraction of v_max")
    reverse_speed: float = param(0.25, lo=0.0, hi=1.0, lo_open=True,
                                 doc="speed when reversing, a fraction of v_max")
    gentle_turns: bool = param(True, doc="the low level prefers turns gentler than the steering limit")
    ground_position_std: float = param(0.0, unit="m/√m", lo=0.0,
                                       doc="position drift of the ground the car is designed for")
    ground_heading_std: float = param(0.0, unit="rad/√m", lo=0.0,
                                      doc="heading drift of the ground the car is designed for")
    ground_sigmas: float = param(3.0, lo=0.0, doc="standard deviations of drift the claims and margins cover")


@dataclass(frozen=True)
class DiversitySettings:
    """``diversity``: a hexagonal lattice whose best-connected member carries the group's
    traffic (selection diversity, §3.2.4). Needs ``[radio] robot_to_robot = "radio"``."""

    spacing_m: float = param(0.0625, unit="m", lo=0.0, lo_open=True,
                             doc="side of the hexagonal lattice (λ/2 at 2.4 GHz)")
    hop_m: float = param(0.125, unit="m", lo=0.0, doc="how far the lattice moves along its orbit per hop")
    dwell_ticks: int = param(1, lo=0, doc="ticks the lattice stands at each stop after a hop")
    orbit_centre: Point | None = param(None, unit="m", default_doc="the first base station",
                                       doc="centre of the circle the lattice moves on [x, y]")
    data_rate_bps: float = param(800.0, unit="bit/s", lo=0.0, doc="data each member generates")
    outage_snr_db: float = param(9.0, unit="dB", doc="the group is in outage when its best SNR is below this")


@dataclass(frozen=True)
class RoutingFields:
    """The routing and queue constants of a tunnel node (sensor or relay robot); docs/behaviors.md."""

    beacon_period_ticks: int = param(1, lo=1, doc="a beacon round every this many ticks")
    window_ticks: int = param(20, lo=1, doc="window of the PRR estimate and lifetime of an advert, ticks")
    min_prr: float = param(0.2, lo=0.0, hi=1.0, lo_open=True, doc="links with an estimated PRR below this are not used")
    max_metric: float = param(30.0, lo=0.0, lo_open=True, doc="a route metric (sum of -ln PRR + hop_cost) above "
                                                              "this is no route")
    hop_cost: float = param(0.1, lo=0.0, lo_open=True, doc="what a hop adds to the route metric besides -ln PRR: "
                                                           "an extra hop must lift delivery by about this share")
    queue_bytes: int = param(2000, unit="B", lo=0, doc="the most a node's queue holds")


@dataclass(frozen=True)
class SensorSettings(RoutingFields):
    """``sensor``: a static node that generates data for a sink and forwards others' hop by hop.
    Needs ``[radio] robot_to_robot = "radio"``."""

    sink: int | None = param(None, lo=0, default_doc="none: it generates nothing",
                             doc="agent id of the sink its data is addressed to")
    data_rate_Bps: float = param(20.0, unit="B/s", lo=0.0, doc="data it generates")


@dataclass(frozen=True)
class RelaySettings(RoutingFields):
    """``relay``: a robot that places itself in the gap between two groups of ``sensor`` nodes
    and forwards their data. Needs ``[radio] robot_to_robot = "radio"``."""

    n_samples: int = param(9, lo=1, doc="points sampled on a circle at its slot (§3.2; Prop. 3.2.1: 9 reach "
                                        "3 dB over the local mean with probability 0.95)")
    spacing_m: float = param(0.15, unit="m", lo=0.0, lo_open=True,
                             doc="distance between sample points (the corridor's decorrelation distance)")
    dwell_ticks: int = param(2, lo=1, doc="ticks at a sample point, reading the beacons of its route neighbours")
    tolerance_m: float = param(0.03, unit="m", lo=0.0, lo_open=True, doc="how close to a point counts as there")
    replan_m: float = param(0.5, unit="m", lo=0.0, doc="a slot moved farther than this is driven to and sampled again")
    margin_m: float = param(0.1, unit="m", lo=0.0, doc="clearance kept beyond the body radius (safe step)")
    lane_offset_m: float = param(0.0, unit="m", doc="slots lie this far left of the line from group A's end "
                                                   "to group B's (clear of the nodes); not used with a path")
    path: Points | None = param(None, unit="m", default_doc="none: the straight line between the gap's ends",
                                doc="the bore's centre line [[x, y], ...] from group A's side to B's: slots are "
                                    "planned on it with the map's walls and the relays drive along it")
    plan_step_m: float = param(0.5, unit="m", lo=0.0, lo_open=True, doc="spacing of the candidate slots on the path")
    plan_clearance_m: float = param(0.5, unit="m", lo=0.0, doc="the path's planning counts a wall crossed by a hop "
                                                              "that passes this close to it (the first Fresnel zone "
                                                              "of a 10 m hop at 2.4 GHz is 0.56 m)")
    plan_margin_db: float = param(1.4, unit="dB", lo=0.0, doc="taken off every planned hop's SNR (the corridor "
                                                             "preset's shadowing on a path, 2 dB / sqrt(2))")


@dataclass(frozen=True)
class RadioSettings:
    """The radio's ``[radio.params]``: its random field and frames."""

    seed: int | None = param(None, lo=0, default_doc="the scenario's seed", doc="seed of the fading field")
    frame_bytes: int = param(50, unit="B", lo=1, doc="bytes per frame")
    nominal_bps: float = param(19200.0, unit="bit/s", lo=0.0, lo_open=True, doc="nominal data rate")
    rssi_noise_db: float = param(0.5, unit="dB", lo=0.0, doc="standard deviation of an RSSI reading")
    wall_loss_db: float = param(0.0, unit="dB", lo=0.0, doc="robot-to-robot links: loss per obstacle wall the "
                                                          "path crosses (multi-wall model; 0: none)")


#: the parameter record of each built-in behavior (commflock.agents.builtin_behaviors names the classes)
BEHAVIOR_SETTINGS: dict[str, type] = {
    "hold": HoldSettings,
    "goto": GoToSettings,
    "flocking": FlockingSettings,
    "formation": FormationSettings,
    "station": StationSettings,
    "track": TrackSettings,
    "diversity": DiversitySettings,
    "sensor": SensorSettings,
    "relay": RelaySettings,
}


@dataclass(frozen=True)
class GroupSettings:
    """A group's ``params`` read by its three records.

    ``behavior`` is None for a plug-in behavior that declares no record: its keys are then
    not checked, and it reads them from ``GroupSpec.params``.
    """

    behavior: Any
    vehicle: Any
    two_level: TwoLevelSettings


def behavior_settings_type(behavior: str, *, source: str = "<scenario>", field: str = "behavior") -> type | None:
    """The parameter record of ``behavior``: a built-in's, or a plug-in's ``Settings`` attribute.

    A plug-in (``module:Class``) is imported to find it; None when it declares none.

    Raises
    ------
    ScenarioError
        For an unknown built-in name (naming the nearest), a plug-in that cannot be
        imported, or a ``Settings`` that is not a parameter record.
    """
    if ":" not in behavior:
        cls = BEHAVIOR_SETTINGS.get(behavior)
        if cls is None:
            import difflib

            near = difflib.get_close_matches(behavior, sorted(BEHAVIOR_SETTINGS), n=1)
            hint = f"did you mean '{near[0]}'? " if near else ""
            raise ScenarioError(source, field, f"unknown behavior {behavior!r}; {hint}"
                                               f"built-ins: {', '.join(sorted(BEHAVIOR_SETTINGS))}, or 'module:Class'")
        return cls
    module_name, _, attr = behavior.partition(":")
    try:
        plugin = getattr(importlib.import_module(module_name), attr)
    except (ImportError, AttributeError) as exc:
        raise ScenarioError(source, field, f"cannot load plug-in behavior {behavior!r}: {exc}") from None
    settings = getattr(plugin, "Settings", None)
    if settings is not None and not is_record(settings):
        raise ScenarioError(source, field, f"{behavior}.Settings is not a parameter record (a frozen dataclass "
                                           "whose fields are declared with commflock.bus.params.param)")
    return settings


def group_param_names(behavior: str, vehicle: VehicleKind | str) -> set[str]:
    """Every key a group of ``behavior`` on ``vehicle`` takes in its ``params``.

    Raises
    ------
    ScenarioError
        As :func:`behavior_settings_type`, or for an unknown vehicle kind.
    """
    try:
        kind = VehicleKind(vehicle)
    except ValueError:
        raise ScenarioError("<scenario>", "vehicle", f"unknown vehicle kind {vehicle!r}") from None
    owners = [VEHICLE_SETTINGS[kind], TwoLevelSettings, behavior_settings_type(behavior)]
    return {name for cls in owners if cls is not None for name in cls.__dataclass_fields__}


def parse_group_settings(behavior: str, vehicle: VehicleKind | str, params: dict[str, Any], *,
                         source: str = "<scenario>", path: str = "params",
                         behavior_type: type | None | bool = True) -> GroupSettings:
    """Read a group's ``params`` into its behavior's, its vehicle's and the two levels' records.

    Parameters
    ----------
    behavior : str
        The group's behavior name.
    vehicle : VehicleKind or str
    params : dict
        The group's ``params`` table.
    source, path : str
        The file and the dotted path of ``params`` in it, for errors.
    behavior_type : type, None or True
        The behavior's record; True (the default) looks it up (:func:`behavior_settings_type`).

    Raises
    ------
    ScenarioError
        On a key none of the three records declares (naming the nearest one), or a value
        one of them rejects, naming ``path.key``.
    """
    kind = VehicleKind(vehicle)
    if behavior_type is True:
        behavior_type = behavior_settings_type(behavior, source=source)
    vehicle_type = VEHICLE_SETTINGS[kind]
    owners = [vehicle_type, TwoLevelSettings] + ([behavior_type] if behavior_type is not None else [])
    names = {name: cls for cls in owners for name in cls.__dataclass_fields__}
    parts: dict[type, dict[str, Any]] = {cls: {} for cls in owners}
    loose: dict[str, Any] = {}
    for key, value in params.items():
        owner = names.get(key)
        if owner is not None:
            parts[owner][key] = value
        elif behavior_type is None:
            loose[key] = value  # a plug-in without a record reads its own keys
        else:
            raise _unknown(key, kind, behavior, names, source, f"{path}.{key}")
    what = f"{behavior} on a {kind.value} takes"
    return GroupSettings(
        behavior=parse_record(behavior_type, parts[behavior_type], source=source, path=path, what=what)
        if behavior_type is not None else None,
        vehicle=parse_record(vehicle_type, parts[vehicle_type], source=source, path=path, what=what),
        two_level=parse_record(TwoLevelSettings, parts[TwoLevelSettings], source=source, path=path, what=what),
    )


def _unknown(key: str, kind: VehicleKind, behavior: str, names: dict[str, type], source: str,
             field: str) -> ScenarioError:
    others = [k.value for k, cls in VEHICLE_SETTINGS.items() if k != kind and key in cls.__dataclass_fields__]
    if others:
        return ScenarioError(source, field, f"not a parameter of a {kind.value} (it is one of: {', '.join(others)})")
    return unknown_key(key, names, source, field, f"{behavior} on a {kind.value} takes")


def resolve_records() -> None:
    """Resolve the fields of every built-in parameter record now (:func:`record_params`):
    for a process that forks agents, so that none of them compiles the annotations again."""
    for cls in (*BEHAVIOR_SETTINGS.values(), *VEHICLE_SETTINGS.values(), TwoLevelSettings, RadioSettings):
        if cls is not None:
            record_params(cls)
