"""The agent's planning round, called by zenoh's thread in lock-step: what it publishes,
what it ignores, and that a failure outside the behavior stops the agent loudly."""

import threading

import pytest

from agents.process import Planner, plans_inline
from agents.simple import Hold
from bus.messages import RejectCounter, Sense, encode
from common import small_scenario


class FakeIO:
    """The parts of AgentIO a Planner uses, recording what would be published."""

    def __init__(self, agent_id, fail_publish=False):
        self.id = agent_id
        self.stop = False
        self.stopped = threading.Event()
        self.cond = threading.Condition()
        self.heading = None
        self.rejected = RejectCounter()
        self.published = []
        self.fail_publish = fail_publish

    def link_for(self, k, wait):
        return None

    def publish(self, sense, action, behavior_name, compute_ms=0.0, heading=None, compute_cpu_ms=0.0):
        if self.fail_publish:
            raise RuntimeError("session closed")
        self.published.append((sense.k, action, compute_cpu_ms))


def sense(agent_id, k):
    return encode(Sense(seq=k, k=k, t=0.1 * k, id=agent_id, pose=(1.0, 2.0, 0.0), velocity=(0.0, 0.0, 0.0),
                        neighbor_ids=(), neighbor_positions=(), neighbor_radii=()))


def planner(io):
    from agents.behavior import AgentContext

    scenario = small_scenario("planner", agents=2, ticks=5, behavior="hold")
    p = Planner(Hold(AgentContext(agent_id=io.id, scenario=scenario, group=scenario.agent_group(io.id))), "disc")
    p.io = io
    return p


def test_each_valid_sense_of_this_agent_is_answered_once():
    io = FakeIO(1)
    p = planner(io)
    p.on_payload(sense(1, 0))
    p.on_payload(sense(0, 1))           # another robot's sense: not ours to answer
    p.on_payload(b"\x93not a sense")    # malformed: dropped and counted
    p.on_payload(sense(1, 1))
    assert [k for k, _, _ in io.published] == [0, 1]
    assert all(action.u == (0.0, 0.0) and action.waypoint == (1.0, 2.0) for _, action, _ in io.published)
    assert all(cpu >= 0.0 for _, _, cpu in io.published)
    assert io.rejected.total == 1
    assert not io.stopped.is_set()


def test_nothing_is_planned_after_stop():
    io = FakeIO(1)
    p = planner(io)
    io.stop = True
    p.on_payload(sense(1, 0))
    assert io.published == []


def test_a_failure_outside_the_behavior_stops_the_agent_and_is_kept_for_the_main_thread():
    io = FakeIO(1, fail_publish=True)
    p = planner(io)
    p.on_payload(sense(1, 0))
    assert io.stopped.is_set()
    assert isinstance(p.failure, RuntimeError)
    p.on_payload(sense(1, 1))  # a failed planner plans no more
    assert io.published == []


@pytest.mark.parametrize("mode, needs_radio, profiling, inline", [
    ("lockstep", False, False, True),
    ("realtime", False, False, False),   # the newest sense wins: the main thread skips stale ones
    ("lockstep", True, False, False),    # link k arrives on the thread inline planning would hold
    ("lockstep", False, True, False),    # the profiler watches the main thread
])
def test_where_planning_runs(mode, needs_radio, profiling, inline):
    scenario = small_scenario("planner", agents=1, ticks=5, behavior="hold", extra={"mode": mode}).to_dict()

    class Behavior:
        pass

    behavior = Behavior()
    behavior.needs_radio = needs_radio
    assert plans_inline(behavior, scenario, profiling) is inline
