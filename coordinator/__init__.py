"""The coordinator: the step loop (J from the robots' polygons, no map) and the built-in optimizers.

The built-ins (CAO, SPSA, hybrid, baseline, explore) are found by name through the
``swarm.optimizers`` entry-point group, like any third-party optimizer.
"""

from coordinator.baseline import Baseline
from coordinator.cao import CAO
from coordinator.core import CoordinatorCore
from coordinator.explore import Explorer
from coordinator.hybrid import Hybrid
from coordinator.spsa import SPSA

__all__ = ["CoordinatorCore", "CAO", "SPSA", "Hybrid", "Baseline", "Explorer"]
