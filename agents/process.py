"""The agent process: one robot's brain on the bus.

It subscribes its ``sense`` (and ``link`` when its behavior uses the radio), builds an
:class:`commflock.agents.behavior.Observation`, calls the behavior's pure ``step`` and publishes
its ``status``, which carries the command the world integrates and, when the behavior
asks, the bytes it offers the radio and the tick it yields until (the world relays both).
The sense is taken by the main thread from a zenoh ring channel (no Python callback and no
queue hand-off between threads on the per-tick path); the other subscriptions' callbacks
only keep what they received. All decoding and planning happens on the main thread.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

import msgspec
import numpy as np
import zenoh

# Loaded (read from numba's cache, or compiled once) before the agent joins, wherever it
# is started from: its users import it lazily (commflock.agents.lazy), and a first step that paid
# for it would miss its deadline.
import commflock.agents.flocking.kernels  # noqa: F401
from commflock.agents.behavior import (UNBUILT, Action, AgentContext, Observation, SensedObservation, behavior_class,
                                      behavior_names)
from commflock.agents.world_link import WorldLink
from commflock.bus import keys
from commflock.bus.local_links import LocalLinkSpec
from commflock.bus.messages import (FormationHeading, Inbox, Link, RejectCounter, Sense, Status, Stop, decoder_of,
                                    refusal)
from commflock.bus.proc import become_process, pin_to_cpu, publish_stats
from commflock.bus.publish import SequencedPublishers
from commflock.bus.scenario import scenario_from_dict
from commflock.bus.settings import resolve_records
from commflock.bus.vehicles import VehicleKind
from commflock.bus.session import BusConfig, one_runtime, zenoh_config

__all__ = ["main", "observation_from", "make_behavior", "safe_step", "AgentIO", "Planner"]

LINK_WAIT_S = 0.5
#: senses the ring channel holds before it drops the oldest (only an agent that fell this
#: many ticks behind loses one: it acts on the newest anyway). A linked agent looks at it
#: once a tick, so it also holds what a buggy peer puts there between two ticks, each then
#: decoded and counted
SENSE_RING = 1024
#: the sense's decoder, called in :meth:`AgentIO.next_sense` without
#: :meth:`RejectCounter.decode` around it (one Python call less a tick; rejects still counted)
_SENSE_DECODER = decoder_of(Sense)


def make_behavior(agent_id: int, scenario_dict: dict, cache_dir: str | None = None):
    """Build the behavior of ``agent_id`` as the agent process does (used by replay too)."""
    scenario = scenario_from_dict(scenario_dict)
    ctx = AgentContext(agent_id=agent_id, scenario=scenario, group=scenario.agent_group(agent_id),
                       cache_dir=cache_dir)
    behavior = behavior_class(ctx.group.behavior)(ctx)
    from commflock.agents.vehicles.twolevel import TwoLevel, needs_two_levels

    drives_itself = getattr(behavior, "drives_itself", False)
    return TwoLevel(ctx, behavior) if needs_two_levels(ctx) and not drives_itself else behavior


def warm_up() -> None:
    """What every agent's start-up computes alike, done once by the fork server before it
    forks (:data:`commflock.orchestrator.runtime.forkserver.WARM_UP`): the built-in
    behaviors' table and the fields of every parameter record."""
    behavior_names()
    resolve_records()


_BRAKE = {VehicleKind.DISC: ("velocity", (0.0, 0.0)), VehicleKind.UNICYCLE: ("unicycle", (0.0, 0.0)),
          VehicleKind.KINEMATIC_CAR: ("car", (0.0, 0.0))}


def safe_step(behavior: Any, state: Any, obs: Observation, vehicle: str) -> tuple[Any, Action]:
    """``behavior.step``, but a behavior that raises brakes instead of killing the robot.

    The robot stops (a dynamic car brakes as hard as it may), keeps its state, and its
    status says ``error`` with the exception's type and message, so the failure is in the
    log and the run goes on. The replay checker calls this same function.
    """
    try:
        return behavior.step(state, obs)
    except Exception as exc:  # a robot's brain must never take its process down
        if vehicle == VehicleKind.DYNAMIC_CAR:
            v = float(np.hypot(obs.velocity[0], obs.velocity[1]))
            kind, u = "accel", (-1e3 if v > 1e-6 else 0.0, 0.0)  # the world clips to a_max
        else:
            kind, u = _BRAKE.get(vehicle, ("velocity", (0.0, 0.0)))
        return state, Action(kind, u, mode="error", extra={"error": f"{type(exc).__name__}: {exc}"[:200]})


