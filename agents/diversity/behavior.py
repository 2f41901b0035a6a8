"""The ``diversity`` behavior: a hexagonal lattice whose best-connected member carries the traffic.

Selection diversity over a group (thesis §3.2.4): ``N`` robots hold a hexagonal lattice of
side ``spacing_m`` (:func:`commflock.bus.starts.hex_patch`, member ``i`` of the group at the
lattice's ``i``-th point, the group's first start position its origin) and move it along
a circle about ``orbit_centre`` (by default the first base station) in hops of ``hop_m``,
standing ``dwell_ticks`` ticks at each stop, so that the group sees many fading draws at a
fixed distance. Every member generates ``data_rate_bps`` into its buffer.

At every tick k a member

1. tells its neighbours its SNR to the base station (an ``snr`` frame, stamped k);
2. names the carrier of tick k by :func:`commflock.agents.diversity.selection.carrier` over
   the reports of tick k - 1 it holds (its own included): the same reports give the same
   carrier at every member;
3. as carrier, offers its whole buffer to the base station; otherwise relays what one
   tick's air time holds of its buffer to the carrier (``relay`` frames, no
   acknowledgement: a lost frame's bytes are lost, and counted by the radio).

Relayed bytes that arrive join the receiver's buffer. A member drives only on the tick
of a hop (towards its lattice point of the next stop) and commands zero velocity while it
dwells; the world's bodies need part of a tick to follow a command, so they come to rest
during the first dwell tick. With ``dwell_ticks`` of 2 or more, the reports of one dwell
tick name the carrier of the next from the very positions it stands at; on the first tick
after a hop the carrier is that of the last stop.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from commflock.agents.behavior import Action, AgentContext, Observation
from commflock.agents.diversity.selection import carrier, reports_of_tick
from commflock.bus.errors import ScenarioError
from commflock.bus.settings import DiversitySettings
from commflock.bus.starts import hex_patch, start_positions

__all__ = ["Diversity", "DiversityMemory", "lattice_reference"]


@dataclass(frozen=True)
class DiversityMemory:
    """What a member remembers between ticks: its buffer [B] and its SNR of the last tick [dB]."""

    buffer_bytes: float = 0.0
    last_snr_db: float | None = None


def lattice_reference(origin: tuple[float, float], centre: tuple[float, float], hop_m: float,
                      dwell_ticks: int, k: int) -> tuple[float, float]:
    """The lattice's origin at tick k [m]: ``origin`` moved ``k // (dwell_ticks + 1)`` hops
    of ``hop_m`` [m] counter-clockwise along its circle about ``centre``.

    >>> x, y = lattice_reference((10.0, 0.0), (0.0, 0.0), math.pi * 10.0 / 2, 0, 1)
    >>> round(x, 9), round(y, 9)
    (0.0, 10.0)
    """
    dx, dy = origin[0] - centre[0], origin[1] - centre[1]
    radius = math.hypot(dx, dy)
    angle = math.atan2(dy, dx) + (k // (dwell_ticks + 1)) * hop_m / radius
    return centre[0] + radius * math.cos(angle), centre[1] + radius * math.sin(angle)


def _geometry(ctx: AgentContext) -> tuple[range, tuple[float, float], tuple[float, float], tuple[float, float]]:
    """The group's ids, the lattice origin [m], this member's offset from it [m] and the orbit's centre [m]."""
    first = sum(g.count for g in ctx.scenario.groups[:ctx.group_index])
    members = range(first, first + ctx.group.count)
    s: DiversitySettings = ctx.settings
    offsets = hex_patch(ctx.group.count, s.spacing_m, (0.0, 0.0))
    origin = tuple(float(v) for v in start_positions(ctx.scenario)[first])
    stations = ctx.scenario.radio.base_stations
    centre = s.orbit_centre if s.orbit_centre is not None else (stations[0].position if stations else None)
    return members, origin, offsets[ctx.agent_id - first], centre


