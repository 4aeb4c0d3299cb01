"""Robot agents and the coordinator driven over the in-memory bus (no processes)."""

import threading

import numpy as np
import pytest

from coordinator.core import CoordinatorCore
from coordinator.node import CoordinatorNode
from logs.recorder import Recorder
from robot_agent.agent import RobotAgent
from robot_agent.local import LocalOptimizerPlanner
from swarm.domain.clock import FakeClock
from swarm.domain.errors import SwarmError
from swarm.domain.scenario import load_scenario
from swarm.app.sim import make_robot, simulate
from transport import keys
from transport.bus import MemoryBus, key_matches
from transport.inbox import LIMIT, Drops, Inbox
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


def test_coordinator_holds_states_only_a_few_steps_ahead_and_counts_the_rest():
    from coordinator.node import STEPS_AHEAD

    sc = load_scenario("convex").replace(iterations=3)
    node = CoordinatorNode(CoordinatorCore(sc.mission()), MemoryBus().peer(), run="t", step_timeout=5)
    node._decided = 0  # gathering step 1
    state = lambda rid, step: RobotState(rid, step, (1.0, 1.0), np.array([[0, 0], [2, 0], [2, 2.0]]), 0).to_msgpack()
    edge = 1 + STEPS_AHEAD
    for step in (1, 2, edge):  # the step being gathered, a genuine robot's one ahead, the last held
        node._file("state", keys.robot_state("t", "r1"), state("r1", step))
    for step in range(edge + 1, edge + 500):  # a flood of well-formed far-future states
        node._file("state", keys.robot_state("t", "r1"), state("r1", step))
    assert dict(node.stats.drops) == {"too_far_ahead": 499}
    assert sorted(node._states) == [1, 2, edge]
    node._decided = 1  # the window moves with the steps decided
    node._file("state", keys.robot_state("t", "r1"), state("r1", edge + 1))
    assert edge + 1 in node._states and node.stats.drops["too_far_ahead"] == 499


def test_agent_drops_old_and_malformed_targets_and_resyncs_on_newer_ones():
    sc = load_scenario("convex").replace(iterations=2)
    hub = MemoryBus()
    agent = RobotAgent(make_robot(sc, 0, sc.world()), hub.peer(), run="t", wait_for=())
    old = Targets(step=2, robot_ids=("r1",), targets=np.array([[9.0, 9.0]]), J=0.1)
    agent.inbox.put("targets", ("k", old.to_msgpack()))
    agent.inbox.put("targets", ("k", b"junk"))
    good = Targets(step=3, robot_ids=("r1",), targets=np.array([[1.0, 1.0]]), J=0.1, final=True)
    agent.inbox.put("targets", ("k", good.to_msgpack()))
    assert agent._await_targets(3, None) == good
    assert dict(agent.drops) == {"late": 1, "malformed:garbage": 1}
    newer = Targets(step=7, robot_ids=("r2",), targets=np.array([[1.0, 1.0]]), J=0.1)
    agent.inbox.put("targets", ("k", newer.to_msgpack()))
    assert agent._await_targets(4, None) == newer  # left behind: resynchronise on step 7
    assert agent.drops["left_behind"] == 1


def test_agent_refuses_a_target_outside_what_it_saw():
    sc = load_scenario("obstacles5").replace(iterations=2)
    agent = RobotAgent(make_robot(sc, 0, sc.world()), MemoryBus(), run="t", wait_for=(), radius=sc.radius)
    state = agent.core.sense(0)
    before = agent.core.motion.position()
    inside_obstacle = Targets(step=0, robot_ids=("r1",), targets=np.array([[10.0, 9.0]]), J=0.1)  # in the 9..11 x 7..11 block
    agent._act(inside_obstacle, None, state)
    assert agent.drops["unsafe_target"] == 1
    assert np.array_equal(agent.core.motion.position(), before)
    nearby = Targets(step=0, robot_ids=("r1",), targets=np.array([[9.1, 1.1]]), J=0.1)
    agent._act(nearby, None, state)
    assert np.allclose(agent.core.motion.position(), [9.1, 1.1])


def _silent_team(sc, hub, then=lambda: None):
    """Robot tokens now; 'ready' from each (and ``then()``) once the coordinator is up and listening."""
    tokens = [hub.peer().declare_token(keys.alive("t", "robot", rid)) for rid in sc.ids]

    def on_coordinator(key, up):
        if up:
            for rid in sc.ids:
                hub.publish(keys.event("t", rid), Event("ready", rid).to_msgpack())
            then()

    hub.watch_tokens(keys.alive("t", "coordinator"), on_coordinator)
    return tokens


