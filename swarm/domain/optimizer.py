"""The optimizer plug-in seam: the ``Optimizer`` protocol and the registry of installed ones.

An optimizer is pure and deterministic: it is told what was measured
(``observe``) and asked where to go next (``propose``), with every random draw
taken from :func:`swarm.domain.rng.stream`. It never touches I/O, so the same
object runs inside the coordinator, inside a robot agent (the distributed
variant), in the single-process simulator, and in ``swarm replay --check``.

Optimizers are found by name through the entry-point group
``swarm.optimizers`` (:mod:`swarm.domain.plugins`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from swarm.domain.feasibility import Feasibility
from swarm.domain.plugins import load_factory
from swarm.domain.scenario import Mission

__all__ = ["Optimizer", "OptimizerFactory", "make_optimizer"]


@runtime_checkable
class Optimizer(Protocol):
    """A coverage controller.

    positions: (M, 2) metres, in the team order given by the Mission.
    """

    name: str

    def observe(self, step: int, positions: np.ndarray, J: float) -> None:
        """Record the coverage J measured at ``positions`` at ``step``."""

    def propose(self, step: int, positions: np.ndarray, feasible: Feasibility) -> np.ndarray:
        """The (M, 2) positions to move to after ``step``."""
        ...


OptimizerFactory = Callable[[Mission], Optimizer]


def make_optimizer(mission: Mission, name: str | None = None) -> Optimizer:
    """The optimizer called ``name`` (default: the mission's algorithm) for ``mission``."""
    factory: OptimizerFactory = load_factory(name or mission.optimizer.algorithm)
    return factory(mission)
