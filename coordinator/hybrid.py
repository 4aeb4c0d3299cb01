"""Hybrid controller (remark 4): SPSA for the first steps, then CAO.

Both run side by side and see every measurement, so CAO's window is already
full of SPSA's exploration when it takes over after ``hybrid_spsa_steps``.
"""

from __future__ import annotations

import numpy as np

from coordinator.cao import CAO
from swarm.domain.feasibility import Feasibility
from coordinator.spsa import SPSA
from swarm.domain.scenario import Mission

__all__ = ["Hybrid"]


class Hybrid:
    name = "hybrid"

    def __init__(self, mission: Mission) -> None:
        self.switch = mission.optimizer.hybrid_spsa_steps
        self.spsa = SPSA(mission)
        self.cao = CAO(mission)

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        self.spsa.observe(step, positions, J)
        self.cao.observe(step, positions, J)

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        if step < self.switch:
            return self.spsa.propose(step, positions, feasible)
        return self.cao.propose(step, positions, feasible)
