"""The world process: owns the pymunk world, publishes the clock, state and senses, and
paces the run (lock-step or real time).

Lock-step (deterministic): at tick k the world publishes ``clock``, ``world/state`` and
every agent's ``sense``; it then waits for the command of tick k (``status k``, which
carries it) from every agent whose liveliness
token was present when tick k was published (and still is), up to ``deadline_s`` of wall
time; a missing command means brake and is counted; then it integrates one tick.

Real time: ticks are paced to the wall clock; the world never waits and integrates each
agent's newest command (a command more than two ticks old means brake).
"""

from __future__ import annotations

import threading
import time

import numpy as np
import zenoh
from scipy.spatial import cKDTree

from commflock.bus import keys
from commflock.bus.messages import Clock, Control, RejectCounter, Sense, Status, WorldState
from commflock.bus.scenario import Scenario, scenario_from_dict, start_positions
from commflock.bus.proc import become_process, publish_stats
from commflock.bus.publish import SequencedPublishers
from commflock.bus.session import BusConfig, zenoh_config
from commflock.world.physics import CMD_BRAKE, World
from commflock.world.sensing import neighbor_lists

__all__ = ["main", "WorldLoop"]

STALE_TICKS = 2
_NO_NEIGHBOURS = ((), (), (), (), ())  # a sense with nobody in range


