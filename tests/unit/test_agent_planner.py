"""The agent's planning round: what it publishes for a sense, with the step's CPU time."""

import threading

from commflock.agents.behavior import AgentContext
from commflock.agents.process import Planner
from commflock.agents.simple import Hold
from commflock.bus.messages import RejectCounter, Sense
from common import small_scenario


class FakeIO:
    """The parts of AgentIO a Planner uses, recording what would be published."""

    reads_links = reads_inbox = False
    reads_heading = True

    def __init__(self, agent_id):
        self.id = agent_id
        self.cond = threading.Condition()
        self.heading = None
        self.rejected = RejectCounter()
        self.published = []

    def heading_now(self):
        with self.cond:
            return self.heading

    def link_for(self, k, wait):
        return None

    def inbox_for(self, sense):
        return None

    def publish(self, sense, action, behavior_name, compute_ms=0.0, heading=None, compute_cpu_ms=0.0):
        self.published.append((sense.k, action, behavior_name, compute_cpu_ms))


def sense(agent_id, k):
    return Sense(seq=k, k=k, t=0.1 * k, id=agent_id, pose=(1.0, 2.0, 0.0), velocity=(0.0, 0.0, 0.0),
                 neighbor_ids=(), neighbor_positions=(), neighbor_radii=())


def test_each_sense_is_answered_with_the_behaviors_action_and_the_start_up_is_marked():
    io = FakeIO(1)
    scenario = small_scenario("planner", agents=2, ticks=5, behavior="hold")
    planner = Planner(Hold(AgentContext(agent_id=1, scenario=scenario, group=scenario.agent_group(1))), "disc", io)
    assert io.rejected.report("agent", 1).cpu_ticking_s == 0.0  # never ticked
    for k in (0, 1):
        planner.plan(sense(1, k))
    assert [(k, name) for k, _, name, _ in io.published] == [(0, "hold"), (1, "hold")]
    assert all(action.u == (0.0, 0.0) and action.waypoint == (1.0, 2.0) for _, action, _, _ in io.published)
    assert all(cpu >= 0.0 for _, _, _, cpu in io.published)
    report = io.rejected.report("agent", 1)
    assert 0.0 < report.cpu_ticking_s <= report.cpu_s


class SenseOnlyIO(FakeIO):
    """An agent subscribed to its senses only: asked for nothing else."""

    reads_heading = False

    def heading_now(self, *args, **kwargs):
        raise AssertionError("asked for what it does not subscribe to")

    link_for = inbox_for = heading_now


def test_an_agent_that_reads_only_its_senses_looks_up_nothing_else():
    io = SenseOnlyIO(1)
    scenario = small_scenario("planner", agents=2, ticks=5, behavior="hold")
    planner = Planner(Hold(AgentContext(agent_id=1, scenario=scenario, group=scenario.agent_group(1))), "disc", io)
    planner.plan(sense(1, 0))
    assert [(k, name) for k, _, name, _ in io.published] == [(0, "hold")]


def test_the_observation_holds_the_senses_numbers_with_or_without_neighbours():
    import numpy as np

    from commflock.agents.process import observation_from

    sense = Sense(seq=0, k=4, t=0.4, id=2, pose=(1.0, 2.0, 0.5), velocity=(0.1, -0.2, 0.0), neighbor_ids=(5, 9),
                  neighbor_positions=((3.0, 4.0), (-1.5, 0.25)), neighbor_radii=(0.2, 0.3),
                  neighbor_yielding=(False, True))
    obs = observation_from(sense, None, None)
    assert obs.pose.tolist() == [1.0, 2.0, 0.5] and obs.velocity.tolist() == [0.1, -0.2, 0.0]
    assert obs.neighbor_positions.tolist() == [[3.0, 4.0], [-1.5, 0.25]] and obs.neighbor_radii.tolist() == [0.2, 0.3]
    assert obs.neighbor_ids.tolist() == [5, 9] and obs.yielding == {9: 4}
    alone = observation_from(Sense(seq=0, k=0, t=0.0, id=2, pose=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                                   neighbor_ids=(), neighbor_positions=(), neighbor_radii=()), None, None)
    assert alone.neighbor_positions.shape == (0, 2) and alone.neighbor_radii.shape == (0,)
    assert alone.neighbor_positions.dtype == np.float64 and alone.neighbor_silent.shape == (0,)


def test_the_sensed_observation_makes_each_array_once_with_the_eager_types():
    import numpy as np

    from commflock.agents.process import observation_from

    sense = Sense(seq=0, k=1, t=0.1, id=2, pose=(1.0, 2.0, 0.5), velocity=(0.1, -0.2, 0.0), neighbor_ids=(5, 9),
                  neighbor_positions=((3.0, 4.0), (-1.5, 0.25)), neighbor_radii=(0.2, 0.3),
                  neighbor_headings=(0.5, -1.0), neighbor_silent=(True, False))
    obs = observation_from(sense, None, None)
    assert obs.neighbor_positions is obs.neighbor_positions and obs.pose is obs.pose
    assert obs.neighbor_ids.dtype == np.int64 and obs.neighbor_silent.dtype == np.bool_
    assert obs.neighbor_headings.tolist() == [0.5, -1.0] and obs.neighbor_silent.tolist() == [True, False]
    plain = observation_from(Sense(seq=0, k=0, t=0.0, id=2, pose=(0.0, 0.0, 0.0), velocity=(0.0, 0.0, 0.0),
                                   neighbor_ids=(7,), neighbor_positions=((1.0, 1.0),), neighbor_radii=(0.2,)),
                             None, None)
    assert plain.neighbor_headings is None and plain.neighbor_silent.tolist() == [False]
    try:
        obs.pose = np.zeros(3)
    except AttributeError:
        pass
    else:
        raise AssertionError("a sensed observation must stay read-only")


def test_open_field_flocking_steps_on_the_ids_it_needs_and_silence_from_the_sense(tmp_path):
    import msgspec

    from commflock.agents.behavior import UNBUILT, Observation
    from commflock.agents.process import make_behavior, observation_from

    scenario = small_scenario("flock", agents=2, ticks=5, behavior="flocking")
    agent = make_behavior(0, scenario.to_dict(), cache_dir=str(tmp_path))
    sensed = Sense(seq=0, k=1, t=0.1, id=0, pose=(-3.0, -3.0, 0.0), velocity=(0.0, 0.0, 0.0), neighbor_ids=(1,),
                   neighbor_positions=((-2.0, -3.0),), neighbor_radii=(0.2,), neighbor_silent=(False,))
    obs = observation_from(sensed, None, None)
    assert obs.any_silent is False
    state = agent.initial_state()
    after, action = agent.step(state, obs)
    # no yielding, no partners, nobody silent: the ids are not made, and the memory is the same
    assert msgspec.structs.asdict(obs)["neighbor_ids"] is UNBUILT and after == state
    eager = Observation(k=1, t=0.1, pose=obs.pose, velocity=obs.velocity, neighbor_ids=obs.neighbor_ids,
                        neighbor_positions=obs.neighbor_positions, neighbor_radii=obs.neighbor_radii,
                        neighbor_silent=obs.neighbor_silent)
    assert agent.step(state, eager)[1] == action and eager.any_silent is False
    silent = observation_from(msgspec.structs.replace(sensed, neighbor_silent=(True,)), None, None)
    assert silent.any_silent is True and agent.step(state, silent)[0].silent == ((1, -2.0, -3.0, 0.2),)
