"""The distributed variant's step logic and loops, over the in-memory bus (no processes)."""

from __future__ import annotations

import dataclasses
import threading
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from coordinator.monitor import MonitorNode
from logs.replay import RunLog
from robot_agent.distributed import DistributedPlanner, NeighbourFeasibility, neighbours_within, per_robot_algorithm
from robot_agent.peer import PeerAgent
from swarm.app.sim import make_robot, simulate_distributed
from swarm.app.verify import check_distributed
from swarm.domain.clock import FakeClock
from swarm.domain.geometry import own_share
from swarm.domain.scenario import load_scenario
from transport.bus import MemoryBus
from transport.messages import Coverage, Decision, RobotState, decode

SQUARE = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])


def _state(rid: str, step: int, pose: tuple[float, float], polygon: np.ndarray = SQUARE) -> RobotState:
    return RobotState(robot_id=rid, step=step, pose=pose, polygon=polygon, t_ns=0)


def test_own_share_is_what_no_other_polygon_covers() -> None:
    right = SQUARE + [2.0, 0.0]  # overlaps the right half
    far = SQUARE + [100.0, 0.0]  # its bounding box misses: it takes no part
    assert own_share(SQUARE, []) == 16.0
    assert own_share(SQUARE, [right]) == pytest.approx(8.0)
    assert own_share(SQUARE, [right, far]) == pytest.approx(8.0)
    assert own_share(SQUARE, [SQUARE]) == pytest.approx(0.0)
    assert own_share(np.empty((0, 2)), [right]) == 0.0


def test_a_candidate_too_close_to_a_neighbour_is_infeasible() -> None:
    mission = load_scenario("convex").mission()
    keep = mission.separation + mission.max_step
    feasible = NeighbourFeasibility(SQUARE, mission, np.array([[2.0, 2.0]]), np.array([keep]))
    cands = np.array([[[2.0 + keep * 0.99, 2.0]], [[2.0 + keep * 1.01, 2.0]], [[0.05, 2.0]]])  # near, far enough, too near a wall
    assert feasible(cands).tolist() == [False, True, False]


def test_the_margin_grows_with_how_far_behind_a_neighbours_state_is() -> None:
    mission = load_scenario("convex").mission()
    s = mission.max_step
    assert DistributedPlanner(mission, "r1", lag=0).margin(10, 10) == s
    async_ = DistributedPlanner(mission, "r1", lag=1)
    assert [async_.margin(10, m) for m in (11, 10, 9)] == [s, 2 * s, 3 * s]


def test_neighbours_are_the_others_within_the_radius() -> None:
    own = _state("r1", 3, (0.0, 0.0))
    states = {"r1": own, "r2": _state("r2", 3, (3.0, 4.0)), "r3": _state("r3", 3, (6.0, 8.0))}
    assert sorted(neighbours_within(own, states, 5.0)) == ["r2"]
    assert sorted(neighbours_within(own, states, float("inf"))) == ["r2", "r3"]


def test_explore_has_no_per_robot_form() -> None:
    assert per_robot_algorithm("explore", explicit=False) == "cao"
    assert per_robot_algorithm("spsa", explicit=True) == "spsa"
    with pytest.raises(ValueError, match="no per-robot form"):
        per_robot_algorithm("explore", explicit=True)


def test_the_plan_does_not_depend_on_the_order_neighbours_arrived_in() -> None:
    mission = load_scenario("convex").mission()
    own = _state("r1", 0, (1.0, 1.0))
    a, b = _state("r2", 0, (3.0, 1.0), SQUARE + 1.0), _state("r3", 0, (1.0, 3.0), SQUARE - 0.5)
    one = DistributedPlanner(mission, "r1").plan(0, own, {"r2": a, "r3": b})
    two = DistributedPlanner(mission, "r1").plan(0, own, {"r3": b, "r2": a})
    assert np.array_equal(one[0], two[0]) and one[1] == two[1]


def _run_over_memory_bus(sc: Any) -> tuple[list[float], list[tuple[str, bytes]]]:
    hub = MemoryBus()
    seen: list[tuple[str, bytes]] = []
    hub.peer().subscribe("swarm/t/**", lambda key, payload: seen.append((key, payload)))
    mission, world = sc.mission(), sc.world()
    monitor = MonitorNode(mission, hub.peer(), run="t", startup_timeout=10)
    agents = [
        PeerAgent(
            make_robot(sc, i, world, clock=FakeClock()), DistributedPlanner(mission, r.id, lag=0), hub.peer(), run="t", team=sc.ids,
            iterations=sc.optimizer.iterations, lockstep=True, wait_for=("coordinator",), startup_timeout=10, linger=0.1,
        )  # fmt: skip
        for i, r in enumerate(sc.robots)
    ]
    threads = [threading.Thread(target=a.run, daemon=True) for a in agents]
    for t in threads:
        t.start()
    J = monitor.run()
    for t in threads:
        t.join(timeout=20)
        assert not t.is_alive()
    assert all(a.steps_done == sc.optimizer.iterations - 1 for a in agents)
    return J, seen


def _log_of(seen: list[tuple[str, bytes]]) -> RunLog:
    log = RunLog()
    for _, payload in seen:
        msg = decode(payload)
        if isinstance(msg, RobotState):
            log.states.setdefault(msg.step, {})[msg.robot_id] = msg
        elif isinstance(msg, Decision):
            log.decisions.setdefault(msg.robot_id, {})[msg.step] = msg
        elif isinstance(msg, Coverage):
            log.coverage[msg.step] = msg
    return log


def test_lockstep_peers_and_their_monitor_over_the_memory_bus_are_simulate_distributed_and_verify() -> None:
    sc = load_scenario("obstacles3").replace(algorithm="cao", iterations=30, seed=2)
    J, seen = _run_over_memory_bus(sc)
    assert J == simulate_distributed(sc).J
    log = _log_of(seen)
    rec = SimpleNamespace(path="memory", metadata={"scenario": {"toml": sc.text}, "run": {"seed": "2", "algorithm": "cao", "iterations": "30"}})
    result = check_distributed(rec, log)  # type: ignore[arg-type]
    assert result.ok and result.verified == 3 * 29, result.mismatch

    # One decision a femtometre off, then one naming a state nobody recorded: both are caught by robot and step.
    d = log.decisions["r2"][7]
    log.decisions["r2"][7] = dataclasses.replace(d, target=(d.target[0] + 1e-15, d.target[1]))
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert not bad.ok and bad.mismatch is not None and bad.mismatch.startswith("robot r2, step 7: recorded target")
    log.decisions["r2"][7] = dataclasses.replace(d, used=(("r1", 29),))
    del log.states[29]["r1"]
    bad = check_distributed(rec, log)  # type: ignore[arg-type]
    assert bad.mismatch == "robot r2, step 7: it used robot r1's state of step 29, which is not recorded"


def test_simulate_distributed_is_reproducible_and_covers_more_than_it_started_with() -> None:
    sc = load_scenario("obstacles4").replace(algorithm="cao", iterations=120, seed=5)
    a, b = simulate_distributed(sc), simulate_distributed(sc)
    assert a.J == b.J and a.positions == b.positions
    assert a.J[-1] > a.J[0] + 0.2
