"""Environment presets: the radio environments of the thesis's measurements (§2.4.3).

Each preset is a frozen :class:`Environment` describing the gain field (multipath
fading and shadowing, :mod:`commflock.radio.channel`) of one kind of place; :func:`make_field`
draws one static realisation of it from a seed:

``lab``
    The cluttered lab room (computers, metal cabinets): isotropic Rayleigh fading at
    2.4 GHz, plane waves from all directions. Its power autocorrelation is
    ``J0^2(2 pi delta / lambda)``, reaching the noise floor about ``lambda/2`` (6 cm)
    away (Figures 2.11-2.13).
``corridor``
    The basement corridor (metal grates and cable ducts along the sides, cabinets at
    the entrance), corridor axis along x: a few strong reflectors, modelled as
    scattered waves arriving in four clusters (along the corridor both ways and off
    the side walls at +-1 rad, angular spread 0.25 rad), plus a weak log-normal
    shadowing (2 dB, 0.7 m). The marginal stays close to Rayleigh but the
    signal also varies over longer distances, and the autocorrelation reaches the
    noise floor about 15 cm away (Figures 2.14-2.16).
``free-space``
    No fading and no shadowing: only the path loss remains.
``shadowed``
    Log-normal shadowing alone (6 dB, decorrelated over 2 m: obstructions of a building's
    scale), no multipath fading: the slow part of the field, to be measured apart from the
    fast one (the diversity rows of docs/reproduction.md).
``shadowed-multipath``
    Both parts: the ``shadowed`` shadowing with the ``lab``'s Rayleigh fading on top. With
    the same seed its shadowing is that of ``shadowed`` (the two parts draw from streams
    spawned apart), so the two fields differ by the multipath alone.

Variants are made with :func:`dataclasses.replace`, e.g. slow temporal variation
(people moving) with ``replace(PRESETS["lab"], doppler_hz=0.5).make_field(seed=1)``.

Examples
--------
>>> import numpy as np
>>> field = make_field("lab", seed=3)
>>> g = field.power_gain_db(np.array([[0.0, 0.0], [0.05, 0.0]]))
>>> g.shape
(2,)
>>> make_field("free-space", seed=0).power_gain_db([[1.0, 1.0]])
array([0.])
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from commflock.radio.channel import (
    CompositeField,
    GainField,
    MultipathField,
    NoFading,
    ShadowingField,
    wavelength_m,
)

__all__ = ["CARRIER_HZ", "PRESETS", "Environment", "make_field"]

CARRIER_HZ = 2.4e9
"""Carrier frequency of the CC2420 measurements, Hz."""

_LAMBDA = wavelength_m(CARRIER_HZ)


@dataclass(frozen=True)
class Environment:
    """Parameters of one radio environment (a preset).

    Attributes
    ----------
    name : str
        Preset name.
    description : str
        What the preset stands for.
    wavelength_m : float
        Carrier wavelength, metres.
    n_waves : int
        Scattered plane waves of the multipath field (0: no multipath fading).
    k_factor : float
        Ricean K factor, linear (0: Rayleigh).
    cluster_angles_rad : tuple of float or None
        Arrival clusters, radians from the x axis (None: isotropic scattering).
    cluster_spread_rad : float
        Angular spread within a cluster, radians.
    shadowing_std_db : float
        Shadowing standard deviation, dB (0: none).
    shadowing_decorrelation_m : float
        Distance at which the shadowing correlation is 1/e, metres.
    doppler_hz : float
        Maximal Doppler shift of the moving scatterers, Hz (0: static in time).
    orientation_depth : float
        Antenna directivity in [0, 1) (0: omnidirectional).
    decorrelation_m : float
        Sample spacing Delta beyond which samples can be treated as independent,
        metres (thesis: 6 cm in the lab, 15 cm in the corridor; 0 without fading).
    sample_spacing_m : float
        Spacing the thesis used for the histogram of independent samples, metres.
    """

    name: str
    description: str
    wavelength_m: float = _LAMBDA
    n_waves: int = 128
    k_factor: float = 0.0
    cluster_angles_rad: tuple[float, ...] | None = None
    cluster_spread_rad: float = 0.2
    shadowing_std_db: float = 0.0
    shadowing_decorrelation_m: float = 1.0
    doppler_hz: float = 0.0
    orientation_depth: float = 0.0
    decorrelation_m: float = 0.0
    sample_spacing_m: float = 0.0

    def __post_init__(self) -> None:
        if not (self.wavelength_m > 0.0 and math.isfinite(self.wavelength_m)):
            raise ValueError(f"wavelength_m must be positive and finite, got {self.wavelength_m!r}")
        if isinstance(self.n_waves, bool) or not isinstance(self.n_waves, int) or self.n_waves < 0:
            raise ValueError(f"n_waves must be a non-negative int, got {self.n_waves!r}")
        if not (self.shadowing_std_db >= 0.0):
            raise ValueError(f"shadowing_std_db must be non-negative, got {self.shadowing_std_db!r}")
        if not (self.decorrelation_m >= 0.0 and self.sample_spacing_m >= 0.0):
            raise ValueError("decorrelation_m and sample_spacing_m must be non-negative")

    def make_field(self, *, seed: int) -> GainField:
        """Draw one static realisation of this environment's gain field.

        Parameters
        ----------
        seed : int
            Seed; the multipath and shadowing components get independent streams
            spawned from it.

        Returns
        -------
        GainField
            Object with ``power_gain_db(points, t=0.0, heading=None)`` returning dB
            relative to the nominal (path-loss) power.
        """
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise ValueError(f"seed must be an int, got {seed!r}")
        ss_multipath, ss_shadow = np.random.SeedSequence(int(seed)).spawn(2)
        parts: list[GainField] = []
        if self.n_waves > 0:
            parts.append(
                MultipathField(
                    self.wavelength_m,
                    seed=np.random.default_rng(ss_multipath),
                    n_waves=self.n_waves,
                    k_factor=self.k_factor,
                    cluster_angles_rad=self.cluster_angles_rad,
                    cluster_spread_rad=self.cluster_spread_rad,
                    doppler_hz=self.doppler_hz,
                    orientation_depth=self.orientation_depth,
                )
            )
        if self.shadowing_std_db > 0.0:
            parts.append(
                ShadowingField(
                    self.shadowing_std_db,
                    self.shadowing_decorrelation_m,
                    seed=np.random.default_rng(ss_shadow),
                )
            )
        if not parts:
            return NoFading()
        if len(parts) == 1:
            return parts[0]
        return CompositeField(parts)


PRESETS: dict[str, Environment] = {
    "lab": Environment(
        name="lab",
        description="cluttered lab room: isotropic Rayleigh fading at 2.4 GHz (Figs 2.11-2.13)",
        n_waves=128,
        decorrelation_m=0.06,
        sample_spacing_m=0.10,
    ),
    "corridor": Environment(
        name="corridor",
        description=(
            "basement corridor along x: four reflector clusters (0, pi, +-1 rad) "
            "plus weak shadowing (Figs 2.14-2.16)"
        ),
        n_waves=128,
        cluster_angles_rad=(0.0, math.pi, 1.0, -1.0),
        cluster_spread_rad=0.25,
        shadowing_std_db=2.0,
        shadowing_decorrelation_m=0.7,
        decorrelation_m=0.15,
        sample_spacing_m=0.15,
    ),
    "free-space": Environment(
        name="free-space",
        description="no fading and no shadowing: path loss only",
        n_waves=0,
    ),
    "shadowed": Environment(
        name="shadowed",
        description="log-normal shadowing alone (6 dB over 2 m), no multipath fading",
        n_waves=0,
        shadowing_std_db=6.0,
        shadowing_decorrelation_m=2.0,
    ),
    "shadowed-multipath": Environment(
        name="shadowed-multipath",
        description="the shadowed preset's shadowing (6 dB over 2 m) with the lab's isotropic Rayleigh fading on top",
        n_waves=128,
        shadowing_std_db=6.0,
        shadowing_decorrelation_m=2.0,
        decorrelation_m=0.06,
        sample_spacing_m=0.10,
    ),
}
"""The presets, by name."""


def make_field(name: str, *, seed: int) -> GainField:
    """One static realisation of the preset environment ``name``.

    Parameters
    ----------
    name : str
        ``"lab"``, ``"corridor"``, ``"free-space"``, ``"shadowed"`` or ``"shadowed-multipath"``
        (see :data:`PRESETS`).
    seed : int
        Seed of the realisation (same seed: same field).

    Returns
    -------
    GainField
        Object with ``power_gain_db(points, t=0.0, heading=None)``: ``(M, 2)``
        positions in metres in, ``M`` gains in dB relative to the nominal power out.
    """
    try:
        env = PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(f"name must be one of {sorted(PRESETS)}, got {name!r}") from None
    return env.make_field(seed=seed)