class WorldLoop:
    """The world's side of the bus, separated from :func:`main` so tests can drive it."""

    def __init__(self, run: str, scenario: Scenario, session: zenoh.Session, *, restore: dict | None = None,
                 barriers: frozenset[int] = frozenset()) -> None:
        self.run = run
        self.scenario = scenario
        self.session = session
        starts = start_positions(scenario)
        self.world = World(scenario, starts)
        self.n = len(starts)
        self.k0 = 0
        self.deadline_misses = 0
        if restore is not None:
            self._restore(restore)
        self.r_max = np.array([scenario.agent_group(i).r_max_m for i in range(self.n)])
        self.radii = [float(s.radius) for s in self.world.specs]  # fixed for the run: senses index it
        self.rejected = RejectCounter()
        self.cond = threading.Condition()
        self.alive: set[int] = set()
        self.latest: dict[int, Status] = {}  # each agent's newest status: the command it carries
        self.yields: dict[int, tuple[int, int]] = {}  # agent -> (tick announced, last tick yielding)
        self.offered = [0] * self.n  # bytes offered during the tick last integrated
        self.applied = [-1] * self.n  # seq of the status each agent's command of that tick came from
        self.stop = False
        self.barriers = barriers
        self.timing: dict[str, float] = {}
        self.resumed: dict[int, set[int]] = {}
        self.k = self.k0
        self.publishers = SequencedPublishers(session)
        self.sense_keys = [keys.sense(run, i) for i in range(self.n)]
        # Lock-step: the agents whose command of tick ``awaited_k`` has not come yet. The
        # callbacks shrink it and wake the main thread only when it empties (waking it
        # for every command to rescan all agents would be N wake-ups and N^2 checks a tick).
        self.awaited_k = -1
        self.awaited: set[int] = set()

    def _restore(self, state: dict) -> None:
        """Resume from a recorded world/state: poses, velocities, wheel speeds and counts."""
        for body, pose, vel in zip(self.world.bodies, state["poses"], state["velocities"]):
            body.position = (pose[0], pose[1])
            body.angle = pose[2]
            body.velocity = (vel[0], vel[1])
        # the dynamic cars' speed states (before they were published, a restarted world
        # set them to 0 and every car stood for a tick while its controller thought it moving)
        speeds = state.get("wheel_speeds") or ()
        if len(speeds) == len(self.world.speed):
            self.world.speed[:] = speeds
        self.world.contacts_agent_agent = state["contacts_agent_agent"]
        self.world.contacts_agent_obstacle = state["contacts_agent_obstacle"]
        self.k0 = int(state["k"])
        self.deadline_misses = int(state["deadline_misses"])

    # -- bus callbacks (zenoh's thread: keep short) ---------------------------------------
    def on_status(self, sample: zenoh.Sample) -> None:
        """An agent's status: keep the command it carries."""
        msg = self.rejected.decode(sample.payload.to_bytes(), Status)
        if msg is None or not (0 <= msg.id < self.n):
            return
        with self.cond:
            prev = self.latest.get(msg.id)
            if prev is None or msg.k >= prev.k:
                self.latest[msg.id] = msg
            if msg.yield_until >= 0:
                # The yield announcement rides on the command itself, so in lock-step the
                # world has every announcement of tick k-1 before it publishes tick k.
                self.yields[msg.id] = (msg.k, msg.yield_until)
            if msg.k == self.awaited_k and msg.id in self.awaited:
                self.awaited.discard(msg.id)
                if not self.awaited:
                    self.cond.notify_all()

    def yielding_at(self, agent_id: int, k: int) -> bool:
        """Whether the agent announced, at an earlier tick, that it yields through tick k (§4.3.3)."""
        notice = self.yields.get(agent_id)
        return notice is not None and notice[0] < k <= notice[1]

    def on_alive(self, sample: zenoh.Sample) -> None:
        try:
            _, ident = keys.parse_alive(str(sample.key_expr))
            agent_id = int(ident)
        except ValueError:
            return
        with self.cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self.alive.add(agent_id)
            else:
                self.alive.discard(agent_id)
                self.awaited.discard(agent_id)  # a dead agent is not waited for
            self.cond.notify_all()

    def on_control(self, sample: zenoh.Sample) -> None:
        msg = self.rejected.decode(sample.payload.to_bytes(), Control)
        if msg is None:
            return
        parts = msg.command.split()
        with self.cond:
            if parts == ["stop"]:
                self.stop = True
            elif len(parts) >= 2 and parts[0] == "resume":
                dead = {int(x) for x in parts[2].split(",") if x} if len(parts) > 2 else set()
                self.resumed[int(parts[1])] = dead
            self.cond.notify_all()

    def wait_at_barrier(self, k: int, timeout_s: float = 60.0) -> None:
        """Lock-step fault barrier: let the orchestrator apply tick k's faults first.

        The clock of tick k goes out, and the world waits for ``resume k`` carrying the
        agents the orchestrator has seen die, so a planned kill lands at exactly this tick
        in every run of the scenario.
        """
        self.publishers.put(keys.clock(self.run), Clock, k=k, t=k * self.scenario.dt_s, dt=self.scenario.dt_s)
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while not self.stop and k not in self.resumed:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return
                self.cond.wait(remaining)
            self.alive -= self.resumed.get(k, set())

    # -- publishing ---------------------------------------------------------------------
    def publish_tick(self, k: int, *, clock: bool = True) -> set[int]:
        """Publish clock, state and senses of tick k; return the agents expected to answer."""
        t = k * self.scenario.dt_s
        poses, vels = self.world.poses_and_velocities()
        with self.cond:
            expected = set(self.alive)
        alive_flags = tuple(i in expected for i in range(self.n))
        # Plain lists once per tick, then per agent only indexing: the same values (and
        # bytes) as numpy indexing per agent, at a fraction of the objects touched.
        pose_rows, vel_rows, speeds = poses.tolist(), vels.tolist(), self.world.speed.tolist()
        tree = cKDTree(poses[:, :2]) if self.n else None  # one per tick: who senses whom, and the gaps
        if clock:
            self.publishers.put(keys.clock(self.run), Clock, k=k, t=t, dt=self.scenario.dt_s)
        self.publishers.put(
            keys.world_state(self.run),
            WorldState,
            k=k,
            t=t,
            ids=tuple(range(self.n)),
            poses=pose_rows,
            velocities=vel_rows,
            alive=alive_flags,
            contacts_agent_agent=self.world.contacts_agent_agent,
            contacts_agent_obstacle=self.world.contacts_agent_obstacle,
            min_gap_m=self.world.min_gap(poses, tree),
            deadline_misses=self.deadline_misses,
            timing=dict(self.timing),
            offered_bytes=tuple(self.offered),
            wheel_speeds=speeds,
            applied=tuple(self.applied),
        )
        with self.cond:
            yielding = [self.yielding_at(i, k) for i in range(self.n)]
        # What a sense lists of body j, one row per body, so that a sense gathers its
        # neighbours' rows once and splits them (tuples and lists pack to the same bytes).
        rows = [(row[:2], radius, flag, row[2], not alive) for row, radius, flag, alive
                in zip(pose_rows, self.radii, yielding, alive_flags)]
        put, sense_keys = self.publishers.put, self.sense_keys
        for i, ids in enumerate(neighbor_lists(tree, self.r_max) if tree is not None else ()):
            positions, radii, flags, headings, silent = zip(*[rows[j] for j in ids]) if ids else _NO_NEIGHBOURS
            put(sense_keys[i], Sense, k=k, t=t, id=i, pose=pose_rows[i], velocity=vel_rows[i], neighbor_ids=ids,
                neighbor_positions=positions, neighbor_radii=radii, neighbor_yielding=flags,
                neighbor_headings=headings, neighbor_silent=silent, wheel_speed=float(speeds[i]))
        return expected

    def wait_for_commands(self, k: int, expected: set[int]) -> None:
        """Lock-step: block until every expected, still-alive agent sent its status k, or the deadline."""
        deadline = time.monotonic() + self.scenario.deadline_s
        with self.cond:
            self.awaited_k = k
            self.awaited = {i for i in expected if i in self.alive and not self._has(i, k)}
            while not self.stop and self.awaited:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    break
                self.cond.wait(remaining)
            self.awaited_k, self.awaited = -1, set()

    def _has(self, agent_id: int, k: int) -> bool:
        cmd = self.latest.get(agent_id)
        return cmd is not None and cmd.k == k

    def commands_for(self, k: int, expected: set[int]) -> list[tuple[str, tuple[float, float]]]:
        """One (kind, u) per agent for tick k; brake where none came (counted if expected).

        Only agents in ``expected`` (alive when the tick was published) may move.

        The bytes each command offers the radio are kept and relayed in the next
        ``world/state``: the radio then serves exactly the offers of the tick it follows,
        in the run and in any rerun of it.
        """
        lockstep = self.scenario.mode == "lockstep"
        out = []
        with self.cond:
            for i in range(self.n):
                cmd = self.latest.get(i)
                # An agent that was not alive when tick k went out is silent in every
                # neighbour's sense of tick k, so it is braked for the tick even if its
                # command arrives: neighbours may treat its body as standing still.
                fresh = cmd is not None and i in expected and (
                    cmd.k == k if lockstep else k - cmd.k <= STALE_TICKS)
                self.offered[i] = max(0, cmd.offered_bytes) if fresh else 0
                self.applied[i] = cmd.seq if fresh else -1
                if fresh:
                    out.append((cmd.cmd_kind, cmd.u))
                else:
                    out.append(CMD_BRAKE)
                    if i in expected and (lockstep or i in self.alive):
                        self.deadline_misses += 1
        return out

    def wait_for_agents(self, expected: set[int], timeout_s: float) -> bool:
        """Before tick 0: wait until every expected agent's token is present."""
        deadline = time.monotonic() + timeout_s
        with self.cond:
            while not self.stop and not expected <= self.alive:
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    return False
                self.cond.wait(remaining)
        return True

    def run_ticks(self) -> None:
        ticks = self.scenario.ticks
        realtime = self.scenario.mode == "realtime"
        self.rejected.mark_first_tick()
        wall0 = time.monotonic()
        for k in range(self.k0, ticks):
            if self.stop:
                return
            self.k = k
            at_barrier = not realtime and k in self.barriers
            if at_barrier:
                self.wait_at_barrier(k)
            t0 = time.perf_counter()
            expected = self.publish_tick(k, clock=not at_barrier)
            t1 = time.perf_counter()
            if realtime:
                target = wall0 + (k + 1 - self.k0) * self.scenario.dt_s
                delay = target - time.monotonic()
                if delay > 0:
                    with self.cond:
                        self.cond.wait_for(lambda: self.stop, timeout=delay)
            else:
                self.wait_for_commands(k, expected)
            t2 = time.perf_counter()
            self.world.step(self.commands_for(k, expected), k=k)
            self.timing = {"publish_ms": 1e3 * (t1 - t0), "wait_ms": 1e3 * (t2 - t1),
                           "physics_ms": 1e3 * (time.perf_counter() - t2)}
        self.k = ticks
        self.publish_tick(ticks)


def main(run: str, scenario_dict: dict, bus: BusConfig, *, wait_agents_s: float = 120.0,
         restore: dict | None = None, barriers: tuple[int, ...] = ()) -> None:
    """Run the world process until the scenario's last tick or a stop command."""
    become_process("world", 0, run)
    scenario = scenario_from_dict(scenario_dict)
    with zenoh.open(zenoh_config(bus)) as session:
        loop = WorldLoop(run, scenario, session, restore=restore, barriers=frozenset(barriers))
        subs = [
            session.declare_subscriber(f"{keys.run_prefix(run)}/agent/*/status", loop.on_status),
            session.liveliness().declare_subscriber(keys.alive_role(run, "agent"), loop.on_alive, history=True),
            session.declare_subscriber(keys.control(run), loop.on_control),
        ]
        token = session.liveliness().declare_token(keys.alive(run, "world", 0))
        try:
            # Best effort: an agent that never shows up is braked and counted, not waited on.
            loop.wait_for_agents(set(range(loop.n)), wait_agents_s if restore is None else 1.0)
            loop.run_ticks()
        finally:
            publish_stats(session, run, "world", 0, loop.rejected)
            token.undeclare()
            for sub in subs:
                sub.undeclare()
