"""The radio process: a thin loop around :func:`commflock.radio.step.step` on the bus.

On every ``world/state`` of tick k the radio evaluates the link budget (path loss,
shadowing and static multipath fading of the scenario's environment, thesis §2.4) at
each agent's position, and publishes to each agent its ``link``: the RSSI the CC2420
would measure there (whole dB, noisy), SNR, PRR and capacity, and the bytes of its buffer
that reached the base station during the previous tick. Bytes an agent offers during
tick k (its status's ``offered_bytes``, which the world relays in ``world/state``) are sent as frames of ``frame_bytes``, no more than the nominal rate allows, each
received with probability PRR.

Zenoh's callback only queues the world states; the main thread decodes each, calls the
step and publishes the links. Every random draw is seeded by (scenario seed, tick,
agent), and the field by the scenario seed alone, so a restarted radio serves the same
field and the same draws.
"""

from __future__ import annotations

import contextlib
import queue

import msgpack
import numpy as np
import zenoh

from commflock.bus import keys
from commflock.bus.messages import RejectCounter, Stop, WorldState
from commflock.bus.proc import become_process, publish_stats
from commflock.bus.publish import SequencedPublishers
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.bus.session import BusConfig, zenoh_config
from commflock.radio import step as radio_step
from commflock.radio.model import RadioModel

__all__ = ["main", "RadioLoop"]


class RadioLoop:
    """The radio's side of the bus: queues world states, steps, publishes."""

    def __init__(self, run: str, scenario: Scenario, publishers: SequencedPublishers) -> None:
        self.run = run
        self.model = RadioModel(scenario)
        self.n = scenario.agent_count
        self.state = radio_step.initial_state(self.n, scenario.radio.r2r_by_radio)
        self.rejected = RejectCounter()
        self.publishers = publishers
        self.link_keys = [keys.link(run, i) for i in range(self.n)]
        self.base_key = keys.base_received(run)
        self.inbox_keys = [keys.inbox(run, i) for i in range(self.n)]
        self.r2r_key = keys.radio_r2r(run)
        # world-state payloads, then None once the run stops (SimpleQueue: no Python lock per put)
        self.inbox: "queue.SimpleQueue[bytes | None]" = queue.SimpleQueue()

    # -- bus callbacks (zenoh's thread: keep short) ---------------------------------------
    def on_state(self, sample: zenoh.Sample) -> None:
        self.inbox.put(sample.payload.to_bytes())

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

    def on_stop(self, sample: zenoh.Sample) -> None:
        if self.rejected.decode(sample.payload.to_bytes(), Stop) is not None:
            self.inbox.put(None)

    # -- the loop -------------------------------------------------------------------------
    def handle(self, payload: bytes) -> None:
        """One world state: decode it, step, publish the links and the base station's totals."""
        world = self.rejected.decode(payload, WorldState)
        if world is None:
            return
        self.state, out = radio_step.step(self.model, self.state, world)
        if out is None:
            return
        put = self.publishers.put_message
        for key, link in zip(self.link_keys, out.links):
            put(key, link)
        put(self.base_key, out.base)
        for key, inbox in zip(self.inbox_keys, out.inboxes):
            put(key, inbox)
        if out.r2r is not None:
            put(self.r2r_key, out.r2r)

    def serve(self) -> None:
        """Handle world states as they come, until the :class:`Stop`."""
        while (payload := self.inbox.get()) is not None:
            self.handle(payload)


def main(run: str, scenario_dict: dict, bus: BusConfig) -> None:
    """Serve links until the run stops."""
    become_process("radio", 0, run)
    scenario = scenario_from_dict(scenario_dict)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(zenoh_config(bus)))
        publishers = stack.enter_context(SequencedPublishers(session))
        loop = RadioLoop(run, scenario, publishers)
        stack.enter_context(session.declare_subscriber(keys.world_state(run), loop.on_state))
        stack.enter_context(session.declare_subscriber(keys.control_stop(run), loop.on_stop))
        stack.enter_context(session.declare_queryable(keys.radio_rssi(run), loop.on_query))
        stack.enter_context(session.liveliness().declare_token(keys.alive(run, "radio", 0)))
        stack.callback(lambda: publish_stats(publishers, run, "radio", 0, loop.rejected))
        loop.serve()
