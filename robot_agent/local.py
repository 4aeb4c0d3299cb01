"""A robot-side optimizer: the hook for the distributed variant of CAO.

:class:`LocalOptimizerPlanner` runs any registered :class:`Optimizer` inside
a robot agent over that robot's own coordinates only, with a J measured from
its own polygon and those of the neighbours it heard (within the
communication radius), still in lockstep with a coordinator's targets. The
distributed variant with no coordinator in the loop is
:mod:`robot_agent.distributed` (step logic) and :mod:`robot_agent.peer`
(``swarm robot --distributed``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.optimizer import Optimizer, make_optimizer
from swarm.domain.geometry import coverage
from swarm.domain.scenario import Mission
from transport.messages import RobotState

__all__ = ["LocalOptimizerPlanner"]


class LocalOptimizerPlanner:
    """Implements :class:`robot_agent.agent.LocalPlanner` with a one-robot optimizer."""

    def __init__(self, mission: Mission, robot_id: str, *, algorithm: str | None = None) -> None:
        own = [r for r in mission.robots if r.id == robot_id]
        if not own:
            raise ValueError(f"robot {robot_id!r} is not in the team")
        self.mission = dataclasses.replace(mission, robots=tuple(own))
        self.optimizer: Optimizer = make_optimizer(self.mission, algorithm)
        self.neighbours_heard: list[int] = []

    def plan(self, step: int, own: RobotState, neighbours: dict[str, RobotState]) -> np.ndarray | None:
        x = np.array([own.pose], dtype=float)  # (1, 2) metres
        J = coverage(
            [own.polygon, *(n.polygon for n in neighbours.values())],
            self.mission.free_area,
            [own.pose, *(n.pose for n in neighbours.values())],
        )
        self.optimizer.observe(step, x, J)
        self.neighbours_heard.append(len(neighbours))
        feasible = Feasibility.for_mission([own.polygon], self.mission)
        return feasible.limit(x, self.optimizer.propose(step, x, feasible))[0]