def observation_from(sense: Sense, link: Link | None, heading: float | None,
                     inbox: Inbox | None = None) -> Observation:
    """The observation of tick ``sense.k`` from the messages that carry it.

    Which neighbours yield comes with the sense: the world relays the announcements that
    rode on the commands of earlier ticks (see :func:`commflock.world.step.publish`), so
    the same inputs give the same observation in the run and in its replay. With
    ``robot_to_robot = "radio"`` it comes with the radio's ``inbox`` instead (only the
    notices that arrived; a sensed neighbour whose notice was lost is not yielding), as do
    the heading other robots told and the data relayed to this one.
    """
    if inbox is None:
        flags = sense.neighbor_yielding
        # most ticks nobody yields: no per-neighbour loop then
        yielding = {i: sense.k for i, flag in zip(sense.neighbor_ids, flags) if flag} if True in flags else {}
        # the radio's fields keep their defaults (each argument given costs the cold tick)
        by_radio: dict[str, Any] = {}
    else:
        heard = {s for s, _ in inbox.yielding}
        yielding = {i: sense.k for i in sense.neighbor_ids if i in heard}
        by_radio = {
            "told_heading": None if inbox.heading is None else (float(inbox.heading[0]), int(inbox.heading[1])),
            "relayed": dict(inbox.relayed),
            "reports": {int(s): (float(v), int(st)) for s, v, st in inbox.snr},
            "beacons": tuple((int(s), int(d), float(m), float(r)) for s, d, m, r in inbox.beacons),
            "data_in": tuple((int(s), int(d), int(b)) for s, d, b in inbox.data),
        }
    # the arrays are made as the step reads them (hold reads its pose only)
    return SensedObservation(
        k=sense.k,
        t=sense.t,
        pose=UNBUILT,
        velocity=UNBUILT,
        neighbor_ids=UNBUILT,
        neighbor_positions=UNBUILT,
        neighbor_radii=UNBUILT,
        neighbor_headings=UNBUILT,
        neighbor_silent=UNBUILT,
        sense=sense,
        link=link,
        yielding=yielding,
        heading=heading,
        wheel_speed=sense.wheel_speed,
        **by_radio,
    )


def _told(action: Action) -> dict[str, Any]:
    """The status fields of what the robot tells others (left out when it tells nothing)."""
    out: dict[str, Any] = {}
    if action.tell_heading is not None:
        out["heading_out"] = (float(action.tell_heading[0]), int(action.tell_heading[1]))
    if action.relay is not None:
        out["relay"] = (int(action.relay[0]), int(action.relay[1]))
    if action.tell_snr is not None:
        out["snr_out"] = (float(action.tell_snr[0]), int(action.tell_snr[1]))
    if action.beacon is not None:
        out["beacon_out"] = tuple((int(d), float(m)) for d, m in action.beacon)
    if action.data_out is not None:
        out["data_out"] = tuple((int(h), int(d), int(b)) for h, d, b in action.data_out)
    return out


