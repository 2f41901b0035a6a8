"""Vehicle kinds, the parameters each kind takes in a group's ``params``, and the one
:class:`VehicleSpec` the world's bodies and the agents' models are both built from.

A group's vehicle is a :class:`VehicleKind`, a ``str`` enum, so ``kind == "disc"`` and
logs that print it stay as they are. Each kind declares its parameters once, as a record
(:data:`VEHICLE_SETTINGS`); :meth:`VehicleSpec.of` resolves the defaults that depend on the
group (a car's length is four body radii unless given), so the world and the agents cannot
disagree on a number.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from commflock.bus.params import param

__all__ = [
    "VehicleKind",
    "CARS",
    "DiscSettings",
    "UnicycleSettings",
    "KinematicCarSettings",
    "DynamicCarSettings",
    "VEHICLE_SETTINGS",
    "VehicleSpec",
]


class VehicleKind(StrEnum):
    """The body and input model of a group (compares equal to its string)."""

    DISC = "disc"
    UNICYCLE = "unicycle"
    KINEMATIC_CAR = "kinematic-car"
    DYNAMIC_CAR = "dynamic-car"

    @property
    def is_car(self) -> bool:
        """A rectangle steered by its front wheels (kinematic or dynamic)."""
        return self in CARS


#: the car kinds: rectangular bodies with a wheelbase and a steering limit
CARS = frozenset({VehicleKind.KINEMATIC_CAR, VehicleKind.DYNAMIC_CAR})

#: how hard the world's wheels pull a body towards its commanded velocity, m/s^2
DRIVE_ACCEL = 100.0


@dataclass(frozen=True)
class DiscSettings:
    """A disc of the group's ``radius_m``, commanded by velocity."""

    drive_accel: float = param(DRIVE_ACCEL, unit="m/s^2", lo=0.0, lo_open=True,
                               doc="how hard the wheels pull the body towards its command (a 1 kg body)")


@dataclass(frozen=True)
class UnicycleSettings(DiscSettings):
    """A disc commanded by speed and turn rate (v, ω)."""

    omega_max: float = param(2.0, unit="rad/s", lo=0.0, lo_open=True, doc="turn-rate limit")


@dataclass(frozen=True)
class KinematicCarSettings(DiscSettings):
    """A rectangle with a rear-axle reference point, commanded by speed and steering (4.16)."""

    length_m: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="4 radius_m",
                                   doc="body length")
    width_m: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="2 radius_m",
                                  doc="body width")
    wheelbase_m: float | None = param(None, unit="m", lo=0.0, lo_open=True, default_doc="0.6 length_m",
                                      doc="distance from the rear to the front axle")
    delta_max_rad: float = param(0.6, unit="rad", lo=0.0, lo_open=True, hi=math.pi / 2, hi_open=True,
                                 doc="steering-angle limit")


@dataclass(frozen=True)
class DynamicCarSettings(KinematicCarSettings):
    """A kinematic car whose speed follows a bounded acceleration (a, δ)."""

    a_max: float = param(1.0, unit="m/s^2", lo=0.0, lo_open=True, doc="acceleration and braking limit")


#: the parameter record of each vehicle kind
VEHICLE_SETTINGS: dict[VehicleKind, type] = {
    VehicleKind.DISC: DiscSettings,
    VehicleKind.UNICYCLE: UnicycleSettings,
    VehicleKind.KINEMATIC_CAR: KinematicCarSettings,
    VehicleKind.DYNAMIC_CAR: DynamicCarSettings,
}


@dataclass(frozen=True)
class VehicleSpec:
    """A group's vehicle with every number resolved: what the world's body and the
    agents' vehicle model are built from.

    Attributes
    ----------
    kind : VehicleKind
    radius_m : float
        The group's body radius [m] (a disc's or a unicycle's body; cars: see ``length_m``).
    v_max : float
        Speed limit [m/s].
    length_m, width_m, wheelbase_m : float
        A car's rectangle and wheelbase [m] (0 for discs and unicycles).
    delta_max_rad : float
        A car's steering limit [rad].
    a_max : float
        A dynamic car's acceleration limit [m/s^2] (1.0, unused, for the other kinds).
    omega_max : float
        A unicycle's turn-rate limit [rad/s] (2.0, unused, for the other kinds).
    drive_accel : float
        How hard the world's wheels pull the body [m/s^2].
    """

    kind: VehicleKind
    radius_m: float
    v_max: float
    length_m: float = 0.0
    width_m: float = 0.0
    wheelbase_m: float = 0.0
    delta_max_rad: float = 0.6
    a_max: float = 1.0
    omega_max: float = 2.0
    drive_accel: float = DRIVE_ACCEL

    @classmethod
    def of(cls, kind: VehicleKind | str, settings: DiscSettings, *, radius_m: float, v_max: float) -> "VehicleSpec":
        """Resolve a kind's settings for a group of body radius ``radius_m`` [m] and ``v_max`` [m/s]."""
        kind = VehicleKind(kind)
        out = cls(kind=kind, radius_m=radius_m, v_max=v_max, drive_accel=settings.drive_accel)
        if isinstance(settings, UnicycleSettings):
            return cls(kind=kind, radius_m=radius_m, v_max=v_max, omega_max=settings.omega_max,
                       drive_accel=settings.drive_accel)
        if isinstance(settings, KinematicCarSettings):
            length = settings.length_m if settings.length_m is not None else 4.0 * radius_m
            width = settings.width_m if settings.width_m is not None else 2.0 * radius_m
            wheelbase = settings.wheelbase_m if settings.wheelbase_m is not None else 0.6 * length
            a_max = settings.a_max if isinstance(settings, DynamicCarSettings) else 1.0
            return cls(kind=kind, radius_m=radius_m, v_max=v_max, length_m=length, width_m=width,
                       wheelbase_m=wheelbase, delta_max_rad=settings.delta_max_rad, a_max=a_max,
                       drive_accel=settings.drive_accel)
        return out

    @property
    def rear_overhang_m(self) -> float:
        """A car's body beyond its rear axle [m], half of what the wheelbase leaves of its length."""
        return (self.length_m - self.wheelbase_m) / 2
