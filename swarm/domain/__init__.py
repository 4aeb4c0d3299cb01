"""The ground floor: the domain model every other package stands on, importing none of them.

Scenario and mission (:mod:`.scenario`), geometry (:mod:`.geometry`), the
feasibility rule (:mod:`.feasibility`), the optimizer protocol and its
plug-in registry (:mod:`.optimizer`, :mod:`.plugins`), seeded streams
(:mod:`.rng`), the clock (:mod:`.clock`) and the error tree (:mod:`.errors`).
"""

__version__ = "0.1.0"

from swarm.domain.errors import (  # noqa: E402
    LogError,
    ProtocolError,
    ScenarioError,
    SwarmError,
    TransportError,
)
from swarm.domain.feasibility import Feasibility  # noqa: E402
from swarm.domain.optimizer import Optimizer, make_optimizer  # noqa: E402
from swarm.domain.plugins import optimizer_names  # noqa: E402
from swarm.domain.scenario import Mission, Scenario, builtin_names, load_scenario  # noqa: E402

__all__ = [
    "__version__",
    "SwarmError",
    "ScenarioError",
    "ProtocolError",
    "TransportError",
    "LogError",
    "Scenario",
    "Mission",
    "load_scenario",
    "builtin_names",
    "Feasibility",
    "Optimizer",
    "make_optimizer",
    "optimizer_names",
]
