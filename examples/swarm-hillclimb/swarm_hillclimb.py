"""Stochastic hill climbing on the measured coverage: a complete third-party optimizer.

Keep the best configuration measured so far; from it, try one random feasible
move of the whole team; if the measured J got worse, go back towards the best.
It uses only the ground floor's public names (``swarm.domain``), draws every
random number from ``swarm.domain.rng.stream`` under its own purpose, and so
runs in ``swarm sim``, ``swarm run`` and ``swarm replay --check`` unchanged.
"""

from __future__ import annotations

import numpy as np

from swarm.domain import Feasibility, Mission
from swarm.domain.rng import stream

__all__ = ["HillClimb"]


class HillClimb:
    name = "hillclimb"

    def __init__(self, mission: Mission, *, step: float = 0.3, tries: int = 20) -> None:
        self.mission = mission
        self.ids = tuple(r.id for r in mission.robots)
        self.step = step  # metres, std of a move per coordinate
        self.tries = tries  # random moves drawn per step; the first feasible one is taken
        self.best_x: np.ndarray | None = None
        self.best_J = -np.inf
        self.improved = False  # did the last measurement beat the best?
        self.returned = False  # was the last proposal a return to the best?

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        self.improved = J > self.best_J
        if self.improved:
            self.best_J, self.best_x = float(J), np.array(positions, dtype=float)

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        x = np.asarray(positions, dtype=float)
        back = self.best_x is not None and not self.improved and not self.returned
        self.returned = bool(back and feasible(self.best_x[None])[0])
        if self.returned and self.best_x is not None:
            return self.best_x.copy()  # the last move made J worse: go back, then try another
        moves = np.stack([stream(self.mission.seed, "swarm_hillclimb:moves", robot=rid, step=step).standard_normal((self.tries, 2)) for rid in self.ids], axis=1)
        cand = x[None] + self.step * moves  # (tries, M, 2)
        ok = feasible(cand)
        return cand[int(np.argmax(ok))] if ok.any() else x.copy()
