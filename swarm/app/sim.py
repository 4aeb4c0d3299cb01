"""``swarm sim``: the whole loop in one process, through the same step code as the runtime.

Robots sense (RobotCore), the coordinator computes J and proposes
(CoordinatorCore), robots move. Messages are round-tripped through msgpack
exactly as on the bus, so ``swarm run`` on the same scenario and seed produces
the same J sequence bit for bit.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from coordinator.core import CoordinatorCore
from robot_agent.core import RobotCore
from robot_agent.distributed import DistributedPlanner, neighbours_within
from robot_agent.motion import SimMotion
from robot_agent.sensor import SimSensor
from swarm.domain.clock import Clock, SystemClock
from swarm.domain.geometry import World, coverage, visibility_polygon
from swarm.domain.scenario import Scenario
from transport.messages import RobotState, Targets

__all__ = ["SimResult", "simulate", "simulate_distributed", "true_coverage", "make_robot", "run_summary"]

Progress = Callable[[int, int, float], None]


@dataclass
class SimResult:
    scenario: Scenario
    J: list[float] = field(default_factory=list)
    J_true: list[float] = field(default_factory=list)
    positions: list[list[list[float]]] = field(default_factory=list)  # per step, per robot, true [x, y]
    distance: list[float] = field(default_factory=list)  # metres driven per robot
    wall_s: float = 0.0
    loop_s: float = 0.0

    def summary(self) -> dict[str, Any]:
        return {
            **run_summary(self.scenario, J=self.J, J_true=self.J_true, positions=self.positions),
            "distance": self.distance,
            "wall_s": round(self.wall_s, 4),
            "loop_s": round(self.loop_s, 4),
        }

    def write(self, out_dir: Path) -> Path:
        out_dir.mkdir(parents=True, exist_ok=True)
        path = out_dir / "summary.json"
        path.write_text(json.dumps(self.summary()))
        return path


def run_summary(sc: Scenario, *, J: list[float], J_true: list[float], positions: list[Any]) -> dict[str, Any]:
    """The fields every ``summary.json`` has, from ``swarm sim`` and ``swarm run`` alike."""
    return {
        "scenario": sc.name,
        "algorithm": sc.optimizer.algorithm,
        "seed": sc.seed,
        "iterations": sc.optimizer.iterations,
        "robots": [{"id": r.id, "range": r.range} for r in sc.robots],
        "J": J,
        "J_true": J_true,
        "positions": positions,
        "final_positions": positions[-1] if positions else [],
        # The scenario itself, so the summary stands alone (a TOML file may move or change).
        "scenario_source": sc.source,
        "scenario_toml": sc.text,
    }


def make_robot(scenario: Scenario, index: int, world: World, *, clock: Clock | None = None) -> RobotCore:
    """The simulated robot ``index`` of ``scenario`` (sensor, motion, step logic)."""
    spec = scenario.robots[index]
    sensor = SimSensor(world, spec.id, spec.range, seed=scenario.seed, noise=scenario.sensor)
    return RobotCore(spec.id, sensor, SimMotion(np.array(spec.start)), clock=clock)


def true_coverage(world: World, positions: np.ndarray, ranges: np.ndarray) -> float:
    """Noiseless J of a configuration: positions (M, 2), ranges (M,), metres."""
    return coverage([visibility_polygon(world, p, r) for p, r in zip(positions, ranges)], world.area, positions)


def simulate(scenario: Scenario, *, progress: Progress | None = None, clock: Clock | None = None) -> SimResult:
    """Run ``scenario`` for its configured iterations in this process."""
    t0 = time.perf_counter()
    clock = clock or SystemClock()
    world = scenario.world()
    robots = [make_robot(scenario, i, world, clock=clock) for i in range(len(scenario.robots))]
    coord = CoordinatorCore(scenario.mission())
    noisy = scenario.sensor.pose_noise > 0 or scenario.sensor.range_noise > 0
    result = SimResult(scenario)
    K = scenario.optimizer.iterations
    t1 = time.perf_counter()
    for k in range(K):
        truth = np.array([rb.motion.position() for rb in robots])
        states = {rb.robot_id: RobotState.from_msgpack(rb.sense(k).to_msgpack()) for rb in robots}
        targets = Targets.from_msgpack(coord.step(k, states, t_ns=clock.now_ns()).to_msgpack())
        result.J.append(targets.J)
        result.J_true.append(true_coverage(world, truth, scenario.ranges) if noisy else targets.J)
        result.positions.append(truth.tolist())
        if not targets.final:
            for rb in robots:
                rb.act(targets)
        if progress:
            progress(k, K, targets.J)
    result.loop_s = time.perf_counter() - t1
    result.distance = [rb.distance for rb in robots]
    result.wall_s = time.perf_counter() - t0
    return result


def simulate_distributed(scenario: Scenario, *, progress: Progress | None = None, clock: Clock | None = None) -> SimResult:
    """The distributed variant in lockstep, in this process: ``swarm run --distributed --lockstep``, bit for bit.

    At every step each robot plans from its own state and the same step's
    states of the robots within the communication radius
    (:class:`DistributedPlanner`, lag 0), then all move; J is the monitor's,
    the coverage of every robot's polygon of the step.
    """
    t0 = time.perf_counter()
    clock = clock or SystemClock()
    world = scenario.world()
    mission = scenario.mission()
    robots = [make_robot(scenario, i, world, clock=clock) for i in range(len(scenario.robots))]
    planners = [DistributedPlanner(mission, rb.robot_id, lag=0) for rb in robots]
    noisy = scenario.sensor.pose_noise > 0 or scenario.sensor.range_noise > 0
    result = SimResult(scenario)
    K = scenario.optimizer.iterations
    t1 = time.perf_counter()
    for k in range(K):
        truth = np.array([rb.motion.position() for rb in robots])
        states = {rb.robot_id: RobotState.from_msgpack(rb.sense(k).to_msgpack()) for rb in robots}
        J = coverage([st.polygon for st in states.values()], mission.free_area, [st.pose for st in states.values()])
        result.J.append(J)
        result.J_true.append(true_coverage(world, truth, scenario.ranges) if noisy else J)
        result.positions.append(truth.tolist())
        if k + 1 < K:  # the last step is sensed for the final J, not acted on
            moves = [planner.plan(k, states[rb.robot_id], neighbours_within(states[rb.robot_id], states, mission.comm_radius))[0] for rb, planner in zip(robots, planners)]
            for rb, target in zip(robots, moves):
                rb.act(Targets(step=k, robot_ids=(rb.robot_id,), targets=target[None], J=J))
        if progress:
            progress(k, K, J)
    result.loop_s = time.perf_counter() - t1
    result.distance = [rb.distance for rb in robots]
    result.wall_s = time.perf_counter() - t0
    return result
