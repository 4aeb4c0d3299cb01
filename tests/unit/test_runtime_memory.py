"""Robot agents and the coordinator driven over the in-memory bus (no processes)."""

import threading

import numpy as np
import pytest

from coordinator.core import CoordinatorCore
from coordinator.node import CoordinatorNode, StepTimeout
from robot_agent.agent import RobotAgent
from robot_agent.local import LocalOptimizerPlanner
from swarm.clock import FakeClock
from swarm.scenario import load_scenario
from swarm.sim import make_robot, simulate
from transport import keys
from transport.bus import MemoryBus, key_matches
from transport.messages import Event, RobotState, Targets


def _swarm(scenario, hub, *, run="t", planners=None, wait_for=("coordinator",)):
    world = scenario.world()
    agents = []
    for i, r in enumerate(scenario.robots):
        agents.append(
            RobotAgent(
                make_robot(scenario, i, world, clock=FakeClock()),
                hub.peer(),
                run=run,
                wait_for=wait_for,
                planner=(planners or {}).get(r.id),
                team=scenario.ids,
                startup_timeout=5,
            )
        )
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents]
    return agents, threads


def _run(node, threads):
    for t in threads:
        t.start()
    J = node.run()
    for t in threads:
        t.join(timeout=10)
        assert not t.is_alive()
    return J


def test_key_matching():
    assert key_matches("swarm/a/**", "swarm/a/robot/r1/state")
    assert key_matches("swarm/a/robot/*/state", "swarm/a/robot/r1/state")
    assert not key_matches("swarm/a/robot/*/state", "swarm/b/robot/r1/state")
    assert not key_matches("swarm/a/robot/*/state", "swarm/a/robot/r1/x/state")


def test_agents_and_coordinator_over_memory_bus_match_sim():
    sc = load_scenario("convex").replace(iterations=40, seed=3)
    hub = MemoryBus()
    seen = []
    hub.subscribe(keys.run_space("t"), lambda k, p: seen.append(k))
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", startup_timeout=5, step_timeout=5)
    agents, threads = _swarm(sc, hub)
    J = _run(node, threads)
    assert J == simulate(sc).J  # bit for bit
    assert sum(1 for k in seen if k.endswith("/state")) == 4 * 40
    assert sum(1 for k in seen if k.endswith("/targets")) == 40
    assert all(a.steps_done == 40 for a in agents)


def test_coordinator_drops_late_duplicate_unknown_and_malformed_states():
    sc = load_scenario("convex").replace(iterations=3)
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", step_timeout=5)
    node._decided = 0
    state = lambda rid, step: RobotState(rid, step, (1.0, 1.0), np.array([[0, 0], [2, 0], [2, 2.0]]), 0).to_msgpack()
    node._file("state", keys.robot_state("t", "r1"), state("r1", 0))  # late: step 0 already decided
    node._file("state", keys.robot_state("t", "r1"), state("r1", 1))
    node._file("state", keys.robot_state("t", "r1"), state("r1", 1))  # duplicate
    node._file("state", keys.robot_state("t", "zz"), state("zz", 1))  # not in the team
    node._file("state", keys.robot_state("t", "r2"), state("r1", 1))  # r2's key carrying r1's state
    node._file("state", keys.robot_state("t", "r1"), b"\xc1garbage")
    assert dict(node.stats.drops) == {"late": 1, "duplicate": 1, "unknown_robot": 1, "spoofed_key": 1, "malformed:garbage": 1}
    assert set(node._states[1]) == {"r1"}


def test_agent_ignores_targets_for_other_steps():
    sc = load_scenario("convex").replace(iterations=2)
    hub = MemoryBus()
    agent = RobotAgent(make_robot(sc, 0, sc.world()), hub.peer(), run="t", wait_for=())
    before = agent.core.motion.position()
    stale = Targets(step=5, robot_ids=("r1",), targets=np.array([[9.0, 9.0]]), J=0.1)
    agent.inbox.put("targets", ("k", stale.to_msgpack()))
    agent.inbox.put("targets", ("k", b"junk"))
    good = Targets(step=0, robot_ids=("r1",), targets=np.array([[1.0, 1.0]]), J=0.1, final=True)
    agent.inbox.put("targets", ("k", good.to_msgpack()))
    assert agent._await_targets(0) == good
    assert dict(agent.drops) == {"future": 1, "malformed:garbage": 1}
    assert np.array_equal(agent.core.motion.position(), before)


def test_step_timeout_names_the_missing_robot():
    sc = load_scenario("convex").replace(iterations=5)
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", startup_timeout=2, step_timeout=0.3)
    tokens = [hub.peer().declare_token(keys.alive("t", "robot", rid)) for rid in sc.ids]
    for rid in sc.ids:  # everyone says ready, nobody sends a state
        hub.publish(keys.event("t", rid), Event("ready", rid).to_msgpack())
    errors = []
    hub.subscribe(keys.events("t"), lambda k, p: errors.append(Event.from_msgpack(p)))
    with pytest.raises(StepTimeout, match="r1, r2, r3, r4 for step 0"):
        node._ready = set(sc.ids)
        node.run()
    assert errors[-1].kind == "error"
    assert len(tokens) == 4


def test_a_robot_side_optimizer_can_be_plugged_in():
    """The distributed hook: each robot runs its own CAO on its neighbours' data."""
    sc = load_scenario("convex").replace(iterations=30, seed=2)
    mission = sc.mission()
    planners = {rid: LocalOptimizerPlanner(mission, rid) for rid in sc.ids}
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(mission), hub.peer(), run="t", startup_timeout=5, step_timeout=5)
    targets = []
    hub.subscribe(keys.targets("t"), lambda k, p: targets.append(Targets.from_msgpack(p)))
    states = []
    hub.subscribe(keys.robot_states("t"), lambda k, p: states.append(RobotState.from_msgpack(p)))
    agents, threads = _swarm(sc, hub, planners=planners)
    J = _run(node, threads)
    assert len(J) == 30
    # Every robot heard all three others at every step (comm radius is unbounded here) ...
    assert all(p.neighbours_heard == [3] * 30 for p in planners.values())
    # ... and moved where its own planner said, not where the coordinator said.
    r1 = [s for s in states if s.robot_id == "r1"]
    coord_r1 = [t.target_for("r1") for t in targets]
    assert any(not np.allclose(r1[k + 1].pose, coord_r1[k]) for k in range(29))
    assert J[-1] > J[0]