def test_a_silent_robot_is_marked_stale_and_the_step_goes_on_without_it():
    sc = load_scenario("convex").replace(iterations=1)
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", startup_timeout=2, step_timeout=0.3)
    events, targets = [], []
    hub.subscribe(keys.events("t"), lambda k, p: events.append(Event.from_msgpack(p)))
    hub.subscribe(keys.targets("t"), lambda k, p: targets.append(Targets.from_msgpack(p)))
    world = sc.world()

    def three_states():  # r4 says nothing
        for i, rid in enumerate(sc.ids[:3]):
            hub.publish(keys.robot_state("t", rid), make_robot(sc, i, world).sense(0).to_msgpack())

    tokens = _silent_team(sc, hub, three_states)
    node.run()
    assert [(e.kind, e.robot_id, e.step) for e in events if e.kind in ("stale", "team")] == [("stale", "r4", 0), ("team", "", 0)]
    assert targets[0].robot_ids == ("r1", "r2", "r3") and targets[0].targets.shape == (3, 2)
    assert len(tokens) == 4


def test_a_lost_robot_is_announced_with_its_step():
    sc = load_scenario("convex").replace(iterations=1)
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", startup_timeout=2, step_timeout=5)
    events = []
    hub.subscribe(keys.events("t"), lambda k, p: events.append(Event.from_msgpack(p)))
    world = sc.world()
    tokens: list = []

    def three_states_then_r4_dies():
        for i, rid in enumerate(sc.ids[:3]):
            hub.publish(keys.robot_state("t", rid), make_robot(sc, i, world).sense(0).to_msgpack())
        threading.Timer(0.3, tokens[3].close).start()  # while step 0 waits for r4

    tokens.extend(_silent_team(sc, hub, three_states_then_r4_dies))
    node.run()
    lost = [(e.robot_id, e.step) for e in events if e.kind == "lost"]
    assert lost == [("r4", 0)]  # long before the 5 s step timeout


def test_no_robot_left_is_an_error_event():
    sc = load_scenario("convex").replace(iterations=5)
    hub = MemoryBus()
    node = CoordinatorNode(CoordinatorCore(sc.mission()), hub.peer(), run="t", startup_timeout=2, step_timeout=0.3)
    errors = []
    hub.subscribe(keys.events("t"), lambda k, p: errors.append(Event.from_msgpack(p)))
    tokens = _silent_team(sc, hub)
    with pytest.raises(SwarmError, match="no robot left at step 0"):
        node.run()
    assert errors[-1].kind == "error" and len(tokens) == 4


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


def test_a_full_inbox_drops_what_arrives_counts_it_and_takes_more_once_read():
    drops = Drops()
    inbox = Inbox(limit=3 * (100 + 1000) + 100, drops=drops)  # three items of 1000 bytes and an empty one (100 counted per item)
    put = inbox.callback("state")
    for n in range(5):
        put("k", bytes([n]) * 1000)
    assert inbox.overflow == 2 and dict(drops) == {"inbox_full": 2}
    put("k", b"")  # a small one still fits
    got = [inbox.get(0.0) for _ in range(5)]
    assert [g[1][1][:1] for g in got[:4]] == [b"\x00", b"\x01", b"\x02", b""] and got[4] is None
    assert inbox.held == 0
    inbox.put("event", ("k", bytes(1000)))
    assert inbox.get(0.0) == ("event", ("k", bytes(1000))) and inbox.overflow == 2
    unbounded = Inbox(limit=None)  # the recorder's: every message is recorded
    for n in range(50):
        unbounded.callback("state")("k", bytes(10_000))
    assert unbounded.overflow == 0 and sum(1 for _ in iter(lambda: unbounded.get(0.0), None)) == 50


def test_a_flooded_coordinator_or_robot_counts_the_inbox_overflow_among_its_drops(tmp_path):
    sc = load_scenario("convex").replace(iterations=3)
    node = CoordinatorNode(CoordinatorCore(sc.mission()), MemoryBus().peer(), run="t", step_timeout=5)
    agent = RobotAgent(make_robot(sc, 0, sc.world()), MemoryBus().peer(), run="t", wait_for=())
    assert node.inbox.limit == agent.inbox.limit == LIMIT
    for inbox, drops in ((node.inbox, node.stats.drops), (agent.inbox, agent.drops)):
        inbox.limit = 4 * (100 + 5)
        for _ in range(10):
            inbox.callback("state")("k", b"flood")
        assert dict(drops) == {"inbox_full": 6}
    assert Recorder(MemoryBus().peer(), tmp_path / "run.mcap", run="t").inbox.limit is None  # it records every message
