"""The coordinator: the Optimizer plug-ins (CAO, SPSA, hybrid), feasibility, the step loop."""

from coordinator.core import CoordinatorCore
from coordinator.optimizer import OPTIMIZERS, Feasibility, Optimizer, make_optimizer, register

__all__ = ["Optimizer", "Feasibility", "OPTIMIZERS", "register", "make_optimizer", "CoordinatorCore"]
