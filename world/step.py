"""The world's tick as two pure steps: what it publishes, and how it integrates.

A lock-step tick k of the world process is

1. :func:`publish`: from the state at tick k, the agents' tokens present at that moment
   and the statuses heard since the last publication, the ``world/state`` and every
   ``sense`` of tick k;
2. :func:`integrate`: from the newest status held from each agent once the wait for
   tick k's commands is over, one command per agent (braking where none is fresh,
   counting the missed deadlines), then the physics of one tick.

:func:`step` composes them (integrate tick k, publish tick k + 1); the process loop
(:mod:`commflock.world.process`) calls the two halves with the waiting between them, and
``commflock replay --check`` (:mod:`commflock.orchestrator.logs.replay`) calls
:func:`step` with the inputs a log recorded. Neither does I/O, locking or publishing, and
their results depend on nothing but the state and the inputs given.

The physics is part of the state. :class:`WorldStepState` holds the pymunk world
(:class:`commflock.world.physics.World`): the bodies' poses and velocities, the kinematic
drives, the joints' accumulated impulses and the contact caches the solver warm-starts
from, the dynamic cars' speed states, the contact counts and the tick that seeds the
ground noise. Copying a pymunk space every tick would cost more than the tick, so
:func:`integrate` advances it in place and hands it on in the state it returns: a state
is consumed by the step it is given to, as pymunk's own ``Space.step`` consumes the
space's past. Two worlds built by :func:`initial_state` from one scenario (and one
restore) and given the same inputs publish the same bytes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from operator import itemgetter
from typing import Mapping, Sequence

import numpy as np
from scipy.spatial import cKDTree

import msgspec

from commflock.bus.messages import R2RFrame, Sense, Status, WorldState
from commflock.bus.scenario import Scenario, start_positions
from commflock.world.physics import CMD_BRAKE, World
from commflock.world.sensing import neighbor_lists

__all__ = ["STALE_TICKS", "WorldSetup", "WorldStepState", "TickMessages", "initial_state", "publish",
           "integrate", "step", "yielding_at", "missed"]

#: real time: a command more than this many ticks old means brake
STALE_TICKS = 2
_NO_NEIGHBOURS = ((), (), (), (), ())  # a sense with nobody in range
_NO_NOTICE = (-1, -1)


@dataclass(frozen=True)
class WorldSetup:
    """What the scenario fixes for the whole run: the constants of every step.

    ``r_max`` [m] is each agent's sensing radius, ``radii`` [m] each body's radius (a
    car's circumradius), ``dt`` [s] the tick. With ``r2r_by_radio`` the robot-to-robot
    messages (yield notices, headings, relays) go to the radio as frames in ``world/state``
    and no sense relays a yield (receivers learn it from their inbox).
    """

    n: int
    dt: float
    lockstep: bool
    r_max: np.ndarray
    radii: tuple[float, ...]
    r2r_by_radio: bool = False


@dataclass(frozen=True)
class WorldStepState:
    """The world between two steps (see the module's text for the physics' part).

    Attributes
    ----------
    setup : WorldSetup
        The run's constants.
    physics : World
        The pymunk world, advanced in place by :func:`integrate`.
    k : int
        The tick the state is at: the next :func:`publish` publishes it.
    deadline_misses : int
        Commands missed so far (a cumulative count, relayed in ``world/state``).
    yields : tuple of (int, int)
        Per agent, its newest yield notice heard: (tick announced, last tick yielding);
        (-1, -1) for none (§4.3.3).
    offered : tuple of int
        Bytes each agent offered the radio with the command last integrated.
    applied : tuple of int
        The ``seq`` of the status whose command each agent's body last integrated (-1: braked).
    published_alive : tuple of bool
        Whose tokens were present when tick k was published: only they may move in it.
    """

    setup: WorldSetup
    physics: World
    k: int
    deadline_misses: int
    yields: tuple[tuple[int, int], ...]
    offered: tuple[int, ...]
    applied: tuple[int, ...]
    published_alive: tuple[bool, ...]


@dataclass(frozen=True)
class TickMessages:
    """What the world publishes at one tick; every ``seq`` is 0 (the publisher numbers them)."""

    state: WorldState
    senses: tuple[Sense, ...]


def initial_state(scenario: Scenario, restore: Mapping | None = None) -> WorldStepState:
    """The world at its first tick: the scenario's start, or a recorded ``world/state``.

    Parameters
    ----------
    scenario : Scenario
        The resolved scenario (map, groups, dt, mode).
    restore : mapping, optional
        A ``world/state`` as a plain map (``WorldState.to_wire()``): its poses, velocities
        [m, rad, m/s, rad/s], wheel speeds, contact counts, deadline misses and tick are
        restored. The yield notices, offers and applied seqs start empty, as in a world
        process restarted from that state.
    """
    starts = start_positions(scenario)
    physics = World(scenario, starts)
    n = len(starts)
    k0, misses = 0, 0
    if restore is not None:
        _restore(physics, restore)
        k0, misses = int(restore["k"]), int(restore["deadline_misses"])
    setup = WorldSetup(n=n, dt=scenario.dt_s, lockstep=scenario.mode == "lockstep",
                       r_max=np.array([scenario.agent_group(i).r_max_m for i in range(n)]),
                       radii=tuple(float(s.radius) for s in physics.specs),
                       r2r_by_radio=scenario.radio.r2r_by_radio)
    return WorldStepState(setup=setup, physics=physics, k=k0, deadline_misses=misses, yields=(_NO_NOTICE,) * n,
                          offered=(0,) * n, applied=(-1,) * n, published_alive=(False,) * n)


def _restore(physics: World, state: Mapping) -> None:
    """Set poses, velocities, wheel speeds and contact counts from a recorded world/state."""
    for body, pose, vel in zip(physics.bodies, state["poses"], state["velocities"]):
        body.position = (pose[0], pose[1])
        body.angle = pose[2]
        body.velocity = (vel[0], vel[1])
    # a dynamic car that restarted at speed 0 would stand a tick while its controller thinks it moving
    speeds = state.get("wheel_speeds") or ()
    if len(speeds) == len(physics.speed):
        physics.speed[:] = speeds
    physics.contacts_agent_agent = state["contacts_agent_agent"]
    physics.contacts_agent_obstacle = state["contacts_agent_obstacle"]


def yielding_at(yields: Sequence[tuple[int, int]], agent_id: int, k: int) -> bool:
    """Whether the agent announced, at an earlier tick, that it yields through tick k (§4.3.3)."""
    announced, until = yields[agent_id]
    return announced < k <= until


def _heard(yields: tuple[tuple[int, int], ...], notices: Sequence[Status]) -> tuple[tuple[int, int], ...]:
    """The yield notices after ``notices`` (statuses in the order they arrived) were heard."""
    announced = [st for st in notices if st.yield_until >= 0]
    if not announced:
        return yields
    out = list(yields)
    for st in announced:
        out[st.id] = (st.k, st.yield_until)
    return tuple(out)


def r2r_frames(notices: Sequence[Status], n: int) -> tuple[R2RFrame, ...]:
    """The robot-to-robot frames the statuses heard offer, by sender and family.

    A status's ``id`` is the agent whose key it came on (the world process refuses any
    other), so a frame's sender is never a payload's claim. Sorted, so the order in which
    the statuses arrived does not change the radio's draws.
    """
    frames = []
    for st in notices:
        if not 0 <= st.id < n:
            continue
        if st.yield_until >= 0:
            frames.append(R2RFrame(family="yield", sender=st.id, to=-1, value=float(st.yield_until), stamp=st.k))
        if isinstance(st.heading_out, tuple):
            frames.append(R2RFrame(family="heading", sender=st.id, to=-1, value=float(st.heading_out[0]),
                                   stamp=int(st.heading_out[1])))
        if isinstance(st.snr_out, tuple):
            frames.append(R2RFrame(family="snr", sender=st.id, to=-1, value=float(st.snr_out[0]),
                                   stamp=int(st.snr_out[1])))
        if isinstance(st.relay, tuple) and st.relay[1] > 0:
            frames.append(R2RFrame(family="relay", sender=st.id, to=int(st.relay[0]), value=float(st.relay[1]),
                                   stamp=0))
        if isinstance(st.beacon_out, tuple):
            frames.extend(R2RFrame(family="beacon", sender=st.id, to=-1, value=float(metric), stamp=int(dest))
                          for dest, metric in st.beacon_out)
        if isinstance(st.data_out, tuple):
            frames.extend(R2RFrame(family="data", sender=st.id, to=int(hop), value=float(b), stamp=int(dest))
                          for hop, dest, b in st.data_out if b > 0)
    # a report or beacon goes on the air before relayed data, so it arrives in the tick it was sent
    order = {"yield": 0, "heading": 1, "snr": 2, "beacon": 3, "relay": 4, "data": 5}
    return tuple(sorted(frames, key=lambda f: (f.sender, order[f.family], f.stamp, f.to)))


def publish(state: WorldStepState, alive: Sequence[bool], notices: Sequence[Status] = (),
            timing: Mapping[str, float] | None = None) -> tuple[WorldStepState, TickMessages]:
    """The ``world/state`` and the senses of tick ``state.k``.

    Parameters
    ----------
    state : WorldStepState
        The world at the tick to publish (not changed).
    alive : sequence of bool
        Per agent, whether its liveliness token is present now: the others are silent in
        every sense of the tick and braked in its integration.
    notices : sequence of Status
        The statuses heard since the last publication, in the order they arrived: their
        yield announcements ride on them (a yield notice of an earlier tick covering this
        one marks the agent yielding in its neighbours' senses).
    timing : mapping of str to float, optional
        The wall-clock figures of the previous tick [ms] to relay (publish, wait, physics).

    Returns
    -------
    (WorldStepState, TickMessages)
        The state with the notices heard and the alive flags kept; the messages.
    """
    setup, world, k = state.setup, state.physics, state.k
    n = setup.n
    t = k * setup.dt
    alive_flags = tuple(bool(a) for a in alive)
    yields = _heard(state.yields, notices)
    poses, vels = world.poses_and_velocities()
    # Plain lists once per tick, then per agent only indexing: the same values (and bytes)
    # as numpy indexing per agent, at a fraction of the objects touched.
    pose_rows, vel_rows, speeds = poses.tolist(), vels.tolist(), world.speed.tolist()
    tree = cKDTree(poses[:, :2]) if n else None  # one per tick: who senses whom, and the gaps
    world_state = WorldState(
        seq=0, k=k, t=t, ids=tuple(range(n)), poses=pose_rows, velocities=vel_rows, alive=alive_flags,
        contacts_agent_agent=world.contacts_agent_agent, contacts_agent_obstacle=world.contacts_agent_obstacle,
        min_gap_m=world.min_gap(poses, tree), deadline_misses=state.deadline_misses,
        timing=dict(timing or {}), offered_bytes=state.offered, wheel_speeds=speeds, applied=state.applied,
        frames=r2r_frames(notices, n) if setup.r2r_by_radio else msgspec.UNSET)
    yielding = [False if setup.r2r_by_radio else announced < k <= until for announced, until in yields]
    # What a sense lists of body j, one list per field, so that a sense takes its
    # neighbours' values of each in one C call (tuples and lists pack to the same bytes).
    columns = ([row[:2] for row in pose_rows], setup.radii, yielding, [row[2] for row in pose_rows],
               [not up for up in alive_flags])
    senses = []
    for i, ids in enumerate(neighbor_lists(tree, setup.r_max) if tree is not None else ()):
        positions, radii, flags, headings, silent = _gather(columns, ids)
        senses.append(Sense(seq=0, k=k, t=t, id=i, pose=pose_rows[i], velocity=vel_rows[i], neighbor_ids=ids,
                            neighbor_positions=positions, neighbor_radii=radii, neighbor_yielding=flags,
                            neighbor_headings=headings, neighbor_silent=silent, wheel_speed=float(speeds[i])))
    out = replace(state, yields=yields, published_alive=alive_flags)
    return out, TickMessages(state=world_state, senses=tuple(senses))


def _gather(columns: tuple[Sequence, ...], ids: list[int]) -> tuple[tuple, ...]:
    """Each column's values at ``ids``, as one tuple per column."""
    if len(ids) > 1:
        take = itemgetter(*ids)
        return tuple(map(take, columns))
    if ids:
        j = ids[0]
        return tuple((column[j],) for column in columns)
    return _NO_NEIGHBOURS


def commands(state: WorldStepState, held: Sequence[Status | None],
             alive_now: Sequence[bool] | None = None) -> tuple[list[tuple[str, tuple[float, float]]], WorldStepState]:
    """One (kind, u) per agent for tick ``state.k``; brake where none is fresh.

    A command is fresh if its agent was alive at the tick's publication and it is of this
    tick (lock-step) or at most :data:`STALE_TICKS` old (real time). An agent that was not
    alive when the tick went out is silent in every neighbour's sense of it, so it is
    braked even if its command came: neighbours may treat its body as standing still. A
    braked agent that was expected (and, in real time, is still alive) missed its deadline.

    The bytes each fresh command offers the radio are kept and relayed in the next
    ``world/state``, so the radio serves exactly the offers of the tick it follows.

    Parameters
    ----------
    held : sequence of Status or None
        Per agent, the newest status the world holds once it stops waiting.
    alive_now : sequence of bool, optional
        Per agent, whether its token is present now (real time only; default: the flags
        at publication).
    """
    setup, k = state.setup, state.k
    expected = state.published_alive
    now = expected if alive_now is None else alive_now
    out, offered, applied = [], [], []
    misses = state.deadline_misses
    for i in range(setup.n):
        cmd = held[i]
        if _fresh(setup, k, cmd, expected[i]):
            out.append((cmd.cmd_kind, cmd.u))
            offered.append(max(0, cmd.offered_bytes))
            applied.append(cmd.seq)
        else:
            out.append(CMD_BRAKE)
            offered.append(0)
            applied.append(-1)
            if expected[i] and (setup.lockstep or now[i]):
                misses += 1
    return out, replace(state, deadline_misses=misses, offered=tuple(offered), applied=tuple(applied))


def _fresh(setup: WorldSetup, k: int, cmd: Status | None, expected: bool) -> bool:
    """Whether ``cmd`` is a command the world integrates at tick k (see :func:`commands`)."""
    return cmd is not None and expected and (cmd.k == k if setup.lockstep else k - cmd.k <= STALE_TICKS)


def missed(state: WorldStepState, held: Sequence[Status | None], alive_now: Sequence[bool]) -> tuple[int, ...]:
    """The agents that missed their command of tick ``state.k``: expected, alive now, and
    braked by :func:`commands` for want of a fresh command (ids, ascending)."""
    setup, k, expected = state.setup, state.k, state.published_alive
    return tuple(i for i in range(setup.n)
                 if expected[i] and alive_now[i] and not _fresh(setup, k, held[i], expected[i]))


def integrate(state: WorldStepState, held: Sequence[Status | None],
              alive_now: Sequence[bool] | None = None) -> WorldStepState:
    """Integrate tick ``state.k`` under the commands :func:`commands` takes from ``held``.

    Returns the state at tick ``k + 1`` (its physics is ``state.physics``, advanced).
    """
    cmds, out = commands(state, held, alive_now)
    out.physics.step(cmds, k=state.k)
    return replace(out, k=state.k + 1)


def step(state: WorldStepState, held: Sequence[Status | None], alive: Sequence[bool],
         notices: Sequence[Status] = (), timing: Mapping[str, float] | None = None,
         alive_now: Sequence[bool] | None = None) -> tuple[WorldStepState, TickMessages]:
    """One whole tick: :func:`integrate` tick k, then :func:`publish` tick k + 1.

    ``alive``, ``notices`` and ``timing`` are :func:`publish`'s inputs for tick k + 1.
    """
    return publish(integrate(state, held, alive_now), alive, notices, timing)
