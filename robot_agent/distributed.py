"""The distributed variant: every robot decides its own move, no coordinator in the loop.

A robot runs a controller (CAO by default, in the spirit of block-coordinate
CAO) over its own two coordinates. What it optimises is its *own share*: the
part of its visibility polygon that none of the neighbours it used sees,
as a fraction of the free area. The team's J is the sum of those shares plus
what several robots see at once, so a robot that grows its share grows J by
as much; only the neighbours whose polygons meet its own take part.

A robot that has settled (its last 30 positions within 0.5 m of their mean)
sits in an optimum of its own share given its neighbours: a block-coordinate
optimum of J, which the team as a whole may still be far from. Now and then
(odds of 1 in 20 a step) it makes a *trip*: it drives straight to a point it
sees, 1-3 m away, picked at random, and stays there if it and its neighbours
now see more together than they did as it set out, by any amount (else it
drives straight back). Both legs run along one segment inside the polygon it
set out from, so no map is needed. Measured on the 65 tuning maps (built-ins,
seeds 0-19 of each family, never 100-107; 500 steps): J at step 500 up by a mean 4.5% with
run seed 1 and 6.1% with seed 2 (36 up and 7 down by more than 0.5% in
each). Two variants did worse on seed 1: staying only on a gain of 0.1% of
the free area (mean 3.9%; obstacles3 lost 17%, its r2
sent back from the first metres of a long climb CAO would have made), and
comparing the robot's own share there with that of the place it left,
measured again against the neighbours (3.0%). Larger teams, whose robots do
not re-measure their window, make no trips (not measured there).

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
from swarm.domain.geometry import coverage, own_share, union_area
from swarm.domain.optimizer import Optimizer, make_optimizer
from swarm.domain.rng import stream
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


#: Largest team whose robots re-measure their CAO window (see DistributedPlanner._restate) and make trips.
RESTATE_MAX = 8
_SETTLED_STEPS = 30  # a robot whose last this many positions ...
_SETTLED_SPREAD = 0.5  # ... lie within this many metres of their mean has settled
_TRIP_ODDS = 1 / 20  # chance, each settled step, that it sets out
_TRIP_REACH = (1.0, 3.0)  # metres: how far a trip goes, at least and at most
_TRIP_PATIENCE = 5  # steps a leg may take beyond its length in max_steps (blocked by a neighbour)
_TRIP_GAIN = 0.0  # what a trip must add to the neighbourhood's coverage (fraction of the free area) for the robot to stay


@dataclasses.dataclass
class _Trip:
    home: np.ndarray  # (2,) where the robot set out from, metres
    covered: float  # what it and its neighbours saw together as it set out, fraction of the free area
    dest: np.ndarray  # (2,) the point it drives to
    legs: int  # steps a leg takes at max_step
    since: int  # step the present leg began
    back: bool = False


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
        # Whether it re-measures that window and makes trips: CAO (the one with a window of J) in a small team.
        self.restating = isinstance(getattr(self.optimizer, "Js", None), list) and self.team <= RESTATE_MAX
        self._trail: list[np.ndarray] = []  # its last positions, while no trip is under way
        self._trip: _Trip | None = None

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
        trip = self._trip_step(step, own, used) if self.restating else None
        wanted = trip[None] if trip is not None else self.optimizer.propose(step, x, feasible)
        return feasible.limit(x, wanted)[0], J

    def _trip_step(self, step: int, own: RobotState, used: list[RobotState]) -> np.ndarray | None:
        """(2,) where a trip (module docstring) takes this robot now, or None: the optimizer decides."""
        x = np.asarray(own.pose, dtype=float)
        trip = self._trip
        if trip is not None:
            there = trip.home if trip.back else trip.dest
            if math.dist(x, there) > 0.5 * self.mission.max_step and step - trip.since < trip.legs + _TRIP_PATIENCE:
                return there
            if trip.back or self._covered(own, used) > trip.covered + _TRIP_GAIN:
                self._trip = None  # home again, or a better place found: the optimizer takes over from here
                self._trail.clear()
                return None
            trip.back, trip.since = True, step
            return trip.home
        self._trail.append(x)
        del self._trail[:-_SETTLED_STEPS]
        if len(self._trail) < _SETTLED_STEPS or np.max(np.hypot(*(np.array(self._trail) - np.mean(self._trail, axis=0)).T)) > _SETTLED_SPREAD:
            return None
        lo, hi = _TRIP_REACH
        legs = math.ceil(hi / self.mission.max_step)
        if step + 2 * (legs + _TRIP_PATIENCE) >= self.mission.optimizer.iterations - 1:
            return None  # no time to come back before the end
        rng = stream(self.mission.seed, "trips", robot=self.robot_id, step=step)
        if rng.random() >= _TRIP_ODDS or len(own.polygon) < 3:
            return None
        # Points it sees: its polygon's vertices, pulled back from the edge by the body and a margin.
        v = np.asarray(own.polygon, dtype=float) - x
        d = np.hypot(v[:, 0], v[:, 1])
        reach = np.minimum(d - self.mission.radius - 0.1, hi)
        ok = np.flatnonzero(reach >= lo)
        if not len(ok):
            return None
        i = int(ok[rng.integers(len(ok))])
        dest = x + v[i] * (reach[i] / d[i])
        self._trip = _Trip(home=x, covered=self._covered(own, used), dest=dest, legs=math.ceil(reach[i] / self.mission.max_step), since=step)
        return dest

    def _covered(self, own: RobotState, used: list[RobotState]) -> float:
        """What this robot and the neighbours used see together, as a fraction of the free area."""
        states = [s for s in (own, *used) if len(s.polygon) >= 3]
        return coverage([s.polygon for s in states], self.mission.free_area, [s.pose for s in states])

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
        it, and a 64-robot simulation of 500 steps 26 minutes): see ``restating``.
        """
        if not self.restating:
            return
        Js: list[float] = self.optimizer.Js  # type: ignore[attr-defined]  # CAO's window of measured J, newest last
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

