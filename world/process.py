"""The world process: a thin loop around :mod:`commflock.world.step` on the bus.

Lock-step (deterministic): at tick k the world publishes ``clock``, ``world/state`` and
every agent's ``sense``; it then waits for the command of tick k (``status k``, which
carries it) from every agent whose liveliness token was present when tick k was
published (and still is), up to ``deadline_s`` of wall time; then it integrates one tick.

Real time: ticks are paced to the wall clock; the world never waits and integrates each
agent's newest command.

In both, an agent that keeps missing its commands while sending nothing is taken for
frozen (:mod:`commflock.world.responsiveness`): silent and braked like one whose token
went, until it answers again; each change of that verdict goes out on
``world/unresponsive`` for the orchestrator.

What to publish and how to integrate are the pure steps' (:func:`commflock.world.step.publish`,
:func:`commflock.world.step.integrate`); this loop only receives (its main thread takes
the statuses from a zenoh FIFO channel, :mod:`commflock.world.inbox`, and keeps each agent's
newest and those heard since the last publication; zenoh's callbacks keep the tokens
present, a stop and a barrier's resume), waits, calls the steps and publishes what they return.
"""

from __future__ import annotations

import contextlib
import threading
import time
from typing import Callable

import zenoh

from commflock.bus import keys
from commflock.bus.local_links import LocalLinkSpec
from commflock.bus.messages import Clock, MessageError, RejectCounter, Resume, Status, Stop, Unresponsive, WorldLog
from commflock.bus.proc import become_process, publish_stats
from commflock.bus.publish import SequencedPublishers
from commflock.bus.scenario import Scenario, scenario_from_dict
from commflock.bus.session import BusConfig, zenoh_config
from commflock.world import step as world_step
from commflock.world.inbox import StatusInbox, StatusSource
from commflock.world.local_links import LinkedInbox, LocalLinks
from commflock.world.responsiveness import FreezeRule, Responsiveness
from commflock.world.step import STALE_TICKS, TickMessages, WorldStepState

__all__ = ["main", "WorldLoop", "STALE_TICKS", "declare_arrivals"]

#: How long the world waits for an agent's local link before tick 0 and after a restart [s]
#: (an agent links as soon as its token is up; one that is late gets its senses on zenoh).
LINK_WAIT_S = 2.0