class Diversity:
    """Hold a moving hexagonal lattice; carry the group's data when best-connected, else relay it."""

    name: ClassVar[str] = "diversity"
    needs_radio: ClassVar[bool] = True

    def __init__(self, ctx: AgentContext) -> None:
        self.ctx = ctx
        self.s: DiversitySettings = ctx.settings
        self.members, self.origin, self.offset, self.centre = _geometry(ctx)
        radio = ctx.scenario.radio.settings
        airtime_s = 8.0 * radio.frame_bytes / radio.nominal_bps
        # the frames one tick's air holds after the SNR report: relayed data arrives in the tick it is sent
        self.relay_cap = max(1, math.floor(ctx.dt / airtime_s) - 1) * radio.frame_bytes

    @staticmethod
    def prepare(ctx: AgentContext) -> None:
        """Before launch: refuse a scenario the lattice cannot run in.

        Raises
        ------
        ScenarioError
            Without ``robot_to_robot = "radio"`` (nothing to relay over), without an orbit
            centre (no base station and no ``orbit_centre``), with the lattice's origin on
            that centre, or with a hop longer than ``v_max`` covers in one tick.
        """
        index, source = ctx.group_index, ctx.scenario.source
        if not ctx.scenario.radio.r2r_by_radio:
            raise ScenarioError(source, "radio.robot_to_robot",
                                f"behavior 'diversity' of groups[{index}] relays over robot-to-robot links: "
                                "set robot_to_robot = 'radio'")
        if not ctx.scenario.radio.base_stations:
            raise ScenarioError(source, "radio.base_stations",
                                f"behavior 'diversity' of groups[{index}] carries data to a base station: give one")
        _, origin, _, centre = _geometry(ctx)
        if centre is None or math.hypot(origin[0] - centre[0], origin[1] - centre[1]) < 1e-9:
            raise ScenarioError(source, f"groups[{index}].params.orbit_centre",
                                "the lattice's first start position must not lie on its orbit's centre")
        s: DiversitySettings = ctx.settings
        if s.hop_m > ctx.group.v_max * ctx.dt:
            raise ScenarioError(source, f"groups[{index}].params.hop_m",
                                f"{s.hop_m} m is more than v_max * dt = {ctx.group.v_max * ctx.dt:.4g} m: "
                                "raise v_max or shorten the hop")

    def initial_state(self) -> DiversityMemory:
        return DiversityMemory()

    def step(self, state: DiversityMemory, obs: Observation) -> tuple[DiversityMemory, Action]:
        k, me, dt = obs.k, self.ctx.agent_id, self.ctx.dt
        link = obs.link
        snr = float(link.snr_db) if link is not None else -math.inf
        delivered = int(link.delivered_bytes) if link is not None else 0
        relayed_in = sum(b for s, b in obs.relayed.items() if s in self.members)
        buffer = max(0.0, state.buffer_bytes + self.s.data_rate_bps / 8.0 * dt + relayed_in - delivered)

        reports = reports_of_tick(obs.reports, self.members, k - 1)
        if state.last_snr_db is not None:
            reports[me] = state.last_snr_db
        chosen = carrier(reports)
        chosen = me if chosen is None else chosen  # nothing heard yet: carry its own
        relay, uplink, relayed_out = None, 0, 0
        if chosen == me:
            uplink = int(buffer)
        else:
            relayed_out = min(int(buffer), self.relay_cap)
            if relayed_out > 0:
                relay = (chosen, relayed_out)
                buffer -= relayed_out

        ref = lattice_reference(self.origin, self.centre, self.s.hop_m, self.s.dwell_ticks, k + 1)
        target = np.array([ref[0] + self.offset[0], ref[1] + self.offset[1]])
        u = np.zeros(2)
        if k == 0 or (k + 1) % (self.s.dwell_ticks + 1) == 0:  # into the lattice, then once per hop
            step = target - obs.pose[:2]
            dist = float(np.hypot(*step))
            reach = self.ctx.group.v_max * dt
            u = step / dt if dist <= reach else step * (reach / (dist * dt))
        extra = {"carrier": chosen, "carrying": chosen == me, "carrier_snr_db": reports.get(chosen, snr),
                 "own_snr_db": snr, "relayed_in_bytes": relayed_in, "relayed_out_bytes": relayed_out}
        return (DiversityMemory(buffer_bytes=buffer, last_snr_db=snr if math.isfinite(snr) else None),
                Action("velocity", (float(u[0]), float(u[1])), mode="carrying" if chosen == me else "relaying",
                       waypoint=(float(target[0]), float(target[1])), buffer_bytes=int(buffer), extra=extra,
                       uplink_bytes=uplink, relay=relay, tell_snr=(snr, k) if math.isfinite(snr) else None))
