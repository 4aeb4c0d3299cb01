"""A naive baseline: random perturbation of the best configuration, kept if J improves.

At step k the team tries x_best + alpha_k * zeta, with alpha_k = c / (k+1)^eta
as in CAO (eq. (7)) and zeta ~ N(0, 1) drawn per robot per step from the
``"baseline"`` stream: N draws, the first feasible one is taken. The trial is
measured at the next step; if its J beats the best so far it becomes the best,
otherwise it is forgotten and the next trial is again drawn around the best,
so the team goes back to the best configuration and perturbs it in one move.
With no feasible trial the team goes back to the best configuration itself if
that is feasible, else it holds. No model of J is fitted: this is what CAO's
surrogate has to beat.
"""

from __future__ import annotations

import numpy as np

from coordinator.cao import perturbations, step_size
from swarm.domain.feasibility import Feasibility
from swarm.domain.scenario import Mission

__all__ = ["Baseline"]


class Baseline:
    name = "baseline"

    def __init__(self, mission: Mission) -> None:
        self.mission = mission
        self.settings = mission.optimizer
        self.ids = tuple(r.id for r in mission.robots)
        self.best_x: np.ndarray | None = None  # (M, 2) metres, the best configuration measured so far
        self.best_J = -np.inf

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        # Accept only a strict improvement of the measured J.
        if J > self.best_J:
            self.best_x = np.asarray(positions, dtype=float).copy()
            self.best_J = float(J)

    def alpha(self, step: int) -> float:
        """Eq. (7): alpha_k = c / (k + 1)^eta, metres (CAO's schedule)."""
        return step_size(self.settings, step)

    def trials(self, step: int, base: np.ndarray) -> np.ndarray:
        """(N, M, 2): base + alpha_k * zeta, zeta ~ N(0, 1) drawn per robot per step."""
        return perturbations(self.mission, "baseline", self.ids, step, base)

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        x = np.asarray(positions, dtype=float)
        best = x if self.best_x is None else self.best_x
        cand = self.trials(step, best)
        ok = feasible(cand)
        if ok.any():
            return cand[int(np.argmax(ok))]
        if not np.array_equal(best, x) and feasible(best[None])[0]:
            return best.copy()
        return x.copy()
