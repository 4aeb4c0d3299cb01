"""The distributed variant: every robot decides its own move, no coordinator in the loop.

A robot runs a controller (CAO by default, in the spirit of block-coordinate
CAO) over its own two coordinates. What it optimises is its *own share*: the
part of its visibility polygon that none of the neighbours it used sees,
as a fraction of the free area. The team's J is the sum of those shares plus
what several robots see at once, so a robot that grows its share grows J by
as much; only the neighbours whose polygons meet its own take part.

Its feasibility rule is its own sensing: a candidate must lie inside its
polygon shrunk by the body radius, and keep the separation plus a margin from
every neighbour's reported position, the margin being how far that neighbour
can drive before this robot's move ends (one ``max_step`` when the state is of
this very step, one more per step of lag).

:class:`DistributedPlanner` is that step logic, pure: the robot process
(:class:`PeerAgent`), ``swarm sim --distributed`` and ``swarm replay --check``
all run it, and every decision names the neighbour states it used, so the
replay re-derives each robot's every target from the recording.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.geometry import own_share, union_area
from swarm.domain.optimizer import Optimizer, make_optimizer
from swarm.domain.scenario import Mission
from transport.messages import RobotState

__all__ = ["DistributedPlanner", "NeighbourFeasibility", "PER_ROBOT_DEFAULT", "RESTATE_MAX", "per_robot_algorithm", "neighbours_within", "used_of"]

PER_ROBOT_DEFAULT = "cao"  # what a robot runs when the scenario names a team-level controller
_TEAM_LEVEL = frozenset({"explore"})  # controllers that plan the team on one shared map: no per-robot form


def per_robot_algorithm(name: str, *, explicit: bool) -> str:
    """The controller each robot runs in a distributed run, given the scenario's (or the user's) choice.

    ``explore`` plans the whole team on one learned map; asked for explicitly
    it is an error, as the scenario's default it becomes :data:`PER_ROBOT_DEFAULT`.
    """
    if name not in _TEAM_LEVEL:
        return name
    if explicit:
        raise ValueError(f"--algorithm {name}: plans the whole team on one shared map and has no per-robot form; use cao, spsa or hybrid with --distributed")
    return PER_ROBOT_DEFAULT


def neighbours_within(own: RobotState, states: Mapping[str, RobotState], radius: float) -> dict[str, RobotState]:
    """The states (other than ``own``'s) reported within ``radius`` metres of ``own``'s pose."""
    return {
        rid: st
        for rid, st in states.items()
        if rid != own.robot_id and math.hypot(st.pose[0] - own.pose[0], st.pose[1] - own.pose[1]) <= radius
    }


class NeighbourFeasibility(Feasibility):
    """One robot's feasibility: its own polygon shrunk by the radius, and room around its neighbours.

    others: (n, 2) neighbours' reported positions, metres; keep: (n,) the
    distance each must be kept at (separation plus that neighbour's margin).
    """

    def __init__(self, polygon: np.ndarray, mission: Mission, others: np.ndarray, keep: np.ndarray) -> None:
        super().__init__([polygon], mission.radius, separation=mission.separation, max_step=mission.max_step)
        self.others = np.asarray(others, dtype=float).reshape(-1, 2)
        self.keep = np.asarray(keep, dtype=float).reshape(-1)

    def __call__(self, candidates: np.ndarray) -> np.ndarray:
        ok = super().__call__(candidates)
        if len(self.others) and len(candidates):
            c = np.asarray(candidates, dtype=float)[:, 0, :]  # (N, 2): this robot only
            d = np.hypot(c[:, None, 0] - self.others[None, :, 0], c[:, None, 1] - self.others[None, :, 1])
            ok &= np.all(d >= self.keep[None, :], axis=1)
        return ok


#: Largest team whose robots re-measure their CAO window (see DistributedPlanner._restate).
RESTATE_MAX = 8


class DistributedPlanner:
    """One robot's step logic in a distributed run (see the module docstring).

    lag: how many steps a neighbour's state may trail this robot's (0 in
    lockstep, where every state used is of the same step).
    """

    def __init__(self, mission: Mission, robot_id: str, *, lag: int = 1) -> None:
        own = [r for r in mission.robots if r.id == robot_id]
        if not own:
            raise ValueError(f"robot {robot_id!r} is not in the team")
        self.robot_id = robot_id
        self.team = len(mission.robots)
        self.mission = dataclasses.replace(mission, robots=tuple(own))
        self.lag = lag
        self.optimizer: Optimizer = make_optimizer(self.mission)
        # This robot's own states in the optimizer's window: what it saw from where.
        self._seen: list[RobotState] = []

    def margin(self, step: int, neighbour_step: int) -> float:
        """How far a neighbour whose state is of ``neighbour_step`` may drive before our move of ``step`` ends, metres."""
        if self.lag == 0:
            return self.mission.max_step
        return self.mission.max_step * max(1, step + 1 + self.lag - neighbour_step)

    def plan(self, step: int, own: RobotState, neighbours: Mapping[str, RobotState]) -> tuple[np.ndarray, float]:
        """(2,) where to go after ``step`` and the own share J it measured, from this step's state and the neighbours used."""
        used = [neighbours[rid] for rid in sorted(neighbours)]  # a fixed order: the result must not depend on arrival
        J = own_share(own.polygon, [n.polygon for n in used], own.pose, [n.pose for n in used]) / self.mission.free_area
        x = np.array([own.pose], dtype=float)  # (1, 2) metres
        others = np.array([n.pose for n in used], dtype=float).reshape(-1, 2)
        keep = np.array([self.mission.separation + self.margin(step, n.step) for n in used], dtype=float)
        feasible = NeighbourFeasibility(own.polygon, self.mission, others, keep)
        self.optimizer.observe(step, x, J)
        self._restate(own, used)
        return feasible.limit(x, self.optimizer.propose(step, x, feasible))[0], J

    def _restate(self, own: RobotState, used: list[RobotState]) -> None:
        """Measure the optimizer's window again against the neighbours as they are now.

        A robot's share depends on where its neighbours are, and they move: the
        shares it measured along its last L + T_h steps were of other
        configurations of the team, and a fit across them learns the neighbours'
        moves as if they were its own. Its own past polygons, measured anew
        against the neighbours' current polygons, are samples of the one function
        it is climbing now (block-coordinate ascent). Only CAO keeps such a window
        (``Js``, aligned with its positions ``xs``). It costs L + T_h unions of the
        neighbourhood a step, so in a team of more than ``RESTATE_MAX`` robots the
        shares stand as measured (16 clustered robots took 23 ms a robot step with
        it, and a 64-robot simulation of 500 steps 26 minutes).
        """
        Js = getattr(self.optimizer, "Js", None)  # CAO's window of measured J, newest last
        if not isinstance(Js, list) or self.team > RESTATE_MAX:
            return
        self._seen.append(own)
        del self._seen[: -len(Js)]
        past = self._seen[:-1]
        if not past:
            return
        # The neighbours that reach any of these polygons, and their union, once for all.
        lo = np.min([s.polygon.min(axis=0) for s in past if len(s.polygon)] or [np.zeros(2)], axis=0)
        hi = np.max([s.polygon.max(axis=0) for s in past if len(s.polygon)] or [np.zeros(2)], axis=0)
        near = [n for n in used if len(n.polygon) >= 3 and np.all(n.polygon.max(axis=0) >= lo) and np.all(n.polygon.min(axis=0) <= hi)]
        polys, poses = [n.polygon for n in near], [n.pose for n in near]
        covered = union_area(polys, poses)
        area = self.mission.free_area
        Js[len(Js) - len(self._seen) : -1] = [
            max(union_area([s.polygon, *polys], [s.pose, *poses]) - covered, 0.0) / area if len(s.polygon) >= 3 else 0.0 for s in past
        ]


def used_of(neighbours: Mapping[str, RobotState]) -> tuple[tuple[str, int], ...]:
    """The (robot id, step) of each neighbour state, sorted by id: what a Decision records."""
    return tuple((rid, neighbours[rid].step) for rid in sorted(neighbours))

