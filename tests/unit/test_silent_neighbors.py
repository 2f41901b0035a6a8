"""Silent neighbours (dead robots) become obstacles for the flocking agents."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from shapely.geometry import Point, Polygon, box

from commflock.agents.behavior import Observation
from commflock.agents.flocking.step.params import FlockingParams
from commflock.agents.flocking.step.waypoint import flocking_step
from commflock.agents.flocking.behavior import FlockingMemory, remembered_silent
from commflock.agents.geometry.navigation import NavigationFunction
from commflock.agents.process import make_behavior
from commflock.agents.geometry.visibility import ObstacleMap
from commflock.bus.messages import Status
from commflock.bus.scenario import parse_scenario
from commflock.world.physics import CMD_BRAKE
from commflock.world import step as world_step

# A wall across the field with one gap (x in [4.7, 5.3]) that a dead body will block.
WALLS = [[[0.0, 4.8], [4.7, 4.8], [4.7, 5.2], [0.0, 5.2]], [[5.3, 4.8], [10.0, 4.8], [10.0, 5.2], [5.3, 5.2]]]


def _scenario(tmp_path, *, silent_as_obstacles: bool = True):
    return parse_scenario({
        "name": "gap", "seed": 1, "duration_s": 1.0, "dt_s": 0.1,
        "world": {"bounds": [0.0, 0.0, 10.0, 10.0], "obstacles": [{"polygon": w} for w in WALLS]},
        "goal": {"position": [5.0, 9.0], "radius_m": 0.5},
        "groups": [{"count": 3, "behavior": "flocking", "radius_m": 0.1, "v_max": 1.0, "r_max_m": 3.0,
                    "params": {"d": 1.0, "xi": 0.1, "yielding": True,
                               "silent_as_obstacles": silent_as_obstacles},
                    "start": {"kind": "explicit", "positions": [[5.0, 3.0], [5.0, 5.0], [2.0, 1.0]]}}],
    }, source="test:gap")


def _obs(k, pose, ids, positions, silent):
    n = len(ids)
    return Observation(k=k, t=0.1 * k, pose=np.array([*pose, 0.0]), velocity=np.zeros(3),
                       neighbor_ids=np.array(ids, dtype=int),
                       neighbor_positions=np.array(positions, dtype=float).reshape(-1, 2),
                       neighbor_radii=np.full(n, 0.1), neighbor_silent=np.array(silent, dtype=bool))


def test_silent_bodies_are_remembered_until_seen_alive():
    known = remembered_silent((), _obs(0, (0, 0), [1, 2], [[1.00004, 2.0], [3.0, 3.0]], [True, False]))
    assert known == ((1, 1.0, 2.0, 0.1),)
    # Out of range it is kept (a dead body does not move) ...
    assert remembered_silent(known, _obs(1, (0, 0), [2], [[3.0, 3.0]], [False])) == known
    # ... and a restarted robot, reported alive, leaves the set.
    assert remembered_silent(known, _obs(2, (0, 0), [1], [[1.0, 2.0]], [False])) == ()


def test_a_dead_body_in_the_gap_reroutes_the_navigation_function(tmp_path):
    scenario = _scenario(tmp_path)
    agent = make_behavior(0, scenario.to_dict(), cache_dir=str(tmp_path))
    q = np.array([5.0, 3.0])
    silent = ((1, 5.0, 5.0, 0.1),)
    nav_map, _ = agent.surroundings((), q)
    nav_dead, omap = agent.surroundings(silent, q)
    # The gap is the only way through; with the body in it the way is shut, so the
    # agent keeps the map's function instead of standing before an infinite one.
    assert np.isfinite(nav_map(q[None]))[0]
    assert nav_dead is nav_map
    # Its body is an obstacle for the line of sight.
    assert omap.distance(np.array([[5.0, 5.0]]))[0] == 0.0
    # A body beside the gap's mouth lengthens the way round without shutting it.
    side = ((1, 4.5, 4.3, 0.1),)
    nav_side, _ = agent.surroundings(side, q)
    assert nav_side is not nav_map
    probe = np.array([[4.5, 4.0]])
    assert nav_side(np.array([[5.0, 3.0]]))[0] >= nav_map(np.array([[5.0, 3.0]]))[0]
    assert np.isinf(nav_side(np.array([[4.5, 4.3]]))[0]) and np.isfinite(nav_map(probe)[0])


def test_a_silent_neighbour_is_an_obstacle_not_a_flockmate(tmp_path):
    scenario = _scenario(tmp_path)
    agent = make_behavior(0, scenario.to_dict(), cache_dir=str(tmp_path))
    # Agent 0 with a dead lower-id... here a dead neighbour 1 just ahead and a live one 2.
    obs = _obs(5, (5.0, 3.0), [1, 2], [[5.3, 3.6], [4.0, 2.4]], [True, False])
    state, action = agent.step(FlockingMemory(), obs)
    assert state.silent == ((1, 5.3, 3.6, 0.1),)
    nav, omap = agent.surroundings(state.silent, obs.pose[:2])
    want = flocking_step(obs.pose[:2], [[4.0, 2.4]], nav, agent.params, obstacles=omap, bounds=agent.bounds)
    assert action.waypoint == (float(want.waypoint[0]), float(want.waypoint[1]))
    # The waypoint keeps the clearance from the dead body (it is an obstacle now).
    assert np.hypot(*(want.waypoint - [5.3, 3.6])) >= 0.1 + agent.params.clearance - 1e-9
    # With the plain algorithm the dead body is a Voronoi neighbour like any other.
    plain = make_behavior(0, _scenario(tmp_path, silent_as_obstacles=False).to_dict(), cache_dir=str(tmp_path))
    _, action_plain = plain.step(FlockingMemory(), obs)
    ref = flocking_step(obs.pose[:2], obs.neighbor_positions, plain.nav, plain.params, obstacles=plain.obstacles,
                        bounds=plain.bounds)
    assert action_plain.waypoint == (float(ref.waypoint[0]), float(ref.waypoint[1]))


def test_a_body_a_hair_inside_its_clearance_still_moves_away():
    wall = [box(0.0, 0.0, 10.0, 1.0)]
    params = FlockingParams(d=1.0, r_max=3.0, k_phi=1.0, epsilon=0.01, u_max=0.1, body_radius=0.1, margin=0.05)
    nav = NavigationFunction.build(wall, (0.0, 0.0, 10.0, 10.0), (5.0, 8.0), 0.25)
    q = np.array([5.0, 1.0 + params.clearance * (1 - 1e-3)])  # the physics left it 0.15 mm short
    step = flocking_step(q, np.empty((0, 2)), nav, params, obstacles=ObstacleMap.from_geometries(wall))
    assert not step.safe_region.is_empty and not step.stayed
    assert step.waypoint[1] > q[1]
    assert Point(step.waypoint).distance(wall[0]) >= Point(q).distance(wall[0])


def test_the_world_brakes_an_agent_that_was_not_alive_at_publication(tmp_path):
    state = world_step.initial_state(_scenario(tmp_path))
    state, out = world_step.publish(replace(state, k=4), alive=[True, False, True])
    sense = out.senses[0]
    assert tuple(sense.neighbor_ids) == (1,) and sense.neighbor_silent == (True,)  # 1 is silent to 0
    held = [Status(seq=1, k=4, t=0.4, id=i, cmd_kind="velocity", u=(0.5, 0.0), yield_until=-1, offered_bytes=0,
                   behavior="goto", mode="", waypoint=None, safe_region=(), buffer_bytes=0, lag_m=0.0)
            for i in range(3)]
    cmds, after = world_step.commands(state, held)
    assert cmds[0] == ("velocity", (0.5, 0.0)) and cmds[2] == ("velocity", (0.5, 0.0))
    assert cmds[1] == CMD_BRAKE
    assert after.deadline_misses == 0  # not expected: not a missed deadline

def test_the_navigation_functions_of_silent_sets_are_bounded_and_rebuilt_the_same(tmp_path):
    from commflock.agents.flocking.behavior import SURROUNDINGS_KEPT

    agent = make_behavior(0, _scenario(tmp_path).to_dict(), cache_dir=str(tmp_path))
    q = np.array([5.0, 3.0])
    first = ((1, 2.0, 2.0, 0.1),)
    probe = np.array([[2.0, 2.3], [6.0, 6.0], [8.0, 2.0]])
    before = agent.surroundings(first, q)[0](probe)
    # a set growing one body a tick, as neighbours are taken for frozen one by one
    grown = first
    for j in range(2, SURROUNDINGS_KEPT + 6):
        grown = grown + ((j, 1.0 + 0.5 * j, 1.0, 0.1),)
        agent.surroundings(grown, q)
    assert len(agent._surroundings) == SURROUNDINGS_KEPT
    assert ((2.0, 2.0, 0.1),) not in agent._surroundings  # keyed by the discs
    # evicted, then rebuilt: the same function
    assert np.array_equal(agent.surroundings(first, q)[0](probe), before)
    # no silent body: the map's own navigation function, never evicted
    assert agent.surroundings((), q)[0] is agent.nav


def test_the_silent_sets_function_is_the_full_build_of_map_and_grown_discs(tmp_path):
    scenario = _scenario(tmp_path)
    agent = make_behavior(0, scenario.to_dict(), cache_dir=str(tmp_path))
    silent = ((1, 4.5, 4.3, 0.1), (2, 0.05, 9.9, 0.1), (3, 5.0, 9.0, 0.1))  # beside the gap, in a corner, on the goal
    nav, _ = agent.surroundings(silent, np.array([5.0, 3.0]))
    grown = [Point(x, y).buffer(r + agent.params.clearance, quad_segs=8) for _, x, y, r in silent]
    full = NavigationFunction.build([Polygon(w) for w in WALLS] + grown,
                                    scenario.world.bounds, scenario.goal.position, agent.xi)
    for name in ("values", "cell_ok", "goal"):
        assert np.array_equal(getattr(nav, name), getattr(full, name)), name
    assert not np.array_equal(full.goal, agent.nav.goal)  # the goal's disc moved it