class WorldLoop:
    """The world's side of the bus: receives, waits, calls the steps, publishes.

    Parameters
    ----------
    run : str
        The run's name (its key prefix).
    scenario : Scenario
        The resolved scenario.
    publishers : SequencedPublishers
        Where the messages go.
    inbox : callable
        Given the number of agents, where the statuses come from (:class:`commflock.world.inbox.StatusInbox`).
    restore : dict, optional
        A recorded ``world/state`` to resume from (:func:`commflock.world.step.initial_state`).
    barriers : frozenset of int
        Lock-step ticks at which the orchestrator applies faults before the tick goes out.
    rejected : RejectCounter, optional
        The counter of what the world refused (shared with its local links'); a new one if not given.
    local_agents : frozenset of int
        The agents that link to the world (with a :class:`LinkedInbox`; otherwise none).
    """

    def __init__(self, run: str, scenario: Scenario, publishers: SequencedPublishers,
                 inbox: Callable[[int], StatusSource], *,
                 restore: dict | None = None, barriers: frozenset[int] = frozenset(),
                 rejected: RejectCounter | None = None, local_agents: frozenset[int] = frozenset()) -> None:
        self.run = run
        self.scenario = scenario
        self.state: WorldStepState = world_step.initial_state(scenario, restore)
        self.n = self.state.setup.n
        self.rejected = rejected if rejected is not None else RejectCounter()
        self.inbox = inbox(self.n)
        self.k0 = self.state.k
        # the local links (those of a linked inbox; None: all on zenoh) and the agents that use them
        self.links: LocalLinks | None = self.inbox.links if isinstance(self.inbox, LinkedInbox) else None
        self.local_agents = local_agents if self.links is not None else frozenset()
        # the condition's own lock, taken bare where nobody is notified (Condition's with is a Python call)
        self.lock = threading.Lock()
        self.cond = threading.Condition(self.lock)
        self.alive: set[int] = set()
        self.latest: dict[int, Status] = {}  # each agent's newest status: the command it carries
        self.heard: list[Status] = []        # statuses since the last publication, in arrival order
        self.stop = False
        self.barriers = barriers
        self.timing: dict[str, float] = {}
        self.resumed: dict[int, tuple[set[int], set[int]]] = {}
        self.publishers = publishers
        self.sense_keys = [keys.sense(run, i) for i in range(self.n)]
        self.status_ids = {keys.status(run, i): i for i in range(self.n)}  # who sent a status, by its key
        self.state_key, self.clock_key = keys.world_state(run), keys.clock(run)
        # Lock-step: the agents whose command of tick ``awaited_k`` has not come yet. The
        # callbacks shrink it and wake the main thread only when it empties, not per command.
        self.awaited_k = -1
        self.awaited: set[int] = set()
        self.published_k = -1  # the latest tick whose senses went out
        self.heard_at = 0.0  # when the latest awaited status came [s, monotonic]
        sup = scenario.supervision
        self.responsive = Responsiveness(self.n, FreezeRule(sup.freeze_after_s, sup.freeze_after_misses))
        self.back: list[int] = []  # agents taken for frozen that answered since the last verdict went out
        self.unresponsive_key = keys.unresponsive(run)
        # the recorder's copy: what came on the status keys since the last world_log, as
        # (key, wall time [ns], payload); the tick's senses join it as they go out
        self.log_key = keys.world_log(run)
        self.unlogged: list[tuple[str, int, bytes]] = []

    # -- statuses (the main thread's) -----------------------------------------------------
    def take_status(self, key: str, payload: bytes) -> None:
        """An agent's status: keep it as the agent's newest and as heard (main thread)."""
        self.unlogged.append((key, time.time_ns(), payload))  # valid or not: the log has every payload
        msg = self.rejected.decode(payload, Status)
        if msg is None:
            return
        sender = self.status_ids.get(key)
        if sender is None:
            try:
                sender = keys.agent_of(key)
            except ValueError as exc:
                self.rejected.reject(MessageError(f"identity: {exc}"))
                return
        if msg.id != sender or not (0 <= msg.id < self.n):
            self.rejected.reject(MessageError(f"identity: a status for agent {msg.id} on agent {sender}'s key"))
            return
        if msg.k > max(self.published_k, self.k0):
            # an agent plans tick k from the sense of tick k: a later tick is forged
            self.rejected.reject(MessageError(f"future tick: status for tick {msg.k}, "
                                              f"tick {self.published_k} is the latest published"))
            return
        now = time.monotonic()
        with self.lock:
            if self.responsive.heard(msg.id, now):
                self.back.append(msg.id)
            prev = self.latest.get(msg.id)
            if prev is None or msg.k >= prev.k:
                self.latest[msg.id] = msg
            self.heard.append(msg)
            if msg.k == self.awaited_k and msg.id in self.awaited:
                self.awaited.discard(msg.id)
                self.heard_at = now

    def take_pending(self) -> None:
        """Every status that has come, without waiting (wake-ups are dropped: their waits are over)."""
        inbox = self.inbox
        while (got := inbox.try_recv()) is not False:
            if got is not None:
                self.take_status(*got)

    # -- bus callbacks (zenoh's thread: keep short) ---------------------------------------
    def on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _, ident = keys.parse_alive(str(sample.key_expr))
            agent_id = int(ident)
        except ValueError:
            return
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(agent_id)
                if 0 <= agent_id < self.n and self.responsive.came_up(agent_id, time.monotonic()):
                    self.back.append(agent_id)
            else:
                self.alive.discard(agent_id)
                if agent_id in self.awaited:  # a dead agent is not waited for
                    self.awaited.discard(agent_id)
                    self.inbox.wake()
            self.cond.notify_all()

    def on_stop(self, sample: zenoh.Sample) -> None:
        if self.rejected.decode(sample.payload.to_bytes(), Stop) is None:
            return
        with self.cond:
            self.stop = True
            self.cond.notify_all()
        self.inbox.wake()

    def on_resume(self, sample: zenoh.Sample) -> None:
        """The orchestrator applied the faults of a barrier tick: note the agents they took down."""
        msg = self.rejected.decode(sample.payload.to_bytes(), Resume)
        if msg is None:
            return
        with self.cond:
            self.resumed[msg.k] = (set(msg.dead), set(msg.back))
            self.cond.notify_all()

    # -- waiting ------------------------------------------------------------------------
    def wait_at_barrier(self, k: int, timeout_s: float = 60.0) -> None:
        """Lock-step fault barrier: let the orchestrator apply tick k's faults first.

        The clock of tick k goes out, and the world waits for the :class:`Resume` of tick k,
        which carries the agents the orchestrator has seen die (a planned kill lands at exactly this tick
        in every run of the scenario) and those it has seen come back (a restarted agent is alive at
        this tick in every run).
        """
        self.log_rest()  # a world killed at the barrier takes nothing unlogged with it
        self.publishers.put(self.clock_key, Clock, k=k, t=k * self.scenario.dt_s, dt=self.scenario.dt_s)
        deadline = time.monotonic() + timeout_s
        with self.cond:
            if not self.cond.wait_for(lambda: self.stop or k in self.resumed, max(0.0, deadline - time.monotonic())):
                return
            dead, back = self.resumed.get(k, (set(), set()))
            # The orchestrator saw these agents' new tokens: wait until this process has too,
            # or the restarted agent is published silent at this tick in some runs (a race
            # of liveliness against the resume, under load) and the run diverges.
            self.cond.wait_for(lambda: self.stop or back <= self.alive, max(0.0, deadline - time.monotonic()))
            self.alive -= dead
        self.wait_linked(set(back) & self.local_agents)

    def wait_for_commands(self, k: int) -> None:
        """Lock-step: block until every expected, still-alive agent sent its status k, or the deadline.

        Tick 0 is each agent's first step (first decode, first calls, caches cold), the end
        of its start-up rather than part of the control loop: it waits as long as first
        statuses keep coming, giving up only after ``launch_stall_s`` with none (as the
        launch does for tokens). 1000 agents on a loaded machine took over 30 s over it, and a
        fixed window that takes the late ones for frozen brings the whole swarm down.
        """
        first = k == 0
        wait_s = max(self.scenario.deadline_s, self.scenario.supervision.launch_stall_s) if first \
            else self.scenario.deadline_s
        expected = self.state.published_alive
        with self.cond:
            self.heard_at = time.monotonic()
            self.awaited_k = k
            self.awaited = {i for i in range(self.n) if expected[i] and i in self.alive and not self._has(i, k)}
        deadline = self.heard_at + wait_s
        inbox = self.inbox
        inbox.wake_at(deadline)
        try:
            # the main thread takes each status as it comes; a wake-up (stop, a dead agent,
            # the deadline) only makes it look again
            while not self.stop and self.awaited:
                if first and self.heard_at + wait_s > deadline:  # each status heard opens a new window
                    deadline = self.heard_at + wait_s
                    inbox.wake_at(deadline)
                if time.monotonic() >= deadline:
                    break
                got = inbox.recv()
                if got is not None:
                    self.take_status(*got)
        finally:
            inbox.wake_at(None)
            with self.cond:
                self.awaited_k, self.awaited = -1, set()

    def _has(self, agent_id: int, k: int) -> bool:
        cmd = self.latest.get(agent_id)
        return cmd is not None and cmd.k == k

    def wait_linked(self, ids: set[int] | frozenset[int]) -> None:
        """Wait (at most :data:`LINK_WAIT_S`) until these agents' local links are up, so that
        their senses go that way from this tick on; one that is late gets them on zenoh."""
        if self.links is not None and ids:
            self.links.wait_linked(ids, LINK_WAIT_S)

    def wait_for_agents(self, expected: set[int], timeout_s: float) -> bool:
        """Before the first tick: wait until every expected agent's token is present."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while not self.stop and not expected <= self.alive:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self.cond.wait(remaining)
        return True

    # -- the tick -----------------------------------------------------------------------
    def publish_tick(self, *, clock: bool = True) -> None:
        """Step :func:`commflock.world.step.publish` with what was received, and publish its messages."""
        self.take_pending()
        with self.cond:
            alive = self._alive()
            heard, self.heard = self.heard, []
            self.responsive.asked([i for i, up in enumerate(alive) if up], time.monotonic())
        self.state, out = world_step.publish(self.state, alive, heard, self.timing)
        with self.cond:
            self.published_k = out.state.k  # before the senses go out: replies to them follow
        if clock:
            k = out.state.k
            self.publishers.put(self.clock_key, Clock, k=k, t=k * self.scenario.dt_s, dt=self.scenario.dt_s)
        self._put(out)

    def _put(self, out: TickMessages) -> None:
        # The statuses this publication heard reach the log before its world/state (one
        # session, one ordered stream), as replay --check reads them; the senses wait for
        # the next world_log.
        self.flush_log(out.state.k)
        pubs = self.publishers
        pubs.put_message(self.state_key, out.state)
        logged, clock_ns, links = self.unlogged, time.time_ns, self.links
        if links is None:
            put = pubs.put_payload
            for key, sense in zip(self.sense_keys, out.senses):
                logged.append((key, clock_ns(), put(key, sense)[1]))
            return
        numbered, send, put_bytes = pubs.numbered, links.send, pubs.put_bytes
        for i, (key, sense) in enumerate(zip(self.sense_keys, out.senses)):
            payload = numbered(key, sense)
            if not send(i, payload):  # not linked (yet), or the link broke: on zenoh
                put_bytes(key, payload)
            logged.append((key, clock_ns(), payload))

    def flush_log(self, k: int) -> None:
        """Send the recorder what came and went since the last :class:`WorldLog` (if anything
        did), before the ``world/state`` of tick ``k``."""
        if not self.unlogged:
            return
        entries, self.unlogged = self.unlogged, []
        # plain (key, ns, payload) tuples: msgspec packs them as the entries' arrays
        self.publishers.put_message(self.log_key, WorldLog(seq=0, k=k, t=k * self.scenario.dt_s,
                                                           entries=entries))  # type: ignore[arg-type]

    def finish(self) -> None:
        """After the last tick: wait (as for a tick) for the statuses of its senses, and log them."""
        if not self.stop and self.published_k >= 0:
            self.wait_for_commands(self.published_k)
        self.log_rest()

    def log_rest(self) -> None:
        """Log every status that has come and every sense sent that is not logged yet."""
        self.take_pending()
        self.flush_log(max(self.published_k, self.k0) + 1)

    def integrate_tick(self) -> None:
        """Step :func:`commflock.world.step.integrate` with the newest status held from each agent."""
        self.take_pending()
        with self.cond:
            held = [self.latest.get(i) for i in range(self.n)]
            now = self._alive()
            verdict = self._judge(world_step.missed(self.state, held, now))
        if verdict is not None:
            self.publishers.put_message(self.unresponsive_key, verdict)
        self.state = world_step.integrate(self.state, held, now)

    def _alive(self) -> list[bool]:
        """Per agent: its token is present and it is not taken for frozen (under the lock)."""
        frozen = self.responsive.frozen
        return [i in self.alive and i not in frozen for i in range(self.n)]

    def _judge(self, missed: tuple[int, ...]) -> Unresponsive | None:
        """Count the tick's missed commands: who is newly frozen, or back (None: no change; under the lock)."""
        expected = [i for i, up in enumerate(self.state.published_alive) if up]
        frozen = self.responsive.judge(missed, expected, time.monotonic())
        back, self.back = self.back, []
        if not (frozen or back):
            return None
        return Unresponsive(seq=0, k=self.state.k, frozen=tuple(i for i, _ in frozen),
                            silent_s=tuple(s for _, s in frozen), back=tuple(sorted(set(back))))

    def run_ticks(self) -> None:
        ticks = self.scenario.ticks
        realtime = self.scenario.mode == "realtime"
        self.rejected.mark_first_tick()
        wall0 = time.monotonic()
        for k in range(self.k0, ticks):
            if self.stop:
                return
            at_barrier = not realtime and k in self.barriers
            if at_barrier:
                self.wait_at_barrier(k)
            t0 = time.perf_counter()
            self.publish_tick(clock=not at_barrier)
            t1 = time.perf_counter()
            if realtime:
                target = wall0 + (k + 1 - self.k0) * self.scenario.dt_s
                delay = target - time.monotonic()
                if delay > 0:
                    with self.cond:
                        self.cond.wait_for(lambda: self.stop, timeout=delay)
            else:
                self.wait_for_commands(k)
            t2 = time.perf_counter()
            self.integrate_tick()
            self.timing = {"publish_ms": 1e3 * (t1 - t0), "wait_ms": 1e3 * (t2 - t1),
                           "physics_ms": 1e3 * (time.perf_counter() - t2)}
        self.publish_tick()
        self.finish()


