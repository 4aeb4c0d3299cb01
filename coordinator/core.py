"""The coordinator's step logic, free of I/O: states in, targets out.

It knows only the Mission (team, ranges, optimizer settings, free area),
never the map: J and feasibility come from the polygons the robots report.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.optimizer import Optimizer, make_optimizer
from swarm.domain.geometry import coverage
from swarm.domain.scenario import Mission
from transport.messages import RobotState, Targets

__all__ = ["CoordinatorCore"]


class CoordinatorCore:
    def __init__(self, mission: Mission, optimizer: Optimizer | None = None) -> None:
        self.mission = mission
        self.ids = tuple(r.id for r in mission.robots)  # the team of the current step, mission order
        self.optimizer = optimizer or make_optimizer(mission)
        # A team change rebuilds the same kind of optimizer for the new team.
        self._factory: Callable[[Mission], Optimizer] = type(optimizer) if optimizer is not None else make_optimizer  # type: ignore[assignment]
        self.iterations = mission.optimizer.iterations
        self.J: list[float] = []
        self.team_changes = 0

    def set_team(self, ids: Sequence[str]) -> bool:
        """Change the team (a robot lost or (re)joined); True if it changed.

        The optimizer's dimension is 2 x team size, so it is rebuilt for the new
        team and starts a fresh window (an optimizer with a ``for_team(mission)``
        method makes its own successor instead, keeping what it learned); random
        streams are keyed by robot id and step, so the rebuilt optimizer is as
        reproducible as the first.
        """
        wanted = set(ids)
        unknown = wanted - {r.id for r in self.mission.robots}
        if unknown:
            raise ValueError(f"robots {sorted(unknown)} are not in the mission's team")
        new = tuple(r.id for r in self.mission.robots if r.id in wanted)
        if new == self.ids:
            return False
        sub = dataclasses.replace(self.mission, robots=tuple(r for r in self.mission.robots if r.id in wanted))
        keep = getattr(self.optimizer, "for_team", None)  # an optimizer that learns a map keeps it across team changes
        self.optimizer = keep(sub) if callable(keep) else self._factory(sub)
        self.ids = new
        self.team_changes += 1
        return True

    def decide(self, k: int, ordered: Sequence[RobotState], *, J: float | None = None) -> tuple[float, np.ndarray]:
        """J of step k and the (M, 2) targets, from the states of the current team in its order.

        J is measured from the polygons (or given, when a replay re-checks a
        recorded J); the optimizer observes it and proposes, and the motion
        limit (at most ``max_step`` per robot, see :meth:`Feasibility.limit`)
        turns the proposal into where the robots are sent.
        """
        x = np.array([s.pose for s in ordered], dtype=float)  # (M, 2) metres
        polygons = [s.polygon for s in ordered]
        if J is None:
            J = coverage(polygons, self.mission.free_area, x)
        feasible = Feasibility.for_mission(polygons, self.mission)
        self.optimizer.observe(k, x, J)
        x_next = feasible.limit(x, self.optimizer.propose(k, x, feasible))
        self.J.append(J)
        return J, x_next

    def step(self, k: int, states: Mapping[str, RobotState], *, t_ns: int = 0) -> Targets:
        """One step from the state of every robot of the current team for step k."""
        J, x_next = self.decide(k, [states[rid] for rid in self.ids])
        return Targets(step=k, robot_ids=self.ids, targets=x_next, J=J, final=k + 1 >= self.iterations, t_ns=t_ns)
