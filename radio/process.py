"""The radio process: position-dependent RSSI and buffered throughput to the base station.

On every ``world/state`` of tick k it evaluates the link budget (path loss, shadowing and
static multipath fading of the scenario's environment, thesis §2.4) at each agent's
position, and publishes to each agent its ``link``: the RSSI the CC2420 would measure
there (whole dB, noisy), SNR, PRR and capacity, and the bytes of its buffer that reached
the base station during the previous tick. Bytes an agent offers on ``uplink k`` are sent
as frames of ``frame_bytes`` during tick k, no more than the nominal rate allows, each
received with probability PRR.

Every random draw is seeded by (scenario seed, tick, agent), and the field by the
scenario seed alone, so a restarted radio serves the same field and the same draws.
"""

from __future__ import annotations

import math
import threading
from typing import Any

import msgpack
import numpy as np
import zenoh

from commflock.bus import keys
from commflock.bus.messages import BaseReceived, Control, Link, RejectCounter, Uplink, WorldState
from commflock.bus.proc import become_process, publish_stats
from commflock.bus.publish import SequencedPublishers
from commflock.bus.scenario import RadioSpec, Scenario, scenario_from_dict
from commflock.bus.session import BusConfig, zenoh_config
from commflock.radio.environments import make_field
from commflock.radio.link import LinkBudget
from commflock.radio.receiver import Receiver

__all__ = ["main", "RadioModel"]


class RadioModel:
    """The radio's pure part: link figures and frame deliveries for one tick."""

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

    def link_figures(self, positions: np.ndarray, k: int) -> dict[str, np.ndarray]:
        """Best base station per agent: true power, measured RSSI, SNR, PRR, capacity."""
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
        return np.max(np.stack([b.received_power_dbm(points) for b in self.budgets]), axis=0)


class RadioLoop:
    def __init__(self, run: str, scenario: Scenario, session: zenoh.Session) -> None:
        self.run = run
        self.model = RadioModel(scenario)
        self.session = session
        self.n = scenario.agent_count
        self.rejected = RejectCounter()
        self.delivered: dict[int, int] = {}
        self.totals = np.zeros(self.n, dtype=np.int64)
        self.last_prr = np.zeros(self.n)
        self.publishers = SequencedPublishers(session)
        self.stop = threading.Event()

    def put(self, key: str, message: type, **fields: Any) -> None:
        self.publishers.put(key, message, **fields)

    def on_uplink(self, sample: zenoh.Sample) -> None:
        """Uplink messages are the log's record; only malformed ones matter here (counted)."""
        self.rejected.decode(sample.payload.to_bytes(), Uplink)

    def on_state(self, sample: zenoh.Sample) -> None:
        state = self.rejected.decode(sample.payload.to_bytes(), WorldState)
        if state is None or len(state.poses) != self.n:
            return
        k = state.k
        # The offers of tick k-1 come relayed in this state (the world took them from each
        # agent's status), so they are complete and the same in every run; the agents' own
        # uplink messages are the record of them.
        delivered = np.zeros(self.n, dtype=np.int64)
        for agent, offered in enumerate(state.offered_bytes[: self.n]):
            delivered[agent] = self.model.deliver(agent, k - 1, int(offered), float(self.last_prr[agent]))
        self.totals += delivered
        positions = np.array(state.poses, dtype=float)[:, :2]
        fig = self.model.link_figures(positions, k)
        self.last_prr = fig["prr"]
        for i in range(self.n):
            self.put(keys.link(self.run, i), Link, k=k, t=state.t, id=i,
                     rssi_dbm=int(fig["rssi_dbm"][i]) if fig["heard"][i] else None,
                     snr_db=float(fig["snr_db"][i]), prr=float(fig["prr"][i]),
                     capacity_bps=float(fig["capacity_bps"][i]), delivered_bytes=int(delivered[i]))
        self.put(keys.base_received(self.run), BaseReceived, k=k, ids=tuple(range(self.n)),
                 total_bytes=tuple(int(x) for x in self.totals))

    def on_query(self, query: zenoh.Query) -> None:
        """``radio/rssi``: payload ``{"points": [[x, y], ...]}`` -> ``{"power_dbm": [...]}``."""
        try:
            raw = msgpack.unpackb(query.payload.to_bytes() if query.payload else b"\x80")
            points = np.asarray(raw.get("points", []), dtype=float).reshape(-1, 2)
            reply = {"power_dbm": self.model.rssi_at(points).tolist() if len(points) else []}
        except Exception as exc:  # a bad query gets an error reply, never a crash
            self.rejected.reject(exc)
            reply = {"error": f"bad query: {exc.__class__.__name__}; send {{'points': [[x, y], ...]}}"}
        query.reply(query.key_expr, msgpack.packb(reply))

    def on_control(self, sample: zenoh.Sample) -> None:
        msg = self.rejected.decode(sample.payload.to_bytes(), Control)
        if msg is not None and msg.command == "stop":
            self.stop.set()


def main(run: str, scenario_dict: dict, bus: BusConfig) -> None:
    """Serve links until the run stops."""
    become_process("radio", 0, run)
    scenario = scenario_from_dict(scenario_dict)
    with zenoh.open(zenoh_config(bus)) as session:
        loop = RadioLoop(run, scenario, session)
        prefix = keys.run_prefix(run)
        subs = [
            session.declare_subscriber(f"{prefix}/agent/*/uplink", loop.on_uplink),
            session.declare_subscriber(keys.world_state(run), loop.on_state),
            session.declare_subscriber(keys.control(run), loop.on_control),
        ]
        queryable = session.declare_queryable(keys.radio_rssi(run), loop.on_query)
        token = session.liveliness().declare_token(keys.alive(run, "radio", 0))
        try:
            loop.stop.wait()
        finally:
            publish_stats(session, run, "radio", 0, loop.rejected)
            token.undeclare()
            queryable.undeclare()
            for sub in subs:
                sub.undeclare()
