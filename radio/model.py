"""The radio's link model for one scenario: link figures and frame deliveries at a tick.

The field is seeded by the scenario's radio seed alone and every draw of tick k by
(seed, tick, agent), so two models of one scenario give the same figures everywhere: in
the radio process, in a restarted one, in ``replay --check`` and in the plots.
"""

from __future__ import annotations

import math
import sys

import numpy as np

from commflock.bus.scenario import RadioSpec, Scenario
from commflock.radio.environments import make_field
from commflock.radio.link import LinkBudget
from commflock.radio.r2r import R2RConfig
from commflock.radio.receiver import CC2420_MAX_TX_POWER_DBM, Receiver
from commflock.radio.robot_links import RobotLinks

__all__ = ["RadioModel"]


class RadioModel:
    """Link figures and frame deliveries of one scenario's radio (constant for the run)."""

    def __init__(self, scenario: Scenario) -> None:
        spec: RadioSpec = scenario.radio
        self.scenario = scenario
        settings = spec.settings
        self.seed = settings.seed if settings.seed is not None else scenario.seed
        field = make_field(spec.environment, seed=self.seed)
        self.frame_bytes = settings.frame_bytes
        self.nominal_bps = settings.nominal_bps
        self.budgets = [
            LinkBudget(b.position, field=field, tx_power_dbm=b.tx_power_dbm, pl0_db=spec.pl0_db,
                       exponent=spec.path_loss_exponent, noise_floor_dbm=spec.noise_floor_dbm,
                       nominal_bps=self.nominal_bps, frame_bytes=self.frame_bytes)
            for b in spec.base_stations
        ]
        self.receiver = Receiver(noise_floor_dbm=spec.noise_floor_dbm,
                                 noise_std_db=settings.rssi_noise_db)
        # robots transmit at the CC2420's full power, as the thesis's motes do
        self.r2r = R2RConfig(
            links=RobotLinks(field, tx_power_dbm=CC2420_MAX_TX_POWER_DBM, pl0_db=spec.pl0_db,
                             exponent=spec.path_loss_exponent, noise_floor_dbm=spec.noise_floor_dbm,
                             frame_bytes=self.frame_bytes, walls=tuple(o.polygon for o in scenario.world.obstacles),
                             wall_loss_db=settings.wall_loss_db),
            seed=self.seed, r_max_m=np.array([g.r_max_m for g in scenario.groups for _ in range(g.count)]),
            dt_s=scenario.dt_s, frame_bytes=self.frame_bytes, nominal_bps=self.nominal_bps,
        ) if spec.r2r_by_radio else None

    def link_figures(self, positions: np.ndarray, k: int) -> dict[str, np.ndarray]:
        """Best base station per agent: true power, measured RSSI, SNR, PRR, capacity
        (none heard, PRR 0, without a base station)."""
        if not self.budgets:
            m = len(positions)
            none = np.full(m, -np.inf)
            return {"power_dbm": none, "rssi_dbm": np.zeros(m, dtype=np.int64), "heard": np.zeros(m, dtype=bool),
                    "snr_db": np.full(m, -sys.float_info.max), "prr": np.zeros(m), "capacity_bps": np.zeros(m)}
        states = [b.evaluate(positions) for b in self.budgets]
        best = np.argmax(np.stack([s.snr_db for s in states]), axis=0)
        pick = lambda name: np.choose(best, [getattr(s, name) for s in states])  # noqa: E731
        power = pick("power_dbm")
        rng = np.random.default_rng([self.seed, k, 0x4AD10])
        rssi = self.receiver.measure(power, rng)
        heard = self.receiver.received(power)
        return {"power_dbm": power, "rssi_dbm": rssi, "heard": heard, "snr_db": pick("snr_db"),
                "prr": pick("prr"), "capacity_bps": pick("capacity_bps")}

    def deliver(self, agent: int, k: int, offered_bytes: int, prr: float) -> int:
        """Bytes of ``offered_bytes`` that reach the base station during tick k."""
        if offered_bytes <= 0:
            return 0
        # Frames the nominal rate allows in tick k: floor((k+1) f) - floor(k f), so the
        # long-run rate is exactly nominal even when f = rate * dt / frame bits is fractional.
        f = self.nominal_bps * self.scenario.dt_s / (8 * self.frame_bytes)
        per_tick = int(math.floor((k + 1) * f) - math.floor(k * f))
        frames = min(math.ceil(offered_bytes / self.frame_bytes), per_tick)
        rng = np.random.default_rng([self.seed, k, agent, 0xF4A])
        received = int(np.count_nonzero(rng.random(frames) < prr))
        return min(offered_bytes, received * self.frame_bytes)

    def rssi_at(self, points: np.ndarray) -> np.ndarray:
        """True received power [dBm] at points (no measurement noise): for maps and tools."""
        if not self.budgets:
            return np.full(len(points), -np.inf)
        return np.max(np.stack([b.received_power_dbm(points) for b in self.budgets]), axis=0)