def declare_arrivals(session: zenoh.Session, stack: contextlib.ExitStack, arriving: list[str]) -> None:
    """Declare each key that messages arrive on, so that zenoh routes each from a cached route.

    A message on a key the session has no resource for is matched afresh against every
    resource the session holds, which in the world are its N sense publishers: O(N) a
    status, O(N²) a tick (1000 statuses cost its receiving threads about 200 ms of CPU,
    9 ms with the keys declared; bench/README.md, N = 1000). Undeclared as ``stack`` unwinds.
    """
    for key in arriving:
        declared = session.declare_keyexpr(key)
        stack.callback(session.undeclare, declared)


def main(run: str, scenario_dict: dict, bus: BusConfig, *, wait_agents_s: float = 120.0,
         restore: dict | None = None, barriers: tuple[int, ...] = (), local: LocalLinkSpec | None = None,
         local_agents: tuple[int, ...] = ()) -> None:
    """Run the world process until the scenario's last tick or a stop command.

    ``local``: the local links' socket and the run's secret (``local_agents``, the agents
    that link; None: every sense and status on zenoh).
    """
    become_process("world", 0, run)
    scenario = scenario_from_dict(scenario_dict)
    with contextlib.ExitStack() as stack:
        session = stack.enter_context(zenoh.open(zenoh_config(bus)))
        publishers = stack.enter_context(SequencedPublishers(session))
        idle_s = min(0.5, scenario.deadline_s)
        rejected = RejectCounter()

        def inbox(n: int) -> StatusInbox:
            if local is None:
                return StatusInbox(session, run, n, idle_s=idle_s)
            return LinkedInbox(session, run, n, idle_s=idle_s, links=LocalLinks(local, n, rejected.reject))

        loop = WorldLoop(run, scenario, publishers, inbox, restore=restore, barriers=frozenset(barriers),
                         rejected=rejected, local_agents=frozenset(local_agents))
        stack.callback(loop.inbox.close)  # a linked inbox closes its links with it
        declare_arrivals(session, stack, [keys.status(run, i) for i in range(loop.n)])
        publishers.declare(*loop.sense_keys, loop.log_key)  # before the token, so tick 0 does not pay for them
        stack.enter_context(session.liveliness().declare_subscriber(keys.alive_role(run, "agent"), loop.on_alive,
                                                                    history=True))
        stack.enter_context(session.declare_subscriber(keys.control_stop(run), loop.on_stop))
        stack.enter_context(session.declare_subscriber(keys.control_resume(run), loop.on_resume))
        stack.enter_context(session.liveliness().declare_token(keys.alive(run, "world", 0)))
        # the stats go out while the session and the token are still there (the stack unwinds after)
        stack.callback(lambda: publish_stats(publishers, run, "world", 0, loop.rejected))
        stack.callback(loop.log_rest)  # before the stats: what a stop or an error left unlogged
        # Best effort: an agent that never shows up is braked and counted, not waited on.
        loop.wait_for_agents(set(range(loop.n)), wait_agents_s if restore is None else 1.0)
        loop.wait_linked(loop.local_agents & loop.alive)
        loop.run_ticks()