class AgentIO:
    """The agent's subscriptions and publishers; the main thread takes its senses from a
    ring channel and works, the other callbacks keep what they received."""

    def __init__(self, run: str, agent_id: int, session: zenoh.Session, *, radio: bool = True,
                 heading: bool = True, inbox: bool = False) -> None:
        """Publishers and subscriptions of one agent; ``radio`` and ``heading`` say whether
        its behavior reads links and the operator's heading (each a subscription less if
        not: fewer declarations for the router to handle as a hundred agents come up);
        ``inbox``: robot-to-robot messages come by radio (``robot_to_robot = "radio"``)."""
        self.run = run
        self.id = agent_id
        self.session = session
        self.rejected = RejectCounter()
        self.cond = threading.Condition()
        self.links: dict[int, Link] = {}
        self.inboxes: dict[int, Inbox] = {}
        self.heading: float | None = None
        self.radio_alive = False
        # what this agent subscribed to: a tick skips the lock and lookups of the others
        self.reads_links = radio
        self.reads_heading = heading
        self.reads_inbox = inbox
        self.stop = False
        self.closed = False
        self.publishers = SequencedPublishers(session)
        self.status_key = keys.status(run, agent_id)
        self.publishers.declare(self.status_key)
        self.sense_key = keys.sense(run, agent_id)
        # recv on the main thread: zenoh's rx thread hands the sample over in Rust, where a
        # Python callback would take the GIL on a thread of its own and queue it
        # (bench/README.md, "An agent's receive path").
        self.sense_sub = session.declare_subscriber(self.sense_key, zenoh.handlers.RingChannel(SENSE_RING))
        self.subs = [self.sense_sub, session.declare_subscriber(keys.control_stop(run), self._on_stop)]
        if radio:
            self.subs.append(session.declare_subscriber(keys.link(run, agent_id), self._on_link))
        if inbox:
            self.subs.append(session.declare_subscriber(keys.inbox(run, agent_id), self._on_inbox))
        if radio or inbox:
            self.subs.append(session.liveliness().declare_subscriber(keys.alive_role(run, "radio"), self._on_radio,
                                                                     history=True))
        if heading:
            self.subs.append(session.declare_subscriber(keys.operator_heading(run), self._on_heading))
        self.link: WorldLink | None = None

    def attach_link(self, spec: LocalLinkSpec) -> None:
        """Take senses and put statuses on a local link to the world whenever the world is up
        (:mod:`commflock.agents.world_link`); zenoh's path stays for when it is not."""
        self.link = WorldLink(spec, self.id)
        self.subs.append(self.session.liveliness().declare_subscriber(keys.alive(self.run, "world", 0),
                                                                      self._on_world, history=True))

    def _on_world(self, sample: zenoh.Sample) -> None:
        up = sample.kind == zenoh.SampleKind.PUT
        with self.cond:
            if self.closed or self.link is None:
                return
            self.link.world_up = up
            self.cond.notify_all()  # a main thread waiting for the world (_wait_for_world)
            if up and self.link.sock is None:  # the main thread links at its next look
                self.session.put(self.sense_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _on_link(self, sample: zenoh.Sample) -> None:
        self._keep(self.links, self.rejected.decode(sample.payload.to_bytes(), Link))

    def _on_inbox(self, sample: zenoh.Sample) -> None:
        msg = self.rejected.decode(sample.payload.to_bytes(), Inbox)
        self._keep(self.inboxes, msg if msg is not None and msg.id == self.id else None)

    def _keep(self, store: dict, msg: Link | Inbox | None) -> None:
        """Keep the radio's message of its tick (the last ten ticks) and wake a waiting tick."""
        if msg is not None:
            with self.cond:
                store[msg.k] = msg
                for old in [k for k in store if k < msg.k - 10]:
                    del store[old]
                self.cond.notify_all()

    def _on_heading(self, sample: zenoh.Sample) -> None:
        msg = self.rejected.decode(sample.payload.to_bytes(), FormationHeading)
        if msg is not None:
            with self.cond:
                self.heading = msg.alpha

    def _on_stop(self, sample: zenoh.Sample) -> None:
        if self.rejected.decode(sample.payload.to_bytes(), Stop) is None:
            return
        # Under the lock, which close() takes: the session must not close while this put is
        # in flight (zenoh-python refuses to, "Already borrowed").
        with self.cond:
            if self.closed:
                return
            self.stop = True
            self.cond.notify_all()
            if self.link is not None:
                self.link.wake()
            # wake the main thread's recv with an empty sense that never leaves this session
            self.session.put(self.sense_key, b"", allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _on_radio(self, sample: zenoh.Sample) -> None:
        with self.cond:
            self.radio_alive = sample.kind == zenoh.SampleKind.PUT
            self.cond.notify_all()

    def heading_now(self) -> float | None:
        """The operator's newest heading [rad], None if none came or it is not subscribed."""
        if not self.reads_heading:
            return None
        with self.cond:
            return self.heading

    def link_for(self, k: int, wait: bool) -> Link | None:
        """The link message of tick k; with ``wait``, give the radio a moment to send it
        (None at once without the radio's subscription)."""
        if not self.reads_links:
            return None
        return self._radio_message(self.links, k, wait)

    def inbox_for(self, sense: Sense) -> Inbox | None:
        """The robot-to-robot inbox of the sense's tick, given the radio a moment to send it
        (an empty one if none came: nothing arrived); None at once when messages between
        robots do not go by radio."""
        if not self.reads_inbox:
            return None
        got = self._radio_message(self.inboxes, sense.k, True)
        return got if got is not None else Inbox(seq=0, k=sense.k, t=sense.t, id=self.id)

    def _radio_message(self, store: dict, k: int, wait: bool) -> Link | Inbox | None:
        deadline = time.monotonic() + LINK_WAIT_S
        with self.cond:
            while wait and self.radio_alive and k not in store and not self.stop:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.cond.wait(remaining)
            return store.get(k)

    def next_sense(self) -> Sense | None:
        """The newest valid sense received (older ones are skipped: act on the newest data);
        waits for one. None when only the stop marker or invalid payloads came.

        Every received payload is decoded, so a malformed one is counted and can never hide
        the valid sense that came before it. SIGTERM still ends the wait (zenoh's ``recv``
        checks for signals, and a condition's wait is interrupted by them).
        """
        link = self.link
        if link is not None and not self.stop:
            fresh = link.sock is None
            if fresh:
                self._wait_for_world(link)
            if link.ensure() is not None:
                # just linked: a sense the world put on zenoh before is still there
                newest = self._ring_senses(self.sense_sub.try_recv()) if fresh else None
                return newest if newest is not None else self._linked_sense(link)
        return self._ring_senses(self.sense_sub.recv())

    def _wait_for_world(self, link: WorldLink) -> None:
        """Sleep until the world's token is up or the run stops; SIGTERM ends it too.

        A zenoh ``recv`` that nothing feeds wakes ten times a second to look for signals
        (0.9 ms of CPU a second): a thousand agents waiting for the world through their
        launch would pay half of two cores for it. A condition's wait does not wake.
        """
        with self.cond:
            while not (link.world_up or self.stop or self.closed):
                self.cond.wait()

    def _keep_newer(self, payload: bytes, newest: Sense | None) -> Sense | None:
        """The newer of ``newest`` and the sense in ``payload`` (a malformed one is counted)."""
        try:
            sense = _SENSE_DECODER.decode(payload)
        except msgspec.DecodeError as exc:
            self.rejected.reject(refusal(exc, payload, Sense))
            return newest
        if sense.id == self.id and (newest is None or sense.k >= newest.k):
            return sense
        return newest

    def _ring_senses(self, sample: zenoh.Sample | None, newest: Sense | None = None) -> Sense | None:
        """The newest of ``newest``, the sense of ``sample`` and the ring channel's others."""
        sub = self.sense_sub
        while sample is not None:  # usually once: one sense a tick
            payload = sample.payload.to_bytes()
            if payload:  # (empty: the stop marker, or the world came up)
                newest = self._keep_newer(payload, newest)
            sample = sub.try_recv()
        return newest

    def _linked_sense(self, link: WorldLink) -> Sense | None:
        """The newest sense on the link; when it is quiet, zenoh's; None when it broke or stopped."""
        packet = link.receive()
        if packet is None:  # quiet: the world may have put this tick's sense on zenoh
            return self._ring_senses(self.sense_sub.try_recv())
        newest = None
        while packet:
            newest = self._keep_newer(packet, newest)
            packet = link.newer()
        # the world puts nothing on zenoh for a linked agent, but whatever came there is
        # still decoded, so that a malformed payload is counted, not left unread
        return self._ring_senses(self.sense_sub.try_recv(), newest)

    def publish(self, sense: Sense, action: Action, behavior_name: str, compute_ms: float = 0.0,
                heading: float | None = None, compute_cpu_ms: float = 0.0) -> None:
        """The status of tick ``sense.k``: the command (the world moves on once it has it),
        the bytes offered the radio, the yield, and the state behind them; one put a tick."""
        # the message built in one call with its seq (sent as built, not copied to set it):
        # the fields are not repacked as keyword arguments on their way to msgspec
        key = self.status_key
        extra = {**action.extra, "compute_ms": compute_ms, "compute_cpu_ms": compute_cpu_ms}
        if heading is not None:
            extra["heading_in"] = heading
        status = Status(
            seq=self.publishers.next_seq(key), k=sense.k, t=sense.t, id=self.id, cmd_kind=action.cmd_kind,
            u=(float(action.u[0]), float(action.u[1])),
            yield_until=-1 if action.yield_until is None else int(action.yield_until),
            offered_bytes=int(action.uplink_bytes or 0), behavior=behavior_name, mode=action.mode,
            waypoint=action.waypoint, safe_region=action.safe_region, buffer_bytes=int(action.buffer_bytes),
            lag_m=float(action.lag_m), extra=extra, **_told(action),
        )
        link = self.link
        if link is None or link.sock is None:
            self.publishers.put_message(key, status)
            return
        payload = self.publishers.numbered(key, status)
        if not link.send(payload):
            self.publishers.put_bytes(key, payload)

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()
        for sub in self.subs:
            sub.undeclare()
        if self.link is not None:
            self.link.close()
        self.publishers.__exit__()


def main(run: str, agent_id: int, scenario_dict: dict, bus: BusConfig, *, cache_dir: str | None = None,
         cpu: int | None = None, local: LocalLinkSpec | None = None) -> None:
    """Run one agent until the run stops (control message, SIGTERM or router loss).

    ``cpu`` pins the process to that CPU (:func:`commflock.bus.proc.pin_to_cpu`); None leaves it free.
    ``local``: the world's local-link socket and this agent's link key (None: senses and
    statuses on zenoh only).

    With ``$COMMFLOCK_PROFILE_DIR`` set, the agent runs under cProfile (CPU time of its
    main thread) and writes ``agent-<id>.prof`` there as it stops: where an agent's time
    goes, without the wall-clock noise of other processes.
    """
    folder = os.environ.get("COMMFLOCK_PROFILE_DIR")
    if not folder:
        _main(run, agent_id, scenario_dict, bus, cache_dir=cache_dir, cpu=cpu, local=local)
        return
    import cProfile

    profiler = cProfile.Profile(time.thread_time)
    try:
        profiler.runcall(_main, run, agent_id, scenario_dict, bus, cache_dir=cache_dir, cpu=cpu, local=local)
    finally:
        profiler.dump_stats(os.path.join(folder, f"agent-{agent_id}.prof"))


class Planner:
    """One planning round per sense: observation -> behavior step -> status (with the command)."""

    def __init__(self, behavior: Any, vehicle: str, io: AgentIO) -> None:
        self.behavior = behavior
        self.vehicle = vehicle
        self.io = io
        self.state: Any = behavior.initial_state()
        # subscribed to nothing but its senses (hold, goto, open-field flocking): a tick
        # then makes none of the lookups of links, headings and inboxes
        self.sense_only = not (io.reads_links or io.reads_heading or io.reads_inbox)

    def plan(self, sense: Sense) -> None:
        """Plan tick ``sense.k`` and publish its status; the first call also marks the end
        of start-up (:meth:`RejectCounter.mark_first_tick`), then hands ``plan`` to the
        round itself, so later ticks make no call for it."""
        self.io.rejected.mark_first_tick()
        self.plan = self._round  # type: ignore[method-assign]
        self._round(sense)

    def _round(self, sense: Sense) -> None:
        io = self.io
        if self.sense_only:
            heading = None
            obs = observation_from(sense, None, None)
        else:
            heading = io.heading_now()
            link = io.link_for(sense.k, wait=self.behavior.needs_radio)
            obs = observation_from(sense, link, heading, io.inbox_for(sense))
        started, started_cpu = time.perf_counter(), time.thread_time()
        self.state, action = safe_step(self.behavior, self.state, obs, self.vehicle)
        # Wall time and this thread's CPU time of the step: on a shared machine the
        # first includes waiting for a core, the second is the step's cost.
        io.publish(sense, action, self.behavior.name, compute_ms=1e3 * (time.perf_counter() - started),
                   heading=heading, compute_cpu_ms=1e3 * (time.thread_time() - started_cpu))


def _main(run: str, agent_id: int, scenario_dict: dict, bus: BusConfig, *, cache_dir: str | None = None,
          cpu: int | None = None, local: LocalLinkSpec | None = None) -> None:
    become_process("agent", agent_id, run)
    pin_to_cpu(cpu)
    behavior = make_behavior(agent_id, scenario_dict, cache_dir)
    scenario = scenario_from_dict(scenario_dict)
    vehicle = scenario.agent_group(agent_id).vehicle
    one_runtime()
    with zenoh.open(zenoh_config(bus)) as session:
        io = AgentIO(run, agent_id, session, radio=behavior.needs_radio,
                     heading=bool(getattr(behavior, "steerable", False)), inbox=scenario.radio.r2r_by_radio)
        planner = Planner(behavior, vehicle, io)
        # The token comes last: whoever sees it may rely on our subscriptions existing.
        token = session.liveliness().declare_token(keys.alive(run, "agent", agent_id))
        if local is not None:
            io.attach_link(local)
        try:
            while not io.stop:
                sense = io.next_sense()
                if sense is not None:
                    planner.plan(sense)
        finally:
            publish_stats(io.publishers, run, "agent", agent_id, io.rejected)
            token.undeclare()
            io.close()
